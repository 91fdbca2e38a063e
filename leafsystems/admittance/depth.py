"""The insertion depth the learned admittance's gates may see: the TCP's depth below the hole's (taught) top face,
from the robot's own TCP pose — for Ch. 3's fixtured hole its taught pose X_WH is known to the robot."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

__all__ = ["insertion_depth_below", "InsertionDepth"]


def insertion_depth_below(X_WH: RigidTransform, p_WT) -> float:
    """−z of the TCP position ``p_WT`` (3,) in the hole frame H (origin on the top face, z out of the hole), m."""
    return float(-(X_WH.inverse().multiply(np.asarray(p_WT, float)))[2])


class InsertionDepth(LeafSystem):
    """Input: X_WTcp (abstract RigidTransform), the measured TCP pose.  State/output: depth (1,) m, sampled every
    ``period`` s (a sampled sensor: the output depends on the state only).  A non-finite pose holds the last value."""

    def __init__(self, X_WH: RigidTransform, period: float):
        super().__init__()
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self._X_WH = RigidTransform(X_WH)
        self._pose = self.DeclareAbstractInputPort("X_WTcp", AbstractValue.Make(RigidTransform()))
        self._depth = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("depth", self._depth)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)

    def _update(self, context, discrete_state):
        p = self._pose.Eval(context).translation()
        if np.all(np.isfinite(p)):
            discrete_state.set_value(self._depth, [insertion_depth_below(self._X_WH, p)])
