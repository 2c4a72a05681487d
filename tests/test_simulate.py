"""The closed loop, its summary and table, the baseline controllers, and the run figures."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.figure import Figure

from qpbtm import SUMMARY_KEYS, ConfigError, Controller, NoCooling, RuleBased, saving, simulate
from qpbtm.plotting import plot_run, plot_runs


def test_summary_has_exactly_the_documented_keys(udds_uncooled):
    summary = udds_uncooled.summary()
    assert tuple(summary) == SUMMARY_KEYS
    assert summary["solver"] == {}  # no solver in the baseline controllers
    json.dumps(summary)  # plain values only: the CLI writes it as JSON


def test_uncooled_udds_heats_the_pack_by_about_10_K(udds_uncooled):
    summary = udds_uncooled.summary()
    assert 9.0 <= summary["T_max_C"] - 35.0 <= 11.0
    assert summary["cooling_energy_Wh"] == 0.0
    assert summary["violation_s"] > 0 and summary["violation_Ks"] > 0
    assert np.all(np.diff(udds_uncooled.temp_C) >= 0)  # no cooler: I^2 R only ever heats
    assert summary["duration_s"] == 1369.0


def test_rule_based_udds_holds_the_set_point(udds_rule_based, udds_uncooled):
    run = udds_rule_based
    summary = run.summary()
    assert 34.0 <= np.min(run.temp_C) and np.max(run.temp_C) <= 36.5
    assert summary["violation_s"] == 0.0
    assert summary["cooling_energy_Wh"] > 0
    # full cooling when on: each second on costs |a_c| * 3 kW = 1 kW of battery power
    seconds_on = np.count_nonzero(run.q_dot_W == -3000.0)
    assert np.all((run.q_dot_W == 0.0) | (run.q_dot_W == -3000.0))
    assert summary["cooling_energy_Wh"] == pytest.approx(seconds_on * 1000.0 / 3600.0, rel=1e-12)
    # cooling is paid for from the battery
    baseline = udds_uncooled.summary()
    assert summary["battery_energy_Wh"] == pytest.approx(
        baseline["battery_energy_Wh"] + summary["cooling_energy_Wh"], rel=1e-12
    )
    assert summary["soc_drop"] > baseline["soc_drop"]


def test_rule_based_switches_with_hysteresis(udds_rule_based):
    temp, q = udds_rule_based.temp_C[:-1], udds_rule_based.q_dot_W
    assert np.all(q[temp > 35.5] == -3000.0)
    assert np.all(q[temp < 34.5] == 0.0)
    inside = (temp >= 34.5) & (temp <= 35.5)
    keeps = q[1:][inside[1:]] == q[:-1][inside[1:]]  # inside the band the switch keeps its state
    assert np.all(keeps)


def test_to_pandas_has_one_row_per_interval(udds_rule_based):
    frame = udds_rule_based.to_pandas()
    assert len(frame) == udds_rule_based.time_s.size - 1 == 1369
    for column in ("time_s", "temp_C", "soc", "temp_next_C", "q_dot_W", "battery_power_W", "unmet_W"):
        assert column in frame.columns
    np.testing.assert_array_equal(frame["temp_next_C"].to_numpy()[:-1], frame["temp_C"].to_numpy()[1:])


def test_same_inputs_give_identical_results(udds_rule_based):
    again = simulate("udds", RuleBased(), t0_C=35.0)
    np.testing.assert_array_equal(again.temp_C, udds_rule_based.temp_C)
    np.testing.assert_array_equal(again.soc, udds_rule_based.soc)
    for name, values in udds_rule_based.signals.items():
        if name != "controller_ms":
            np.testing.assert_array_equal(again.signals[name], values)
    first, second = udds_rule_based.summary(), again.summary()
    first.pop("wall_s"), second.pop("wall_s")
    assert first == second


def test_longer_control_interval_holds_the_input_over_blocks():
    run = simulate("nycc", RuleBased(), t0_C=35.6, dt_s=5)
    assert run.time_s[1] == 5.0 and run.time_s.size == 598 // 5 + 1
    assert run.q_dot_W[0] == -3000.0  # above set-point + dead-band at the start


def test_saving_against_a_baseline():
    base = {"soc_drop": 0.10, "battery_energy_Wh": 1000.0}
    better = {"soc_drop": 0.09, "battery_energy_Wh": 950.0}
    assert saving(better, base) == pytest.approx({"soc_drop": 0.10, "battery_energy": 0.05})


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"soc0": 3.0}, "soc0 must lie in"),
        ({"t0_C": float("nan")}, "t0_C must be a finite"),
        ({"t0_C": 120.0}, "far outside the resistance table"),
        ({"dt_s": 1.5}, "whole number of seconds"),
        ({"preset": "tesla"}, "unknown preset 'tesla'"),
        ({"forecast": "psychic"}, "unknown forecast 'psychic'"),
    ],
)
def test_bad_simulation_inputs_raise(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        simulate("nycc", NoCooling(), **kwargs)


def test_an_object_without_the_controller_methods_is_rejected():
    with pytest.raises(ConfigError, match="does not implement"):
        simulate("nycc", object())
    assert isinstance(RuleBased(), Controller) and isinstance(NoCooling(), Controller)


@pytest.mark.parametrize(
    ("kwargs", "fragment"), [({"deadband_K": -1.0}, "deadband_K"), ({"setpoint_C": np.inf}, "setpoint_C")]
)
def test_bad_thermostat_settings_raise(kwargs, fragment):
    with pytest.raises(ConfigError, match=fragment):
        RuleBased(**kwargs)


def _texts(fig):
    axes = fig.axes
    labels = [ax.get_ylabel() for ax in axes] + [axes[-1].get_xlabel()]
    legends = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in axes]
    return labels, legends


def test_plot_run_draws_three_labelled_panels(udds_rule_based, tmp_path):
    fig = plot_run(udds_rule_based)
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    labels, legends = _texts(fig)
    assert labels == ["temperature (°C)", "SOC (%)", "power (kW)", "time (s)"]
    assert "allowed range" in legends[0] and "allowed range" in legends[1]
    assert len(legends[2]) == 2  # Q_dot and P_temp
    # the lines carry the run's data in the plotted units
    temp_line = fig.axes[0].get_lines()[0]
    np.testing.assert_array_equal(temp_line.get_ydata(), udds_rule_based.temp_C)
    assert np.min(fig.axes[2].get_lines()[0].get_ydata()) == pytest.approx(-3.0)
    # the shaded temperature band is the 20-40 degC limit
    band = [p for p in fig.axes[0].patches if p.get_label() == "allowed range"][0]
    corners = fig.axes[0].transData.inverted().transform(band.get_transform().transform(band.get_path().vertices))
    assert (corners[:, 1].min(), corners[:, 1].max()) == pytest.approx((20.0, 40.0))
    path = tmp_path / "run.png"
    fig.savefig(path, dpi=60)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert fig._repr_png_()[:8] == b"\x89PNG\r\n\x1a\n"  # what a notebook displays


def test_plot_runs_overlays_one_line_per_run(udds_rule_based, udds_uncooled):
    fig = plot_runs([udds_uncooled, udds_rule_based], ["no cooling", "rule-based"], title="UDDS")
    _, legends = _texts(fig)
    assert legends[0][:2] == ["no cooling", "rule-based"]
    assert len(fig.axes[0].get_lines()) >= 2
    # the temperature view shows the uncooled peak above the 40 degC limit
    low, high = fig.axes[0].get_ylim()
    assert high > np.max(udds_uncooled.temp_C) and low < 35.0
    with pytest.raises(ConfigError, match="2 results but 1 labels"):
        plot_runs([udds_uncooled, udds_rule_based], ["only one"])
    with pytest.raises(ConfigError, match="at least one"):
        plot_runs([])
