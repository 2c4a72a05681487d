"""The paper's experiments beside ours: what ``qpbtm reproduce`` runs and writes.

The experiments are data: a :class:`Setup` lists them as named
:class:`~qpbtm.runner.RunOptions` (:meth:`Setup.experiments`), each run once
and shared between the tables that need it. :func:`run_experiments`
simulates them through :func:`qpbtm.runner.run`; :func:`savings` and
:func:`evaluate_claims` turn the summaries into the paper's measures and the
verdicts on claims C1-C6; :func:`render_report`, :func:`write_figures` and
:func:`results_document` write them out. No number in the report is typed in
except the paper's, which are in :data:`PAPER`.

Measures, as the paper defines them: the *saving* of a controller is the
reduction of the SOC drop over the cycle relative to the rule-based
controller from the same initial state, ``(dSOC_rule - dSOC) / dSOC_rule``;
the *battery-energy saving* is the same with the battery energy. A
*violation* is time above ``T_UL = 40 degC`` (see :mod:`qpbtm.metrics`).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nonlinear_ref.errors import ConfigError, QpbtmError, SolverNotFound
from nonlinear_ref.params import PRESETS

from .cycles import DriveCycle, load_cycle
from .metrics import VIOLATION_TOL_K, saving
from .runner import RunOptions, build_controller, run

if TYPE_CHECKING:
    from .simulate import SimulationResult

#: The paper's numbers, transcribed from ``/work/shared/reference/PAPER_RESULTS.md``,
#: which takes them from the LaTeX source of Amini, Sun & Kolmanovsky, CDC 2018
#: (``000_d538d66e1df7b32d.txt``, including its commented-out tables). Savings
#: are fractions of the rule-based SOC drop, times in seconds; temperatures
#: (the keys of ``two_layer_saving``) in degC.
PAPER: dict[str, Any] = {
    "source": "Amini, Sun & Kolmanovsky, IEEE CDC 2018, via shared/reference/PAPER_RESULTS.md",
    # Single-layer MPC, UDDS, T0 = 35 degC, exact preview (commented-out table, Sec. III)
    "single_layer_saving": {10: 0.048, 60: 0.045, 120: 0.053, 180: 0.050},
    "single_layer_violation_s": {10: 321.0, 60: 225.0, 120: 78.0, 180: 60.0},
    "rule_based_violation_s": 101.0,
    "single_layer_mean_step_s": {10: 0.75, 60: 2.22, 120: 6.24, 180: 10.78},
    "single_layer_max_step_s": 20.0,  # "the maximum reached about 20 s"
    # Preview quality (UDDS, single-layer N = 180, T0 = 35 degC)
    "exact_saving": 0.05,
    "traffic_flow_saving": 0.039,
    "two_layer_traffic_flow_saving": 0.039,
    # IOCH (two-layer, UDDS, T0 = 39 degC)
    "ioch_violation_reduction": 0.13,
    "ioch_saving_cost": 0.01,  # one percentage point of saving
    # Two-layer MPC with IOCH against rule-based: cycle -> T0 (degC) -> saving
    "two_layer_saving": {"udds": {35.0: 0.029, 39.0: 0.028}, "nycc": {35.0: 0.077, 39.0: 0.079}},
    # Table I: per-layer step times (s) without and with IOCH
    "table_1_s": {
        "single layer N = 180: average": (10.78, None),
        "scheduling (H_l = 180 s, T_l = 5 s): average": (0.855, 2.071),
        "scheduling: max": (1.396, 4.265),
        "piloting (H_s = 15 s, T_s = 1 s): average": (0.206, 0.197),
        "piloting: max": (0.563, 0.780),
    },
}

#: The paper's claims, in its words as summarized in PAPER_RESULTS.md.
CLAIMS = {
    "C1": "every predictive controller uses less battery energy than the rule-based one",
    "C2": "a longer horizon keeps the temperature limit better (N = 180 violates less than N = 10)",
    "C3": "the traffic-flow preview saves less than the exact preview, but still saves",
    "C4": "the two-layer MPC saves about as much as the single-layer N = 180 MPC with the same preview, "
    "at a small fraction of its computation",
    "C5": "IOCH lowers the limit violation, at a small energy cost",
    "C6": "the saving is larger on NYCC than on UDDS",
}

#: C4 "about as much": the two savings differ by at most this fraction of the single layer's.
C4_SAVING_RTOL = 0.25
#: C4 "a small fraction of its computation": solver time per simulated second at most this fraction.
C4_TIME_FRACTION = 0.25
#: C5 "a small energy cost": IOCH gives up at most this much saving (the paper reports 0.01).
C5_MAX_COST = 0.015

#: Runs at a time unless told otherwise: one per core, at most this many.
MAX_DEFAULT_JOBS = 4

#: Solver of the runs unless told otherwise: the runner's default.
DEFAULT_SOLVER = RunOptions().solver

_PREDICTIVE = ("single-layer", "two-layer")


@dataclass(frozen=True)
class Experiment:
    """One closed loop of a reproduction.

    Attributes
    ----------
    name : str
        Readable run name, the key in ``results.json`` (see :func:`run_name`).
    options : RunOptions
        What :func:`qpbtm.runner.run` simulates.
    baseline : str or None
        Name of the rule-based run its savings are measured against.
    optional : bool
        A controller that may be missing from this build (the offline
        optimum): if it cannot be built, the run is reported as unavailable.
    """

    name: str
    options: RunOptions
    baseline: str | None = None
    optional: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.options, RunOptions):
            raise ConfigError(f"experiment {self.name!r}: options must be a RunOptions, got {self.options!r}")


def run_name(options: RunOptions) -> str:
    """A readable, unique name of a run: controller, its settings, cycle and T0."""
    cycle = options.cycle.name if isinstance(options.cycle, DriveCycle) else str(options.cycle)
    parts = [options.controller]
    if options.controller == "single-layer":
        parts += [f"N={options.horizon:g}", options.preview]
    elif options.controller == "two-layer":
        parts += ["IOCH" if options.ioch else "no-IOCH", options.preview]
    parts.append(cycle)
    parts.append("T0=default" if options.t0 is None else f"T0={options.t0:g}C")
    return " ".join(parts)


@dataclass(frozen=True)
class Setup:
    """Which closed loops make up a reproduction.

    The defaults are the paper's: horizons of 10-180 s on UDDS from 35 degC,
    the two-layer MPC on UDDS and NYCC from 35 and 39 degC.

    Parameters
    ----------
    cycle : str or DriveCycle
        The paper's UDDS: cycle of the horizon sweep, the preview comparison,
        IOCH and the first two-layer comparison.
    stop_and_go : str, DriveCycle or None
        The paper's NYCC (claim C6); None leaves it out.
    horizons_s : tuple of float
        Single-layer horizons (N at T_s = 1 s).
    t0_C, t0_hot_C : float
        The two initial temperatures (35 and 39 degC); IOCH is studied from
        the hotter.
    horizon_long_s, dt_long_s, horizon_short_s : float
        Two-layer horizons H_l, T_l and H_s.
    solver : str
        QP backend of every MPC run.
    preset : str
        Parameter preset.
    traffic_flow_single_layer : bool
        Include the single-layer traffic-flow run at the longest horizon and
        the two-layer run without IOCH beside it (claims C3, C4).
    offline_optimum : bool
        Include the offline optimum (the achievable saving) where it is built.
    label : str
        Name of this selection, as the report marks missing rows
        (``"not run in --quick"``).
    """

    cycle: str | DriveCycle = "udds"
    stop_and_go: str | DriveCycle | None = "nycc"
    horizons_s: tuple[float, ...] = (10.0, 60.0, 120.0, 180.0)
    t0_C: float = 35.0
    t0_hot_C: float = 39.0
    horizon_long_s: float = 180.0
    dt_long_s: float = 5.0
    horizon_short_s: float = 15.0
    solver: str = DEFAULT_SOLVER
    preset: str = "amini2018"
    traffic_flow_single_layer: bool = True
    offline_optimum: bool = True
    label: str = "full"

    def __post_init__(self) -> None:
        object.__setattr__(self, "cycle", load_cycle(self.cycle))
        if self.stop_and_go is not None:
            object.__setattr__(self, "stop_and_go", load_cycle(self.stop_and_go))
            if self.stop_and_go.name == self.cycle.name:
                raise ConfigError(f"stop_and_go must differ from cycle, both are {self.cycle.name!r}")
        horizons = tuple(self.horizons_s)
        if not horizons or not all(_positive(h) for h in horizons) or len(set(horizons)) != len(horizons):
            raise ConfigError(f"horizons_s must be distinct positive numbers of seconds, got {self.horizons_s!r}")
        object.__setattr__(self, "horizons_s", tuple(float(h) for h in sorted(horizons)))
        for name in ("t0_C", "t0_hot_C"):
            if not (isinstance(getattr(self, name), (int, float)) and math.isfinite(getattr(self, name))):
                raise ConfigError(f"{name} must be a finite temperature in degC, got {getattr(self, name)!r}")
        if not self.t0_hot_C > self.t0_C:
            raise ConfigError(f"t0_hot_C = {self.t0_hot_C} must be above t0_C = {self.t0_C} degC")
        for name in ("horizon_long_s", "dt_long_s", "horizon_short_s"):
            if not _positive(getattr(self, name)):
                raise ConfigError(f"{name} must be a positive number of seconds, got {getattr(self, name)!r}")
        if self.preset not in PRESETS:
            raise ConfigError(f"unknown preset {self.preset!r}; available: {', '.join(PRESETS)}")
        from .qp.backends import available_solvers

        if self.solver not in available_solvers():
            raise SolverNotFound(
                f"unknown or uninstalled QP solver {self.solver!r}; installed: {', '.join(available_solvers())}"
            )
        if not (isinstance(self.label, str) and self.label.strip()):
            raise ConfigError(f"label must be a non-empty string, got {self.label!r}")

    @classmethod
    def quick(cls, solver: str = DEFAULT_SOLVER) -> Setup:
        """The ``--quick`` selection: N = 10 and 180, UDDS only, no traffic-flow single layer."""
        return cls(horizons_s=(10.0, 180.0), stop_and_go=None, traffic_flow_single_layer=False, solver=solver,
                   label="quick")

    @property
    def not_run(self) -> str:
        """How the report marks a row whose runs are not in this selection."""
        return "not run" if self.label == "full" else f"not run in --{self.label}"

    @property
    def n_max_s(self) -> float:
        """The longest single-layer horizon."""
        return self.horizons_s[-1]

    def cycles(self) -> list[DriveCycle]:
        """The cycles of the two-layer comparison, the main one first."""
        return [self.cycle] if self.stop_and_go is None else [self.cycle, self.stop_and_go]

    def _options(self, cycle: DriveCycle, t0_C: float, controller: str, **more) -> RunOptions:
        return RunOptions(cycle=cycle, controller=controller, t0=float(t0_C), preset=self.preset, solver=self.solver,
                          horizon_long=self.horizon_long_s, dt_long=self.dt_long_s,
                          horizon_short=self.horizon_short_s, **more)

    def rule(self, cycle: DriveCycle, t0_C: float) -> Experiment:
        """The rule-based baseline on a cycle from ``t0_C``."""
        options = self._options(cycle, t0_C, "rule-based")
        return Experiment(run_name(options), options)

    def uncooled(self, cycle: DriveCycle, t0_C: float) -> Experiment:
        """The cooler off: the pack's own heating, and the most any controller could save."""
        options = self._options(cycle, t0_C, "none")
        return Experiment(run_name(options), options, self.rule(cycle, t0_C).name)

    def single(self, horizon_s: float, preview: str = "exact") -> Experiment:
        """Single-layer MPC on the main cycle from ``t0_C``."""
        options = self._options(self.cycle, self.t0_C, "single-layer", horizon=float(horizon_s), preview=preview)
        return Experiment(run_name(options), options, self.rule(self.cycle, self.t0_C).name)

    def two_layer(self, cycle: DriveCycle, t0_C: float, ioch: bool) -> Experiment:
        """Two-layer MPC with the traffic-flow preview."""
        options = self._options(cycle, t0_C, "two-layer", ioch=ioch, preview="traffic-flow")
        return Experiment(run_name(options), options, self.rule(cycle, t0_C).name)

    def offline(self, cycle: DriveCycle, t0_C: float) -> Experiment:
        """The offline whole-cycle optimum: the saving any controller could reach."""
        options = self._options(cycle, t0_C, "offline-optimal")
        return Experiment(run_name(options), options, self.rule(cycle, t0_C).name, optional=True)

    def experiments(self) -> list[Experiment]:
        """Every run of this selection, each once."""
        hot = self.t0_hot_C
        wanted: list[Experiment] = []
        for cycle in self.cycles():
            wanted += [self.rule(cycle, self.t0_C), self.rule(cycle, hot), self.uncooled(cycle, self.t0_C)]
        wanted += [self.single(h) for h in self.horizons_s]
        if self.traffic_flow_single_layer:
            wanted += [self.single(self.n_max_s, "traffic-flow"), self.two_layer(self.cycle, self.t0_C, False)]
        wanted.append(self.two_layer(self.cycle, hot, False))
        for cycle in self.cycles():
            wanted += [self.two_layer(cycle, self.t0_C, True), self.two_layer(cycle, hot, True)]
        if self.offline_optimum:
            for cycle in self.cycles():
                wanted += [self.offline(cycle, self.t0_C), self.offline(cycle, hot)]
        unique: dict[str, Experiment] = {}
        for experiment in wanted:
            unique.setdefault(experiment.name, experiment)
        return list(unique.values())

    def as_dict(self) -> dict[str, Any]:
        """The setup as plain values (cycles by name)."""
        values = dataclasses.asdict(self)
        values["cycle"] = self.cycle.name
        values["stop_and_go"] = None if self.stop_and_go is None else self.stop_and_go.name
        values["horizons_s"] = list(self.horizons_s)
        return values


