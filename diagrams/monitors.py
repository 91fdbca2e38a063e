"""Evaluation-side systems of the cells: they read the simulator's truth (contact results), which no skill sees."""

from pydrake.systems.framework import LeafSystem

__all__ = ["PenetrationMonitor"]


class PenetrationMonitor(LeafSystem):
    """The deepest point-contact penetration seen so far.

    Input: contact_results (abstract ``ContactResults`` of ``plant``).  State/output: max_depth (1,) m, updated every
    ``period`` s.
    """

    def __init__(self, plant, period: float):
        super().__init__()
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self._cr = self.DeclareAbstractInputPort("contact_results", plant.get_contact_results_output_port().Allocate())
        self._max = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("max_depth", self._max)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, discrete_state):
        cr = self._cr.Eval(context)
        depth = context.get_discrete_state(self._max).get_value()[0]
        for i in range(cr.num_point_pair_contacts()):
            depth = max(depth, cr.point_pair_contact_info(i).point_pair().depth)
        discrete_state.set_value(self._max, [depth])
