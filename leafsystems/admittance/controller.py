"""The learned admittance of Sec. 3.3–3.4 as a Drake LeafSystem: TCP wrench in, TCP twist command out.

The math is in :mod:`leafsystems.admittance.gmr` (regression, feed rule) and :mod:`leafsystems.admittance.stability`
(certificate); this is the thin sampled wrapper.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from leafsystems.admittance.gmr import FeedRule, GmrModel, embedding, gating_violations
from leafsystems.admittance.stability import LyapunovReport, lyapunov_check

__all__ = ["GmrAdmittanceController"]


class GmrAdmittanceController(LeafSystem):
    """Sampled GMR admittance: ``ẋ_c = E ŷ(w̄) + e_vz φ(f̄_z)`` with ω_z = 0 (:mod:`leafsystems.admittance.gmr`).

    Input ports:
        wrench_tcp (6,): the contact wrench applied to the peg by the environment, about the TCP, expressed in the
            tool frame T (+z_T along the peg axis, into the hole), Drake ``SpatialForce`` order
            [τx, τy, τz, fx, fy, fz] (N·m, N) — the sign of :mod:`leafsystems.sensing.ft_sensor`.
        features (k,): declared only for a model with k gate features (:attr:`GmrModel.feature_names` order and
            units, e.g. the insertion depth in m); read unfiltered at each update, the gates see ``[w̄; s]``.
    Discrete state (updated every ``period`` s from t = 0):
        filtered wrench w̄ (6,) [τ; f]: first-order low-pass ``w̄ ← w̄ + α (w − w̄)``, α = T/(τ + T) (τ = 0: none);
        twist command (6,) [ωx, ωy, ωz, vx, vy, vz] (rad/s, m/s) in T, from w̄ after the update;
        health (1,): 1.0, or 0.0 after an update whose input was not finite or whose features port is unconnected.
    Output ports:
        twist_command (6,): the command state, Drake ``SpatialVelocity`` order [ω; v] of the TCP in T. Zero before
            the first update.
        healthy (1,): the health state.

    A non-finite input (wrench or features) leaves w̄ and the command as they were (the servo keeps its last command)
    and sets healthy to 0 for that period; the next finite reading resumes filtering from the held w̄.  A model with
    gate features whose ``features`` port has no value (unconnected, not fixed) commands the zero twist (no feed
    either) and sets healthy to 0 at every update; w̄ keeps filtering the wrench.

    Parameters
    ----------
    model : GmrModel with 6 inputs ([τ; f]), optionally followed by k gate features, and 4 outputs
        ([v_x, v_y, ω_x, ω_y]) — or 6 outputs ([ω; v]) with ``feed=None``.
    K_P, K_I, K_d : gains and environment damping for :func:`leafsystems.admittance.stability.lyapunov_check`.
    period : T (s), 1 kHz by default.  filter_time_constant : τ (s).  feed : the Sec. 3.4 axial feed (None: v_z = 0
        unless the model commands it).
    inertia, servo_stiffness, delay_steps, sensor_filter_time_constant : passed on to the check (SDP search;
        sampled-data check of this loop).  Behind the station's ``ft.wrench_tcp`` (a sampled, already low-passed
        reading) the loop is ``delay_steps=2, sensor_filter_time_constant=`` the sensor's τ; then this controller's
        own ``filter_time_constant`` can be 0.
    allow_unverified : build even if the check fails.  Otherwise a model that is not certified raises ``ValueError``
        naming every failing condition with its margin — for a model with gate features also one whose feature
        columns or preloads do not vanish (:func:`leafsystems.admittance.gmr.gating_violations`), which the check
        does not cover: built with ``allow_unverified``, such a controller has ``report`` None.
    """

    def __init__(self, model: GmrModel, K_P, K_I, K_d, *, period: float = 1e-3, filter_time_constant: float = 5e-3,
                 feed: FeedRule | None = FeedRule(), inertia=None, servo_stiffness=None, delay_steps: int = 1,
                 sensor_filter_time_constant: float = 0.0, allow_unverified: bool = False):
        super().__init__()
        if not isinstance(model, GmrModel):
            raise ValueError(f"model must be a GmrModel, got {type(model).__name__}")
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        if not filter_time_constant >= 0:
            raise ValueError(f"filter_time_constant must be ≥ 0, got {filter_time_constant}")
        uncovered = gating_violations(model)
        if uncovered:
            if not allow_unverified:
                raise ValueError("GmrAdmittanceController: the certificate does not cover this gated model; failing: "
                                 + "; ".join(uncovered) + " (pass allow_unverified=True to run it anyway)")
            self._report = None
        else:
            self._report = lyapunov_check(model, K_P, K_I, K_d, feed=feed, inertia=inertia,
                                          servo_stiffness=servo_stiffness, period=period,
                                          filter_time_constant=filter_time_constant, delay_steps=delay_steps,
                                          sensor_filter_time_constant=sensor_filter_time_constant)
            if not self._report.stable and not allow_unverified:
                raise ValueError("GmrAdmittanceController: the model is not certified stable for these gains; "
                                 "failing: " + "; ".join(self._report.failing())
                                 + " (pass allow_unverified=True to run it anyway)")
        self._model, self._feed = model, feed
        self._E = embedding(model.output_dim)
        self._alpha = period / (filter_time_constant + period)
        self._wrench = self.DeclareVectorInputPort("wrench_tcp", 6)
        self._features = (self.DeclareVectorInputPort("features", model.n_features) if model.n_features else None)
        self._w_filt = self.DeclareDiscreteState(6)
        self._cmd = self.DeclareDiscreteState(6)
        self._health = self.DeclareDiscreteState(np.ones(1))
        self.DeclareStateOutputPort("twist_command", self._cmd)
        self.DeclareStateOutputPort("healthy", self._health)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    @property
    def report(self) -> LyapunovReport | None:
        """The stability report the controller was built with (None: a gated model the check does not cover, built
        with ``allow_unverified``)."""
        return self._report

    def twist(self, w_filtered: np.ndarray, features=None) -> np.ndarray:
        """The command (6,) [ω; v] for a filtered wrench (6,) [τ; f] and, for a model with k gate features, the
        features (k,) — the map the update applies."""
        w_filtered = np.asarray(w_filtered, dtype=float)
        k = self._model.n_features
        if k:
            if features is None:
                raise ValueError(f"the model's gates need the features {self._model.feature_names}")
            u = np.concatenate([w_filtered, np.asarray(features, dtype=float).reshape(k)])
        elif features is not None and np.size(features):
            raise ValueError("the model has no gate features")
        else:
            u = w_filtered
        twist = self._E @ self._model.predict(u)
        if self._feed is not None:
            twist[5] = self._feed(w_filtered[5])
        return twist

    def _update(self, context, discrete_state):
        w = self._wrench.Eval(context)
        s = None
        if self._features is not None:
            if not self._features.HasValue(context):  # the gates cannot be evaluated: stop, report
                w_bar = context.get_discrete_state(self._w_filt).get_value()
                if np.all(np.isfinite(w)):
                    discrete_state.set_value(self._w_filt, w_bar + self._alpha * (w - w_bar))
                discrete_state.set_value(self._cmd, np.zeros(6))
                discrete_state.set_value(self._health, [0.0])
                return
            s = self._features.Eval(context)
        if not np.all(np.isfinite(w)) or (s is not None and not np.all(np.isfinite(s))):
            discrete_state.set_value(self._health, [0.0])
            return
        w_bar = context.get_discrete_state(self._w_filt).get_value()
        w_bar = w_bar + self._alpha * (w - w_bar)
        discrete_state.set_value(self._w_filt, w_bar)
        discrete_state.set_value(self._cmd, self.twist(w_bar, s))
        discrete_state.set_value(self._health, [1.0])
