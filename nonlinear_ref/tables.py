"""Look-up tables in (SOC, temperature) with clamped bilinear interpolation.

The battery model needs U_oc(SOC, T) and R(SOC, T) (paper, Eq. 2) and the QP
layers linearize with their partial derivatives, so :class:`SocTempTable`
returns the value and both derivatives from one vectorized evaluation.
Outside the grid the table is clamped: the value is held at the edge and the
derivative along the clamped axis is zero.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from functools import cached_property
from importlib import resources

import numpy as np

from .errors import ParameterError


@dataclass(frozen=True, eq=False)
class SocTempTable:
    """A table ``values[i, j]`` at ``soc[i]`` and ``temp_C[j]``.

    Parameters
    ----------
    soc : array_like
        Strictly increasing SOC breakpoints (fraction, 0..1).
    temp_C : array_like
        Strictly increasing temperature breakpoints in degrees Celsius.
    values : array_like
        Table values, shape ``(len(soc), len(temp_C))``.
    unit : str
        Unit of the values (for messages and plots).
    """

    soc: np.ndarray
    temp_C: np.ndarray
    values: np.ndarray
    unit: str = ""

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("soc", "temp_C", "values"):
            try:
                arrays[name] = np.asarray(getattr(self, name), dtype=float)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"table {name} must be numbers, got {getattr(self, name)!r}") from exc
        soc, temp, vals = arrays["soc"], arrays["temp_C"], arrays["values"]
        for name, axis in (("soc", soc), ("temp_C", temp)):
            if axis.ndim != 1 or axis.size < 2:
                raise ParameterError(
                    f"table axis {name} needs at least 2 breakpoints in one dimension, got shape {axis.shape}"
                )
            if not np.all(np.diff(axis) > 0):
                raise ParameterError(f"table axis {name} must be strictly increasing, got {axis.tolist()}")
        if soc[0] < 0 or soc[-1] > 1:
            raise ParameterError(f"table axis soc must lie in [0, 1], got {soc[0]}..{soc[-1]}")
        if vals.shape != (soc.size, temp.size):
            raise ParameterError(
                f"table values have shape {vals.shape}, expected {(soc.size, temp.size)} (soc x temp_C)"
            )
        if not np.all(np.isfinite(vals)):
            raise ParameterError("table values must be finite")
        object.__setattr__(self, "soc", soc)
        object.__setattr__(self, "temp_C", temp)
        object.__setattr__(self, "values", vals)

    def scaled(self, factor: float, unit: str | None = None) -> SocTempTable:
        """Return the same table with every value multiplied by ``factor``."""
        return SocTempTable(self.soc, self.temp_C, self.values * factor, self.unit if unit is None else unit)

    @cached_property
    def _lists(self):
        return self.soc.tolist(), self.temp_C.tolist(), self.values.tolist()

    def scalar(self, soc: float, temp_C: float) -> float:
        """Interpolated value at one point, in plain Python (fast for the plant's inner loop)."""
        s_axis, t_axis, v = self._lists
        s = min(max(soc, s_axis[0]), s_axis[-1])
        t = min(max(temp_C, t_axis[0]), t_axis[-1])
        i = min(bisect_right(s_axis, s) - 1, len(s_axis) - 2)
        j = min(bisect_right(t_axis, t) - 1, len(t_axis) - 2)
        ws = (s - s_axis[i]) / (s_axis[i + 1] - s_axis[i])
        wt = (t - t_axis[j]) / (t_axis[j + 1] - t_axis[j])
        row0, row1 = v[i], v[i + 1]
        lo = row0[j] + wt * (row0[j + 1] - row0[j])
        hi = row1[j] + wt * (row1[j + 1] - row1[j])
        return lo + ws * (hi - lo)

    def __call__(self, soc, temp_C):
        """Interpolated value at ``(soc, temp_C)`` (broadcasting)."""
        return self.evaluate(soc, temp_C)[0]

    def evaluate(self, soc, temp_C):
        """Value and partial derivatives at ``(soc, temp_C)``.

        Returns
        -------
        value, d_dsoc, d_dT : ndarray or float
            The value, its derivative in SOC (per unit SOC) and in temperature
            (per kelvin). Where an axis is clamped its derivative is zero. On
            a breakpoint the derivative of the cell to the right is returned.
        """
        s, t = np.broadcast_arrays(np.asarray(soc, dtype=float), np.asarray(temp_C, dtype=float))
        i, ws, ds_in = _locate(self.soc, s)
        j, wt, dt_in = _locate(self.temp_C, t)
        v = self.values
        v00 = v[i, j]
        v01 = v[i, j + 1]
        v10 = v[i + 1, j]
        v11 = v[i + 1, j + 1]
        lo = v00 + wt * (v01 - v00)
        hi = v10 + wt * (v11 - v10)
        value = lo + ws * (hi - lo)
        h_s = self.soc[i + 1] - self.soc[i]
        h_t = self.temp_C[j + 1] - self.temp_C[j]
        d_soc = np.where(ds_in, (hi - lo) / h_s, 0.0)
        left = v10 - v00
        right = v11 - v01
        d_t = np.where(dt_in, ((v01 - v00) + ws * (right - left)) / h_t, 0.0)
        if value.ndim == 0:
            return float(value), float(d_soc), float(d_t)
        return value, d_soc, d_t


def _locate(axis: np.ndarray, x: np.ndarray):
    """Cell index, weight in the cell, and whether ``x`` lies inside the axis."""
    inside = (x >= axis[0]) & (x <= axis[-1])
    xc = np.clip(x, axis[0], axis[-1])
    idx = np.clip(np.searchsorted(axis, xc, side="right") - 1, 0, axis.size - 2)
    w = (xc - axis[idx]) / (axis[idx + 1] - axis[idx])
    return idx, w, inside


def load_table(filename: str, unit: str, scale: float = 1.0) -> SocTempTable:
    """Load a table shipped in ``nonlinear_ref/data``.

    The CSV has ``#`` comment lines, a header ``soc,T<temp>C...`` whose column
    names carry the temperature, and one row per SOC breakpoint.
    """
    text = resources.files("nonlinear_ref").joinpath("data").joinpath(filename).read_text()
    rows = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    header = rows[0].split(",")
    temps = [float(name[1:].split("C")[0]) for name in header[1:]]
    data = np.array([[float(x) for x in row.split(",")] for row in rows[1:]])
    return SocTempTable(data[:, 0], np.array(temps), data[:, 1:] * scale, unit)