@dataclass(frozen=True)
class Reproduction:
    """What a reproduction produced.

    Attributes
    ----------
    setup : Setup
        The selection that ran.
    results : dict of str to SimulationResult
        Every finished run by name.
    unavailable : dict of str to str
        Optional runs that could not be built, with the reason.
    summaries, savings : dict
        Per run, its summary and (against its baseline) its savings.
    claims : dict of str to bool or None
        C1-C6: holds, does not hold, or None when a needed run is not in the selection.
    evidence : dict of str to str
        One sentence per claim.
    meta : dict
        Wall time, machine load, versions.
    files : tuple of Path
        What was written.
    """

    setup: Setup
    results: dict[str, SimulationResult]
    unavailable: dict[str, str]
    summaries: dict[str, dict[str, Any]]
    savings: dict[str, dict[str, Any]]
    claims: dict[str, bool | None]
    evidence: dict[str, str]
    meta: dict[str, Any] = field(default_factory=dict)
    files: tuple[Path, ...] = ()


def run_experiments(
    experiments: Sequence[Experiment], *, progress: bool = True, jobs: int = 1
) -> tuple[dict[str, SimulationResult], dict[str, str]]:
    """Simulate each experiment once, with a progress bar on stderr.

    Parameters
    ----------
    experiments : sequence of Experiment
        The runs, with unique names.
    progress : bool
        Show the progress bar.
    jobs : int
        Runs at a time: 1 runs them in this process, more on a process pool
        (the longest first). Each run's step times are then measured while
        the other workers compute, so keep ``jobs`` at most the number of
        idle cores.

    Returns
    -------
    results : dict of str to SimulationResult
        The finished runs by name, in the order of ``experiments``.
    unavailable : dict of str to str
        Optional experiments whose controller this build cannot make, with the reason.

    Raises
    ------
    ConfigError
        If two experiments share a name, or ``jobs`` is not a whole number >= 1.
    """
    from tqdm import tqdm

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs must be a whole number >= 1, got {jobs!r}")
    names = [e.name for e in experiments]
    doubles = sorted({n for n in names if names.count(n) > 1})
    if doubles:
        raise ConfigError(f"experiment names must be unique; repeated: {', '.join(map(repr, doubles))}")
    unavailable: dict[str, str] = {}
    todo = []
    for experiment in experiments:
        if experiment.optional:
            try:
                build_controller(experiment.options)
            except (ImportError, QpbtmError) as exc:
                unavailable[experiment.name] = f"{type(exc).__name__}: {exc}"
                continue
        todo.append(experiment)
    finished: dict[str, SimulationResult] = {}
    bar = tqdm(total=len(todo), desc="reproduce", unit="run", file=sys.stderr, disable=not progress)
    if jobs == 1 or len(todo) < 2:
        for experiment in todo:
            bar.set_postfix_str(experiment.name, refresh=True)
            finished[experiment.name] = run(experiment.options)
            bar.update()
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=min(jobs, len(todo))) as pool:
            futures = {pool.submit(run, e.options): e.name for e in sorted(todo, key=_cost, reverse=True)}
            for future in as_completed(futures):
                finished[futures[future]] = future.result()
                bar.set_postfix_str(futures[future], refresh=False)
                bar.update()
    bar.close()
    return {e.name: finished[e.name] for e in todo}, unavailable


