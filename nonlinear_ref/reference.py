"""CasADi-free reference solutions: the exact NMPC step and the offline optimum.

Two yardsticks for the linearized (QP) controllers of :mod:`qpbtm`:

:func:`solve_nmpc`
    One step of the single-layer economic MPC of Eq. (11), exactly as
    :mod:`nonlinear_ref.problem` defines it (Euler model of Eqs. 9-10, soft
    T and SOC limits, ``q_dot_min_W <= Q_dot <= q_dot_max_W``), solved as a
    smooth nonlinear program by SLSQP without any linearization of the
    model. Single shooting: the inputs (in kW) and one slack per limited
    state are the unknowns, the states are functions of the inputs, and the
    soft limits become the smooth constraints ``s >= T - T_UL``,
    ``s >= T_LL - T``, ``s >= 0`` (likewise for SOC, in percentage points).
    Gradients and constraint Jacobians are analytic: the forward
    sensitivities of the Euler recursion built from
    :func:`nonlinear_ref.battery.rates_jacobian`.

:func:`offline_optimum`
    With the whole cycle known, the least cooling energy (Wh) plus a soft
    penalty on temperatures outside [T_LL, T_UL], found by dynamic
    programming on a temperature grid with the reference plant's RK4 step
    (:class:`VectorPlant`, the array form of
    :class:`nonlinear_ref.plant.BatteryPlant`) as the transition. The SOC
    is a slowly varying parameter of the transition, taken from the
    previous forward pass and iterated to a fixed point.

:func:`solve_offline_nlp`
    The same whole-cycle problem as an NLP (the machinery of
    :func:`solve_nmpc` with the Euler model), for short cycles: it
    cross-checks the dynamic programme.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.optimize import minimize

from .battery import max_discharge_power_array_W, max_discharge_power_W, operating_point, rates_jacobian
from .errors import ConfigError, PowerLimitError, SolverError
from .params import Preset
from .plant import BatteryPlant
from .problem import CostWeights, economic_cost_kJ, limit_excess
from .vehicle import motor_limit_battery_W

#: A state whose extreme rollouts stay this far inside a limit gets no slack
#: for it (K for temperature, percentage points for SOC); see :func:`solve_nmpc`.
SCREEN_MARGIN = 0.5


# --------------------------------------------------------------------------
# The exact NMPC step
# --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class NmpcResult:
    """Solution of one exact NMPC step.

    Attributes
    ----------
    q_dot_W : ndarray, shape (N,)
        Optimal heat flows.
    temp_C, soc : ndarray, shape (N + 1,)
        Euler rollout of ``q_dot_W`` from the initial state (Eqs. 9-10).
    cost_kJ : float
        :func:`nonlinear_ref.problem.economic_cost_kJ` of that rollout.
    status : str
        SLSQP's exit message.
    success : bool
        True when SLSQP met its tolerance.
    iterations : int
        SLSQP iterations (summed when the slack screening re-solved).
    kkt_residual : float
        Largest violation of the first-order conditions at the solution
        (stationarity projected on the bounds, complementarity and primal
        feasibility of the limit rows), in kJ per unit of the scaled
        variables, from SLSQP's multipliers.
    p_trac_W : ndarray, shape (N,)
        The traction preview the problem used (after clipping).
    clipped_steps : int
        Preview steps whose demand exceeded what the pack and motor deliver.
    solve_ms : float
        Wall time of the whole solve.
    """

    q_dot_W: np.ndarray
    temp_C: np.ndarray
    soc: np.ndarray
    cost_kJ: float
    status: str
    success: bool
    iterations: int
    kkt_residual: float
    p_trac_W: np.ndarray
    clipped_steps: int
    solve_ms: float

    def __post_init__(self) -> None:
        n = np.shape(self.q_dot_W)[0]
        if np.shape(self.temp_C) != (n + 1,) or np.shape(self.soc) != (n + 1,) or np.shape(self.p_trac_W) != (n,):
            raise ConfigError(
                f"NmpcResult needs N inputs and N + 1 states, got {np.shape(self.q_dot_W)}, "
                f"{np.shape(self.temp_C)}, {np.shape(self.soc)} and a preview of {np.shape(self.p_trac_W)}"
            )


class _EulerModel:
    """Euler rollout of Eqs. (9)-(10) and its input sensitivities, per kW."""

    def __init__(self, preset: Preset, temp0_C: float, soc0: float, p_trac_W: np.ndarray, dt_s: float) -> None:
        self.battery = preset.battery
        self.a_c = preset.cooling.a_c
        self.temp0_C = float(temp0_C)
        self.soc0 = float(soc0)
        self.p_trac_W = p_trac_W
        self.dt_s = float(dt_s)
        self._key: bytes | None = None
        self._states: tuple[np.ndarray, np.ndarray] | None = None
        self._sens: tuple[np.ndarray, np.ndarray] | None = None

    def rollout(self, q_kW: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(T, SOC)`` at steps 0..N for inputs in kW (cached)."""
        key = q_kW.tobytes()
        if key != self._key:
            self._key, self._sens = key, None
            bat, a_c, dt = self.battery, self.a_c, self.dt_s
            n = q_kW.size
            temp = np.empty(n + 1)
            soc = np.empty(n + 1)
            t, s = self.temp0_C, self.soc0
            temp[0], soc[0] = t, s
            for i, (p, q) in enumerate(zip(self.p_trac_W.tolist(), (1e3 * q_kW).tolist())):
                op = operating_point(bat, t, s, p + a_c * q, q)
                t += dt * op.dT_dt_K_per_s
                s += dt * op.dsoc_dt_per_s
                temp[i + 1], soc[i + 1] = t, s
            self._states = (temp, soc)
        return self._states

    def sensitivities(self, q_kW: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``dT_j/du_i`` and ``dSOC_j/du_i`` (rows j = 1..N, columns i, u in kW)."""
        temp, soc = self.rollout(q_kW)
        if self._sens is None:
            n = q_kW.size
            jac = rates_jacobian(self.battery, self.a_c, temp[:-1], soc[:-1], self.p_trac_W, 1e3 * q_kW)
            dt = self.dt_s
            a = np.empty((n, 2, 2))
            a[:, 0, 0] = 1.0 + dt * jac.dT_dt_dT
            a[:, 0, 1] = dt * jac.dT_dt_dsoc
            a[:, 1, 0] = dt * jac.dsoc_dt_dT
            a[:, 1, 1] = 1.0 + dt * jac.dsoc_dt_dsoc
            b_t = 1e3 * dt * jac.dT_dt_dq
            b_s = 1e3 * dt * jac.dsoc_dt_dq
            d_temp = np.zeros((n, n))
            d_soc = np.zeros((n, n))
            g = np.zeros((2, n))
            for j in range(n):
                g[:, :j] = a[j] @ g[:, :j]
                g[0, j], g[1, j] = b_t[j], b_s[j]
                d_temp[j, : j + 1] = g[0, : j + 1]
                d_soc[j, : j + 1] = g[1, : j + 1]
            self._sens = (d_temp, d_soc)
        return self._sens


def deliverable_preview_W(preset: Preset, temp_lo_C, temp_hi_C, soc, p_trac_W) -> tuple[np.ndarray, int]:
    """Clip a traction preview to what the motor and the pack can deliver.

    The plant serves the cooler first and delivers at most
    ``max_discharge_power_W - P_temp`` (and the motor's rated power). The
    preview is clipped to that limit with the cooler at full power and the
    pack at the weaker of two temperatures per step (``temp_lo_C``,
    ``temp_hi_C``: the range the states can reach). The clipped demand then
    stays deliverable for every input the optimizer tries: the voltage
    floor keeps it at least 23 % below the power at which Eq. (4) has no
    solution (both shipped presets, the whole table). Returns the clipped
    preview and the number of clipped steps.
    """
    bat = preset.battery
    p = np.asarray(p_trac_W, dtype=float)
    p_temp_max_W = preset.cooling.a_c * preset.cooling.q_dot_min_W
    limit = np.full(p.size, motor_limit_battery_W(preset.vehicle))
    for temps in (temp_lo_C, temp_hi_C):
        pack = max_discharge_power_array_W(bat.ocv_pack(soc, temps), bat.r_pack(soc, temps), bat.voltage_min_V)
        limit = np.minimum(limit, pack - p_temp_max_W)
    clipped = p > limit
    return np.where(clipped, limit, p), int(np.count_nonzero(clipped))


def _check_problem(preset: Preset, temp0_C, soc0, p_trac_W, dt_s) -> np.ndarray:
    p = np.asarray(p_trac_W, dtype=float)
    if p.ndim != 1 or p.size < 1 or not np.all(np.isfinite(p)):
        raise ConfigError(f"the traction preview must be a non-empty 1-D array of finite watts, got shape {p.shape}")
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0):
        raise ConfigError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
    if not (isinstance(temp0_C, (int, float)) and math.isfinite(temp0_C)):
        raise ConfigError(f"the initial temperature must be finite (degC), got {temp0_C!r}")
    if not (isinstance(soc0, (int, float)) and 0.0 <= soc0 <= 1.0):
        raise ConfigError(f"the initial SOC must lie in [0, 1], got {soc0!r}")
    return p


def _limited_rollout(preset: Preset, temp0_C: float, soc0: float, p_dem_W: np.ndarray, q_dot_W: float, dt_s: float):
    """Euler rollout at a constant input with the demand clipped step by step as the plant clips it."""
    bat = preset.battery
    a_c = preset.cooling.a_c
    cap_W = motor_limit_battery_W(preset.vehicle)
    p_temp_max_W = a_c * preset.cooling.q_dot_min_W
    temp = np.empty(p_dem_W.size + 1)
    soc = np.empty(p_dem_W.size + 1)
    t, s = float(temp0_C), float(soc0)
    temp[0], soc[0] = t, s
    for i, p in enumerate(p_dem_W.tolist()):
        pack_W = max_discharge_power_W(bat.ocv_pack.scalar(s, t), bat.r_pack.scalar(s, t), bat.voltage_min_V)
        op = operating_point(bat, t, s, min(p, cap_W, pack_W - p_temp_max_W) + a_c * q_dot_W, q_dot_W)
        t += dt_s * op.dT_dt_K_per_s
        s += dt_s * op.dsoc_dt_per_s
        temp[i + 1], soc[i + 1] = t, s
    return temp, soc


def solve_nmpc(
    preset: Preset,
    temp0_C: float,
    soc0: float,
    p_trac_W,
    *,
    dt_s: float = 1.0,
    weights: CostWeights = CostWeights(),
    q_dot_prev_W: float = 0.0,
    q_dot_init_W=None,
    tol: float = 1e-10,
    max_iter: int = 500,
) -> NmpcResult:
    """Solve one step of the single-layer economic MPC exactly (Eq. 11).

    The cost is :func:`nonlinear_ref.problem.economic_cost_kJ` over the
    horizon ``N = len(p_trac_W)``; the model is the nonlinear Euler
    recursion, never linearized. Unknowns: ``u = Q_dot / 1000`` (kW) and
    the slacks of the soft limits, which SLSQP (dense, quasi-Newton) solves
    with analytic gradients and constraint Jacobians to ``ftol = tol``.

    To keep the NLP small, each state's limits are screened with the
    rollouts at the cooler off and at full power, which bound every plan's
    states (T and SOC are monotone in the inputs): a limit both stay
    :data:`SCREEN_MARGIN` inside of gets no row; a limit the better of the
    two meets with that margin gets a hard row ``T_j <= T_UL``, which gives
    the soft limit's optimum as long as its multiplier stays below the L1
    weight ``dt * w1`` (exact penalty); every other limit gets a slack. The
    solution is then checked: a hard row whose multiplier exceeds
    ``dt * w1``, or a state without a row outside its limits, gets a slack
    and the problem is solved again. The answer is therefore that of the
    problem with a slack on every state (``tests/test_reference.py`` checks
    this).

    Parameters
    ----------
    preset : Preset
        Model parameters.
    temp0_C, soc0 : float
        Measured state.
    p_trac_W : array_like, shape (N,)
        Traction preview; clipped by :func:`deliverable_preview_W`.
    dt_s : float
        Step of the Euler model.
    weights : CostWeights
        Soft-limit and rate weights.
    q_dot_prev_W : float
        Last applied input (for the rate term).
    q_dot_init_W : array_like, optional
        Initial guess (e.g. the shifted previous plan); ``q_dot_prev_W``
        held over the horizon by default.
    tol : float
        SLSQP's tolerance on the cost in kJ (``ftol``).
    max_iter : int
        SLSQP iteration limit.

    Returns
    -------
    NmpcResult
    """
    started = time.perf_counter()
    p_dem = _check_problem(preset, temp0_C, soc0, p_trac_W, dt_s)
    cool = preset.cooling
    n = p_dem.size
    lo_kW, hi_kW = cool.q_dot_min_W / 1e3, cool.q_dot_max_W / 1e3
    if q_dot_init_W is None:
        u0 = np.full(n, min(max(q_dot_prev_W / 1e3, lo_kW), hi_kW))
    else:
        u0 = np.asarray(q_dot_init_W, dtype=float) / 1e3
        if u0.shape != (n,) or not np.all(np.isfinite(u0)):
            raise ConfigError(f"q_dot_init_W must hold {n} finite values, got shape {u0.shape}")
        u0 = np.clip(u0, lo_kW, hi_kW)

    # Reachable state ranges (cooler off / at full power) for clipping and screening.
    hot_t, hot_s = _limited_rollout(preset, temp0_C, soc0, p_dem, cool.q_dot_max_W, dt_s)
    cold_t, cold_s = _limited_rollout(preset, temp0_C, soc0, p_dem, cool.q_dot_min_W, dt_s)
    p_use, clipped = deliverable_preview_W(preset, cold_t[:-1], hot_t[:-1], cold_s[:-1], p_dem)
    model = _EulerModel(preset, temp0_C, soc0, p_use, dt_s)
    hot_t, hot_s = (x.copy() for x in model.rollout(np.full(n, hi_kW)))
    cold_t, cold_s = (x.copy() for x in model.rollout(np.full(n, lo_kW)))

    rows = _screen_rows(preset, weights, hot_t, hot_s, cold_t, cold_s)
    iterations = 0
    for _ in range(2 * n + 2):
        nlp = _Nlp(model, preset, weights, q_dot_prev_W, rows)
        res = nlp.solve(u0, tol, max_iter)
        iterations += int(res.nit)
        if res.status == 4 and any(r.slot is None for r in rows):  # hard rows incompatible
            rows = [r._replace(slot=-1) for r in rows]
            continue
        u = nlp.inputs_kW(res.x)
        temp, soc = (x.copy() for x in model.rollout(u))
        extra = nlp.uncertified(res, temp, soc)
        if not extra:
            break
        rows = _with_slacks(preset, weights, rows, extra)
        u0 = u
    else:
        raise SolverError("solve_nmpc: the slack screening did not settle")
    q = 1e3 * u
    return NmpcResult(
        q_dot_W=q,
        temp_C=temp,
        soc=soc,
        cost_kJ=economic_cost_kJ(preset, weights, temp, soc, q, dt_s, q_dot_prev_W),
        status=str(res.message),
        success=bool(res.success),
        iterations=iterations,
        kkt_residual=nlp.kkt_residual(res),
        p_trac_W=p_use,
        clipped_steps=clipped,
        solve_ms=1e3 * (time.perf_counter() - started),
    )


class _Row(NamedTuple):
    """One limit of one predicted state: ``sign * state + offset (+ slack) >= 0``.

    ``j`` indexes the states 1..N (0-based), ``kind`` is 0 for temperature
    (K) and 1 for SOC (percentage points); ``slot`` is -1 for a row with a
    slack (the slot is assigned by :class:`_Nlp`) and None for a hard row.
    """

    j: int
    kind: int
    sign: float
    offset: float
    slot: int | None


def _l1_weight(weights: CostWeights, kind: int) -> float:
    return weights.temp_l1_kJ_per_Ks if kind == 0 else weights.soc_l1_kJ_per_pct_s


def _screen_rows(preset: Preset, weights: CostWeights, hot_t, hot_s, cold_t, cold_s) -> list[_Row]:
    """The limit rows the states can reach, hard where the limit can surely be met.

    The states are monotone in the inputs, so the rollouts with the cooler
    off (``hot``) and at full power (``cold``) bound every plan's states. A
    limit that both stay :data:`SCREEN_MARGIN` inside gets no row; one that
    the better of the two meets with that margin gets a hard row (the soft
    limit is exact there while its multiplier stays below the L1 weight, see
    :meth:`_Nlp.uncertified`); the others get a slack.
    """
    lim = preset.limits
    m = SCREEN_MARGIN
    specs = (
        (0, hot_t[1:], cold_t[1:], lim.T_max_C, lim.T_min_C, (weights.temp_l1_kJ_per_Ks, weights.temp_l2_kJ_per_K2s)),
        (1, 100.0 * hot_s[1:], 100.0 * cold_s[1:], 100.0 * lim.soc_max, 100.0 * lim.soc_min,
         (weights.soc_l1_kJ_per_pct_s, weights.soc_l2_kJ_per_pct2_s)),
    )
    rows = []
    for kind, hot, cold, upper, lower, (w1, w2) in specs:
        if w1 == 0 and w2 == 0:
            continue
        lo_state, hi_state = np.minimum(hot, cold), np.maximum(hot, cold)
        for j in np.flatnonzero(hi_state > upper - m).tolist():
            hard = w1 > 0 and lo_state[j] <= upper - m
            rows.append(_Row(j, kind, -1.0, upper, None if hard else -1))
        for j in np.flatnonzero(lo_state < lower + m).tolist():
            hard = w1 > 0 and hi_state[j] >= lower + m
            rows.append(_Row(j, kind, 1.0, -lower, None if hard else -1))
    return rows


def _with_slacks(preset: Preset, weights: CostWeights, rows: list[_Row], extra: list[tuple[int, int]]) -> list[_Row]:
    """Rows with a slack for every (state, kind) in ``extra`` (adding both limits' rows)."""
    lim = preset.limits
    need = set(extra)
    out = [r._replace(slot=-1) if (r.j, r.kind) in need else r for r in rows]
    have = {(r.j, r.kind, r.sign) for r in out}
    for j, kind in sorted(need):
        upper, lower = (lim.T_max_C, lim.T_min_C) if kind == 0 else (100.0 * lim.soc_max, 100.0 * lim.soc_min)
        for sign, offset in ((-1.0, upper), (1.0, -lower)):
            if (j, kind, sign) not in have:
                out.append(_Row(j, kind, sign, offset, -1))
    return out


class _Nlp:
    """The smooth NLP of :func:`solve_nmpc` for one set of limit rows.

    Variables ``x = [u / U_SCALE (N), slack / S_SCALE]`` with ``u`` in kW
    and the slacks in K or percentage points; one slack serves both limits
    of a state.
    """

    #: Units in which the inputs (kW) and the slacks (K, percentage points)
    #: enter SLSQP. Its first Hessian guess is the identity; these scales
    #: suit the nearly linear cost (1 kW and 1 K units need 2-3 times more
    #: iterations and stop short more often).
    U_SCALE = 5.0
    S_SCALE = 0.1

    def __init__(self, model: _EulerModel, preset: Preset, weights: CostWeights, q_prev_W: float, rows) -> None:
        self.model = model
        self.preset = preset
        self.w = weights
        self.n = model.p_trac_W.size
        self.u_prev_kW = q_prev_W / 1e3
        slots: dict[tuple[int, int], int] = {}
        self.rows = []
        for r in rows:
            if r.slot is not None:
                r = r._replace(slot=slots.setdefault((r.j, r.kind), self.n + len(slots)))
            self.rows.append(r)
        self.slack_keys = list(slots)
        self.n_x = self.n + len(slots)
        kinds = np.array([k for _, k in self.slack_keys], dtype=int)
        self._w1 = np.where(kinds == 0, weights.temp_l1_kJ_per_Ks, weights.soc_l1_kJ_per_pct_s)
        self._w2 = np.where(kinds == 0, weights.temp_l2_kJ_per_K2s, weights.soc_l2_kJ_per_pct2_s)
        cool = preset.cooling
        self.lower = np.concatenate([np.full(self.n, cool.q_dot_min_W / 1e3 / self.U_SCALE), np.zeros(len(slots))])
        self.upper = np.concatenate([np.full(self.n, cool.q_dot_max_W / 1e3 / self.U_SCALE), np.full(len(slots), np.inf)])
        self._row_j = np.array([r.j for r in self.rows], dtype=int)
        self._row_kind = np.array([r.kind for r in self.rows], dtype=int)
        self._row_sign = np.array([r.sign for r in self.rows])
        self._row_offset = np.array([r.offset for r in self.rows])
        self._row_slot = np.array([-1 if r.slot is None else r.slot for r in self.rows], dtype=int)

    def inputs_kW(self, x) -> np.ndarray:
        return np.clip(x[: self.n] * self.U_SCALE, self.lower[: self.n] * self.U_SCALE, self.upper[: self.n] * self.U_SCALE)

    def cost(self, x) -> float:
        u = x[: self.n] * self.U_SCALE
        s = x[self.n :] * self.S_SCALE
        dt, w = self.model.dt_s, self.w
        du = np.diff(np.concatenate([[self.u_prev_kW], u]))
        return float(
            dt * self.preset.cooling.a_c * u.sum()
            + dt * np.sum(self._w1 * s + self._w2 * s * s)
            + w.rate_kJ_per_kW2 * np.dot(du, du)
        )

    def cost_grad(self, x) -> np.ndarray:
        u = x[: self.n] * self.U_SCALE
        s = x[self.n :] * self.S_SCALE
        dt, rate = self.model.dt_s, self.w.rate_kJ_per_kW2
        du = np.diff(np.concatenate([[self.u_prev_kW], u]))
        g_u = np.full(self.n, dt * self.preset.cooling.a_c) + 2.0 * rate * du
        g_u[:-1] -= 2.0 * rate * du[1:]
        return np.concatenate([self.U_SCALE * g_u, self.S_SCALE * dt * (self._w1 + 2.0 * self._w2 * s)])

    def _states(self, x):
        temp, soc = self.model.rollout(np.ascontiguousarray(x[: self.n] * self.U_SCALE))
        return np.where(self._row_kind == 0, temp[self._row_j + 1], 100.0 * soc[self._row_j + 1])

    def constraints(self, x) -> np.ndarray:
        slack = np.where(self._row_slot >= 0, self.S_SCALE * x[np.maximum(self._row_slot, 0)], 0.0)
        return self._row_sign * self._states(x) + self._row_offset + slack

    def constraints_jac(self, x) -> np.ndarray:
        d_temp, d_soc = self.model.sensitivities(np.ascontiguousarray(x[: self.n] * self.U_SCALE))
        jac = np.zeros((len(self.rows), self.n_x))
        sens = np.where((self._row_kind == 0)[:, None], d_temp[self._row_j], 100.0 * d_soc[self._row_j])
        jac[:, : self.n] = (self._row_sign * self.U_SCALE)[:, None] * sens
        has = np.flatnonzero(self._row_slot >= 0)
        jac[has, self._row_slot[has]] = self.S_SCALE
        return jac

    def solve(self, u0_kW: np.ndarray, tol: float, max_iter: int):
        temp, soc = self.model.rollout(u0_kW)
        s_exc, z_exc = limit_excess(self.preset, temp[1:], soc[1:])
        slack0 = [s_exc[j] if kind == 0 else z_exc[j] for j, kind in self.slack_keys]
        x0 = np.concatenate([u0_kW / self.U_SCALE, np.asarray(slack0) / self.S_SCALE])
        constraints = []
        if self.rows:
            constraints.append({"type": "ineq", "fun": self.constraints, "jac": self.constraints_jac})
        return minimize(
            self.cost,
            x0,
            jac=self.cost_grad,
            method="SLSQP",
            bounds=list(zip(self.lower, np.where(np.isinf(self.upper), None, self.upper))),
            constraints=constraints,
            options={"ftol": tol, "maxiter": max_iter},
        )

    def multipliers(self, res) -> np.ndarray:
        return np.asarray(getattr(res, "multipliers", np.zeros(len(self.rows))), dtype=float).reshape(-1)

    def uncertified(self, res, temp, soc) -> list[tuple[int, int]]:
        """States whose soft limit the solution does not provably honour.

        A hard row is exact for the soft limit while its multiplier (kJ per
        unit of the state) stays at most ``dt * w1``: then ``s = 0`` satisfies
        the soft problem's optimality conditions. A state without a row must
        lie inside its limits.
        """
        out = set()
        if self.rows:
            lam = self.multipliers(res)
            dt = self.model.dt_s
            for r, lam_r in zip(self.rows, lam.tolist()):
                if r.slot is None and lam_r > dt * _l1_weight(self.w, r.kind) * (1.0 - 1e-9):
                    out.add((r.j, r.kind))
        s_exc, z_exc = limit_excess(self.preset, temp[1:], soc[1:])
        covered = {(r.j, r.kind) for r in self.rows}
        for kind, excess in ((0, s_exc), (1, z_exc)):
            w1, w2 = (self.w.temp_l1_kJ_per_Ks, self.w.temp_l2_kJ_per_K2s) if kind == 0 else (
                self.w.soc_l1_kJ_per_pct_s, self.w.soc_l2_kJ_per_pct2_s)
            if w1 == 0 and w2 == 0:
                continue
            for j in np.flatnonzero(excess > 0).tolist():
                if (j, kind) not in covered:
                    out.add((j, kind))
        return sorted(out)

    def kkt_residual(self, res) -> float:
        """First-order optimality error at ``res.x`` (see :class:`NmpcResult`)."""
        x = np.clip(res.x, self.lower, self.upper)
        grad = self.cost_grad(x)
        worst = 0.0
        if self.rows:
            lam = self.multipliers(res)
            c = self.constraints(x)
            grad = grad - self.constraints_jac(x).T @ lam
            worst = max(float(np.max(np.abs(lam * c))), float(np.max(-np.minimum(c, 0.0))), float(np.max(-np.minimum(lam, 0.0))))
        width = np.where(np.isinf(self.upper), 1.0, self.upper - self.lower)
        at_lo = x <= self.lower + 1e-9 * width
        at_hi = x >= self.upper - 1e-9 * width
        stat = np.where(at_lo, np.minimum(grad, 0.0), np.where(at_hi, np.maximum(grad, 0.0), grad))
        return max(worst, float(np.max(np.abs(stat))))


# --------------------------------------------------------------------------
# The offline whole-cycle optimum
# --------------------------------------------------------------------------


class _LeanTable:
    """Value-only clamped bilinear interpolation of a :class:`SocTempTable` on arrays."""

    def __init__(self, table) -> None:
        self.soc = table.soc
        self.temp = table.temp_C
        self.values = table.values.ravel()
        self.n_temp = table.temp_C.size

    def __call__(self, soc, temp_C):
        s = np.clip(soc, self.soc[0], self.soc[-1])
        t = np.clip(temp_C, self.temp[0], self.temp[-1])
        i = np.minimum(np.searchsorted(self.soc, s, side="right") - 1, self.soc.size - 2)
        j = np.minimum(np.searchsorted(self.temp, t, side="right") - 1, self.n_temp - 2)
        ws = (s - self.soc[i]) / (self.soc[i + 1] - self.soc[i])
        wt = (t - self.temp[j]) / (self.temp[j + 1] - self.temp[j])
        flat = i * self.n_temp + j
        v = self.values
        lo = v[flat] + wt * (v[flat + 1] - v[flat])
        hi = v[flat + self.n_temp] + wt * (v[flat + self.n_temp + 1] - v[flat + self.n_temp])
        return lo + ws * (hi - lo)


class VectorPlant:
    """:meth:`BatteryPlant.step` for arrays of states and inputs (broadcasting).

    The same RK4 sub-steps, limits (motor rating, pack power with the cooler
    served first) and formulas as the scalar plant; with the plant's number
    of sub-steps the two agree to rounding. Fewer sub-steps differ only
    where a step crosses a table breakpoint or the pack limit starts to cut
    the demand: over 1 s with 2 sub-steps by up to 2e-5 K and 1.2e-4 K,
    with 1 sub-step by up to 3e-4 K and 2e-3 K (elsewhere by 1e-14 K).
    """

    def __init__(self, preset: Preset) -> None:
        bat = preset.battery
        self.preset = preset
        self._ocv = _LeanTable(bat.ocv_pack)
        self._r = _LeanTable(bat.r_pack)
        self._a_c = preset.cooling.a_c
        self._v_min = bat.voltage_min_V
        self._cap_W = motor_limit_battery_W(preset.vehicle)
        self._mc = bat.thermal_capacity_J_per_K
        self._c_as = bat.capacity_As

    def pack_limit_W(self, temp_C, soc):
        """Largest terminal power (voltage floor), W."""
        return max_discharge_power_array_W(self._ocv(soc, temp_C), self._r(soc, temp_C), self._v_min)

    def step(self, temp_C, soc, p_trac_demand_W, q_dot_W, dt_s: float, substeps_per_s: int):
        """States ``(T, SOC)`` at the end of the interval.

        Raises
        ------
        PowerLimitError
            Where the cooler alone asks for more than the pack can deliver.
        """
        q = np.asarray(q_dot_W, dtype=float)
        p_temp = self._a_c * q
        p_dem = np.minimum(np.asarray(p_trac_demand_W, dtype=float), self._cap_W)
        v_min, mc, c_as = self._v_min, self._mc, self._c_as

        def rates(t, s):
            uoc = self._ocv(s, t)
            r = self._r(s, t)
            limit = max_discharge_power_array_W(uoc, r, v_min)
            if np.any(p_temp > limit):
                raise PowerLimitError(f"cooling power {float(np.max(p_temp)):.1f} W exceeds what the pack can deliver")
            power = np.minimum(p_dem, limit - p_temp) + p_temp
            current = 2.0 * power / (uoc + np.sqrt(np.maximum(uoc * uoc - 4.0 * r * power, 0.0)))
            return (current * current * r + q) / mc, -current / c_as

        n = max(1, round(substeps_per_s * dt_s))
        h = dt_s / n
        t = np.asarray(temp_C, dtype=float)
        s = np.asarray(soc, dtype=float)
        for _ in range(n):
            k1 = rates(t, s)
            k2 = rates(t + 0.5 * h * k1[0], s + 0.5 * h * k1[1])
            k3 = rates(t + 0.5 * h * k2[0], s + 0.5 * h * k2[1])
            k4 = rates(t + h * k3[0], s + h * k3[1])
            t = t + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            s = s + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        return t, s


@dataclass(frozen=True)
class DpSettings:
    """Grids of the offline dynamic programme (see :func:`offline_optimum`).

    Parameters
    ----------
    temp_step_K : float
        Spacing of the temperature grid of the value function.
    q_step_W : float
        Spacing of the input grid of the backward pass.
    policy_q_step_W : float
        Spacing of the input grid of the decisions.
    margin_below_K : float
        The grid reaches this far below ``min(T0, T_UL)``.
    substeps_per_s : int
        RK4 sub-steps per second of the transitions (see :class:`VectorPlant`
        for their error).
    max_passes : int
        Limit on the SOC fixed-point passes.
    soc_tol : float
        The passes stop when the SOC trajectory moves less than this.
    """

    temp_step_K: float = 0.05
    q_step_W: float = 100.0
    policy_q_step_W: float = 10.0
    margin_below_K: float = 4.0
    substeps_per_s: int = 1
    max_passes: int = 6
    soc_tol: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("temp_step_K", "q_step_W", "policy_q_step_W", "margin_below_K", "soc_tol"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"DpSettings.{name} must be a positive number, got {value!r}")
        for name in ("substeps_per_s", "max_passes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"DpSettings.{name} must be a positive integer, got {value!r}")


def _penalty_Wh(preset: Preset, weights: CostWeights, temp_C, dt_s: float):
    """Soft temperature-limit cost of the states, Wh (the kJ weights of Eq. 11 / 3.6)."""
    lim = preset.limits
    t = np.asarray(temp_C, dtype=float)
    s = np.maximum(t - lim.T_max_C, 0.0) + np.maximum(lim.T_min_C - t, 0.0)
    return dt_s * (weights.temp_l1_kJ_per_Ks * s + weights.temp_l2_kJ_per_K2s * s * s) / 3.6


def _input_samples(preset: Preset) -> np.ndarray:
    """The three inputs through which ``T_next(Q)`` is interpolated."""
    cool = preset.cooling
    return np.array([cool.q_dot_min_W, 0.5 * (cool.q_dot_min_W + cool.q_dot_max_W), cool.q_dot_max_W])


def _input_grid(preset: Preset, step_W: float) -> np.ndarray:
    """Inputs from the cooler off to full power, about ``step_W`` apart."""
    cool = preset.cooling
    n = max(2, int(math.ceil((cool.q_dot_max_W - cool.q_dot_min_W) / step_W)) + 1)
    return np.linspace(cool.q_dot_max_W, cool.q_dot_min_W, n)


def _quadratic_in_q(q3_W: np.ndarray, t3_C: np.ndarray, q_W: np.ndarray) -> np.ndarray:
    """Interpolate ``T_next(Q)`` through three samples (last axis of ``t3_C``) at ``q_W``.

    Away from the pack's power limit ``T_next`` is smooth in Q and nearly
    affine (the cooler changes the battery power by at most 1 kW); the
    quadratic through three samples is within 1e-6 K of it.
    """
    a, b, c = q3_W
    la = (q_W - b) * (q_W - c) / ((a - b) * (a - c))
    lb = (q_W - a) * (q_W - c) / ((b - a) * (b - c))
    lc = (q_W - a) * (q_W - b) / ((c - a) * (c - b))
    return t3_C[..., 0:1] * la + t3_C[..., 1:2] * lb + t3_C[..., 2:3] * lc


#: Where the traction demand reaches this fraction of what the pack can
#: deliver with the cooler at full power, the plant's power limit may cut it
#: within the step and ``T_next(Q)`` is evaluated at every input instead.
_CLIP_GUARD = 0.95


class OfflinePolicy:
    """The feedback law of the offline optimum.

    At step ``k`` and the measured temperature it takes the input that
    minimizes the Bellman right-hand side: cooling energy plus limit
    penalty of the step (Wh) plus the dynamic programme's value of the next
    temperature, interpolated linearly on the grid, over inputs
    ``policy_q_step_W`` apart. The next temperature is the backward pass's
    transition (plant RK4 at the SOC reference and three inputs),
    interpolated linearly in T and quadratically in Q; near the pack's
    power limit the plant step is evaluated at every candidate from the
    measured state instead. On the dynamic programme's own trajectory the
    law reproduces its schedule; off it (plant or SOC mismatch) it is the
    optimal correction, so errors do not drift.

    Attributes
    ----------
    temp_grid_C : ndarray, shape (M,)
        Uniform temperature grid.
    value_Wh : ndarray, shape (n + 1, M)
        Optimal cost-to-go at each step and grid temperature.
    """

    def __init__(self, preset, p_trac_W, dt_s, weights, temp_grid_C, value_Wh, rise3_K, near_limit, settings) -> None:
        self.preset = preset
        self.p_trac_W = p_trac_W
        self.dt_s = dt_s
        self.weights = weights
        self.temp_grid_C = temp_grid_C
        self.value_Wh = value_Wh
        self.q_candidates_W = _input_grid(preset, settings.policy_q_step_W)
        self._rise3_K = rise3_K
        self._near_limit = near_limit
        self._q3 = _input_samples(preset)
        self._substeps = settings.substeps_per_s
        self._vector = VectorPlant(preset)
        self._energy_Wh = preset.cooling.a_c * self.q_candidates_W * dt_s / 3600.0
        self._p_temp_max_W = preset.cooling.a_c * preset.cooling.q_dot_min_W
        self._cap_W = motor_limit_battery_W(preset.vehicle)

    @property
    def n_steps(self) -> int:
        """Number of control intervals the policy covers."""
        return self.p_trac_W.size

    def value_at(self, k: int, temp_C):
        """Cost-to-go (Wh) from step ``k`` at ``temp_C`` (held at the grid's ends)."""
        return np.interp(temp_C, self.temp_grid_C, self.value_Wh[k])

    def q_dot_W(self, k: int, temp_C: float, soc: float) -> float:
        """Optimal Q_dot for interval ``k`` from the measured state."""
        if not (isinstance(k, (int, np.integer)) and 0 <= k < self.n_steps):
            raise ConfigError(f"step {k!r} lies outside the offline schedule of {self.n_steps} intervals")
        p = float(self.p_trac_W[k])
        bat = self.preset.battery
        pack_W = max_discharge_power_W(bat.ocv_pack.scalar(soc, temp_C), bat.r_pack.scalar(soc, temp_C), bat.voltage_min_V)
        if self._near_limit[k] or min(p, self._cap_W) > _CLIP_GUARD * (pack_W - self._p_temp_max_W):
            t_next, _ = self._vector.step(temp_C, soc, p, self.q_candidates_W, self.dt_s, self._substeps)
        else:
            grid = self.temp_grid_C
            pos = min(max((temp_C - grid[0]) / (grid[1] - grid[0]), 0.0), grid.size - 1.0)
            j = min(int(pos), grid.size - 2)
            rise = self._rise3_K[k, j] + (pos - j) * (self._rise3_K[k, j + 1] - self._rise3_K[k, j])
            t_next = temp_C + _quadratic_in_q(self._q3, rise, self.q_candidates_W)
        total = (
            self._energy_Wh
            + _penalty_Wh(self.preset, self.weights, t_next, self.dt_s)
            + self.value_at(k + 1, t_next)
        )
        return float(self.q_candidates_W[int(np.argmin(total))])


@dataclass(frozen=True, eq=False)
class OfflineResult:
    """A whole-cycle schedule and its figures.

    Attributes
    ----------
    q_dot_W : ndarray, shape (n,)
        Heat flow of each interval.
    temp_C, soc : ndarray, shape (n + 1,)
        States along the schedule (the plant's for ``method="dp"``, the
        Euler model's for ``method="nlp"``).
    cooling_energy_Wh : float
        Electrical energy of the cooler, ``sum(a_c Q dt) / 3600``.
    penalty_Wh : float
        Soft temperature-limit cost (the kJ weights of Eq. 11 / 3.6).
    objective_Wh : float
        ``cooling_energy_Wh + penalty_Wh``: what is minimized.
    violation_Ks : float
        Integrated excess over T_UL on the control grid.
    method : str
        ``"dp"`` or ``"nlp"``.
    iterations : int
        SOC passes of the dynamic programme, or SLSQP iterations.
    wall_s : float
        Wall time.
    policy : OfflinePolicy or None
        The feedback law (dynamic programme only).
    """

    q_dot_W: np.ndarray
    temp_C: np.ndarray
    soc: np.ndarray
    cooling_energy_Wh: float
    penalty_Wh: float
    objective_Wh: float
    violation_Ks: float
    method: str
    iterations: int
    wall_s: float
    policy: OfflinePolicy | None = None

    def __post_init__(self) -> None:
        n = np.shape(self.q_dot_W)[0]
        if np.shape(self.temp_C) != (n + 1,) or np.shape(self.soc) != (n + 1,):
            raise ConfigError(f"OfflineResult needs n inputs and n + 1 states, got {n}, {np.shape(self.temp_C)}")
        if self.method not in ("dp", "nlp"):
            raise ConfigError(f"OfflineResult.method must be 'dp' or 'nlp', got {self.method!r}")


def schedule_figures(preset: Preset, weights: CostWeights, q_dot_W, temp_C, dt_s: float) -> dict[str, float]:
    """Cooling energy, penalty, objective (Wh) and violation (K s) of a schedule.

    ``temp_C`` holds the states including the initial one; the penalty and
    the violation count the states after each interval, as
    :func:`qpbtm.metrics.summarize` does.
    """
    temp = np.asarray(temp_C, dtype=float)
    cooling = float(preset.cooling.a_c * np.sum(q_dot_W) * dt_s / 3600.0) + 0.0
    penalty = float(np.sum(_penalty_Wh(preset, weights, temp[1:], dt_s)))
    return {
        "cooling_energy_Wh": cooling,
        "penalty_Wh": penalty,
        "objective_Wh": cooling + penalty,
        "violation_Ks": float(np.sum(np.maximum(temp[1:] - preset.limits.T_max_C, 0.0)) * dt_s),
    }


def _backward_pass(preset, weights, p_dem, soc_ref, grid, dt_s, settings: DpSettings):
    """Value function on the grid, from the end of the cycle back to its start.

    ``V_n = 0``; ``V_k(T) = min_Q [E(Q) + pen(T') + V_{k+1}(T')]`` with
    ``T' = T_next(T, SOC_ref_k, P_k, Q)`` and ``V_{k+1}`` interpolated
    linearly (held at the grid's ends). Returns the value function, the
    temperature rises ``T' - T`` at the three sample inputs of every step
    and grid node, and which steps come near the pack's power limit.
    """
    vector = VectorPlant(preset)
    cool = preset.cooling
    n, m = p_dem.size, grid.size
    q_grid = _input_grid(preset, settings.q_step_W)
    q3 = _input_samples(preset)
    energy = cool.a_c * q_grid * dt_s / 3600.0
    p_temp_max_W = cool.a_c * cool.q_dot_min_W
    cap_W = motor_limit_battery_W(preset.vehicle)
    t_low, step = float(grid[0]), float(grid[1] - grid[0])
    value = np.zeros((n + 1, m))
    rise3 = np.empty((n, m, 3))
    near_limit = np.empty(n, dtype=bool)
    chunk = max(1, 16_384 // (3 * m))
    for stop in range(n, 0, -chunk):
        ks = np.arange(max(0, stop - chunk), stop)
        t3, _ = vector.step(grid[None, :, None], soc_ref[ks, None, None], p_dem[ks, None, None], q3, dt_s,
                            settings.substeps_per_s)
        rise3[ks] = t3 - grid[None, :, None]
        room = vector.pack_limit_W(grid[None, :], soc_ref[ks, None]).min(axis=1) - p_temp_max_W
        near_limit[ks] = np.minimum(p_dem[ks], cap_W) > _CLIP_GUARD * room
        for k in ks[::-1].tolist():
            if near_limit[k]:
                t_next, _ = vector.step(grid[:, None], soc_ref[k], p_dem[k], q_grid[None, :], dt_s,
                                        settings.substeps_per_s)
            else:
                t_next = grid[:, None] + _quadratic_in_q(q3, rise3[k], q_grid[None, :])
            pos = np.clip((t_next - t_low) / step, 0.0, m - 1.0)
            j = np.minimum(pos.astype(int), m - 2)
            v = value[k + 1]
            total = energy + _penalty_Wh(preset, weights, t_next, dt_s) + v[j] + (pos - j) * (v[j + 1] - v[j])
            value[k] = total.min(axis=1)
    return value, rise3, near_limit


def _aligned_grid(anchor_C: float, low_C: float, high_C: float, step_K: float) -> np.ndarray:
    """Uniform grid covering [low, high] with a node on ``anchor_C`` (the limit's kink)."""
    below = int(math.ceil((anchor_C - low_C) / step_K))
    above = int(math.ceil((high_C - anchor_C) / step_K))
    return anchor_C + step_K * np.arange(-below, above + 1)


def _forward(plant: BatteryPlant, p_dem, temp0_C: float, soc0: float, dt_s: float, law):
    """Run ``law(k, T, SOC) -> Q_dot`` on a plant; returns ``(Q, T, SOC)``."""
    n = p_dem.size
    q = np.empty(n)
    temp = np.empty(n + 1)
    soc = np.empty(n + 1)
    temp[0], soc[0] = temp0_C, soc0
    for k in range(n):
        q[k] = law(k, float(temp[k]), float(soc[k]))
        out = plant.step(float(temp[k]), float(soc[k]), float(p_dem[k]), float(q[k]), dt_s)
        temp[k + 1], soc[k + 1] = out.temp_C, out.soc
    return q, temp, soc


def offline_optimum(
    preset: Preset,
    p_trac_W,
    temp0_C: float,
    soc0: float,
    *,
    dt_s: float = 1.0,
    weights: CostWeights = CostWeights(),
    settings: DpSettings = DpSettings(),
    plant_substeps_per_s: int = 10,
) -> OfflineResult:
    """Least cooling energy over a whole known cycle, by dynamic programming.

    Minimizes ``sum(a_c Q_k dt) / 3600`` (cooling energy, Wh) plus the soft
    temperature-limit cost of Eq. (11) converted to Wh, over
    ``q_dot_min_W <= Q_k <= q_dot_max_W``, with the final temperature free.
    With the default weights a 1 K excess for 1 s costs about ten times the
    cooling that removes it, so T stays at or below T_UL wherever the
    cooler can hold it. SOC limits and the input-rate term are not part of
    this problem.

    Method: backward dynamic programming of the value function on a uniform
    temperature grid (``settings.temp_step_K``, from ``margin_below_K`` below
    ``min(T0, T_UL)`` to above the uncooled peak), with the plant's RK4 step
    as the transition and the SOC as a parameter taken from the previous
    forward pass (iterated until it moves less than ``soc_tol``); then a
    forward pass on the real plant (:class:`BatteryPlant` with
    ``plant_substeps_per_s``) under the feedback law of
    :class:`OfflinePolicy`. The figures are those of that forward pass, an
    input sequence the plant really follows, so they bound the optimum from
    above. How the grids bound the gap: the heat removed is the Joule heat
    plus ``m C (T_0 - T_n)``, so a schedule whose temperatures stay within
    ``delta`` of the optimal ones differs only through the final
    temperature and the Joule heat; the error does not accumulate over
    the steps and is of the order of ``m C delta |a_c| / 3600`` Wh (0.28 Wh
    for ``delta`` = 0.05 K with ``amini2018``). Halving both grid steps
    changes the UDDS figures by less than 0.01 Wh, and
    :func:`solve_offline_nlp` agrees on short cycles (``tests/test_reference.py``).

    Parameters
    ----------
    preset : Preset
        Model parameters.
    p_trac_W : array_like, shape (n,)
        Traction power demand of each control interval.
    temp0_C, soc0 : float
        Initial state.
    dt_s : float
        Control interval.
    weights : CostWeights
        Only the temperature weights are used.
    settings : DpSettings
        Grids.
    plant_substeps_per_s : int
        RK4 sub-steps per second of the plant of the forward pass.

    Returns
    -------
    OfflineResult
    """
    started = time.perf_counter()
    p_dem = _check_problem(preset, temp0_C, soc0, p_trac_W, dt_s)
    lim = preset.limits

    # The uncooled run bounds every temperature (the states are monotone in Q)
    # and gives the first SOC reference.
    fast = BatteryPlant(preset, settings.substeps_per_s)
    temp_hot, soc_ref = _forward(fast, p_dem, temp0_C, soc0, dt_s, lambda k, t, s: 0.0)[1:]
    low = min(float(temp0_C), lim.T_max_C) - settings.margin_below_K
    high = max(float(temp_hot.max()), lim.T_max_C) + 2.0 * settings.temp_step_K

    # A first pass on a grid four times coarser, with the fast plant, gives the
    # SOC reference of the optimal schedule; the fine passes refine it.
    coarse = dataclasses.replace(settings, temp_step_K=4.0 * settings.temp_step_K, q_step_W=2.0 * settings.q_step_W)
    passes = 0
    for level, plant in [(coarse, fast)] + [(settings, BatteryPlant(preset, plant_substeps_per_s))] * settings.max_passes:
        passes += 1
        grid = _aligned_grid(lim.T_max_C, low, high, level.temp_step_K)
        value, rise3, near_limit = _backward_pass(preset, weights, p_dem, soc_ref, grid, dt_s, level)
        policy = OfflinePolicy(preset, p_dem, dt_s, weights, grid, value, rise3, near_limit, level)
        q, temp, soc = _forward(plant, p_dem, temp0_C, soc0, dt_s, policy.q_dot_W)
        moved = float(np.max(np.abs(soc - soc_ref)))
        soc_ref = soc
        if level is settings and moved < settings.soc_tol:
            break
    return OfflineResult(
        q_dot_W=q,
        temp_C=temp,
        soc=soc,
        **schedule_figures(preset, weights, q, temp, dt_s),
        method="dp",
        iterations=passes,
        wall_s=time.perf_counter() - started,
        policy=policy,
    )


def solve_offline_nlp(
    preset: Preset,
    p_trac_W,
    temp0_C: float,
    soc0: float,
    *,
    dt_s: float = 1.0,
    weights: CostWeights = CostWeights(),
    tol: float = 1e-10,
    max_iter: int = 1000,
) -> OfflineResult:
    """The problem of :func:`offline_optimum` as one NLP over the whole (short) cycle.

    :func:`solve_nmpc` with the horizon set to the cycle, the SOC and rate
    weights set to zero and the cost converted from kJ to Wh. It uses the
    Euler model of Eqs. (9)-(10) instead of the RK4 plant; over a 1 s step
    between 35 and 41 degC at urban-cycle powers (-21..35 kW) the two differ
    by 1.5e-6 K typically and 1.4e-4 K at most. SLSQP is dense, so keep the
    cycle to a few hundred steps.
    """
    started = time.perf_counter()
    w = CostWeights(
        temp_l1_kJ_per_Ks=weights.temp_l1_kJ_per_Ks,
        temp_l2_kJ_per_K2s=weights.temp_l2_kJ_per_K2s,
        soc_l1_kJ_per_pct_s=0.0,
        soc_l2_kJ_per_pct2_s=0.0,
        rate_kJ_per_kW2=0.0,
    )
    res = solve_nmpc(preset, temp0_C, soc0, p_trac_W, dt_s=dt_s, weights=w, tol=tol, max_iter=max_iter)
    return OfflineResult(
        q_dot_W=res.q_dot_W,
        temp_C=res.temp_C,
        soc=res.soc,
        **schedule_figures(preset, weights, res.q_dot_W, res.temp_C, dt_s),
        method="nlp",
        iterations=res.iterations,
        wall_s=time.perf_counter() - started,
    )
