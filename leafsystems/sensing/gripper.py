"""Width command of the parallel-jaw gripper → desired state of its two finger joints (implicit PD in the plant)."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

__all__ = ["GripperCommand", "MAX_WIDTH"]

MAX_WIDTH = 0.11  # m, both fingers at their 0.055 m travel


class GripperCommand(LeafSystem):
    """Input port: width_command (1,) jaw opening in m (optional; unconnected = open).
    Output port: desired_state (4,) [q_left, q_right, v_left, v_right] for the finger joints.

    Drake's SAP aborts (an index assertion in ``SapContactProblem::get_constraint``) when a PD-controlled actuator's
    desired-state port is left unconnected, so the plant's port is always fed from here.
    """

    def __init__(self):
        super().__init__()
        self._width = self.DeclareVectorInputPort("width_command", 1)
        self.DeclareVectorOutputPort("desired_state", 4, self._calc)

    def _calc(self, context, output):
        w = self._width.Eval(context)[0] if self._width.HasValue(context) else MAX_WIDTH
        if not np.isfinite(w):
            w = MAX_WIDTH
        half = float(np.clip(w, 0.0, MAX_WIDTH)) / 2
        output.SetFromVector([half, half, 0.0, 0.0])
