"""Battery model of Eqs. (1)-(8): current, power limit and the analytic Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

from nonlinear_ref import BatteryPlant, PowerLimitError, current_A, max_discharge_power_W, operating_point
from nonlinear_ref.battery import rates_jacobian

# States inside table cells (away from the SOC breakpoints 0.1k and the T breakpoints 0/10/25/40/45 degC),
# with traction demands from regeneration to a hard acceleration and Q_dot from off to full cooling.
TEMP_C = np.array([30.3, 33.7, 41.2, 27.5, 37.9, 18.4])
SOC = np.array([0.55, 0.73, 0.42, 0.81, 0.36, 0.64])
P_TRAC_W = np.array([20e3, -15e3, 5e3, 30e3, 0.0, 45e3])
Q_DOT_W = np.array([-1500.0, -3000.0, 0.0, -700.0, -2200.0, -10.0])


def _rates(preset, temp, soc, q):
    out = rates_jacobian(preset.battery, preset.cooling.a_c, temp, soc, P_TRAC_W, q)
    return np.array([out.dT_dt, out.dsoc_dt])


@pytest.mark.parametrize(
    ("variable", "step"),
    [("T", 1e-3), ("soc", 1e-5), ("q", 0.1)],
)
def test_rates_jacobian_matches_central_differences(preset, variable, step):
    jac = rates_jacobian(preset.battery, preset.cooling.a_c, TEMP_C, SOC, P_TRAC_W, Q_DOT_W)
    shift = {name: np.zeros_like(TEMP_C) for name in ("T", "soc", "q")}
    shift[variable] = np.full_like(TEMP_C, step)
    up = _rates(preset, TEMP_C + shift["T"], SOC + shift["soc"], Q_DOT_W + shift["q"])
    down = _rates(preset, TEMP_C - shift["T"], SOC - shift["soc"], Q_DOT_W - shift["q"])
    fd_temp_rate, fd_soc_rate = (up - down) / (2 * step)
    suffix = {"T": "dT", "soc": "dsoc", "q": "dq"}[variable]
    np.testing.assert_allclose(getattr(jac, f"dT_dt_{suffix}"), fd_temp_rate, rtol=1e-6, atol=1e-15)
    np.testing.assert_allclose(getattr(jac, f"dsoc_dt_{suffix}"), fd_soc_rate, rtol=1e-6, atol=1e-18)


def test_vectorized_rates_equal_the_scalar_routes(preset):
    """rates_jacobian, operating_point and the plant's rates are three codings of Eqs. (1)-(5)."""
    jac = rates_jacobian(preset.battery, preset.cooling.a_c, TEMP_C, SOC, P_TRAC_W, Q_DOT_W)
    plant = BatteryPlant(preset)
    for k in range(TEMP_C.size):
        power = P_TRAC_W[k] + preset.cooling.a_c * Q_DOT_W[k]
        op = operating_point(preset.battery, TEMP_C[k], SOC[k], power, Q_DOT_W[k])
        dT, dsoc, current, *_ = plant.rates(TEMP_C[k], SOC[k], P_TRAC_W[k], Q_DOT_W[k])
        assert jac.dT_dt[k] == pytest.approx(op.dT_dt_K_per_s, rel=1e-12) == dT
        assert jac.dsoc_dt[k] == pytest.approx(op.dsoc_dt_per_s, rel=1e-12) == dsoc
        assert jac.current_A[k] == pytest.approx(op.current_A, rel=1e-12) == current


@pytest.mark.parametrize("power_W", [-40e3, -1e3, 0.0, 1e-6, 1.0, 12e3, 60e3])
def test_current_delivers_the_power_at_the_terminal_voltage(preset, power_W):
    """Eq. (4): U I = P with U = U_oc - I R, and I is the smaller (efficient) root."""
    uoc = preset.battery.ocv_V(0.6, 35.0)
    r = preset.battery.resistance_ohm(0.6, 35.0)
    current = current_A(power_W, uoc, r)
    voltage = uoc - current * r
    assert voltage * current == pytest.approx(power_W, rel=1e-12, abs=1e-9)
    assert current < uoc / (2 * r)
    assert np.sign(current) == np.sign(power_W)


def test_current_keeps_full_precision_at_tiny_power(preset):
    # the textbook root (U_oc - sqrt(U_oc^2 - 4RP)) / 2R keeps only ~5 digits at 1 uW; I = P / U_oc to first order
    uoc, r = 680.0, 1.4
    assert current_A(1e-6, uoc, r) == pytest.approx(1e-6 / uoc, rel=1e-9)


def test_current_raises_beyond_the_deliverable_power(preset):
    uoc, r = 680.0, 1.4
    p_peak = uoc * uoc / (4 * r)
    assert np.isfinite(current_A(0.999 * p_peak, uoc, r))
    with pytest.raises(PowerLimitError, match="exceeds what the pack can deliver"):
        current_A(1.001 * p_peak, uoc, r)
    # one bad entry in a vector is enough: never a NaN in the result
    with pytest.raises(PowerLimitError):
        current_A(np.array([1e3, 1.5 * p_peak, 2e3]), uoc, r)
    with pytest.raises(PowerLimitError):
        operating_point(preset.battery, 35.0, 0.5, 1e6, 0.0)
    with pytest.raises(PowerLimitError):
        rates_jacobian(preset.battery, preset.cooling.a_c, np.array([35.0]), np.array([0.5]), np.array([1e6]), 0.0)


@pytest.mark.parametrize(("soc", "temp_C"), [(0.8, 35.0), (0.35, 22.0), (0.95, 44.0)])
def test_max_discharge_power_sits_on_the_cell_voltage_floor(preset, soc, temp_C):
    battery = preset.battery
    uoc, r = battery.ocv_V(soc, temp_C), battery.resistance_ohm(soc, temp_C)
    floor_V = battery.voltage_min_V
    assert floor_V == pytest.approx(168 * 3.0)
    p_max = max_discharge_power_W(uoc, r, floor_V)
    at_max = uoc - r * current_A(p_max, uoc, r)
    assert at_max == pytest.approx(floor_V, rel=1e-9)  # 3.0 V per cell exactly at the limit
    beyond = uoc - r * current_A(1.001 * p_max, uoc, r)
    assert beyond < floor_V


def test_max_discharge_power_is_the_peak_when_the_floor_is_low():
    uoc, r = 680.0, 1.4
    assert max_discharge_power_W(uoc, r, 0.3 * uoc) == pytest.approx(uoc * uoc / (4 * r), rel=1e-15)
    # continuity where the two branches meet (floor = U_oc / 2)
    assert max_discharge_power_W(uoc, r, 0.5 * uoc) == pytest.approx(uoc * uoc / (4 * r), rel=1e-15)


def test_heating_follows_eq_1_and_soc_eq_5(preset):
    battery = preset.battery
    op = operating_point(battery, 35.0, 0.6, 25e3, -3000.0)
    assert op.heat_W == pytest.approx(op.current_A**2 * op.resistance_ohm, rel=1e-14)
    assert op.dT_dt_K_per_s == pytest.approx((op.heat_W - 3000.0) / (57.12 * 521.0), rel=1e-12)
    # C_nom = 10.8 kWh at 168 x 3.87 V, in ampere-seconds
    assert op.dsoc_dt_per_s == pytest.approx(-op.current_A / (10800.0 / (168 * 3.87) * 3600.0), rel=1e-12)
