"""The back-offs of the upper temperature limit learned from the closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from qpbtm import ConfigError
from qpbtm.mpc.backoff import BackoffOptions, BurstReserve, LearnedBackoff


def _fed(options, errors_K, n_steps=4, dt_s=5.0):
    """A back-off that saw plans at 0, 5, 10, ... s and, at each later instant, errors_K[j - 1] at look-ahead j."""
    learned = LearnedBackoff(n_steps, dt_s, options)
    for i in range(40):
        t_s = dt_s * i
        learned.observe(t_s, 40.0)
        planned = 40.0 - np.concatenate([[0.0], errors_K])  # realised 40 degC lands errors_K above these
        learned.remember(t_s, planned)
    return learned


def test_margin_is_the_running_maximum_of_the_quantiles_capped_at_max_K():
    learned = _fed(BackoffOptions(quantile=0.9, window=20, max_K=1.5, min_samples=3), np.array([0.4, 0.2, 1.0, 2.0]))
    np.testing.assert_allclose(learned.margin_K(), [0.4, 0.4, 1.0, 1.5], rtol=0, atol=1e-12)


def test_quantile_of_varied_errors():
    """Errors 0.0, 0.1, ..., 0.9 K at look-ahead 1 repeat; the 0.9 quantile of the last ten is 0.81 K."""
    learned = LearnedBackoff(1, 1.0, BackoffOptions(quantile=0.9, window=10, max_K=5.0, min_samples=10))
    for i in range(30):
        learned.observe(float(i), 40.0)
        learned.remember(float(i), np.array([40.0, 40.0 - 0.1 * ((i + 1) % 10)]))
    np.testing.assert_allclose(learned.margin_K(), [np.quantile(0.1 * np.arange(10), 0.9)], rtol=1e-12)


def test_over_predicting_layer_and_too_few_samples_give_no_margin():
    assert not _fed(BackoffOptions(), np.full(4, -0.7)).margin_K().any()
    few = LearnedBackoff(3, 5.0, BackoffOptions(min_samples=5))
    for i in range(4):  # four errors of 1 K at look-ahead 1 only
        few.observe(5.0 * i, 41.0)
        few.remember(5.0 * i, np.full(4, 40.0))
    assert not few.margin_K().any()


@pytest.mark.parametrize(
    ("options", "bad"),
    [
        ({"quantile": 1.5}, "quantile"),
        ({"window": 0}, "window"),
        ({"max_K": -1.0}, "max_K"),
        ({"min_samples": 10, "window": 5}, "min_samples"),
        ({"window": 2.5}, "window"),
        ({"burst_window_s": -1}, "burst_window_s"),
        ({"burst_prior_K": float("nan")}, "burst_prior_K"),
        ({"burst_prior_s": -5.0}, "burst_prior_s"),
    ],
)
def test_bad_options_raise_config_error(options, bad):
    with pytest.raises(ConfigError, match=bad):
        BackoffOptions(**options)


def _reserve_after(preset, temps_C, q_dots_W, **options):
    """A burst reserve that measured ``temps_C`` (1 s apart) under the inputs ``q_dots_W`` applied before each."""
    reserve = BurstReserve(preset, 1.0, BackoffOptions(**options))
    for temp_C, q_dot_W in zip(temps_C, q_dots_W, strict=True):
        reserve.observe(temp_C, q_dot_W)
    return reserve


def test_reserve_is_the_worst_rise_under_full_cooling(preset):
    """Under full cooling every measured rise counts as it is: the reserve is the largest climb."""
    full = preset.cooling.q_dot_min_W
    temps = [35.0, 35.5, 36.5, 36.2, 36.4, 37.0, 36.0]  # climbs 1.5 K, dips 0.3, climbs 0.8 K
    reserve = _reserve_after(preset, temps, [full] * len(temps), burst_prior_K=0.0)
    assert reserve.reserve_K() == pytest.approx(1.5 - 0.3 + 0.8, abs=1e-12)


def test_reserve_subtracts_the_cooling_left_unused(preset):
    """Rising 0.5 K/s with the cooler off, the pack would have risen 0.5 - |Q_dot_min| / (m C_th) per second
    under full cooling; a pack held still with the cooler off would have cooled, so it shows no burst."""
    per_s_K = -preset.cooling.q_dot_min_W / preset.battery.thermal_capacity_J_per_K
    rising = _reserve_after(preset, [35.0, 35.5, 36.0, 36.5, 37.0], [0.0] * 5, burst_prior_K=0.0)
    assert rising.reserve_K() == pytest.approx(4 * (0.5 - per_s_K), abs=1e-12)
    assert _reserve_after(preset, [35.0] * 11, [0.0] * 11, burst_prior_K=0.0).reserve_K() == 0.0


def test_reserve_forgets_bursts_older_than_its_window(preset):
    full = preset.cooling.q_dot_min_W
    temps = [35.0, 37.0] + [37.0 - 0.01 * i for i in range(1, 30)]
    recent = _reserve_after(preset, temps, [full] * len(temps), burst_prior_K=0.0, burst_window_s=10)
    assert recent.reserve_K() == 0.0
    whole = _reserve_after(preset, temps, [full] * len(temps), burst_prior_K=0.0, burst_window_s=100)
    assert whole.reserve_K() == pytest.approx(2.0, abs=1e-12)


def test_reserve_prior_fades_over_its_seconds(preset):
    full = preset.cooling.q_dot_min_W
    fresh = BurstReserve(preset, 1.0, BackoffOptions(burst_prior_K=2.0, burst_prior_s=120.0))
    assert fresh.reserve_K() == 2.0
    still = [36.0] * 61  # 60 intervals of no rise under full cooling: no burst seen
    assert _reserve_after(preset, still, [full] * 61, burst_prior_s=120.0).reserve_K() == pytest.approx(1.0)
    assert _reserve_after(preset, [36.0] * 200, [full] * 200).reserve_K() == 0.0
    assert _reserve_after(preset, [36.0] * 5, [full] * 5, burst_window_s=0).reserve_K() == 0.0


def test_partly_filled_windows_give_numpy_quantiles():
    """While the windows fill, each look-ahead's quantile is np.nanquantile's of the errors it has (to the bit)."""
    rng = np.random.default_rng(7)
    learned = LearnedBackoff(6, 1.0, BackoffOptions(quantile=0.8, window=50, max_K=100.0, min_samples=1))
    for i in range(30):
        learned.observe(float(i), 40.0)
        learned.remember(float(i), 40.0 - np.concatenate([[0.0], rng.normal(0.0, 1.0, 6)]))
    errors = learned._errors_K
    expected = np.minimum(np.maximum.accumulate(np.maximum(np.nanquantile(errors, 0.8, axis=1), 0.0)), 100.0)
    np.testing.assert_array_equal(learned.margin_K(), expected)
    assert np.isnan(errors).any()  # the windows are only partly filled
