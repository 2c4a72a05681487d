"""Sparse QPs with a fixed sparsity pattern.

Every MPC layer solves, at each step, a QP of the same shape

    minimize    1/2 x' P x + q' x
    subject to  l <= A x <= u

whose numbers change but whose pattern does not. :class:`SparsePattern`
fixes the pattern once and maps values given in the order the layer builds
them ("slots") onto the CSC data arrays, so an update is one fancy-indexing
copy and a backend can keep its factorization structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


class SparsePattern:
    """A CSC pattern assembled from blocks of (row, col) slots.

    Call :meth:`add` for each block of entries, then :meth:`freeze`. Later,
    :meth:`csc_data` turns a vector of slot values (in the order added) into
    the CSC ``data`` array.
    """

    def __init__(self, shape: tuple[int, int]) -> None:
        self.shape = shape
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self._slices: dict[str, slice] = {}
        self._count = 0
        self.matrix: sp.csc_matrix | None = None
        self._order: np.ndarray | None = None

    def add(self, name: str, rows, cols) -> slice:
        """Reserve slots for entries at ``(rows[i], cols[i])``; returns their slot slice."""
        rows = np.atleast_1d(np.asarray(rows, dtype=np.int64))
        cols = np.atleast_1d(np.asarray(cols, dtype=np.int64))
        rows, cols = np.broadcast_arrays(rows, cols)
        block = slice(self._count, self._count + rows.size)
        self._rows.append(rows.ravel())
        self._cols.append(cols.ravel())
        self._slices[name] = block
        self._count += rows.size
        return block

    def slot(self, name: str) -> slice:
        """Slot slice of a named block."""
        return self._slices[name]

    @property
    def n_slots(self) -> int:
        """Number of entries reserved."""
        return self._count

    def freeze(self) -> sp.csc_matrix:
        """Build the CSC structure; duplicate positions are an error."""
        rows = np.concatenate(self._rows)
        cols = np.concatenate(self._cols)
        keys = rows * self.shape[1] + cols
        if np.unique(keys).size != keys.size:
            raise ValueError("a sparsity pattern has two slots at the same position")
        ids = np.arange(1, rows.size + 1, dtype=float)
        matrix = sp.csc_matrix((ids, (rows, cols)), shape=self.shape)
        matrix.sort_indices()
        self._order = matrix.data.astype(np.int64) - 1
        self.matrix = matrix
        return matrix

    def csc_data(self, slot_values: np.ndarray) -> np.ndarray:
        """CSC data for values given per slot."""
        return slot_values[self._order]

    def positions(self, name: str) -> np.ndarray:
        """Indices into the CSC ``data`` array of a named block's entries, in slot order."""
        if self._order is None:
            raise ValueError("positions need a frozen pattern: call freeze() first")
        where = np.empty(self._count, dtype=np.int64)
        where[self._order] = np.arange(self._count)
        return where[self._slices[name]]


@dataclass
class SparseQP:
    """QP data in OSQP's form; ``P`` holds the upper triangle."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray

    @property
    def n_variables(self) -> int:
        """Number of decision variables."""
        return self.q.size

    @property
    def n_constraints(self) -> int:
        """Number of constraint rows."""
        return self.l.size

    def full_P(self) -> sp.csc_matrix:
        """The symmetric P (both triangles)."""
        upper = self.P
        return (upper + sp.triu(upper, k=1).T).tocsc()
