"""A six-axis force/torque sensor read from the reaction wrench of the weld between sensor and tool.

Sign convention (the dissertation's Fig. 2.3): the reading is the wrench **applied to the tool by the environment**,
after tool-gravity compensation.  Drake's ``MultibodyPlant.get_reaction_forces_output_port()`` reports, for a weld
joint, ``F_CJc_Jc``: the spatial force the *parent* (sensor) applies on the *child* body C (tool) at the joint's child
frame Jc, expressed in Jc.  Quasi-statically the tool is in equilibrium, F_joint + F_gravity + F_env = 0, so

    F_env = −F_joint − F_gravity.

Without compensation the reading is −F_joint = F_env + F_gravity (the tool's weight shows as a force along g).  The
measurement frame M is Jc (the sensor's tool-side face, z along the tool axis).  Under acceleration the tool's inertial
wrench appears in the reading too, as on a real sensor.

Wrenches are 6-vectors in Drake's ``SpatialForce`` order ``[τx, τy, τz, fx, fy, fz]`` (N·m, N).
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from leafsystems.sensing.wrench import gravity_wrench, lowpass_gain, wrench_sensor_to_tcp

__all__ = ["FtSensorConfig", "FtSensor"]


@dataclass
class FtSensorConfig:
    """ATI Mini45-like defaults: 1 kHz, first-order low-pass τ = 5 ms, resolution-level noise (std), no bias."""

    period: float = 1e-3
    filter_time_constant: float = 5e-3  # s; 0 disables the low-pass
    noise_force_std: float = 0.0  # N (Mini45 resolution ≈ 1/16 N)
    noise_torque_std: float = 0.0  # N·m (≈ 1/752 N·m)
    bias: list[float] = field(default_factory=lambda: [0.0] * 6)  # [τ; f] added to the reading
    gravity_compensation: bool = True
    seed: int = 0


class FtSensor(LeafSystem):
    """Simulated F/T sensor at a weld joint (see the module docstring for the sign convention).

    Input ports:
        reaction_forces: (abstract) the plant's reaction forces, list of SpatialForce per joint.
        state: (n_x,) the plant's state (for the tool's orientation and, with a gripper, its finger positions).
    Discrete state: the filtered wrench at Mo in M, (6,).
    Output ports:
        wrench_sensor: (6,) [τ; f] at the measurement frame origin Mo, expressed in M (N·m, N).
        wrench_tcp: (6,) the same at the TCP, expressed in the TCP frame (Eq. 3.1).
        X_MTcp: (abstract RigidTransform) pose of the TCP in the measurement frame.
        healthy: (1,) 1.0 while readings are finite; on a non-finite reading the last value is held and this is 0.
    """

    def __init__(self, plant, weld_joint, tcp_frame, config: FtSensorConfig = FtSensorConfig(), tool_bodies=None):
        """``tool_bodies``: every body the sensor carries (default: the weld's child alone), for gravity
        compensation."""
        super().__init__()
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._weld_index = int(weld_joint.index())
        self._frame_M = weld_joint.frame_on_child()
        self._X_MTcp = tcp_frame.CalcPose(self._plant_context, self._frame_M)  # X_MTcp, fixed: both on the tool body
        self._tool_bodies = [b.index() for b in (tool_bodies or [weld_joint.child_body()])]
        self._config = config
        self._a = lowpass_gain(config.period, config.filter_time_constant)
        self._rng = np.random.default_rng(config.seed)
        self._noise_std = np.array([config.noise_torque_std] * 3 + [config.noise_force_std] * 3)
        self._bias = np.asarray(config.bias, float)
        if self._bias.shape != (6,):
            raise ValueError(f"config.bias must have 6 entries [τ; f], got {self._bias.shape}")

        self._reaction = self.DeclareAbstractInputPort(
            "reaction_forces", plant.get_reaction_forces_output_port().Allocate())
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._w = self.DeclareDiscreteState(6)
        self._health = self.DeclareDiscreteState(1)
        self.DeclareStateOutputPort("wrench_sensor", self._w)
        self.DeclareVectorOutputPort("wrench_tcp", 6, self._calc_wrench_tcp,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareAbstractOutputPort("X_MTcp", lambda: AbstractValue.Make(RigidTransform()),
                                       self._calc_X_MTcp, prerequisites_of_calc={self.nothing_ticket()})
        self.DeclareStateOutputPort("healthy", self._health)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

    @property
    def X_MTcp(self) -> RigidTransform:
        """Pose of the TCP in the measurement frame (the sensor-to-TCP transform of Eq. 3.1)."""
        return self._X_MTcp

    def measure(self, context) -> np.ndarray:
        """The unfiltered, noise-free reading [τ; f] at Mo in M for the plant inputs in ``context``."""
        F_joint = self._reaction.Eval(context)[self._weld_index].get_coeffs()
        w = -np.asarray(F_joint, float)
        if self._config.gravity_compensation:
            self._plant.SetPositionsAndVelocities(self._plant_context, self._state.Eval(context))
            M = self._plant.CalcSpatialInertia(self._plant_context, self._frame_M, self._tool_bodies)
            R_WM = self._frame_M.CalcPoseInWorld(self._plant_context).rotation()
            w = w - gravity_wrench(M.get_mass(), M.get_com(), R_WM)
        return w

    def _initialize(self, context, discrete_state):
        discrete_state.set_value(self._w, np.zeros(6))
        discrete_state.set_value(self._health, [1.0])

    def _update(self, context, discrete_state):
        w_prev = context.get_discrete_state(self._w).get_value()
        w = self.measure(context) + self._bias
        if np.any(self._noise_std > 0):
            w = w + self._rng.normal(0.0, 1.0, 6) * self._noise_std
        if not np.all(np.isfinite(w)):
            discrete_state.set_value(self._health, [0.0])
            return
        discrete_state.set_value(self._w, w_prev + self._a * (w - w_prev))
        discrete_state.set_value(self._health, [1.0])

    def _calc_wrench_tcp(self, context, output: BasicVector):
        w_M = context.get_discrete_state(self._w).get_value()
        output.SetFromVector(wrench_sensor_to_tcp(w_M, self._X_MTcp))

    def _calc_X_MTcp(self, context, output):
        output.set_value(self._X_MTcp)