def _cost(experiment: Experiment) -> float:
    """A rough relative cost of a run, to start the longest first."""
    options = experiment.options
    steps = load_cycle(options.cycle).duration_s
    per_step = {"single-layer": options.horizon or 180.0, "two-layer": 30.0, "offline-optimal": 10.0,
                "nmpc-reference": 1000.0}
    return steps * per_step.get(options.controller, 1.0)


def savings(experiments: Sequence[Experiment], summaries: Mapping[str, dict]) -> dict[str, dict[str, Any]]:
    """Savings of every run that has a baseline, against it (see :func:`qpbtm.metrics.saving`)."""
    out = {}
    for experiment in experiments:
        if experiment.baseline is None or experiment.name not in summaries or experiment.baseline not in summaries:
            continue
        out[experiment.name] = {"baseline": experiment.baseline,
                                **saving(summaries[experiment.name], summaries[experiment.baseline])}
    return out


def solver_ms_per_s(summary: Mapping[str, Any]) -> float:
    """Solver wall time per simulated second of driving (ms/s), summed over a run's layers."""
    total_ms = sum(stats["time_ms"]["mean"] * stats["solves"] for stats in summary["solver"].values())
    return total_ms / summary["duration_s"]


def evaluate_claims(
    setup: Setup, summaries: Mapping[str, dict], saved: Mapping[str, dict]
) -> tuple[dict[str, bool | None], dict[str, str]]:
    """Verdicts on claims C1-C6 from the measured summaries and savings.

    A claim needing a run that is not in ``summaries`` gets None and an
    evidence sentence naming the missing run.

    Returns
    -------
    claims : dict of str to bool or None
    evidence : dict of str to str
    """
    claims: dict[str, bool | None] = {}
    evidence: dict[str, str] = {}
    checks: dict[str, tuple[list[str], Callable[[], tuple[bool, str]]]] = {}
    hot = setup.t0_hot_C
    n_lo, n_hi = setup.single(setup.horizons_s[0]).name, setup.single(setup.n_max_s).name

    predictive = [name for name, s in summaries.items() if s["controller"] in _PREDICTIVE and name in saved]

    def c1() -> tuple[bool, str]:
        losers = [n for n in predictive if saved[n]["soc_drop"] <= 0 or saved[n]["battery_energy"] <= 0]
        low = min(predictive, key=lambda n: saved[n]["soc_drop"])
        low_e = min(predictive, key=lambda n: saved[n]["battery_energy"])
        text = (f"{len(predictive) - len(losers)} of {len(predictive)} predictive runs save against rule-based; the "
                f"smallest SOC-drop saving is {_pct(saved[low]['soc_drop'])} ({low}), the smallest battery-energy "
                f"saving {_pct(saved[low_e]['battery_energy'])} ({low_e}).")
        return not losers, text

    checks["C1"] = ([] if predictive else ["any single- or two-layer run"], c1)

    def c2() -> tuple[bool, str]:
        lo, hi = summaries[n_lo], summaries[n_hi]
        holds = hi["violation_s"] < lo["violation_s"]
        text = (f"above 40 °C: N = {setup.n_max_s:g} for {hi['violation_s']:.0f} s ({hi['violation_Ks']:.2f} K·s), "
                f"N = {setup.horizons_s[0]:g} for {lo['violation_s']:.0f} s ({lo['violation_Ks']:.2f} K·s)")
        if not holds and lo["violation_s"] == 0 and hi["violation_s"] == 0:
            text += "; no horizon violates the limit, so the longer one has nothing to improve"
        paper = PAPER["single_layer_violation_s"]
        if setup.cycle.name == "udds" and setup.horizons_s[0] in paper and setup.n_max_s in paper:
            text += f" (paper: {paper[setup.n_max_s]:.0f} s against {paper[setup.horizons_s[0]]:.0f} s)"
        return holds, text + "."

    checks["C2"] = ([n_lo, n_hi] if n_lo != n_hi else [n_lo, "a second horizon"], c2)

    n_tf = setup.single(setup.n_max_s, "traffic-flow").name

    def c3() -> tuple[bool, str]:
        exact, flow = saved[n_hi]["soc_drop"], saved[n_tf]["soc_drop"]
        return 0 < flow < exact, (
            f"at N = {setup.n_max_s:g} the traffic-flow preview saves {_pct(flow)} against {_pct(exact)} with the "
            f"exact preview (paper: {_pct(PAPER['traffic_flow_saving'])} against {_pct(PAPER['exact_saving'])}).")

    checks["C3"] = ([n_hi, n_tf], c3)

    two_tf = setup.two_layer(setup.cycle, setup.t0_C, False).name

    def c4() -> tuple[bool, str]:
        s2, s1 = saved[two_tf]["soc_drop"], saved[n_tf]["soc_drop"]
        t2, t1 = solver_ms_per_s(summaries[two_tf]), solver_ms_per_s(summaries[n_tf])
        close = abs(s2 - s1) <= C4_SAVING_RTOL * abs(s1)
        cheap = t2 <= C4_TIME_FRACTION * t1
        return close and cheap, (
            f"with the traffic-flow preview the two-layer MPC saves {_pct(s2)} against {_pct(s1)} for the single "
            f"layer (within {C4_SAVING_RTOL:.0%} of it: {'yes' if close else 'no'}) and solves for {t2:.1f} ms per "
            f"second of driving against {t1:.1f} ms ({t2 / t1:.1%}; at most {C4_TIME_FRACTION:.0%}: "
            f"{'yes' if cheap else 'no'}).")

    checks["C4"] = ([two_tf, n_tf], c4)

    on, off = setup.two_layer(setup.cycle, hot, True).name, setup.two_layer(setup.cycle, hot, False).name

    def c5() -> tuple[bool, str]:
        v_on, v_off = summaries[on]["violation_s"], summaries[off]["violation_s"]
        cost = saved[off]["soc_drop"] - saved[on]["soc_drop"]
        lower = v_on < v_off
        small = cost <= C5_MAX_COST
        reduction = f"{100 * (v_off - v_on) / v_off:.0f} % less" if v_off > 0 else "no violation to reduce"
        return lower and small, (
            f"from {hot:g} °C IOCH spends {v_on:.0f} s above 40 °C against {v_off:.0f} s without ({reduction}; "
            f"paper: {100 * PAPER['ioch_violation_reduction']:.0f} % less) and gives up {_pp(cost)} of saving "
            f"(at most {100 * C5_MAX_COST:.1f} pp counts as small; paper: {100 * PAPER['ioch_saving_cost']:.1f} pp).")

    checks["C5"] = ([on, off], c5)

    if setup.stop_and_go is None:
        pairs: list[tuple[str, str]] = []
        c6_needs = ["the two-layer runs on the stop-and-go cycle (nycc)"]
    else:
        pairs = [(setup.two_layer(setup.stop_and_go, t0, True).name, setup.two_layer(setup.cycle, t0, True).name)
                 for t0 in (setup.t0_C, hot)]
        c6_needs = [name for pair in pairs for name in pair]

    def c6() -> tuple[bool, str]:
        parts, holds = [], True
        for (sg, main), t0 in zip(pairs, (setup.t0_C, hot)):
            a, b = saved[sg]["soc_drop"], saved[main]["soc_drop"]
            holds &= a > b
            parts.append(f"from {t0:g} °C {_pct(a)} on {setup.stop_and_go.name} against {_pct(b)} on "
                         f"{setup.cycle.name}")
        paper = PAPER["two_layer_saving"]
        quoted = "; ".join(f"from {t0:g} °C {_pct(paper['nycc'][t0])} against {_pct(paper['udds'][t0])}"
                           for t0 in sorted(paper["udds"]))
        return holds, "two-layer MPC with IOCH saves " + "; ".join(parts) + f" (paper: {quoted})."

    checks["C6"] = (c6_needs, c6)

    for claim, (needs, check) in checks.items():
        missing = [n for n in needs if n not in summaries]
        if missing:
            claims[claim] = None
            evidence[claim] = f"not evaluated: needs {', '.join(missing)} ({setup.not_run})."
            continue
        claims[claim], evidence[claim] = check()
    return claims, evidence


