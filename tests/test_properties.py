"""Property-based closed loops (hypothesis): random valid speed traces, T0 and SOC0.

For every drawn case: the loop completes, the states are finite and
physical, the heat and charge balances of the plant hold, and a second run
with the same inputs gives bit-identical results. The rule-based loop gets
:data:`THERMOSTAT_EXAMPLES` examples, the single-layer MPC (10 s horizon)
:data:`MPC_EXAMPLES`, sized so that this file runs in well under a minute.

The balances (0.1 % of the gross flow, :data:`BALANCE_TOL`):
``m C (T_N - T_0) = sum (I^2 R + Q_dot) dt`` (Eq. 1) and
``SOC_N - SOC_0 = -sum I dt / C_nom`` (Eq. 5), on the interval means the
plant records.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from qpbtm import DriveCycle, RuleBased, simulate
from qpbtm.mpc.single_layer import SingleLayerMPC

THERMOSTAT_EXAMPLES = 50
MPC_EXAMPLES = 10
BALANCE_TOL = 1e-3
SPEED_MAX_MPS = 35.0


@st.composite
def speed_traces(draw, min_s: int = 20, max_s: int = 120):
    """A 1 Hz trace: a start speed, then accelerations within +-3 m/s^2, clipped to 0..35 m/s."""
    start = draw(st.floats(0.0, 30.0))
    accel = draw(st.lists(st.floats(-3.0, 3.0), min_size=min_s, max_size=max_s))
    speed = np.clip(start + np.cumsum([0.0, *accel]), 0.0, SPEED_MAX_MPS)
    return DriveCycle("drawn", speed)


#: Start temperatures across the whole range ``simulate`` accepts short of
#: the extremes (tables held at their edge outside 0-45 degC) and SOCs from
#: which two minutes at full power cannot empty or overfill the pack.
T0_C = st.floats(-10.0, 55.0)
SOC0 = st.floats(0.3, 0.95)


def _check_run(run) -> None:
    preset = run.preset
    n = run.time_s.size - 1
    assert all(values.shape == (n,) for values in run.signals.values())
    assert np.all(np.isfinite(run.temp_C)) and np.all(np.isfinite(run.soc))
    assert np.all((run.soc > 0.0) & (run.soc < 1.0))
    # I^2 R >= 0: only the cooler, at most 3 kW, takes heat out
    cooling_K = -preset.cooling.q_dot_min_W * run.dt_s / preset.battery.thermal_capacity_J_per_K
    assert np.all(np.diff(run.temp_C) >= -cooling_K * (1 + 1e-9)) and np.all(run.heat_W >= 0.0)
    # the trace-miss path only ever cuts a traction demand, never regeneration
    assert np.all(run.unmet_W >= -1e-9) and np.all(run.unmet_W <= np.maximum(run.p_trac_demand_W, 0.0) + 1e-6)

    dt = run.dt_s
    heat_in_J = np.sum(run.heat_W + run.q_dot_W) * dt
    stored_J = preset.battery.thermal_capacity_J_per_K * (run.temp_C[-1] - run.temp_C[0])
    gross_J = np.sum(np.abs(run.heat_W) + np.abs(run.q_dot_W)) * dt
    assert abs(stored_J - heat_in_J) <= BALANCE_TOL * gross_J + 1e-9

    charge = -np.sum(run.current_A) * dt / preset.battery.capacity_As
    gross = np.sum(np.abs(run.current_A)) * dt / preset.battery.capacity_As
    assert abs((run.soc[-1] - run.soc[0]) - charge) <= BALANCE_TOL * gross + 1e-12


def _check_identical(first, second) -> None:
    assert np.array_equal(first.temp_C, second.temp_C) and np.array_equal(first.soc, second.soc)
    for name, values in first.signals.items():
        if name != "controller_ms":  # wall time, the one thing that may differ
            assert np.array_equal(values, second.signals[name]), name


@settings(max_examples=THERMOSTAT_EXAMPLES, deadline=None)
@given(cycle=speed_traces(), t0_C=T0_C, soc0=SOC0)
def test_thermostat_loop_on_random_traces(cycle, t0_C, soc0):
    run = simulate(cycle, RuleBased(), t0_C=t0_C, soc0=soc0)
    _check_run(run)
    assert set(np.unique(run.q_dot_W)) <= {0.0, -3000.0}
    _check_identical(run, simulate(cycle, RuleBased(), t0_C=t0_C, soc0=soc0))


@settings(max_examples=MPC_EXAMPLES, deadline=None)
@given(cycle=speed_traces(max_s=60), t0_C=T0_C, soc0=SOC0)
def test_single_layer_mpc_loop_on_random_traces(cycle, t0_C, soc0):
    run = simulate(cycle, SingleLayerMPC(10), t0_C=t0_C, soc0=soc0)
    _check_run(run)
    records = [record for step in run.solves for record in step]
    assert len(records) == run.time_s.size - 1
    assert all(record.failed == (record.fallback is not None) for record in records)
    assert np.all((run.q_dot_W >= -3000.0 - 1e-6) & (run.q_dot_W <= 1e-6))
    _check_identical(run, simulate(cycle, SingleLayerMPC(10), t0_C=t0_C, soc0=soc0))
