"""Previews of the traction power that the MPC layers plan with.

A forecast answers one question: at control step ``k`` (time ``k`` s), what
is the mean traction power over each of the next ``n_steps`` blocks of
``dt_s`` seconds? Past the end of the cycle the vehicle stands still and
draws only its auxiliary load.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from nonlinear_ref.errors import ConfigError
from nonlinear_ref.params import VehicleParams
from nonlinear_ref.vehicle import traction_power_W

from .cycles import DriveCycle


@runtime_checkable
class Forecast(Protocol):
    """Anything that gives a traction power preview."""

    def preview_W(self, k: int, n_steps: int, dt_s: float) -> np.ndarray:
        """Mean traction power in W over each of ``n_steps`` blocks of ``dt_s`` from time ``k``."""


def block_means(p_trac_W: np.ndarray, start: int, n_steps: int, dt_s: float, standstill_W: float) -> np.ndarray:
    """Means of a 1 Hz power series over consecutive blocks, padded past its end."""
    block = _block_length(dt_s)
    need = start + n_steps * block
    series = p_trac_W[start:need]
    if series.size < n_steps * block:
        series = np.concatenate([series, np.full(n_steps * block - series.size, standstill_W)])
    return series.reshape(n_steps, block).mean(axis=1)


def _block_length(dt_s: float) -> int:
    block = round(dt_s)
    if block < 1 or not math.isclose(block, dt_s, abs_tol=1e-9):
        raise ConfigError(f"a preview step must be a whole number of seconds, got dt_s = {dt_s!r}")
    return block


class ExactForecast:
    """The true future traction power: perfect preview (paper Sec. III).

    Parameters
    ----------
    p_trac_W : array_like
        Demanded traction power of each 1 s interval of the cycle.
    standstill_W : float
        Power drawn after the cycle ends (the auxiliary load).
    """

    name = "exact"

    def __init__(self, p_trac_W, standstill_W: float = 0.0) -> None:
        self.p_trac_W = np.asarray(p_trac_W, dtype=float)
        self.standstill_W = float(standstill_W)

    @classmethod
    def from_cycle(cls, cycle: DriveCycle, vehicle: VehicleParams) -> ExactForecast:
        """Exact preview of a cycle driven by a vehicle."""
        return cls(traction_power_W(vehicle, cycle.speed_mps), vehicle.aux_power_W)

    def preview_W(self, k: int, n_steps: int, dt_s: float) -> np.ndarray:
        """Block means of the true demand."""
        return block_means(self.p_trac_W, k, n_steps, dt_s, self.standstill_W)


def make_forecast(name: str, cycle: DriveCycle, vehicle: VehicleParams, **options) -> Forecast:
    """Build a forecast by name for a cycle: ``"exact"`` or ``"traffic-flow"``."""
    factories = {"exact": ExactForecast.from_cycle}
    try:
        factory = factories[name]
    except KeyError:
        raise ConfigError(f"unknown forecast {name!r}; available: {', '.join(factories)}") from None
    return factory(cycle, vehicle, **options)
