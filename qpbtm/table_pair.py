"""U_oc and R looked up together, for the layers' linearizations.

A layer evaluates both tables of the battery (paper, Eq. 2) at the same
``(SOC, T)`` points every step. :class:`TablePair` does both in one set of
array operations: one search per axis on the union of the two tables'
breakpoints gives each table's cell, one gather brings every per-cell
coefficient, and the arithmetic is that of
:meth:`nonlinear_ref.tables.SocTempTable.evaluate`, so the numbers are the
same to the last bit.
"""

from __future__ import annotations

import numpy as np

from nonlinear_ref.tables import SocTempTable

#: Rows of the per-cell coefficients: the value at the low corner, the slopes and the twist
#: per unit weight, the low breakpoints and the inverse steps.
_BASE, _ALONG_SOC, _ALONG_T, _TWIST, _SOC_LO, _INV_S, _T_LO, _INV_T = range(8)


def _cell_of(axis: np.ndarray, union: np.ndarray) -> np.ndarray:
    """Per union interval (``searchsorted(union, x, "right")``), the cell of ``axis`` that holds ``x``.

    The number of interior breakpoints of ``axis`` at or below ``x``, which is
    the cell :meth:`SocTempTable.evaluate` finds for ``x`` clamped to ``axis``.
    """
    below = np.concatenate([[-np.inf], union])
    return np.searchsorted(axis[1:-1], below, side="right")


class TablePair:
    """Two tables in (SOC, T) evaluated at the same points.

    Parameters
    ----------
    first, second : SocTempTable
        The tables (the pack's U_oc and R); their breakpoints may differ.
    """

    def __init__(self, first: SocTempTable, second: SocTempTable) -> None:
        tables = (first, second)
        union_s = np.unique(np.concatenate([t.soc for t in tables]))
        union_t = np.unique(np.concatenate([t.temp_C for t in tables]))
        self._union_s, self._union_t = union_s, union_t
        self._n_t = union_t.size + 1
        coefficients, cells, offset = [], [], 0
        for t in tables:
            v = t.values
            v00, v01, v10, v11 = v[:-1, :-1], v[:-1, 1:], v[1:, :-1], v[1:, 1:]
            along_soc, along_t = v10 - v00, v01 - v00
            n_s, n_t = v00.shape
            rows = np.empty((8, n_s, n_t))
            rows[_BASE], rows[_ALONG_SOC], rows[_ALONG_T] = v00, along_soc, along_t
            rows[_TWIST] = v11 - v10 - along_t
            rows[_SOC_LO], rows[_INV_S] = t.soc[:-1, None], (1.0 / np.diff(t.soc))[:, None]
            rows[_T_LO], rows[_INV_T] = t.temp_C[None, :-1], (1.0 / np.diff(t.temp_C))[None, :]
            coefficients.append(rows.reshape(8, -1))
            i, j = _cell_of(t.soc, union_s), _cell_of(t.temp_C, union_t)
            cells.append((offset + i[:, None] * n_t + j[None, :]).ravel())
            offset += n_s * n_t
        self._coefficients = np.concatenate(coefficients, axis=1)
        self._cells = np.stack(cells)
        self._soc_lo = np.array([[t.soc[0]] for t in tables])
        self._soc_hi = np.array([[t.soc[-1]] for t in tables])
        self._temp_lo = np.array([[t.temp_C[0]] for t in tables])
        self._temp_hi = np.array([[t.temp_C[-1]] for t in tables])

    def evaluate(self, soc: np.ndarray, temp_C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Values and derivatives in SOC and T at 1-D points, each of shape ``(2, n)`` (row 0: ``first``).

        As :meth:`SocTempTable.evaluate`: clamped outside the grid, with a
        zero derivative along a clamped axis.
        """
        sc = np.minimum(np.maximum(soc, self._soc_lo), self._soc_hi)
        tc = np.minimum(np.maximum(temp_C, self._temp_lo), self._temp_hi)
        union = np.searchsorted(self._union_s, soc, side="right") * self._n_t
        union += np.searchsorted(self._union_t, temp_C, side="right")
        base, c_s, c_t, c_st, s_lo, inv_s, t_lo, inv_t = self._coefficients[:, self._cells[:, union]]
        ws = (sc - s_lo) * inv_s
        wt = (tc - t_lo) * inv_t
        slope_t = c_t + ws * c_st
        value = base + ws * c_s + wt * slope_t
        d_soc = (sc == soc) * (c_s + wt * c_st) * inv_s
        d_t = (tc == temp_C) * slope_t * inv_t
        return value, d_soc, d_t
