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

__all__ = ["FtSensorConfig", "FtSensor", "mini45"]


@dataclass
class FtSensorConfig:
    """ATI Mini45-like sensor: 1 kHz, first-order low-pass τ = 5 ms; white noise, a bias and a tare.

    The bias is ``bias`` plus, per axis, a uniform draw in ±``bias_range`` = [N·m, N] from the sensor's ``seed`` (an
    offset not zeroed since the last tool change).  With ``tare_samples`` > 0 the sensor is tared at initialisation,
    as before every real insertion: it averages that many noisy readings of the initial (resting, contact-free) state
    and removes their mean from every later reading (the trials start at rest in free space).  :func:`mini45` gives the datasheet resolution as noise.
    """

    period: float = 1e-3
    filter_time_constant: float = 5e-3  # s; 0 disables the low-pass
    noise_force_std: float = 0.0  # N (Mini45 SI-290-10 resolution 1/16 N)
    noise_torque_std: float = 0.0  # N·m (1/752 N·m)
    bias: list[float] = field(default_factory=lambda: [0.0] * 6)  # [τ; f] added to the reading
    bias_range: list[float] = field(default_factory=lambda: [0.0, 0.0])  # N·m, N: uniform per-axis bias half-width
    tare_samples: int = 0  # readings averaged at rest for the tare (0: no tare)
    gravity_compensation: bool = True
    seed: int = 0


def mini45(**overrides) -> FtSensorConfig:
    """The ATI Mini45 (SI-290-10 calibration) as used in the dissertation: resolution-level noise (1/16 N, 1/752 N·m
    std), a bias of up to ±2 N, ±0.02 N·m per axis, and a tare over 50 readings at rest."""
    return FtSensorConfig(**{**dict(noise_force_std=1.0 / 16.0, noise_torque_std=1.0 / 752.0,
                                    bias_range=[0.02, 2.0], tare_samples=50), **overrides})


class FtSensor(LeafSystem):
    """Simulated F/T sensor at a weld joint (see the module docstring for the sign convention).

    Input ports:
        reaction_forces: (abstract) the plant's reaction forces, list of SpatialForce per joint.
        state: (n_x,) the plant's state (for the tool's orientation and, with a gripper, its finger positions).
    Discrete state: the filtered wrench at Mo in M, (6,); health (1,); the tare offset (6,).
    Output ports:
        wrench_sensor: (6,) [τ; f] at the measurement frame origin Mo, expressed in M (N·m, N).
        wrench_tcp: (6,) the same at the TCP, expressed in the TCP frame (Eq. 3.1).
        X_MTcp: (abstract RigidTransform) pose of the TCP in the measurement frame.
        healthy: (1,) 1.0 while readings are finite; on a non-finite reading the last value is held and this is 0.
        wrench_measured: (6,) the unfiltered, noise-free, bias-free wrench at Mo in M (the simulator's truth, for
            evaluations such as the sensor's rated range; no skill reads it).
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
        bias_range = np.asarray(config.bias_range, float)
        if bias_range.shape != (2,) or np.any(bias_range < 0) or not np.all(np.isfinite(bias_range)):
            raise ValueError(f"config.bias_range must be 2 finite numbers >= 0 [N·m, N], got {config.bias_range}")
        if not (isinstance(config.tare_samples, (int, np.integer)) and config.tare_samples >= 0):
            raise ValueError(f"config.tare_samples must be an integer >= 0, got {config.tare_samples!r}")
        if np.any(bias_range > 0):
            self._bias = self._bias + self._rng.uniform(-1.0, 1.0, 6) * np.repeat(bias_range, 3)

        self._reaction = self.DeclareAbstractInputPort(
            "reaction_forces", plant.get_reaction_forces_output_port().Allocate())
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._w = self.DeclareDiscreteState(6)
        self._health = self.DeclareDiscreteState(1)
        self._tare = self.DeclareDiscreteState(6)  # the offset removed from every reading
        self.DeclareStateOutputPort("wrench_sensor", self._w)
        self.DeclareVectorOutputPort("wrench_tcp", 6, self._calc_wrench_tcp,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareAbstractOutputPort("X_MTcp", lambda: AbstractValue.Make(RigidTransform()),
                                       self._calc_X_MTcp, prerequisites_of_calc={self.nothing_ticket()})
        self.DeclareStateOutputPort("healthy", self._health)
        self.DeclareVectorOutputPort("wrench_measured", 6, lambda c, o: o.SetFromVector(self.measure(c)))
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

    def _raw(self, context) -> np.ndarray:
        """One reading as the sensor's electronics give it: the measured wrench, the bias and the noise."""
        w = self.measure(context) + self._bias
        if np.any(self._noise_std > 0):
            w = w + self._rng.normal(0.0, 1.0, 6) * self._noise_std
        return w

    def _initialize(self, context, discrete_state):
        # The tare is taken at rest in free space before the trial starts, where the tool-weight-compensated reading
        # is the bias plus noise.  (At initialisation the discrete plant's reaction-force output has not yet been
        # through a step, so it cannot be read here.)
        n = self._config.tare_samples
        tare = self._bias + (self._rng.normal(0.0, 1.0, (n, 6)) * self._noise_std).mean(axis=0) if n > 0 \
            else np.zeros(6)
        discrete_state.set_value(self._tare, tare)
        discrete_state.set_value(self._w, np.zeros(6))
        discrete_state.set_value(self._health, [1.0])

    def _update(self, context, discrete_state):
        w_prev = context.get_discrete_state(self._w).get_value()
        w = self._raw(context) - context.get_discrete_state(self._tare).get_value()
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
