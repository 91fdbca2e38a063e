"""The hand-over of the assembly (Ch. 2 → Ch. 3): the alignment sequencer's station commands until its ``feed``
phase, then the learned admittance's twist."""

import numpy as np
from pydrake.systems.framework import LeafSystem

from leafsystems.alignment.sequencer import FEED

__all__ = ["SkillHandover"]


class SkillHandover(LeafSystem):
    """Passes the alignment sequencer's commands to the arm until its ``feed`` phase, then the GMR's twist.

    Input ports:
        phase (1,): the sequencer's phase index (:data:`leafsystems.alignment.sequencer.PHASES`).
        sequencer_twist, sequencer_wrench, sequencer_compliance (6,): the sequencer's station commands (twist [ω; v]
            in T, rad/s and m/s; wrench the tool exerts [τ; f] in T, N·m and N; force-mode compliance per axis).
        gmr_twist (6,): the learned admittance's twist command [ω; v] in T.
    Discrete state (updated every ``period`` s): handed_over (1,): 0, then 1 (latched) from the first update at which
        the phase is ``feed``; a ``failed`` phase before that never hands over.  t_handover (1,) s (NaN before).
    Output ports:
        twist_command, wrench_command, compliance (6,): to the station's ``fanuc.*`` inputs — the sequencer's before
            the hand-over; afterwards the GMR twist with zero wrench and zero compliance (pure twist command, as the
            learned controller was certified for).
        handed_over (1,): the state.
    """

    def __init__(self, period: float):
        super().__init__()
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._seq = {k: self.DeclareVectorInputPort(f"sequencer_{k}", 6) for k in ("twist", "wrench", "compliance")}
        self._gmr = self.DeclareVectorInputPort("gmr_twist", 6)
        self._state = self.DeclareDiscreteState(np.array([0.0, np.nan]))
        for name, key in (("twist_command", "twist"), ("wrench_command", "wrench"), ("compliance", "compliance")):
            self.DeclareVectorOutputPort(name, 6, lambda c, o, key=key: o.SetFromVector(self._select(c, key)))
        self.DeclareVectorOutputPort("handed_over", 1, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).get_value()[:1]), prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _select(self, context, key: str) -> np.ndarray:
        if context.get_discrete_state(self._state).get_value()[0] > 0.5:
            return self._gmr.Eval(context) if key == "twist" else np.zeros(6)
        return self._seq[key].Eval(context)

    def _update(self, context, discrete_state):
        handed, t_h = context.get_discrete_state(self._state).get_value()
        if handed < 0.5 and int(self._phase.Eval(context)[0]) == FEED:
            discrete_state.set_value(self._state, [1.0, context.get_time()])
