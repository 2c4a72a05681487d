"""One MPC layer as a sequence of QPs of fixed pattern (successive linearization).

Scaling. Every variable is an energy, so that the QP's numbers are of order
1-1000 and the dynamics have coefficients near one (in physical units the
thermal coefficients are ~1e-5 and first-order solvers stall):

    u_i = Q_dot_i / 1000                    [kW]  i = 0..N-1
    X_j = m C_th (T_j - T_0) / 1000          [kJ]  heat stored since now, j = 1..N
    S_j = C_nom U_ref (SOC_j - SOC_0) / 1000 [kJ]  charge since now at U_ref
    sX_j, sS_j >= 0                          [kJ]  soft-limit slacks (economic layers)
    e_j >= 0                                 [kJ]  IOCH slack, Eq. (19) (scheduling layer)

so one kW of cooling for one second removes one kJ from X. (S in percent
of SOC instead, of order 1 rather than 1000, was measured and dropped: OSQP's
own step got 1.6x faster, but the closed loops moved further from
Clarabel's, and OSQP through cvxpy or qpsolvers at their own tolerances
failed on a third to most of the UDDS steps.) Constraint rows,
each block N long: the linearized dynamics of X and S, the actuator range,
and (economic layers) the soft limits ``X_j - sX_j + e_j <= mC (T_UL - T_0)``,
``X_j + sX_j >= mC (T_LL - T_0)``, the same for S, and the slacks' signs.
The model is linearized about a trajectory - by default the previous plan
shifted by one step - and the cost adds a proximal term
``w_prox |u - u_bar|^2`` that vanishes at a converged SQP iterate. Every
block has length N, so shifting a solution by one step for the warm start is
a roll of each block (plus the change of the origin T_0, SOC_0).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from nonlinear_ref.ageing import AgeingCost
from nonlinear_ref.errors import ConfigError, QpbtmError, SolverError
from nonlinear_ref.params import Preset
from nonlinear_ref.problem import CostWeights, economic_cost_kJ, euler_rollout

from ..models import FullModel, Linearization, TaylorModel
from ..qp.backends import QPBackend, QPResult, make_backend
from ..qp.problem import SparsePattern, SparseQP
from .ageing_terms import AgeingTerms

KW = 1e3
PCT = 100.0

#: Backends that run ADMM (first-order) on the layer QPs.
FIRST_ORDER_BACKENDS = ("osqp", "qpsolvers:osqp", "qpsolvers:scs", "cvxpy", "cvxpy:OSQP", "cvxpy:SCS")


def default_prox_kJ_per_kW2(solver: str) -> float:
    """Proximal weight a backend needs: 1 kJ/kW^2 for ADMM, 0.01 for the others.

    On this nearly linear cost OSQP reaches its iteration limit on most UDDS
    steps with 0.01 and converges with 1. The term vanishes at a converged SQP
    iterate, but it slows the SQP (30 QPs stay up to 1.8 % above the exact
    NMPC optimum with 1, reach it with 0.01) and makes the real-time iteration
    ramp its input over a few steps, so interior-point and active-set backends
    get the small weight.
    """
    return 1.0 if solver in FIRST_ORDER_BACKENDS else 0.01


#: A solution whose inputs lie outside the actuator range by more than this
#: fraction of the range (30 W for the 3 kW cooler) is a failed solve; the
#: inputs of an accepted one are clipped to the range.
BOUND_TOL = 0.01
#: Inputs this close (W) to an actuator bound are put on it: interior-point
#: solvers stop just inside an active bound, and full cooling should be full.
SNAP_W = 1e-3


@dataclass(frozen=True)
class LayerSpec:
    """What a layer optimizes.

    Parameters
    ----------
    n_steps : int
        Horizon length N in steps.
    dt_s : float
        Step of the layer's model.
    economic : bool
        Minimize the cooling energy with soft T and SOC limits (Eqs. 11, 16).
    tracking : bool
        Track reference trajectories T*, SOC* (the piloting layer).
    ioch : bool
        Add the IOCH slack of Eqs. (18)-(19).
    weights : CostWeights
        Soft-limit and input-rate weights.
    prox_kJ_per_kW2 : float
        Proximal weight about the linearization point.
    track_temp_per_K2, track_soc_per_pct2 : float
        Tracking weights (piloting layer); ``w1`` of the paper is their ratio.
    ioch_gamma_kJ_per_K2 : float
        gamma of Eq. (18).
    ageing : AgeingCost, optional
        Price the capacity fade too (economic layers; see
        :mod:`qpbtm.mpc.ageing_terms`). None or a zero weight: Eq. (11) alone.
    """

    n_steps: int
    dt_s: float
    economic: bool = True
    tracking: bool = False
    ioch: bool = False
    weights: CostWeights = CostWeights()
    prox_kJ_per_kW2: float = 0.01
    track_temp_per_K2: float = 1.0
    track_soc_per_pct2: float = 1.0
    ioch_gamma_kJ_per_K2: float = 100.0
    ageing: AgeingCost | None = None

    def __post_init__(self) -> None:
        if self.ageing is not None and (not isinstance(self.ageing, AgeingCost) or not self.economic):
            raise ConfigError(f"ageing must be an AgeingCost of an economic layer, got {self.ageing!r}")
        if not isinstance(self.n_steps, int) or self.n_steps < 1:
            raise ConfigError(f"a layer needs at least one step, got n_steps = {self.n_steps!r}")
        if self.economic == self.tracking:
            raise ConfigError("a layer is either economic or tracking")
        if self.ioch and not self.economic:
            raise ConfigError("IOCH applies to an economic (scheduling) layer")
        for name in ("prox_kJ_per_kW2", "track_temp_per_K2", "track_soc_per_pct2", "ioch_gamma_kJ_per_K2"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")


@dataclass(eq=False)
class Plan:
    """A layer's plan: inputs and predicted states on the layer's grid."""

    q_dot_W: np.ndarray
    temp_C: np.ndarray
    soc: np.ndarray
    dt_s: float
    status: str
    iterations: int
    sqp_iterations: int
    preset: Preset
    weights: CostWeights
    q_dot_prev_W: float
    p_trac_W: np.ndarray
    ioch_slack_K: np.ndarray | None = None

    @cached_property
    def cost_kJ(self) -> float:
        """Cost of the Euler rollout of ``q_dot_W`` (the nonlinear problem's objective)."""
        temp, soc = self.rollout
        return economic_cost_kJ(self.preset, self.weights, temp, soc, self.q_dot_W, self.dt_s, self.q_dot_prev_W)

    @cached_property
    def rollout(self) -> tuple[np.ndarray, np.ndarray]:
        """States of the full Euler model driven by the plan and the preview it was made for."""
        return euler_rollout(self.preset, self.temp_C[0], self.soc[0], self.p_trac_W, self.q_dot_W, self.dt_s)


class HorizonQP:
    """The QP of one layer: pattern built once, numbers filled each step."""

    def __init__(self, spec: LayerSpec, preset: Preset) -> None:
        self.spec = spec
        self.preset = preset
        bat = preset.battery
        #: kJ per kelvin and kJ per unit SOC: the scales of X and S
        self.kJ_per_K = bat.thermal_capacity_J_per_K / KW
        self.kJ_per_soc = bat.capacity_As * float(bat.ocv_pack(0.5, 25.0)) / KW
        n = spec.n_steps
        blocks = ["u", "X", "S"] + (["sX", "sS"] if spec.economic else []) + (["e"] if spec.ioch else [])
        self.var = {name: i * n for i, name in enumerate(blocks)}
        self.n_var = len(blocks) * n
        rows = ["dX", "dS", "u"] + (["Xu", "Xl", "Su", "Sl", "sX", "sS"] if spec.economic else [])
        rows += ["e"] if spec.ioch else []
        self.row = {name: i * n for i, name in enumerate(rows)}
        self.n_row = len(rows) * n
        ageing = spec.ageing
        self.ageing = AgeingTerms(ageing, preset, spec.dt_s) if ageing is not None and ageing.weight > 0 else None
        self._build_A()
        self._build_P()
        l = np.full(self.n_row, -np.inf)
        u = np.full(self.n_row, np.inf)
        self.qp = SparseQP(self.P, np.zeros(self.n_var), self.A, l, u)
        self._set_fixed_bounds()

    def _block(self, name: str) -> slice:
        start = self.var[name]
        return slice(start, start + self.spec.n_steps)

    def _rows(self, name: str) -> slice:
        start = self.row[name]
        return slice(start, start + self.spec.n_steps)

    # -- structure ---------------------------------------------------------
    def _build_A(self) -> None:
        n, v, r = self.spec.n_steps, self.var, self.row
        i = np.arange(n)
        later = np.arange(1, n)
        pat = SparsePattern((self.n_row, self.n_var))
        # dynamics: Y_{i+1} - a_YX X_i - a_YS S_i - b_Y u_i = c_i   (X_0 = S_0 = 0)
        for row in ("dX", "dS"):
            pat.add(f"{row}:next", r[row] + i, v[row[1]] + i)
            pat.add(f"{row}:X", r[row] + later, v["X"] + later - 1)
            pat.add(f"{row}:S", r[row] + later, v["S"] + later - 1)
            pat.add(f"{row}:u", r[row] + i, v["u"] + i)
        pat.add("u", r["u"] + i, v["u"] + i)
        constant = {"dX:next": 1.0, "dS:next": 1.0, "u": 1.0}
        if self.spec.economic:
            for row, x, slack, sign in (
                ("Xu", "X", "sX", -1.0),
                ("Xl", "X", "sX", 1.0),
                ("Su", "S", "sS", -1.0),
                ("Sl", "S", "sS", 1.0),
            ):
                pat.add(f"{row}:x", r[row] + i, v[x] + i)
                pat.add(f"{row}:s", r[row] + i, v[slack] + i)
                constant[f"{row}:x"], constant[f"{row}:s"] = 1.0, sign
            pat.add("sX", r["sX"] + i, v["sX"] + i)
            pat.add("sS", r["sS"] + i, v["sS"] + i)
            constant["sX"] = constant["sS"] = 1.0
        if self.spec.ioch:
            pat.add("Xu:e", r["Xu"] + i, v["e"] + i)
            pat.add("e", r["e"] + i, v["e"] + i)
            constant["Xu:e"] = constant["e"] = 1.0
        self.A = pat.freeze()
        self._a_pattern = pat
        self._a_slots = np.zeros(pat.n_slots)
        for name, value in constant.items():
            self._a_slots[pat.slot(name)] = value

    def _build_P(self) -> None:
        spec, n = self.spec, self.spec.n_steps
        w = spec.weights
        i = np.arange(n)
        diag = np.zeros(self.n_var)
        rate = w.rate_kJ_per_kW2
        diag[self._block("u")] = 2.0 * spec.prox_kJ_per_kW2 + 2.0 * rate * np.where(i < n - 1, 2.0, 1.0)
        if spec.economic:
            diag[self._block("sX")] = 2.0 * spec.dt_s * w.temp_l2_kJ_per_K2s / self.kJ_per_K**2
            diag[self._block("sS")] = 2.0 * spec.dt_s * w.soc_l2_kJ_per_pct2_s * (PCT / self.kJ_per_soc) ** 2
        if self.ageing is not None:
            diag[self._block("X")] = self.ageing.curvature_kJ_per_K2 / self.kJ_per_K**2
        if spec.tracking:
            diag[self._block("X")] = 2.0 * spec.track_temp_per_K2 / self.kJ_per_K**2
            diag[self._block("S")] = 2.0 * spec.track_soc_per_pct2 * (PCT / self.kJ_per_soc) ** 2
        if spec.ioch:
            diag[self._block("e")] = 2.0 * spec.ioch_gamma_kJ_per_K2 / self.kJ_per_K**2
        off = np.zeros(self.n_var - 1)
        off[self.var["u"] : self.var["u"] + n - 1] = -2.0 * rate
        P = sp.diags([diag, off], [0, 1], shape=(self.n_var, self.n_var), format="csc")
        P.eliminate_zeros()
        P.sort_indices()
        self.P = P  # constant: no weight of the layer changes between steps

    def _set_fixed_bounds(self) -> None:
        """Bounds that never change, and finite placeholders where the others go.

        Backends read at setup which rows are equalities and which bounds
        are finite, so those must be right before the first update.
        """
        l, u = self.qp.l, self.qp.u
        for rows in ("dX", "dS"):
            l[self._rows(rows)] = u[self._rows(rows)] = 0.0
        if self.spec.economic:
            u[self._rows("Xu")] = u[self._rows("Su")] = 0.0
            l[self._rows("Xl")] = l[self._rows("Sl")] = 0.0
        cool = self.preset.cooling
        l[self._rows("u")] = cool.q_dot_min_W / KW
        u[self._rows("u")] = cool.q_dot_max_W / KW
        if self.spec.economic:
            l[self._rows("sX")] = 0.0
            l[self._rows("sS")] = 0.0
        if self.spec.ioch:
            lim = self.preset.limits
            l[self._rows("e")] = 0.0
            u[self._rows("e")] = self.kJ_per_K * (lim.T_max_C - lim.T_min_C)

    # -- numbers -------------------------------------------------------------
    def update(
        self,
        temp0_C: float,
        soc0: float,
        lin: Linearization,
        point: tuple[np.ndarray, np.ndarray, np.ndarray],
        q_prev_W: float,
        reference: tuple[np.ndarray, np.ndarray] | None = None,
        violation_K: float = 0.0,
        p_blocks_W=None,
        ageing_beyond_s: float = 0.0,
        ageing_drive_A=None,
        backoff_K: np.ndarray | None = None,
        q_dot_max_W: np.ndarray | None = None,
    ) -> SparseQP:
        """Fill the QP for the current state, linearization and references.

        ``point`` is the linearization trajectory ``(temp_C, soc, q_dot_W)`` at
        steps 0..N-1 (``temp_C[0], soc[0]`` the measured state); ``reference``
        the tracked ``(temp_C, soc)`` at steps 1..N; ``violation_K`` the IOCH
        delta of Eq. (20); ``p_blocks_W`` the preview (1 s values, shape
        (N, block)), ``ageing_beyond_s`` the trip's time after the horizon and
        ``ageing_drive_A`` measured drive currents, for the ageing term
        (:mod:`qpbtm.mpc.ageing_terms`); ``backoff_K`` lowers the upper
        temperature limit of steps 1..N (economic layers, see
        :mod:`qpbtm.mpc.backoff`); ``q_dot_max_W`` (N values) lowers the
        upper bound of the inputs below the actuator's.
        """
        spec = self.spec
        kx, ks = self.kJ_per_K, self.kJ_per_soc
        pat, slots = self._a_pattern, self._a_slots
        temp_bar, soc_bar, q_bar = point
        # affine model in physical units: y+ = a_yT T + a_ys SOC + b_y Q + c_y
        a_tt, a_ts, b_t = lin.dT_dT, lin.dT_dsoc, lin.dT_dq
        a_st, a_ss, b_s = lin.dsoc_dT, lin.dsoc_dsoc, lin.dsoc_dq
        c_t = lin.temp_next_C - a_tt * temp_bar - a_ts * soc_bar - b_t * q_bar
        c_s = lin.soc_next - a_st * temp_bar - a_ss * soc_bar - b_s * q_bar
        # the same in the scaled deviation variables
        slots[pat.slot("dX:X")] = -a_tt[1:]
        slots[pat.slot("dX:S")] = -a_ts[1:] * kx / ks
        slots[pat.slot("dX:u")] = -b_t * KW * kx
        slots[pat.slot("dS:X")] = -a_st[1:] * ks / kx
        slots[pat.slot("dS:S")] = -a_ss[1:]
        slots[pat.slot("dS:u")] = -b_s * KW * ks
        self.qp.A.data[:] = pat.csc_data(slots)
        l, u = self.qp.l, self.qp.u
        rhs_x = kx * (c_t + a_tt * temp0_C + a_ts * soc0 - temp0_C)
        rhs_s = ks * (c_s + a_st * temp0_C + a_ss * soc0 - soc0)
        l[self._rows("dX")] = u[self._rows("dX")] = rhs_x
        l[self._rows("dS")] = u[self._rows("dS")] = rhs_s
        q_top_W = self.preset.cooling.q_dot_max_W
        u[self._rows("u")] = (q_top_W if q_dot_max_W is None else np.minimum(q_dot_max_W, q_top_W)) / KW
        q = self.qp.q
        q[:] = 0.0
        q[self._block("u")] = -2.0 * spec.prox_kJ_per_kW2 * q_bar / KW
        q[self.var["u"]] -= 2.0 * spec.weights.rate_kJ_per_kW2 * q_prev_W / KW
        if spec.economic:
            lim, w = self.preset.limits, spec.weights
            u[self._rows("Xu")] = kx * (lim.T_max_C - temp0_C)
            if backoff_K is not None:
                u[self._rows("Xu")] -= kx * backoff_K
            l[self._rows("Xl")] = kx * (lim.T_min_C - temp0_C)
            u[self._rows("Su")] = ks * (lim.soc_max - soc0)
            l[self._rows("Sl")] = ks * (lim.soc_min - soc0)
            q[self._block("u")] += spec.dt_s * self.preset.cooling.a_c
            q[self._block("sX")] = spec.dt_s * w.temp_l1_kJ_per_Ks / kx
            q[self._block("sS")] = spec.dt_s * w.soc_l1_kJ_per_pct_s * PCT / ks
        if self.ageing is not None:
            per_K, per_soc, per_W = self.ageing.linear_terms(
                lin, soc_bar, temp0_C, p_blocks_W, ageing_beyond_s, ageing_drive_A
            )
            q[self._block("X")] += per_K / kx
            q[self._block("S")] += per_soc / ks
            q[self._block("u")] += per_W * KW
        if spec.tracking:
            if reference is None:
                raise ConfigError("a tracking layer needs reference=(temp_C, soc), got None")
            ref_t, ref_soc = reference
            q[self._block("X")] = -2.0 * spec.track_temp_per_K2 * (ref_t - temp0_C) / kx
            q[self._block("S")] = -2.0 * spec.track_soc_per_pct2 * PCT**2 * (ref_soc - soc0) / ks
        if spec.ioch:
            q[self._block("e")] = -2.0 * spec.ioch_gamma_kJ_per_K2 * violation_K / kx
        return self.qp

    def unpack(self, x: np.ndarray, temp0_C: float, soc0: float):
        """``(q_dot_W, temp_C, soc, ioch_slack_K)`` of a QP solution (states include step 0)."""
        cool = self.preset.cooling
        q_dot = np.minimum(np.maximum(x[self._block("u")] * KW, cool.q_dot_min_W), cool.q_dot_max_W)
        q_dot[q_dot < cool.q_dot_min_W + SNAP_W] = cool.q_dot_min_W
        q_dot[q_dot > cool.q_dot_max_W - SNAP_W] = cool.q_dot_max_W
        temp = np.concatenate([[temp0_C], temp0_C + x[self._block("X")] / self.kJ_per_K])
        soc = np.concatenate([[soc0], soc0 + x[self._block("S")] / self.kJ_per_soc])
        eps = x[self._block("e")] / self.kJ_per_K if self.spec.ioch else None
        return q_dot, temp, soc, eps

    def shifted(self, z: np.ndarray, d_temp_K: float = 0.0, d_soc: float = 0.0) -> np.ndarray:
        """A primal or dual vector moved one step ahead, the last step repeated.

        For a primal vector, ``d_temp_K`` and ``d_soc`` move the origin of X and
        S from the old measured state to the new one (new minus old).
        """
        n = self.spec.n_steps
        blocks = z.reshape(-1, n)
        moved = np.concatenate([blocks[:, 1:], blocks[:, -1:]], axis=1).ravel()
        if d_temp_K or d_soc:
            moved[self._block("X")] -= self.kJ_per_K * d_temp_K
            moved[self._block("S")] -= self.kJ_per_soc * d_soc
        return moved


class QPLayer:
    """A layer's model, QP, backend and memory of its last solution.

    Parameters
    ----------
    name : str
        Layer name in solver statistics.
    spec : LayerSpec
        What the layer optimizes.
    preset : Preset
        Model parameters.
    model : {"full", "taylor"}
        Control-oriented model (Eqs. 9-10 or 12-13).
    solver : str
        Backend name.
    solver_options : mapping, optional
        Options passed to the backend.
    """

    def __init__(self, name, spec: LayerSpec, preset: Preset, model: str, solver: str, solver_options=None) -> None:
        self.name = name
        self.spec = spec
        self.preset = preset
        models: dict[str, type[FullModel] | type[TaylorModel]] = {"full": FullModel, "taylor": TaylorModel}
        self.model = models[model](preset, spec.dt_s)
        self.qp = HorizonQP(spec, preset)
        self.solver_options = dict(solver_options or {})
        self.backend: QPBackend = make_backend(solver, solver_options)
        try:
            self.backend.setup(self.qp.qp)
        except QpbtmError:
            raise
        except Exception as exc:
            raise self._unsurvivable(exc, "setup") from exc
        self._last: tuple | None = None  # primal, dual, and the state they are relative to
        self.last_plan: Plan | None = None

    def reset(self) -> None:
        """Forget the previous solution (a new closed loop)."""
        self._last = None
        self.last_plan = None

    def _cold_point(self, temp0_C, soc0, p_blocks, q_prev_W, spread=None):
        n = self.spec.n_steps
        q = np.full(n, float(q_prev_W))
        temp, soc = np.empty(n), np.empty(n)
        temp[0], soc[0] = temp0_C, soc0
        for i in range(n - 1):
            s2 = None if spread is None else spread[i : i + 1]
            lin = self.model.linearize(temp[i : i + 1], soc[i : i + 1], q[i : i + 1], p_blocks[i : i + 1], s2)
            temp[i + 1], soc[i + 1] = lin.temp_next_C[0], lin.soc_next[0]
        return temp, soc, q

    def solve(
        self,
        temp0_C: float,
        soc0: float,
        p_blocks_W: np.ndarray,
        q_prev_W: float,
        *,
        sqp_iters: int = 1,
        sqp_tol_W: float = 1.0,
        reference=None,
        violation_K: float = 0.0,
        ageing_beyond_s: float = 0.0,
        ageing_drive_A=None,
        spread_blocks_W2: np.ndarray | None = None,
        backoff_K: np.ndarray | None = None,
        q_dot_max_W: np.ndarray | None = None,
    ) -> tuple[Plan | None, dict]:
        """Plan from the measured state; returns ``(plan or None, record fields)``.

        With ``sqp_iters > 1`` the QP is re-linearized about its own solution
        until the inputs move by less than ``sqp_tol_W`` in every step.
        ``spread_blocks_W2`` (the preview's spread, shaped as ``p_blocks_W``)
        makes the model plan for the expected heat; ``backoff_K`` (N values)
        tightens the upper temperature limit of an economic layer;
        ``q_dot_max_W`` (N values) caps the inputs below the actuator's bound.
        """
        tic = time.perf_counter()
        n = self.spec.n_steps
        x_warm: np.ndarray | None
        if self._last is not None:
            x_old, y_old, temp_old, soc_old = self._last
            x_warm = self.qp.shifted(x_old, temp0_C - temp_old, soc0 - soc_old)
            y_warm = None if y_old is None else self.qp.shifted(y_old)
            q_dot, temp, soc, _ = self.qp.unpack(x_warm, temp0_C, soc0)
            point = (temp[:n], soc[:n], q_dot)
        else:
            x_warm = y_warm = None
            point = self._cold_point(temp0_C, soc0, p_blocks_W, q_prev_W, spread_blocks_W2)
        iterations = 0
        setup_ms = solve_ms = 0.0
        result: QPResult
        failed_status = None
        done = 0
        for done in range(1, sqp_iters + 1):
            lin = self.model.linearize(point[0], point[1], point[2], p_blocks_W, spread_blocks_W2)
            ageing = (p_blocks_W, ageing_beyond_s, ageing_drive_A)
            qp = self.qp.update(
                temp0_C, soc0, lin, point, q_prev_W, reference, violation_K, *ageing, backoff_K, q_dot_max_W
            )
            result = self._call(self.backend.solve, qp, x_warm, y_warm)
            if not result.ok:
                failed_status = failed_status or result.status
                result = self._retry(qp, result)
            iterations += result.iterations
            setup_ms += result.setup_ms
            solve_ms += result.solve_ms
            if not result.ok or result.x is None:
                break
            solution = self.qp.unpack(result.x, temp0_C, soc0)
            q_new, temp_new, soc_new, _ = solution
            step_W = float(np.abs(q_new - point[2]).max())
            point = (temp_new[:n], soc_new[:n], q_new)
            x_warm, y_warm = result.x, result.y
            if done > 1 and step_W < sqp_tol_W:
                break
        record = {
            "layer": self.name,
            "status": result.status,
            "iterations": iterations,
            "setup_ms": setup_ms,
            "solve_ms": solve_ms,
            "sqp_iterations": done,
            "failed": failed_status is not None,
            "fallback": "retry" if failed_status is not None and result.ok else None,
        }
        if failed_status is not None:
            record["status"] = f"{failed_status} -> {result.status}"
        if not result.ok:
            self._last = None
            record["total_ms"] = 1e3 * (time.perf_counter() - tic)
            return None, record
        self._last = (result.x, result.y, temp0_C, soc0)
        q_dot, temp, soc, eps = solution
        plan = Plan(
            q_dot,
            temp,
            soc,
            self.spec.dt_s,
            result.status,
            iterations,
            done,
            self.preset,
            self.spec.weights,
            float(q_prev_W),
            p_blocks_W.mean(axis=1),
            eps,
        )
        self.last_plan = plan
        record["total_ms"] = 1e3 * (time.perf_counter() - tic)
        return plan, record

    def _retry(self, qp: SparseQP, failed: QPResult) -> QPResult:
        """First fallback: the backend's patient re-solve, where it has one."""
        retry = getattr(self.backend, "retry", None)
        return failed if retry is None else self._call(retry, qp)

    def _call(self, method, qp: SparseQP, *warm) -> QPResult:
        """Run a backend solve; a numerical failure of any form becomes a failed :class:`QPResult`.

        An exception (other than a TypeError or AttributeError, which
        :meth:`_unsurvivable` turns into an error), a result claiming success
        with a non-finite or wrongly shaped solution, or inputs far outside
        the actuator range (:data:`BOUND_TOL`) are failed solves that the
        fallback chain handles.
        """
        tic = time.perf_counter()
        try:
            result = method(qp, *warm)
        except QpbtmError:
            raise
        except (TypeError, AttributeError) as exc:
            raise self._unsurvivable(exc, "solve") from exc
        except Exception as exc:
            elapsed_ms = 1e3 * (time.perf_counter() - tic)
            return QPResult(None, None, f"error: {type(exc).__name__}: {exc}", False, 0, 0.0, elapsed_ms)
        if not isinstance(result, QPResult):
            return QPResult(None, None, f"error: backend returned {type(result).__name__}", False, 0, 0.0, 0.0)
        problem = self._invalid(result) if result.ok else None
        if problem is None:
            return result
        return QPResult(
            None, None, f"{result.status} but {problem}", False, result.iterations, result.setup_ms, result.solve_ms
        )

    def _invalid(self, result: QPResult) -> str | None:
        """Why a result reported as solved is unusable, or None if it is usable."""
        x, y = result.x, result.y
        if x is None:
            return "the backend returned no solution"
        if np.shape(x) != (self.qp.n_var,):
            return f"the solution has shape {np.shape(x)}, expected ({self.qp.n_var},)"
        x = np.asarray(x)
        if not np.isfinite(x).all():
            return "the solution is not finite"
        if y is not None and (np.shape(y) != (self.qp.n_row,) or not np.isfinite(y).all()):
            return f"the dual has shape {np.shape(y)} or is not finite, expected ({self.qp.n_row},) finite values"
        cool = self.preset.cooling
        tol_kW = BOUND_TOL * (cool.q_dot_max_W - cool.q_dot_min_W) / KW
        u = x[self.qp._block("u")]
        if u.min() < cool.q_dot_min_W / KW - tol_kW or u.max() > cool.q_dot_max_W / KW + tol_kW:
            return (
                f"Q_dot {KW * u.min():.0f}..{KW * u.max():.0f} W lies outside "
                f"[{cool.q_dot_min_W}, {cool.q_dot_max_W}] W"
            )
        return None

    def _unsurvivable(self, exc: Exception, during: str) -> QpbtmError:
        """The error for a backend failure that no fallback can fix.

        A TypeError or AttributeError is how solvers reject an unknown or
        mistyped option; with options given it is a configuration error,
        without it a defect of the backend.
        """
        what = f"QP backend {self.backend.name!r} of layer {self.name!r} failed during {during}"
        if self.solver_options:
            return ConfigError(f"{what}; check solver_options {self.solver_options!r}: {type(exc).__name__}: {exc}")
        return SolverError(f"{what}: {type(exc).__name__}: {exc}")
