"""The resistance scale k of the ``amini2018`` pack, recomputed from the plant alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nonlinear_ref import AMINI2018_R_SCALE
from nonlinear_ref.calibration import calibrate_r_scale, uncooled_rise_K
from qpbtm import NoCooling, simulate


def _with_scale(preset, k):
    return preset.replace(battery=dataclasses.replace(preset.battery, r_scale=k))


def test_rise_at_the_calibrated_scale_is_10_K(preset, udds):
    assert preset.battery.r_scale == AMINI2018_R_SCALE
    assert uncooled_rise_K(preset, udds.speed_mps) == pytest.approx(10.0, abs=0.05)


def test_calibrated_scale_is_bracketed_within_half_a_percent(preset, udds):
    """The rise grows with k, so rises on either side of 10 K at k (1 -/+ 0.5 %) pin the root within 0.5 %."""
    below = uncooled_rise_K(_with_scale(preset, AMINI2018_R_SCALE * 0.995), udds.speed_mps)
    above = uncooled_rise_K(_with_scale(preset, AMINI2018_R_SCALE * 1.005), udds.speed_mps)
    assert below < 10.0 < above


@pytest.mark.slow
def test_calibrate_r_scale_recomputes_the_shipped_constant(preset, udds):
    k = calibrate_r_scale(preset, udds.speed_mps)
    assert k == pytest.approx(AMINI2018_R_SCALE, rel=0.005)


def test_udds_hill_makes_more_heat_than_the_cooler_removes(udds_uncooled):
    """The hard accelerations of t = 190-310 s make ~5 kW of heat, above the cooler's 3 kW (the paper's Fig. 2)."""
    run = udds_uncooled
    hill = (run.time_s[:-1] >= 190) & (run.time_s[:-1] <= 310)
    peak_W = np.max(run.heat_W[hill])
    assert peak_W > -run.preset.cooling.q_dot_min_W
    assert peak_W == pytest.approx(5e3, rel=0.1)


@pytest.mark.parametrize("cycle", ["nycc", "hwfet", "wltc3b"])
def test_hot_pack_meets_the_demand_of_the_other_cycles(cycle):
    summary = simulate(cycle, NoCooling(), t0_C=35.0).summary()
    assert summary["unmet_energy_Wh"] == 0.0
    assert summary["trace_miss_s"] == 0.0


def test_hot_pack_meets_the_udds_demand(udds_uncooled):
    summary = udds_uncooled.summary()
    assert summary["unmet_energy_Wh"] == 0.0
    assert summary["trace_miss_s"] == 0.0
