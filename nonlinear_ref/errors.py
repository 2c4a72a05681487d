"""Exception hierarchy shared by :mod:`nonlinear_ref` and :mod:`qpbtm`.

The classes live here, in the lower package, so that both packages raise the
same types; :mod:`qpbtm` re-exports them.  Every error a user can trigger with
bad input is also a :class:`ValueError`, so ``except ValueError`` keeps working.
"""

from __future__ import annotations


class QpbtmError(Exception):
    """Base class of every error raised on purpose by qpbtm."""


class ParameterError(QpbtmError, ValueError):
    """A model parameter (battery, vehicle, cooling, limits) is invalid."""


class CycleError(QpbtmError, ValueError):
    """A drive cycle is malformed (NaN, negative speed, bad time axis...)."""


class ConfigError(QpbtmError, ValueError):
    """A controller, simulation or sweep configuration is invalid."""


class PowerLimitError(QpbtmError, ValueError):
    """The requested battery power exceeds what the pack can deliver."""


class SolverNotFound(QpbtmError, LookupError):
    """The requested QP solver backend is not installed or unknown."""


class SolverError(QpbtmError, RuntimeError):
    """A solver failed in a way that cannot be handled by a fallback."""
