"""The FANUC's Cartesian interface: a TCP twist command (with an optional force-control mode) → joint commands.

The real controller is a stiff, non-back-drivable joint position servo.  Here the plant's joint actuators run Drake's
*implicit* PD (``JointActuator.set_controller_gains``; unconditionally stable at any step), and this system integrates
the commanded joint positions q_d from the TCP twist by differential IK at the controller rate (1 kHz by default).

Differential IK (:func:`joint_velocity_for_twist`): for the square 6×6 Jacobian of a 6-DOF arm away from
singularities, ``DoDifferentialInverseKinematics``'s QP (max α ∈ [0, 1] s.t. J q̇ = α V, joint position and velocity
limits) has the closed-form solution q̇ = α J⁻¹ V with α the largest step that keeps every limit; we compute it in
closed form (a damped solve near singularities) instead of solving a QP in Python every millisecond.

Force-control mode (as on the real robot): per TCP axis i an admittance on the F/T reading,

    V_i = V_cmd,i + c_i (W_cmd,i + W_env,i),

where W_env is the wrench applied to the tool *by the environment* (the F/T convention), W_cmd the wrench the tool
should *exert on* the environment, and c_i ≥ 0 the compliance of the axis (rad/s per N·m, m/s per N); c_i = 0 is a pure
velocity axis.  At equilibrium W_env = −W_cmd.  The sampled loop is stable only for small c·k·T
(``docs/drake_facts.md``, ``docs/notes/station.md``): keep c_f·k_t·T ≲ 0.4 with k the contact-plus-servo stiffness.

Vectors are in Drake's order: twists ``[ωx ωy ωz vx vy vz]`` and wrenches ``[τx τy τz fx fy fz]``, both in the TCP
frame.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from leafsystems.sensing.cartesian import admittance_twist, clamp_twist, joint_velocity_for_twist

__all__ = ["CartesianConfig", "CartesianController"]


@dataclass
class CartesianConfig:
    period: float = 1e-3
    max_linear_speed: float = 0.25  # m/s, TCP
    max_angular_speed: float = 1.0  # rad/s, TCP
    compliance: list[float] = field(default_factory=lambda: [0.0] * 6)  # default c (force mode off)
    damping: float = 1e-4  # damped least squares λ near singularities


class CartesianController(LeafSystem):
    """TCP twist (and force mode) → commanded joint state of one arm, plus gravity feed-forward.

    Input ports (all in the TCP frame, Drake's [rotational; translational] order):
        twist_command: (6,) desired TCP twist (rad/s, m/s).
        wrench_command: (6,) wrench the tool should exert on the environment (force mode; N·m, N). Optional.
        compliance: (6,) per-axis compliance c (force mode; 0 = velocity axis). Optional: default from config.
        wrench_tcp: (6,) the F/T reading at the TCP (wrench of the environment on the tool). Optional.
        state: (n_x,) the plant's state (for the measured TCP pose output).
    Discrete state: q_d (6), q̇_d (6), gravity feed-forward τ_g (6), healthy (1).
    Output ports:
        desired_state: (12,) [q_d; q̇_d] for the plant's implicit joint PD.
        feedforward_torque: (6,) τ_g(q_d), gravity compensation of arm and tool.
        position_commanded: (6,) q_d.
        X_WTcp: (abstract RigidTransform) measured TCP pose (from the plant state).
        healthy: (1,) 0 after a non-finite command or reading (the last command is then held: q̇_d = 0).
    """

    def __init__(self, plant, arm_instance, tcp_frame, q_initial, config: CartesianConfig = CartesianConfig()):
        super().__init__()
        self._plant = plant
        self._ctx = plant.CreateDefaultContext()
        self._arm = arm_instance
        self._tcp = tcp_frame
        self._config = config
        n = plant.num_positions(arm_instance)
        if n != 6:
            raise ValueError(f"arm_instance must have 6 joints, has {n}")
        self._q0 = np.asarray(q_initial, float)
        if self._q0.shape != (6,):
            raise ValueError(f"q_initial must have shape (6,), got {self._q0.shape}")
        self._q_lo = plant.GetPositionsFromArray(arm_instance, plant.GetPositionLowerLimits())
        self._q_hi = plant.GetPositionsFromArray(arm_instance, plant.GetPositionUpperLimits())
        self._v_max = plant.GetVelocitiesFromArray(arm_instance, plant.GetVelocityUpperLimits())
        self._v_index = np.asarray(plant.GetVelocitiesFromArray(arm_instance, np.arange(plant.num_velocities())), int)
        self._c_default = np.asarray(config.compliance, float)
        if self._c_default.shape != (6,) or np.any(self._c_default < 0):
            raise ValueError(f"config.compliance must be 6 non-negative numbers, got {config.compliance}")

        self._twist = self.DeclareVectorInputPort("twist_command", 6)
        self._wrench_cmd = self.DeclareVectorInputPort("wrench_command", 6)
        self._compliance = self.DeclareVectorInputPort("compliance", 6)
        self._wrench = self.DeclareVectorInputPort("wrench_tcp", 6)
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._xd = self.DeclareDiscreteState(np.concatenate([self._q0, np.zeros(6), self._gravity(self._q0), [1.0]]))
        self.DeclareVectorOutputPort("desired_state", 12, lambda c, o: o.SetFromVector(self._x(c)[:12]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("feedforward_torque", 6, lambda c, o: o.SetFromVector(self._x(c)[12:18]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("position_commanded", 6, lambda c, o: o.SetFromVector(self._x(c)[:6]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("healthy", 1, lambda c, o: o.SetFromVector(self._x(c)[18:]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareAbstractOutputPort("X_WTcp", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WTcp,
                                       prerequisites_of_calc={self._state.ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)

    def _x(self, context):
        return context.get_discrete_state(self._xd).get_value()

    def _gravity(self, q):
        self._plant.SetPositions(self._ctx, self._arm, q)
        return -self._plant.GetVelocitiesFromArray(self._arm, self._plant.CalcGravityGeneralizedForces(self._ctx))

    def set_commanded_positions(self, context, q) -> None:
        """Resets q_d (and zeroes q̇_d) in this system's ``context``, e.g. after ``SetPositions`` between trials."""
        q = np.asarray(q, float)
        context.SetDiscreteState(np.concatenate([q, np.zeros(6), self._gravity(q), [1.0]]))

    def _read(self, port, context, default):
        return port.Eval(context) if port.HasValue(context) else default

    def _update(self, context, discrete_state):
        x = self._x(context)
        q = x[:6]
        V_cmd = self._read(self._twist, context, np.zeros(6))
        W_cmd = self._read(self._wrench_cmd, context, np.zeros(6))
        c = self._read(self._compliance, context, self._c_default)
        W_env = self._read(self._wrench, context, np.zeros(6))
        if not (np.all(np.isfinite(V_cmd)) and np.all(np.isfinite(W_cmd)) and np.all(np.isfinite(c))
                and np.all(np.isfinite(W_env))) or np.any(np.asarray(c) < 0):
            discrete_state.set_value(self._xd, np.concatenate([q, np.zeros(6), x[12:18], [0.0]]))
            return
        cfg = self._config
        V_T = clamp_twist(admittance_twist(V_cmd, W_cmd, W_env, c), cfg.max_angular_speed, cfg.max_linear_speed)
        self._plant.SetPositions(self._ctx, self._arm, q)
        R_WT = self._tcp.CalcPoseInWorld(self._ctx).rotation().matrix()
        V_W = np.concatenate([R_WT @ V_T[:3], R_WT @ V_T[3:]])
        J = self._plant.CalcJacobianSpatialVelocity(self._ctx, JacobianWrtVariable.kV, self._tcp, np.zeros(3),
                                                    self._plant.world_frame(), self._plant.world_frame())
        J = J[:, self._v_index]
        qdot, _ = joint_velocity_for_twist(J, V_W, q, self._q_lo, self._q_hi, self._v_max, cfg.period, cfg.damping)
        q_next = q + qdot * cfg.period
        discrete_state.set_value(self._xd, np.concatenate([q_next, qdot, self._gravity(q_next), [1.0]]))

    def _calc_X_WTcp(self, context, output):
        self._plant.SetPositionsAndVelocities(self._ctx, self._state.Eval(context))
        output.set_value(self._tcp.CalcPoseInWorld(self._ctx))
