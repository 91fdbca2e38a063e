"""A force-controlled press through the station's Cartesian interface: approach above the hole, descend into the
bore under velocity control, press on its floor with a commanded force in force mode, hold, retract."""

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

__all__ = ["PressConfig", "PressSequencer", "PHASES"]


@dataclass
class PressConfig:
    approach_height: float = 0.005  # m above the hole's top face
    descend_speed: float = 0.01  # m/s
    contact_threshold: float = 2.0  # N: switch from velocity descent to force control
    press_force: float = 10.0  # N along the peg axis (tool z), exerted on the environment
    press_compliance: float = 2e-4  # m/s per N on the tool z axis
    hold_time: float = 1.0  # s at the commanded force
    retract_height: float = 0.06  # m above the top face
    retract_speed: float = 0.05  # m/s
    gain: float = 4.0  # 1/s, pose servo of the approach and retract
    max_speed: float = 0.1  # m/s


APPROACH, DESCEND, PRESS, RETRACT, DONE = range(5)



PHASES = ("approach", "descend", "press", "retract", "done")



class PressSequencer(LeafSystem):
    """Approach → descend → press (force mode) → hold → retract, as a periodic discrete state machine.

    Inputs: X_WTcp (abstract RigidTransform), wrench_tcp (6,) [τ; f] of the environment on the tool, in TCP.
    State: [phase, phase start time] (2,); the twist (6,); the last finite force of wrench_tcp (3,), which stands in
    for a non-finite reading (an F/T dropout).
    Outputs: twist_command (6,), wrench_command (6,), compliance (6,) in the TCP frame; phase (1,).
    """

    def __init__(self, config: PressConfig, p_WHole, X_WTcp_home, period: float):
        super().__init__()
        self._cfg = config
        self._p_above = np.asarray(p_WHole, float) + [0, 0, config.approach_height]
        self._p_retract = np.asarray(p_WHole, float) + [0, 0, config.retract_height]
        self._R_WT = X_WTcp_home.rotation()
        self._pose = self.DeclareAbstractInputPort("X_WTcp", _abstract_pose())
        self._wrench = self.DeclareVectorInputPort("wrench_tcp", 6)
        self._s = self.DeclareDiscreteState(np.array([APPROACH, 0.0]))  # phase, phase start time
        self.DeclareVectorOutputPort("twist_command", 6, self._calc_twist, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("wrench_command", 6, self._calc_wrench, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("compliance", 6, self._calc_compliance, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetFromVector(self._state(c)[:1]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self._tw = self.DeclareDiscreteState(6)
        self._f_last = self.DeclareDiscreteState(3)  # the last finite force (an F/T dropout's NaN reading is held)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _state(self, context):
        return context.get_discrete_state(self._s).get_value()

    def _servo(self, X_WT, p_goal) -> np.ndarray:
        """Twist in the TCP frame toward p_goal at the home orientation (proportional, speed-limited)."""
        v_W = self._cfg.gain * (p_goal - X_WT.translation())
        n = np.linalg.norm(v_W)
        if n > self._cfg.max_speed:
            v_W *= self._cfg.max_speed / n
        R_TW = X_WT.rotation().inverse()
        aa = (self._R_WT @ R_TW).ToAngleAxis()  # rotation from the current to the home orientation, in W
        w_W = self._cfg.gain * aa.angle() * aa.axis()
        return np.concatenate([R_TW @ w_W, R_TW @ v_W])

    def _update(self, context, discrete_state):
        phase, t0 = self._state(context)
        t = context.get_time()
        X_WT = self._pose.Eval(context)
        f_env = self._wrench.Eval(context)[3:]
        if np.all(np.isfinite(f_env)):
            discrete_state.set_value(self._f_last, f_env)
        else:  # zero-order hold of the last finite reading
            f_env = context.get_discrete_state(self._f_last).get_value()
        twist = np.zeros(6)
        new_phase = phase
        if phase == APPROACH:
            twist = self._servo(X_WT, self._p_above)
            if np.linalg.norm(X_WT.translation() - self._p_above) < 5e-6:  # inside the 15 µm clearance
                new_phase = DESCEND
        elif phase == DESCEND:
            twist[5] = self._cfg.descend_speed  # tool z points down, into the hole
            if -f_env[2] > self._cfg.contact_threshold:
                new_phase = PRESS
        elif phase == PRESS:
            if t - t0 > self._cfg.hold_time + 1.0:  # 1 s to settle, then the hold
                new_phase = RETRACT
        elif phase == RETRACT:
            twist[5] = -self._cfg.retract_speed
            if X_WT.translation()[2] > self._p_retract[2]:
                new_phase = DONE
        discrete_state.set_value(self._tw, twist)
        discrete_state.set_value(self._s, [new_phase, t if new_phase != phase else t0])

    def _calc_twist(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._tw).get_value())

    def _calc_wrench(self, context, output):
        w = np.zeros(6)
        if self._state(context)[0] == PRESS:
            w[5] = self._cfg.press_force
        output.SetFromVector(w)

    def _calc_compliance(self, context, output):
        c = np.zeros(6)
        if self._state(context)[0] == PRESS:
            c[5] = self._cfg.press_compliance
        output.SetFromVector(c)



def _abstract_pose():
    return AbstractValue.Make(RigidTransform())