def reproduce(
    out_dir: str | os.PathLike,
    *,
    quick: bool = False,
    solver: str | None = None,
    setup: Setup | None = None,
    progress: bool = True,
    jobs: int | None = None,
) -> Reproduction:
    """Run the paper's experiments and write ``report.md``, ``results.json`` and the figures.

    Parameters
    ----------
    out_dir : path
        Directory to write into (created if missing).
    quick : bool
        Run :meth:`Setup.quick` instead of the full selection.
    solver : str, optional
        QP backend of the MPC runs (default :data:`DEFAULT_SOLVER`).
    setup : Setup, optional
        A custom selection; excludes ``quick`` and ``solver``.
    progress : bool
        Show a progress bar on stderr.
    jobs : int, optional
        Runs at a time (see :func:`run_experiments`); by default one per
        core, at most :data:`MAX_DEFAULT_JOBS`.

    Returns
    -------
    Reproduction
    """
    if setup is not None and (quick or solver is not None):
        raise ConfigError("give either a setup or quick/solver, not both")
    if setup is None:
        chosen = DEFAULT_SOLVER if solver is None else solver
        setup = Setup.quick(chosen) if quick else Setup(solver=chosen)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    load_before = _load_average()
    started = time.perf_counter()
    experiments = setup.experiments()
    jobs = min(os.cpu_count() or 1, MAX_DEFAULT_JOBS) if jobs is None else jobs
    results, unavailable = run_experiments(experiments, progress=progress, jobs=jobs)
    wall_s = time.perf_counter() - started
    summaries = {name: result.summary() for name, result in results.items()}
    saved = savings(experiments, summaries)
    claims, evidence = evaluate_claims(setup, summaries, saved)
    meta = {
        "selection": setup.label,
        "finished_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "runs_wall_s": wall_s,
        "runs": len(results),
        "jobs": jobs,
        "load_average_before": load_before,
        "load_average_after": _load_average(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "qpbtm": _version(),
        "setup": setup.as_dict(),
    }
    reproduction = Reproduction(setup, results, unavailable, summaries, saved, claims, evidence, meta)
    files = write_figures(reproduction, out)
    (out / "results.json").write_text(json.dumps(results_document(reproduction, experiments), indent=2) + "\n")
    (out / "report.md").write_text(render_report(reproduction, [f.name for f in files]))
    return dataclasses.replace(reproduction, files=(out / "report.md", out / "results.json", *files))


def results_document(reproduction: Reproduction, experiments: Sequence[Experiment]) -> dict[str, Any]:
    """The content of ``results.json``: runs, savings, claims, the paper's numbers."""
    by_name = {e.name: e for e in experiments}
    runs = {
        name: {"options": by_name[name].options.as_dict(), "baseline": by_name[name].baseline, "summary": summary}
        for name, summary in reproduction.summaries.items()
    }
    return {
        "meta": reproduction.meta,
        "runs": runs,
        "unavailable": reproduction.unavailable,
        "savings": reproduction.savings,
        "claims": reproduction.claims,
        "evidence": reproduction.evidence,
        "paper": _jsonable(PAPER),
    }


# ---------------------------------------------------------------- the report


def render_report(reproduction: Reproduction, figures: Sequence[str] = ()) -> str:
    """``report.md``: each paper figure beside ours, the computation table, the claims and why."""
    r = _View(reproduction)
    setup, meta = reproduction.setup, reproduction.meta
    load = meta.get("load_average_before"), meta.get("load_average_after")
    lines = [
        f"# Reproduction of Amini, Sun & Kolmanovsky (CDC 2018): {setup.label} run",
        "",
        f"{meta.get('finished_utc', '')}; {meta.get('runs', 0)} closed loops in {meta.get('runs_wall_s', 0.0):.0f} s "
        f"of wall time, {meta.get('jobs', 1)} at a time on {meta.get('cpu_count')} cores (load average "
        f"{_load_text(load[0])} before, {_load_text(load[1])} after); solver `{setup.solver}`, preset `{setup.preset}`, qpbtm "
        f"{meta.get('qpbtm')}, Python {meta.get('python')}.",
        "",
        "*Saving* is the paper's measure: the reduction of the SOC drop over the cycle relative to the rule-based "
        "controller (on/off, set-point 35 °C) from the same initial state. *Battery-energy saving* is the same "
        "reduction of the battery energy ∫UI dt. *Time above 40 °C* counts the control steps with the pack more than "
        f"{1e3 * VIOLATION_TOL_K:g} mK above T_UL. A difference is ours minus the paper's. Paper numbers: "
        f"{PAPER['source']}.",
        "",
        "## Claims",
        "",
    ]
    rows = [[c, CLAIMS[c], _verdict(reproduction.claims[c]), reproduction.evidence[c]] for c in CLAIMS]
    lines += _table(["claim", "statement", "verdict", "evidence"], rows)
    lines += _horizon_section(r)
    lines += _preview_section(r)
    lines += _ioch_section(r)
    lines += _two_layer_section(r)
    lines += _computation_section(r)
    lines += _why_section(r)
    lines += _runs_section(r)
    if figures:
        lines += ["", "## Figures", ""]
        for name in figures:
            lines += [f"![{name}]({name})", ""]
    return "\n".join(lines).rstrip() + "\n"


class _View:
    """Lookups for the report: a run's summary, saving, or how its absence is marked."""

    def __init__(self, reproduction: Reproduction) -> None:
        self.rep = reproduction
        self.setup = reproduction.setup

    def summary(self, name: str) -> dict | None:
        return self.rep.summaries.get(name)

    def saving(self, name: str, kind: str = "soc_drop") -> float | None:
        entry = self.rep.savings.get(name)
        return None if entry is None else entry[kind]

    def absent(self, name: str) -> str:
        reason = self.rep.unavailable.get(name)
        return f"unavailable ({reason})" if reason else self.setup.not_run

    def cell(self, name: str, value: Callable[[dict], str]) -> str:
        summary = self.summary(name)
        return self.absent(name) if summary is None else value(summary)

    def saving_cell(self, name: str, kind: str = "soc_drop") -> str:
        value = self.saving(name, kind)
        return self.absent(name) if value is None else _pct(value)

    def is_paper_cycle(self, cycle: DriveCycle | None, paper_name: str) -> bool:
        return cycle is not None and cycle.name == paper_name


def _horizon_section(r: _View) -> list[str]:
    setup = r.setup
    on_udds = r.is_paper_cycle(setup.cycle, "udds") and setup.t0_C == 35.0
    rule = setup.rule(setup.cycle, setup.t0_C).name
    lines = ["", f"## Fig. 2 and its table: single-layer MPC horizons ({setup.cycle.name}, T0 = {setup.t0_C:g} °C, "
             "exact preview)", ""]
    header = ["controller", "paper saving", "our saving", "difference", "our battery-energy saving",
              "paper time above 40 °C", "our time above 40 °C", "difference", "our T max"]
    paper_rule = PAPER["rule_based_violation_s"] if on_udds else None
    rows = [["rule-based", "baseline", "baseline", "—", "baseline", _opt_s(paper_rule),
             r.cell(rule, lambda s: f"{s['violation_s']:.0f} s"),
             r.cell(rule, lambda s: _diff_s(s["violation_s"], paper_rule)),
             r.cell(rule, lambda s: f"{s['T_max_C']:.2f} °C")]]
    paper_horizons = set(PAPER["single_layer_saving"]) if on_udds else set()
    for horizon in sorted(set(setup.horizons_s) | paper_horizons):
        name = setup.single(horizon).name
        paper_saving = PAPER["single_layer_saving"].get(horizon) if on_udds else None
        paper_viol = PAPER["single_layer_violation_s"].get(horizon) if on_udds else None
        rows.append([
            f"MPC N = {horizon:g}", _opt_pct(paper_saving), r.saving_cell(name),
            _diff_pp(r.saving(name), paper_saving, r.absent(name)), r.saving_cell(name, "battery_energy"),
            _opt_s(paper_viol), r.cell(name, lambda s: f"{s['violation_s']:.0f} s"),
            r.cell(name, lambda s, p=paper_viol: _diff_s(s["violation_s"], p)),
            r.cell(name, lambda s: f"{s['T_max_C']:.2f} °C"),
        ])
    if setup.offline_optimum:
        name = setup.offline(setup.cycle, setup.t0_C).name
        rows.append(["offline optimum (the achievable saving)", "—", r.saving_cell(name), "—",
                     r.saving_cell(name, "battery_energy"), "—", r.cell(name, lambda s: f"{s['violation_s']:.0f} s"),
                     "—", r.cell(name, lambda s: f"{s['T_max_C']:.2f} °C")])
    return lines + _table(header, rows)


def _preview_section(r: _View) -> list[str]:
    setup = r.setup
    on_udds = r.is_paper_cycle(setup.cycle, "udds") and setup.t0_C == 35.0
    lines = ["", f"## Figs. 4-5: exact against traffic-flow preview ({setup.cycle.name}, T0 = {setup.t0_C:g} °C)", ""]
    header = ["controller", "paper saving", "our saving", "difference", "our battery-energy saving",
              "our time above 40 °C", "our T max"]
    entries = [
        (f"single layer N = {setup.n_max_s:g}, exact", setup.single(setup.n_max_s).name, PAPER["exact_saving"]),
        (f"single layer N = {setup.n_max_s:g}, traffic-flow", setup.single(setup.n_max_s, "traffic-flow").name,
         PAPER["traffic_flow_saving"]),
        ("two-layer (no IOCH), traffic-flow", setup.two_layer(setup.cycle, setup.t0_C, False).name,
         PAPER["two_layer_traffic_flow_saving"]),
    ]
    rows = []
    for label, name, paper in entries:
        paper = paper if on_udds and setup.n_max_s == 180.0 else None
        rows.append([label, _opt_pct(paper), r.saving_cell(name), _diff_pp(r.saving(name), paper, r.absent(name)),
                     r.saving_cell(name, "battery_energy"), r.cell(name, lambda s: f"{s['violation_s']:.0f} s"),
                     r.cell(name, lambda s: f"{s['T_max_C']:.2f} °C")])
    return lines + _table(header, rows)


def _ioch_section(r: _View) -> list[str]:
    setup = r.setup
    hot = setup.t0_hot_C
    on, off = setup.two_layer(setup.cycle, hot, True).name, setup.two_layer(setup.cycle, hot, False).name
    paper_here = r.is_paper_cycle(setup.cycle, "udds") and hot == 39.0
    lines = ["", f"## Fig. 6: IOCH on and off (two-layer, traffic-flow, {setup.cycle.name}, T0 = {hot:g} °C)", ""]
    s_on, s_off = r.summary(on), r.summary(off)
    both = s_on is not None and s_off is not None
    marker = r.absent(on if s_on is None else off)

    def reduction(key: str) -> str:
        if not both:
            return marker
        if s_off[key] <= 0:
            return "no violation without IOCH"
        return f"{100 * (s_off[key] - s_on[key]) / s_off[key]:.0f} %"

    cost = None if not both else r.saving(off) - r.saving(on)
    paper_red = PAPER["ioch_violation_reduction"] if paper_here else None
    paper_cost = PAPER["ioch_saving_cost"] if paper_here else None
    rows = [
        ["time above 40 °C without IOCH", "—", r.cell(off, lambda s: f"{s['violation_s']:.0f} s"), "—"],
        ["time above 40 °C with IOCH", "—", r.cell(on, lambda s: f"{s['violation_s']:.0f} s"), "—"],
        ["violation reduction by IOCH (time)", _opt_pct(paper_red, digits=0), reduction("violation_s"),
         marker if not both else _diff_pp(None if s_off["violation_s"] <= 0 else
                                          (s_off["violation_s"] - s_on["violation_s"]) / s_off["violation_s"],
                                          paper_red, "—")],
        ["violation integral without / with IOCH", "—",
         marker if not both else f"{s_off['violation_Ks']:.2f} / {s_on['violation_Ks']:.2f} K·s", "—"],
        ["violation reduction by IOCH (K·s)", "—", reduction("violation_Ks"), "—"],
        ["T max without / with IOCH", "—", marker if not both else f"{s_off['T_max_C']:.2f} / {s_on['T_max_C']:.2f} °C",
         "—"],
        ["saving without IOCH", "—", r.saving_cell(off), "—"],
        ["saving with IOCH", "—", r.saving_cell(on), "—"],
        ["saving given up for IOCH", _opt_pp(paper_cost), marker if cost is None else _pp(cost),
         _diff_pp(cost, paper_cost, marker)],
    ]
    return lines + _table(["quantity", "paper", "ours", "difference"], rows)


def _two_layer_section(r: _View) -> list[str]:
    setup = r.setup
    lines = ["", "## Figs. 7-8: two-layer MPC with IOCH (traffic-flow) against rule-based", ""]
    header = ["cycle", "T0", "paper saving", "our saving", "difference", "our battery-energy saving",
              "offline-optimal saving (limit)", "time above 40 °C, two-layer / rule-based", "two-layer T max"]
    rows = []
    roles = [(setup.cycle, "udds"), (setup.stop_and_go, "nycc")]
    for cycle, paper_name in roles:
        for t0 in (setup.t0_C, setup.t0_hot_C):
            if cycle is None:
                rows.append([paper_name, f"{t0:g} °C", _opt_pct(PAPER["two_layer_saving"][paper_name].get(t0))]
                            + [setup.not_run] * 6)
                continue
            name = setup.two_layer(cycle, t0, True).name
            rule = setup.rule(cycle, t0).name
            paper = PAPER["two_layer_saving"][paper_name].get(t0) if cycle.name == paper_name else None
            limit = setup.offline(cycle, t0).name
            limit_cell = r.saving_cell(limit) if setup.offline_optimum else "not run (offline optimum left out)"
            viol = r.cell(name, lambda s, rule=rule: f"{s['violation_s']:.0f} s / " + r.cell(
                rule, lambda b: f"{b['violation_s']:.0f} s"))
            rows.append([cycle.name, f"{t0:g} °C", _opt_pct(paper), r.saving_cell(name),
                         _diff_pp(r.saving(name), paper, r.absent(name)), r.saving_cell(name, "battery_energy"),
                         limit_cell, viol, r.cell(name, lambda s: f"{s['T_max_C']:.2f} °C")])
    return lines + _table(header, rows)


def _computation_section(r: _View) -> list[str]:
    setup = r.setup
    hot = setup.t0_hot_C
    single = setup.single(setup.n_max_s).name
    runs = (setup.two_layer(setup.cycle, hot, False).name, setup.two_layer(setup.cycle, hot, True).name)
    lines = ["", "## Table I: computation per step (paper: MATLAB, YALMIP + IPOPT on an i7 at 2.6 GHz, seconds; "
             f"ours: this machine, `{setup.solver}`, milliseconds, build + solve)", "",
             f"Our two-layer times are from the runs on {setup.cycle.name} from {hot:g} °C without and with IOCH; "
             f"the single layer is N = {setup.n_max_s:g}, exact preview, from {setup.t0_C:g} °C.", ""]

    def layer_ms(name: str, layer: str, stat: str) -> str:
        summary = r.summary(name)
        if summary is None:
            return r.absent(name)
        stats = summary["solver"].get(layer)
        return "—" if stats is None else f"{stats['time_ms'][stat]:.2f} ms"

    paper_rows = PAPER["table_1_s"]
    keys = list(paper_rows)
    spec = [
        (f"single layer N = {setup.n_max_s:g}: average", keys[0], (single, None), "single-layer", "mean"),
        (f"single layer N = {setup.n_max_s:g}: max", None, (single, None), "single-layer", "max"),
        (keys[1], keys[1], runs, "scheduling", "mean"),
        (keys[2], keys[2], runs, "scheduling", "max"),
        (keys[3], keys[3], runs, "piloting", "mean"),
        (keys[4], keys[4], runs, "piloting", "max"),
    ]
    rows = []
    for label, key, (name_off, name_on), layer, stat in spec:
        if key is None:
            paper = (PAPER["single_layer_max_step_s"], None)
        else:
            paper = paper_rows[key]
        rows.append([label, _opt_sec(paper[0]), layer_ms(name_off, layer, stat),
                     _opt_sec(paper[1]), "n/a" if name_on is None else layer_ms(name_on, layer, stat)])
    lines += _table(["layer", "paper, T_UL = 40 °C (no IOCH)", "ours, no IOCH", "paper, IOCH", "ours, IOCH"], rows)
    lines += ["", f"Single-layer step time against the horizon ({setup.cycle.name}, exact preview):", ""]
    rows = []
    for horizon in setup.horizons_s:
        name = setup.single(horizon).name
        paper = PAPER["single_layer_mean_step_s"].get(horizon)
        summary = r.summary(name)
        stats = None if summary is None else summary["solver"].get("single-layer")
        if stats is None:
            rows.append([f"{horizon:g}", _opt_sec(paper), r.absent(name), r.absent(name), r.absent(name), "—"])
            continue
        t = stats["time_ms"]
        ratio = f"{1e3 * paper / t['mean']:.0f}×" if paper else "—"
        rows.append([f"{horizon:g}", _opt_sec(paper), f"{t['mean']:.2f} ms", f"{t['p95']:.2f} ms",
                     f"{t['max']:.2f} ms", ratio])
    return lines + _table(["N", "paper average", "our mean", "our p95", "our max", "paper / ours"], rows)


def _why_section(r: _View) -> list[str]:
    setup = r.setup
    lines = ["", "## Why our numbers differ from the paper's", ""]
    facts = []
    for cycle in setup.cycles():
        for t0 in (setup.t0_C, setup.t0_hot_C):
            rule = r.summary(setup.rule(cycle, t0).name)
            if rule is None:
                continue
            share = rule["cooling_energy_Wh"] / rule["battery_energy_Wh"]
            text = (f"On {cycle.name} from {t0:g} °C the rule-based controller spends "
                    f"{rule['cooling_energy_Wh']:.1f} Wh of its {rule['battery_energy_Wh']:.0f} Wh of battery energy on cooling ({_pct(share)}): no "
                    "controller can save more battery energy than this, but for the slightly lower I²R loss of a "
                    "warmer pack")
            limit = setup.offline(cycle, t0).name
            if r.saving(limit) is not None:
                text += (f", and the offline optimum, which keeps 40 °C, saves {_pct(r.saving(limit))} of the SOC drop "
                         f"({_pct(r.saving(limit, 'battery_energy'))} of the battery energy)")
            paper_name = "udds" if cycle is setup.cycle else "nycc"
            paper = PAPER["two_layer_saving"][paper_name].get(t0) if cycle.name == paper_name else None
            if paper is not None:
                text += f"; the paper's two-layer saving here is {_pct(paper)}"
            facts.append(text + ".")
    for cycle in setup.cycles():
        name = setup.uncooled(cycle, setup.t0_C).name
        uncooled = r.rep.results.get(name)
        summary = r.summary(name)
        if uncooled is None or summary is None:
            continue
        capacity_W = -uncooled.preset.cooling.q_dot_min_W
        heat = uncooled.signals["heat_W"]
        over_s = float((heat > capacity_W).sum() * uncooled.dt_s)
        facts.append(
            f"Plant calibration: with the cooler off, {cycle.name} from {setup.t0_C:g} °C heats the pack by "
            f"{summary['T_max_C'] - setup.t0_C:.1f} K (to {summary['T_max_C']:.1f} °C; {summary['violation_s']:.0f} s "
            f"above 40 °C). Its I²R heat averages {heat.mean():.0f} W (peak {heat.max():.0f} W) against "
            f"{capacity_W:.0f} W of cooling capacity, which it exceeds for {over_s:.0f} s. Without any cooling the "
            f"battery spends {_pct(r.saving(name, 'battery_energy'))} less energy than with the rule-based "
            f"controller ({_pct(r.saving(name))} of the SOC drop).")
    shortest = r.summary(setup.single(setup.horizons_s[0]).name)
    paper_short = PAPER["single_layer_violation_s"].get(setup.horizons_s[0])
    if shortest is not None:
        text = (f"The single-layer MPC with the shortest horizon, N = {setup.horizons_s[0]:g}, spends "
                f"{shortest['violation_s']:.0f} s above 40 °C (peak {shortest['T_max_C']:.2f} °C)")
        if paper_short is not None and setup.cycle.name == "udds":
            text += f" against the paper's {paper_short:.0f} s"
        facts.append(text + ".")
    two = r.summary(setup.two_layer(setup.cycle, setup.t0_C, True).name)
    single = r.summary(setup.single(setup.n_max_s).name)
    if two is not None and single is not None:
        facts.append(
            f"On {setup.cycle.name} from {setup.t0_C:g} °C the two-layer MPC with IOCH spends "
            f"{two['violation_s']:.0f} s above 40 °C (peak {two['T_max_C']:.2f} °C) where the single layer with N = {setup.n_max_s:g} spends "
            f"{single['violation_s']:.0f} s: as in the paper, its piloting layer has no temperature limit, and the "
            "scheduling layer plans with the traffic-flow preview.")
    rule = r.summary(setup.rule(setup.cycle, setup.t0_C).name)
    if rule is not None:
        text = (f"The rule-based controller on {setup.cycle.name} from {setup.t0_C:g} °C peaks at "
                f"{rule['T_max_C']:.2f} °C and spends {rule['violation_s']:.0f} s above 40 °C")
        if setup.cycle.name == "udds" and setup.t0_C == 35.0:
            text += f" (paper: {PAPER['rule_based_violation_s']:.0f} s)"
        facts.append(text + ".")
    gaps = []
    for horizon in setup.horizons_s:
        ours, paper = r.saving(setup.single(horizon).name), PAPER["single_layer_saving"].get(horizon)
        if ours is not None and paper is not None and setup.cycle.name == "udds" and setup.t0_C == 35.0:
            gaps.append(f"N = {horizon:g}: {_pct(ours)} against {_pct(paper)} ({_pp(ours - paper)})")
    if gaps:
        text = "Single-layer savings, ours against the paper's: " + "; ".join(gaps) + "."
        bound = r.saving(setup.uncooled(setup.cycle, setup.t0_C).name)
        smallest = min(PAPER["single_layer_saving"].values())
        if bound is not None and smallest > bound:
            text += (f" Even the smallest of the paper's savings ({_pct(smallest)}) exceeds what switching the cooler "
                     f"off altogether saves in our plant ({_pct(bound)}), so no controller can reach it here.")
        facts.append(text)
    lines += [f"- {fact}" for fact in facts] if facts else ["- no rule-based run in this selection."]
    return lines


def _runs_section(r: _View) -> list[str]:
    lines = ["", "## Every run", ""]
    header = ["run", "SOC drop", "battery energy", "cooling energy", "T max", "time above 40 °C", "K·s above",
              "solver failures / fallbacks", "wall"]
    rows = []
    for name, s in r.rep.summaries.items():
        failures = sum(v["failures"] for v in s["solver"].values())
        fallbacks = sum(v["fallbacks"] for v in s["solver"].values())
        rows.append([name, f"{100 * s['soc_drop']:.3f} pp", f"{s['battery_energy_Wh']:.1f} Wh",
                     f"{s['cooling_energy_Wh']:.2f} Wh", f"{s['T_max_C']:.2f} °C", f"{s['violation_s']:.0f} s",
                     f"{s['violation_Ks']:.2f}", f"{failures} / {fallbacks}", f"{s['wall_s']:.1f} s"])
    for name, reason in r.rep.unavailable.items():
        rows.append([name] + [f"unavailable ({reason})"] + ["—"] * 7)
    return lines + _table(header, rows)


# ---------------------------------------------------------------- figures


def write_figures(reproduction: Reproduction, out_dir: Path) -> list[Path]:
    """The paper-style PNGs of the runs present; returns the files written."""
    from .forecast import TrafficFlowForecast
    from .plotting import layer_step_times_ms, plot_preview, plot_step_times, plot_trajectories

    setup, results = reproduction.setup, reproduction.results
    written: list[Path] = []

    def save(fig, filename: str) -> None:
        path = out_dir / filename
        fig.savefig(path, dpi=110)
        written.append(path)

    def present(entries: Sequence[tuple[str, str, str | None]]):
        kept = [(results[n], label, results.get(b) if b else None) for n, label, b in entries if n in results]
        return [k[0] for k in kept], [k[1] for k in kept], [k[2] for k in kept]

    rule0 = setup.rule(setup.cycle, setup.t0_C).name
    entries = [(rule0, "rule-based (set-point 35 °C)", None)]
    entries += [(setup.single(h).name, f"single-layer MPC, N = {h:g} s", rule0) for h in setup.horizons_s]
    runs, labels, bases = present(entries)
    if runs:
        save(plot_trajectories(runs, labels, baselines=bases,
                               title=f"Fig. 2: single-layer MPC horizons, {setup.cycle.name}, exact preview, "
                                     f"T0 = {setup.t0_C:g} °C"), "fig2_single_layer_horizons.png")

    vehicle = results[rule0].preset.vehicle if rule0 in results else None
    if vehicle is not None:
        forecast = TrafficFlowForecast.from_cycle(setup.cycle, vehicle)
        duration = int(setup.cycle.duration_s)
        instants = [int(duration * f) for f in (0.1, 0.4, 0.7)]
        save(plot_preview(forecast, instants, int(min(setup.horizon_long_s, duration)),
                          title=f"Fig. 3: traffic-flow preview of {setup.cycle.name}"), "fig3_traffic_flow_preview.png")

    entries = [(rule0, "rule-based", None),
               (setup.single(setup.n_max_s).name, f"single layer N = {setup.n_max_s:g}, exact", rule0),
               (setup.single(setup.n_max_s, "traffic-flow").name, f"single layer N = {setup.n_max_s:g}, traffic-flow",
                rule0),
               (setup.two_layer(setup.cycle, setup.t0_C, False).name, "two-layer, traffic-flow", rule0)]
    runs, labels, bases = present(entries)
    if len(runs) > 1:
        save(plot_trajectories(runs, labels, baselines=bases,
                               title=f"Figs. 4-5: exact against traffic-flow preview, {setup.cycle.name}, "
                                     f"T0 = {setup.t0_C:g} °C"), "fig4_5_exact_vs_traffic_flow.png")

    hot = setup.t0_hot_C
    rule_hot = setup.rule(setup.cycle, hot).name
    entries = [(rule_hot, "rule-based", None),
               (setup.two_layer(setup.cycle, hot, False).name, "two-layer without IOCH", rule_hot),
               (setup.two_layer(setup.cycle, hot, True).name, "two-layer with IOCH", rule_hot)]
    runs, labels, bases = present(entries)
    if len(runs) > 1:
        save(plot_trajectories(runs, labels, baselines=bases,
                               title=f"Fig. 6: IOCH on and off, {setup.cycle.name}, traffic-flow, T0 = {hot:g} °C"),
             "fig6_ioch_on_off.png")

    for number, cycle in zip((7, 8), setup.cycles()):
        entries, colours, styles = [], [], []
        for t0, style in ((setup.t0_C, "-"), (hot, "--")):
            rule = setup.rule(cycle, t0).name
            entries += [(rule, f"rule-based, T0 = {t0:g} °C", None),
                        (setup.two_layer(cycle, t0, True).name, f"two-layer with IOCH, T0 = {t0:g} °C", rule)]
            colours += ["tab:gray", "tab:blue"]
            styles += [style, style]
        kept = [i for i, e in enumerate(entries) if e[0] in results]
        runs, labels, bases = present([entries[i] for i in kept])
        if len(runs) > 1:
            save(plot_trajectories(runs, labels, baselines=bases, colors=[colours[i] for i in kept],
                                   styles=[styles[i] for i in kept],
                                   title=f"Fig. {number}: two-layer MPC against rule-based, {cycle.name}"),
                 f"fig{number}_two_layer_{cycle.name}.png")

    groups: dict[str, Any] = {}
    paper_ms: dict[str, float] = {}
    for horizon in setup.horizons_s:
        name = setup.single(horizon).name
        if name in results:
            label = f"single layer\nN = {horizon:g}"
            groups[label] = layer_step_times_ms(results[name])["single-layer"]
            if horizon in PAPER["single_layer_mean_step_s"]:
                paper_ms[label] = 1e3 * PAPER["single_layer_mean_step_s"][horizon]
    table = PAPER["table_1_s"]
    for ioch, column in ((False, 0), (True, 1)):
        name = setup.two_layer(setup.cycle, hot, ioch).name
        if name not in results:
            continue
        times = layer_step_times_ms(results[name])
        tag = "IOCH" if ioch else "no IOCH"
        for layer, key in (("scheduling", "scheduling (H_l = 180 s, T_l = 5 s): average"),
                           ("piloting", "piloting (H_s = 15 s, T_s = 1 s): average")):
            if layer in times:
                label = f"{layer}\n({tag})"
                groups[label] = times[layer]
                paper_ms[label] = 1e3 * table[key][column]
    if groups:
        save(plot_step_times(groups, paper_mean_ms=paper_ms,
                             title=f"Step times per layer ({setup.solver}, {setup.cycle.name})"),
             "step_times.png")
    return written


# ---------------------------------------------------------------- helpers


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def _pct(x: float) -> str:
    return f"{100.0 * x:.2f} %"


def _pp(x: float) -> str:
    return f"{100.0 * x:+.2f} pp"


def _opt_pct(x: float | None, digits: int = 1) -> str:
    return "—" if x is None else f"{100.0 * x:.{digits}f} %"


def _opt_pp(x: float | None) -> str:
    return "—" if x is None else f"{100.0 * x:.1f} pp"


def _opt_s(x: float | None) -> str:
    return "—" if x is None else f"{x:.0f} s"


def _opt_sec(x: float | None) -> str:
    return "n/a" if x is None else f"{x:g} s"


def _diff_pp(ours: float | None, paper: float | None, absent: str) -> str:
    if ours is None:
        return absent
    return "—" if paper is None else _pp(ours - paper)


def _diff_s(ours: float, paper: float | None) -> str:
    return "—" if paper is None else f"{ours - paper:+.0f} s"


def _verdict(value: bool | None) -> str:
    return "not evaluated" if value is None else ("**holds**" if value else "**does not hold**")


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        if len(row) != len(header):
            raise ConfigError(f"report table row has {len(row)} cells for {len(header)} columns: {row!r}")
        lines.append("| " + " | ".join(str(c).replace("|", "/").replace("\n", " ") for c in row) + " |")
    return lines


def _load_average() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _load_text(load) -> str:
    return "unknown" if not load else " / ".join(f"{v:.2f}" for v in load)


def _version() -> str:
    from . import __version__

    return __version__


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    return value
