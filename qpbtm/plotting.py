"""Figures of closed-loop runs: temperature, SOC and cooling over time.

The figures are :class:`matplotlib.figure.Figure` objects built without
pyplot, so they render headless (on the Agg canvas) and leave no global
figure state behind; save one with ``fig.savefig("run.png")``, or leave it
as a notebook cell's value to see it (it renders itself as PNG). The allowed ranges of Eq. (11), ``[T_LL, T_UL]`` and
``[SOC_min, SOC_max]``, are shaded.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from nonlinear_ref.errors import ConfigError

if TYPE_CHECKING:
    from .simulate import SimulationResult

_BAND_COLOR = "tab:green"


class RunFigure(Figure):
    """A Figure that shows itself as a PNG in IPython and Jupyter, with or without pyplot."""

    def _repr_png_(self) -> bytes:
        buffer = io.BytesIO()
        self.savefig(buffer, format="png", dpi=100)
        return buffer.getvalue()


def plot_run(result: SimulationResult, *, title: str | None = None) -> Figure:
    """Temperature, SOC, Q_dot and P_temp of one run over time.

    Parameters
    ----------
    result : SimulationResult
        The run to draw.
    title : str, optional
        Figure title; by default the controller, cycle and initial state.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if title is None:
        title = (
            f"{result.controller} on {result.cycle} ({result.preset.name}, "
            f"T0 = {result.temp_C[0]:.1f} °C, SOC0 = {result.soc[0]:.2f})"
        )
    return plot_runs([result], [result.controller], title=title)


def plot_runs(
    results: Sequence[SimulationResult],
    labels: Sequence[str] | None = None,
    *,
    title: str | None = None,
) -> Figure:
    """Several runs overlaid, one colour per run, in three stacked panels.

    Top: pack temperature (°C) with the allowed range shaded; middle: SOC
    (%) with its allowed range shaded; bottom: the heat flow Q_dot (solid)
    and the cooler's electrical power P_temp = a_c Q_dot of Eq. (8)
    (dashed), both in kW. Interval signals are drawn as steps.

    Parameters
    ----------
    results : sequence of SimulationResult
        The runs; the limits drawn are those of the first run's preset.
    labels : sequence of str, optional
        One legend label per run; the controller names by default.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ConfigError
        If there is no run, or the number of labels differs from the number of runs.
    """
    runs = list(results)
    if not runs:
        raise ConfigError("plot_runs needs at least one simulation result, got none")
    names = [r.controller for r in runs] if labels is None else [str(label) for label in labels]
    if len(names) != len(runs):
        raise ConfigError(f"plot_runs got {len(runs)} results but {len(names)} labels; give one label per result")
    limits = runs[0].preset.limits

    fig = RunFigure(figsize=(9.0, 7.5), layout="constrained")
    ax_temp, ax_soc, ax_cool = fig.subplots(3, 1, sharex=True)
    colors = [f"C{i % 10}" for i in range(len(runs))]

    for run, name, color in zip(runs, names, colors):
        ax_temp.plot(run.time_s, run.temp_C, color=color, label=name)
        ax_soc.plot(run.time_s, 100.0 * run.soc, color=color, label=name)
        q_kW = np.append(run.q_dot_W, run.q_dot_W[-1]) / 1e3
        p_kW = np.append(run.p_temp_W, run.p_temp_W[-1]) / 1e3
        single = len(runs) == 1
        ax_cool.plot(run.time_s, q_kW, color=color, drawstyle="steps-post",
                     label=r"$\dot Q$ (heat flow into the pack)" if single else name)
        ax_cool.plot(run.time_s, p_kW, color="tab:red" if single else color, linestyle="--",
                     drawstyle="steps-post", label=r"$P_{temp}$ (cooler power)" if single else None)

    temps = np.concatenate([r.temp_C for r in runs])
    socs = 100.0 * np.concatenate([r.soc for r in runs])
    _shade(ax_temp, limits.T_min_C, limits.T_max_C, temps, reach=5.0, label="allowed range")
    _shade(ax_soc, 100.0 * limits.soc_min, 100.0 * limits.soc_max, socs, reach=10.0, label="allowed range")

    ax_temp.set_ylabel("temperature (°C)")
    ax_soc.set_ylabel("SOC (%)")
    ax_cool.set_ylabel("power (kW)")
    ax_cool.set_xlabel("time (s)")
    ax_cool.axhline(0.0, color="0.6", linewidth=0.6)
    ax_temp.legend(loc="best", fontsize="small")
    ax_soc.legend(loc="best", fontsize="small")
    if len(runs) == 1:
        ax_cool.legend(loc="best", fontsize="small")
    else:
        key = [
            Line2D([], [], color="0.3", label=r"$\dot Q$ (heat flow into the pack)"),
            Line2D([], [], color="0.3", linestyle="--", label=r"$P_{temp}$ (cooler power)"),
        ]
        ax_cool.legend(handles=key, loc="best", fontsize="small")
    for ax in (ax_temp, ax_soc, ax_cool):
        ax.grid(True, alpha=0.3)
    ax_cool.set_xlim(0.0, max(float(r.time_s[-1]) for r in runs))
    if title:
        fig.suptitle(title)
    return fig


def _shade(ax, low: float, high: float, data: np.ndarray, *, reach: float, label: str) -> None:
    """Shade the allowed band and frame the view on the data and the limits within ``reach`` of it."""
    lo, hi = float(np.min(data)), float(np.max(data))
    for limit in (low, high):
        if lo - reach <= limit <= hi + reach:
            lo, hi = min(lo, limit), max(hi, limit)
    margin = max(0.08 * (hi - lo), 0.5)
    ax.axhspan(low, high, color=_BAND_COLOR, alpha=0.12, label=label)
    for limit in (low, high):
        ax.axhline(limit, color=_BAND_COLOR, linestyle=":", linewidth=1.0)
    ax.set_ylim(lo - margin, hi + margin)
