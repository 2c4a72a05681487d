"""What every QP backend returns, and the small helpers the backends share."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Bounds at or beyond this magnitude are absent (OSQP's convention).
INFINITY = 1e20


@dataclass(frozen=True)
class QPResult:
    """What a backend returns for one solve.

    ``ok`` is True only for a solution the backend reports as solved to its
    tolerance with finite values.
    """

    x: np.ndarray | None
    y: np.ndarray | None
    status: str
    ok: bool
    iterations: int
    setup_ms: float
    solve_ms: float


def finite_result(x, y, status: str, solved: bool, iterations: int, setup_ms: float, solve_ms: float) -> QPResult:
    """A :class:`QPResult` that is ``ok`` only if ``solved`` and ``x`` is finite."""
    ok = solved and x is not None and bool(np.isfinite(x).all())
    return QPResult(x, y, status, ok, int(iterations), setup_ms, solve_ms)


def shown(options: Mapping[str, Any]) -> str:
    """Solver options as they appear in an error message."""
    return "{" + ", ".join(f"{k!r}: {v!r}" for k, v in options.items()) + "}"


def first_line(exc: Exception) -> str:
    """An exception's type and the first line of its message."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"
