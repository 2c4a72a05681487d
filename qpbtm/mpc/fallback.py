"""What a controller applies when its QP gives no usable plan.

The chain, each link recorded in the step's :class:`~qpbtm.SolveRecord`:

1. ``retry``: the backend's patient re-solve (done inside the layer);
2. ``shifted-plan``: the next input of the last good plan, while it lasts;
3. ``rule-based``: the on/off thermostat's action, which is always defined.

The thermostat sees the temperature at every step, used or not, so that its
switch state is current when it is needed.
"""

from __future__ import annotations

import numpy as np

from nonlinear_ref.params import Preset

from ..controllers import RuleBased
from .layer import Plan


class FallbackChain:
    """Keeps the last good input sequence and a thermostat in step with the plant."""

    def __init__(self, preset: Preset) -> None:
        self.thermostat = RuleBased()
        self.thermostat.reset(preset, 1.0)
        self._inputs_W = np.zeros(0)
        self._next = 0

    def choose(self, plan: Plan | None, record: dict, temp_C: float) -> tuple[float, dict]:
        """The input to apply, and the record completed with the fallback taken."""
        thermostat_W = self.thermostat.action(temp_C)
        if plan is not None:
            self._inputs_W, self._next = plan.q_dot_W, 1
            return float(plan.q_dot_W[0]), record
        record = {**record, "failed": True}
        if self._next < self._inputs_W.size:
            q_dot = float(self._inputs_W[self._next])
            self._next += 1
            return q_dot, {**record, "fallback": "shifted-plan"}
        return thermostat_W, {**record, "fallback": "rule-based"}
