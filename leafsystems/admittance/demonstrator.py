"""A simulated hand-held demonstration device and the scripted expert that moves it (dissertation Sec. 3.2, Fig. 3.9).

The device
----------
The peg and its F/T sensor are the station's peg tool on the FANUC arm (``diagrams.station``): the arm's Cartesian
controller is the "hand" — it tracks the twist the expert commands, so the expert's compliance (the admittance law of
:mod:`leafsystems.admittance.expert`) is closed through the station's filtered F/T reading (``ft.wrench_tcp``) exactly
as a person's arm closes it through touch.  What the device *records* is what a real hand-held device records: the F/T
sensor's wrench at the sensor frame (``ft.wrench_sensor``, 1 kHz) and the peg's twist from motion capture
(:class:`MotionCapture`, 960 Hz, with marker noise), assembled into
:class:`leafsystems.admittance.demonstration.Demonstration` objects.

Conventions: those of :mod:`leafsystems.admittance.gmr` — wrench ``[τ; f]`` of the environment on the peg about the
TCP in the tool frame T (+z_T along the peg axis into the hole), twist ``[ω; v]`` of the TCP in T.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from leafsystems.admittance.expert import (BORE, CHAMFER, OperatorStyle, demonstrator_twist, force_pivot,
                                          insertion_phase, lowest_rim_direction, tilt_vector)

__all__ = ["ScriptedDemonstrator", "MotionCapture"]


class ScriptedDemonstrator(LeafSystem):
    """The compliant, phase-aware expert moving the demonstration device (module docstring).

    Input ports:
        wrench_tcp (6,): [τ; f] of the environment on the peg about the TCP in T (N·m, N) — the station's
            ``ft.wrench_tcp``.
        X_WTcp (abstract RigidTransform): the TCP pose in the world (what the person sees; privileged).
    Discrete state (updated every ``period`` s): twist command (6,) [ω; v] in T; tremor (6,); phase (1,).
    Output ports:
        twist_command (6,): the command [ω; v] (rad/s, m/s) in T, for the station's ``fanuc.twist_command``.
        phase (1,): :data:`CHAMFER` (0) or :data:`BORE` (1).

    A non-finite wrench holds the last command (the hand stops changing what it does).
    """

    def __init__(self, style: OperatorStyle, X_WH: RigidTransform, R_WT_upright: RotationMatrix, *,
                 peg_radius: float, bore_radius: float, chamfer: float, tip_chamfer: float = 0.0,
                 period: float = 1e-3, seed: int = 0):
        super().__init__()
        if not period > 0:
            raise ValueError(f"period must be > 0, got {period}")
        self._style, self._period = style, period
        self._X_HW = X_WH.inverse()
        self._R_HT_up = X_WH.rotation().inverse() @ R_WT_upright
        self._r, self._R, self._c, self._w = float(peg_radius), float(bore_radius), float(chamfer), float(tip_chamfer)
        self._rng = np.random.default_rng(seed)
        self._decay = np.exp(-period / style.tremor_time_constant) if style.tremor_time_constant > 0 else 0.0
        std = np.array([style.tremor_angular] * 3 + [style.tremor_linear] * 3)
        self._kick = std * np.sqrt(1.0 - self._decay ** 2)
        self._wrench = self.DeclareVectorInputPort("wrench_tcp", 6)
        self._pose = self.DeclareAbstractInputPort("X_WTcp", AbstractValue.Make(RigidTransform()))
        self._cmd = self.DeclareDiscreteState(6)
        self._tremor = self.DeclareDiscreteState(6)
        self._phase = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("twist_command", self._cmd)
        self.DeclareStateOutputPort("phase", self._phase)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, discrete_state):
        w = self._wrench.Eval(context)
        if not np.all(np.isfinite(w)):
            return
        X_HT = self._X_HW @ self._pose.Eval(context)
        theta = tilt_vector(X_HT.rotation(), self._R_HT_up)
        s = self._style
        if s.phase_from == "depth":
            phase = BORE if X_HT.translation()[2] <= -s.bore_depth else CHAMFER
        else:
            phase = insertion_phase(X_HT, self._r, self._R, self._c, self._w)
        if s.pivot == "high_rim":
            pivot = -self._r * lowest_rim_direction(X_HT.rotation())
        elif s.pivot == "force":
            pivot = force_pivot(w, self._r, s.pivot_sign)
        else:
            pivot = None
        tremor = self._decay * context.get_discrete_state(self._tremor).get_value() \
            + self._kick * self._rng.standard_normal(6)
        discrete_state.set_value(self._tremor, tremor)
        discrete_state.set_value(self._phase, [phase])
        discrete_state.set_value(self._cmd, demonstrator_twist(self._style, phase, w, theta, tremor, pivot))


class MotionCapture(LeafSystem):
    """Motion capture of the peg: the TCP twist in T and the TCP pose in the hole frame, sampled at ``rate``.

    Input ports:
        state (n_x,): the plant's state.
    Discrete state (updated every 1/rate s): twist (6,) [ω; v] of the TCP in T (rad/s, m/s), with white noise of
        std ``noise_std`` = (rad/s, m/s); pose (5,) [p_HTcp (3) in H (m); tilt θ_x, θ_y in T (rad)] (noise-free,
        for scoring).
    Output ports:
        twist (6,), pose (5,).
    """

    def __init__(self, plant, tcp_frame, X_WH: RigidTransform, R_WT_upright: RotationMatrix, *, rate: float = 960.0,
                 noise_std: tuple[float, float] = (0.0, 0.0), seed: int = 0):
        super().__init__()
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self._plant, self._ctx, self._tcp = plant, plant.CreateDefaultContext(), tcp_frame
        self._X_HW = X_WH.inverse()
        self._R_HT_up = X_WH.rotation().inverse() @ R_WT_upright
        self._std = np.array([noise_std[0]] * 3 + [noise_std[1]] * 3, float)
        self._rng = np.random.default_rng(seed)
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._twist = self.DeclareDiscreteState(6)
        self._pose_H = self.DeclareDiscreteState(5)
        self.DeclareStateOutputPort("twist", self._twist)
        self.DeclareStateOutputPort("pose", self._pose_H)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate, 0.0, self._update)

    def _update(self, context, discrete_state):
        self._plant.SetPositionsAndVelocities(self._ctx, self._state.Eval(context))
        X_WT = self._tcp.CalcPoseInWorld(self._ctx)
        V_W = self._tcp.CalcSpatialVelocityInWorld(self._ctx)
        R_TW = X_WT.rotation().inverse()
        V_T = np.concatenate([R_TW @ V_W.rotational(), R_TW @ V_W.translational()])
        discrete_state.set_value(self._twist, V_T + self._std * self._rng.standard_normal(6))
        X_HT = self._X_HW @ X_WT
        theta = tilt_vector(X_HT.rotation(), self._R_HT_up)
        discrete_state.set_value(self._pose_H, np.concatenate([X_HT.translation(), theta[:2]]))


