"""The F/T misalignment estimator of Ch. 2 as a Drake LeafSystem: a thin wrapper of
:mod:`leafsystems.alignment.contact_model`."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from leafsystems.alignment.contact_model import PegHole, misalignment_from_tcp_wrench, press_azimuth_error

__all__ = ["FtMisalignmentEstimator", "ESTIMATE_LAYOUT"]

#: Index of each entry of the ``estimate`` output.
ESTIMATE_LAYOUT = {"alpha": 0, "p_TH": slice(1, 4), "valid": 4, "psi": 5, "samples": 6, "press_error": 7}


class FtMisalignmentEstimator(LeafSystem):
    """Estimates the peg–hole misalignment from the wrench averaged while the arm holds the press (Sec. 2.3).

    Every ``period`` s, while ``hold`` > 0.5, the TCP wrench is pushed into a ring buffer of the last
    ``n = round(window / period)`` samples; once the buffer is full, each update estimates from its mean
    (:func:`leafsystems.alignment.contact_model.misalignment_from_tcp_wrench`).  When ``hold`` drops the buffer is
    emptied and the estimate is held; when a new hold starts, ``valid`` drops to 0 until the buffer is full again.
    A window whose mean is not a three-point contact for the model (or has no lateral force to give the azimuth)
    keeps the last α̂, p_TH, ψ and sets ``valid`` = 0.  Non-finite wrench samples are skipped (not buffered).
    ``method`` and ``rim_elevation`` select the model (``contact_model.estimate_tilt_flagged``); ``min_lateral_force``
    (N) is the smallest lateral force that defines the azimuth; a window whose moment is more than
    ``max_press_error`` (rad) off y^P (``contact_model.press_azimuth_error``: the press is not aimed along the hole's
    lean plane) is invalid too, and that angle is output so a sequencer can re-aim the press.

    The model assumes fully mobilised friction, which a static press does not give and a slow tilt sweep during the
    window does (measured: ``docs/notes/alignment.md``); keep the window short (10–20 ms) during such a sweep.

    Inputs
    ------
    wrench_tcp : (6,)
        Wrench applied to the tool by the environment, about the TCP (O_P, the end-face centre), expressed in the TCP
        frame T (z_T out of the peg), Drake SpatialForce order [τx τy τz fx fy fz], N·m and N.
    hold : (1,)
        > 0.5 while the arm holds the press (force control), else ≤ 0.5.

    State (discrete)
    ----------------
    buffer : (6 n,)
        Ring buffer of wrench samples.
    counters : (2,)
        [next write index, number of samples buffered].
    estimate : (8,)
        The output.

    Outputs
    -------
    estimate : (8,)
        [α̂ (rad), p_TH (3, m: the hole centre O_H in T), valid (0/1), ψ (rad: azimuth of x^P — the lateral force
        direction — in T), samples (number averaged), press_error (rad: atan2(M_x, M_y) of the last full window,
        updated even when invalid)]; see ``ESTIMATE_LAYOUT``.  α̂ and p_TH are NaN before the first
        valid window.  The hole axis in T is ``contact_model.hole_pose_in_tcp(α̂, ψ, g)[0][:, 2]``.  Both are in the
        TCP frame *at the measurement*: compose with the station's ``fanuc.X_WTcp`` sampled in the same window to
        get the hole in the world.
    """

    def __init__(self, g: PegHole, mu: float, period: float = 1e-3, window: float = 0.1, method: str = "exact",
                 min_lateral_force: float = 0.5, rim_elevation=None, max_press_error: float = np.radians(5.0)):
        super().__init__()
        # validates g, mu, method and rim_elevation with the model's own messages (a zero wrench is merely invalid)
        misalignment_from_tcp_wrench(np.zeros(6), g, mu, method, min_lateral_force, rim_elevation, max_press_error)
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be a positive time in s, got {period!r}")
        if not (np.isfinite(window) and window >= period):
            raise ValueError(f"window must be at least one period ({period} s), got {window!r}")
        self._g, self._mu, self._method, self._rim_elevation = g, float(mu), method, rim_elevation
        self._min_lateral_force, self._max_press_error = float(min_lateral_force), float(max_press_error)
        self._n = int(round(window / period))
        self._wrench = self.DeclareVectorInputPort("wrench_tcp", 6)
        self._hold = self.DeclareVectorInputPort("hold", 1)
        self._buffer = self.DeclareDiscreteState(6 * self._n)
        self._counters = self.DeclareDiscreteState(2)
        initial = np.full(8, np.nan)
        initial[4:7] = [0.0, 0.0, 0.0]
        self._estimate = self.DeclareDiscreteState(BasicVector(initial))
        self.DeclareStateOutputPort("estimate", self._estimate)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    @property
    def window_samples(self) -> int:
        """Samples averaged per estimate."""
        return self._n

    def _update(self, context, discrete_state):
        idx, count = context.get_discrete_state(self._counters).get_value().astype(int)
        estimate = context.get_discrete_state(self._estimate).get_value().copy()
        if self._hold.Eval(context)[0] <= 0.5:
            discrete_state.get_mutable_vector(self._counters).SetFromVector([0.0, 0.0])
            return
        w = np.asarray(self._wrench.Eval(context), dtype=float)
        if count == 0:
            estimate[4] = 0.0  # a new hold: the held estimate is stale until the window is full
        if not np.all(np.isfinite(w)):
            estimate[6] = count
            discrete_state.get_mutable_vector(self._estimate).SetFromVector(estimate)
            return
        buffer = context.get_discrete_state(self._buffer).get_value().copy().reshape(self._n, 6)
        buffer[idx] = w
        idx, count = (idx + 1) % self._n, min(count + 1, self._n)
        estimate[6] = count
        if count == self._n:
            mean = buffer.mean(axis=0)
            alpha, psi, p_TH, valid = misalignment_from_tcp_wrench(
                mean, self._g, self._mu, self._method, self._min_lateral_force, self._rim_elevation,
                self._max_press_error)
            estimate[7] = press_azimuth_error(mean)
            if valid:
                estimate[:6] = [alpha, *p_TH, 1.0, psi]
            else:
                estimate[4] = 0.0
        discrete_state.get_mutable_vector(self._buffer).SetFromVector(buffer.ravel())
        discrete_state.get_mutable_vector(self._counters).SetFromVector([idx, count])
        discrete_state.get_mutable_vector(self._estimate).SetFromVector(estimate)
