"""Sparse QPs of fixed pattern and the solver backends that solve them."""

from .backends import QPBackend, QPResult, available_solvers, make_backend
from .problem import SparsePattern, SparseQP

__all__ = ["QPBackend", "QPResult", "SparsePattern", "SparseQP", "available_solvers", "make_backend"]
