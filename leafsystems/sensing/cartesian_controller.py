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

Per period the update is one Python call doing the work that has no Drake system: the admittance and limits on Python
floats (:mod:`leafsystems.sensing.cartesian`), the TCP Jacobian of a private plant context set only when q_d changed,
and the damped 6 × 6 solve by LAPACK; its outputs are state output ports.  Drake's DifferentialInverseKinematics
systems solve a QP (to the solver's tolerance), not this closed form, so they are not used.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.tree import JacobianWrtVariable, JointIndex
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import AffineSystem, MatrixGain
from scipy.linalg.lapack import dgesv

from leafsystems.common.checks import check_scalar
from leafsystems.sensing.cartesian import step_limit, twist_command

__all__ = ["CartesianConfig", "CartesianController", "add_gravity_feedforward"]


@dataclass
class CartesianConfig:
    period: float = 1e-3
    max_linear_speed: float = 0.25  # m/s, TCP
    max_angular_speed: float = 1.0  # rad/s, TCP
    compliance: list[float] = field(default_factory=lambda: [0.0] * 6)  # default c (force mode off)
    damping: float = 1e-4  # damped least squares λ near singularities
    # s a non-finite wrench_tcp (an F/T dropout) is bridged by the last finite reading (zero-order hold), healthy 0;
    # 0: not bridged, a non-finite reading holds q_d at once (as does a longer gap once it is over)
    wrench_hold_time: float = 0.0


class CartesianController(LeafSystem):
    """TCP twist (and force mode) → commanded joint state of one arm, plus gravity feed-forward.

    Input ports (all in the TCP frame, Drake's [rotational; translational] order):
        twist_command: (6,) desired TCP twist (rad/s, m/s).
        wrench_command: (6,) wrench the tool should exert on the environment (force mode; N·m, N). Optional.
        compliance: (6,) per-axis compliance c (force mode; 0 = velocity axis). Optional: default from config.
        wrench_tcp: (6,) the F/T reading at the TCP (wrench of the environment on the tool). Optional.
        state: (n_x,) the plant's state (for the measured TCP pose output).
    Discrete state: [q_d; q̇_d] (12), healthy (1), and with joints carried by the arm (a gripper's fingers) the
    gravity feed-forward τ_g (6) (see below).
    Output ports:
        desired_state: (12,) [q_d; q̇_d] for the plant's implicit joint PD.
        feedforward_torque: (6,) τ_g(q_d), gravity compensation of arm and tool.
        position_commanded: (6,) q_d.
        X_WTcp: (abstract RigidTransform) measured TCP pose (from the plant state).
        healthy: (1,) 0 after a non-finite command or reading (the last command is then held: q̇_d = 0).

    desired_state and healthy are state output ports (evaluated without calling Python).

    With ``config.wrench_hold_time`` > 0 (the station's F/T dropouts, :class:`leafsystems.sensing.ft_sensor.
    FtSensorConfig`) a non-finite wrench_tcp is replaced by the last finite one (discrete state (6,), zero before the
    first; with a count (1,) of the updates it has been held) for up to that long: the arm keeps moving on it, with
    healthy 0, and resumes on the next finite reading; beyond it the update holds q_d as without the option.

    Kinematics at q_d (the Jacobian, τ_g) are evaluated in a private plant context that holds the arm at q_d.  The
    positions of the joints the arm carries in that context are the measured ones of the last X_WTcp evaluation (the
    plant's defaults before one), and they enter τ_g: with such joints τ_g is computed by the update (for q_k+1, which
    leaves the context current for the next update's Jacobian) and kept as state, output by a state output port.
    Without them (:attr:`gravity_from_q_d`) τ_g is a function of q_d alone: feedforward_torque computes it when
    evaluated, and :func:`add_gravity_feedforward` computes the same values in C++ (the station uses that).
    X_WTcp uses a second private context set from the state input, evaluated only when that input changes (the
    output port's cache).
    """

    def __init__(self, plant, arm_instance, tcp_frame, q_initial, config: CartesianConfig = CartesianConfig()):
        super().__init__()
        self._plant = plant
        self._ctx = plant.CreateDefaultContext()  # the arm at q_d
        self._ctx_measured = plant.CreateDefaultContext()  # the measured positions (X_WTcp)
        self._arm = arm_instance
        self._tcp = tcp_frame
        self._world = plant.world_frame()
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
        self._limits = (self._q_lo.tolist(), self._q_hi.tolist(), self._v_max.tolist())
        self._v_index = np.asarray(plant.GetVelocitiesFromArray(arm_instance, np.arange(plant.num_velocities())), int)
        self._v_arm = _as_slice(self._v_index)  # a slice when contiguous (cheaper than an index array)
        self._kV = JacobianWrtVariable.kV
        self._nq = plant.num_positions()
        self._carried_q_index = _carried_position_indices(plant, arm_instance)
        self._carried_q = plant.GetPositions(self._ctx)[self._carried_q_index].tobytes()
        self._q_ctx = None  # bytes of the arm positions in self._ctx
        self._c_default = np.asarray(config.compliance, float)
        if self._c_default.shape != (6,) or np.any(self._c_default < 0):
            raise ValueError(f"config.compliance must be 6 non-negative numbers, got {config.compliance}")
        self._damping = config.damping**2 * np.eye(6)
        hold = check_scalar("config.wrench_hold_time", config.wrench_hold_time)
        if hold < 0:
            raise ValueError(f"config.wrench_hold_time must be >= 0 (s), got {hold}")
        self._hold_updates = int(math.floor(hold / config.period + 1e-9))
        self._zero_list = [0.0] * 6
        self._c_list = self._c_default.tolist()
        self._p_TcpTcp = np.zeros(3)
        self._one = np.ones(1)
        self._zero = np.zeros(1)

        self._twist = self.DeclareVectorInputPort("twist_command", 6)
        self._wrench_cmd = self.DeclareVectorInputPort("wrench_command", 6)
        self._compliance = self.DeclareVectorInputPort("compliance", 6)
        self._wrench = self.DeclareVectorInputPort("wrench_tcp", 6)
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._xd = self.DeclareDiscreteState(np.concatenate([self._q0, np.zeros(6)]))
        self._ok = self.DeclareDiscreteState(self._one)
        self._tau = None if self.gravity_from_q_d else self.DeclareDiscreteState(self._gravity(self._q0))
        if self._hold_updates > 0:
            self._w_last = self.DeclareDiscreteState(6)  # the last finite wrench_tcp
            self._w_held = self.DeclareDiscreteState(1)  # updates it has been held for
        self.DeclareStateOutputPort("desired_state", self._xd)
        if self._tau is None:
            self.DeclareVectorOutputPort(
                "feedforward_torque", 6,
                lambda c, o: o.SetFromVector(self._gravity(c.get_discrete_state(self._xd).get_value()[:6].copy())),
                prerequisites_of_calc={self.discrete_state_ticket(self._xd)})
        else:
            self.DeclareStateOutputPort("feedforward_torque", self._tau)
        self.DeclareVectorOutputPort("position_commanded", 6,
                                     lambda c, o: o.SetFromVector(c.get_discrete_state(self._xd).get_value()[:6]),
                                     prerequisites_of_calc={self.discrete_state_ticket(self._xd)})
        self.DeclareStateOutputPort("healthy", self._ok)
        self.DeclareAbstractOutputPort("X_WTcp", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WTcp,
                                       prerequisites_of_calc={self._state.ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)

    @property
    def gravity_from_q_d(self) -> bool:
        """True when the arm carries no joints, so that τ_g depends on q_d alone (see the class docstring)."""
        return self._carried_q_index.size == 0

    def _gravity(self, q: np.ndarray) -> np.ndarray:
        """τ_g(q) (6,) for the arm at ``q`` (float array (6,)); leaves the private context at q."""
        self._plant.SetPositions(self._ctx, self._arm, q)
        self._q_ctx = q.tobytes()
        return -self._plant.CalcGravityGeneralizedForces(self._ctx)[self._v_arm]

    def set_commanded_positions(self, context, q) -> None:
        """Resets q_d (and zeroes q̇_d) in this system's ``context``, e.g. after ``SetPositions`` between trials."""
        q = np.array(q, float)
        context.SetDiscreteState(int(self._xd), np.concatenate([q, np.zeros(6)]))
        if self._tau is not None:
            context.SetDiscreteState(int(self._tau), self._gravity(q))
        context.SetDiscreteState(int(self._ok), self._one)

    def _update(self, context, discrete_state):
        # Drake hands this handler the current discrete state in ``discrete_state``; it is updated in place.
        x = discrete_state.get_mutable_value(self._xd)  # [q_d; q̇_d]
        q = x[:6]
        port = self._twist
        V_cmd = port.Eval(context).tolist() if port.HasValue(context) else self._zero_list
        port = self._wrench_cmd
        W_cmd = port.Eval(context).tolist() if port.HasValue(context) else self._zero_list
        port = self._compliance
        c = port.Eval(context).tolist() if port.HasValue(context) else self._c_list
        port = self._wrench
        W_env = port.Eval(context).tolist() if port.HasValue(context) else self._zero_list
        held = False
        if self._hold_updates > 0:
            if all(map(math.isfinite, W_env)):
                discrete_state.set_value(self._w_last, W_env)
                discrete_state.set_value(self._w_held, self._zero)
            else:
                n = discrete_state.get_value(self._w_held)[0] + 1.0
                discrete_state.set_value(self._w_held, [n])
                if n <= self._hold_updates:
                    W_env, held = discrete_state.get_value(self._w_last).tolist(), True
        cfg = self._config
        V_T = twist_command(V_cmd, W_cmd, W_env, c, cfg.max_angular_speed, cfg.max_linear_speed)
        # A non-finite input makes its entry of V_T non-finite (x·0, ∞ − ∞ and NaN are NaN); the exact test runs
        # only then (or on an overflow of finite inputs, which it lets through as before).
        if not math.isfinite(sum(V_T)) or min(c) < 0:
            if not all(map(math.isfinite, V_cmd + W_cmd + c + W_env)) or min(c) < 0:
                x[6:] = 0.0  # hold q_d; τ_g is unchanged
                discrete_state.set_value(self._ok, self._zero)
                return
        if q.tobytes() != self._q_ctx:
            self._plant.SetPositions(self._ctx, self._arm, q)
            self._q_ctx = q.tobytes()
        # J expressed in the TCP frame: J_T = R J_W with R = diag(R_TW, R_TW) orthogonal, so J_Tᵀ (J_T J_Tᵀ + λ² I)⁻¹
        # V_T = J_Wᵀ (J_W J_Wᵀ + λ² I)⁻¹ V_W: the world-frame solve, without rotating V_T into the world.
        J = self._plant.CalcJacobianSpatialVelocity(self._ctx, self._kV, self._tcp, self._p_TcpTcp, self._world,
                                                    self._tcp)[:, self._v_arm]
        A = J @ J.T
        A += self._damping
        _, _, y, info = dgesv(A, V_T, overwrite_a=True)  # cartesian.damped_pinv_solve, inlined
        if info != 0:
            raise np.linalg.LinAlgError("Singular matrix")
        qdot = J.T @ y
        alpha = step_limit(qdot.tolist(), q.tolist(), *self._limits, cfg.period)
        if alpha != 1.0:
            qdot *= alpha
        x[6:] = qdot
        x[:6] += qdot * cfg.period  # q_k+1 = q_k + q̇ T
        if self._tau is not None:
            q_next = x[:6]
            self._plant.SetPositions(self._ctx, self._arm, q_next)
            self._q_ctx = q_next.tobytes()
            np.negative(self._plant.CalcGravityGeneralizedForces(self._ctx)[self._v_arm],
                        out=discrete_state.get_mutable_value(self._tau))
        discrete_state.set_value(self._ok, self._zero if held else self._one)

    def _calc_X_WTcp(self, context, output):
        x = self._state.Eval(context)
        self._plant.SetPositions(self._ctx_measured, x[:self._nq])
        output.set_value(self._tcp.CalcPoseInWorld(self._ctx_measured))
        if self._carried_q_index.size:
            carried = x[self._carried_q_index]
            if carried.tobytes() != self._carried_q:  # a gripper's fingers moved: they enter τ_g
                self._carried_q = carried.tobytes()
                q_all = self._plant.GetPositions(self._ctx)
                q_all[self._carried_q_index] = carried
                self._plant.SetPositions(self._ctx, q_all)


def add_gravity_feedforward(builder, controller: CartesianController, name: str):
    """Adds C++ systems computing ``controller``'s feedforward_torque τ_g(q_d) from its desired_state output, the same
    values (Drake's ``InverseDynamics`` in gravity-compensation mode evaluates the same ``CalcGravityGeneralizedForces``
    at the same positions): an ``AffineSystem`` placing q_d in the plant state of the controller's private context,
    ``InverseDynamics``, and a ``MatrixGain`` selecting the arm's joints.  Requires ``controller.gravity_from_q_d``.
    Connects the controller's desired_state; returns the τ_g (6,) output port.  Systems are named ``name`` + suffix.
    """
    if not controller.gravity_from_q_d:
        raise ValueError("the arm carries joints: its τ_g depends on their positions, not on q_d alone")
    plant = controller._plant
    nq, nv = plant.num_positions(), plant.num_velocities()
    q_arm = np.asarray(plant.GetPositionsFromArray(controller._arm, np.arange(nq)), int)
    D = np.zeros((nq + nv, 12))
    D[q_arm, np.arange(6)] = 1.0  # [q; v] ← q_d in the arm's slots
    x0 = np.concatenate([plant.GetPositions(controller._ctx), np.zeros(nv)])
    x0[q_arm] = 0.0
    to_state = builder.AddNamedSystem(f"{name}_state", AffineSystem(
        np.zeros((0, 0)), np.zeros((0, 12)), np.zeros(0), np.zeros((nq + nv, 0)), D, x0))
    gravity = builder.AddNamedSystem(name, InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
    select = np.zeros((6, nv))
    select[np.arange(6), controller._v_index] = 1.0
    arm = builder.AddNamedSystem(f"{name}_arm", MatrixGain(select))
    builder.Connect(controller.GetOutputPort("desired_state"), to_state.get_input_port())
    builder.Connect(to_state.get_output_port(), gravity.get_input_port_estimated_state())
    builder.Connect(gravity.get_output_port_generalized_force(), arm.get_input_port())
    return arm.get_output_port()


def _as_slice(index: np.ndarray):
    """``index`` as a slice if it is a contiguous ascending range, else unchanged."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


def _carried_position_indices(plant, arm_instance) -> np.ndarray:
    """Indices in the plant's q of the joints whose child body the arm's joints move, other than the arm's own."""
    arm_joints = set(int(j) for j in plant.GetJointIndices(arm_instance))
    moved = set(int(b) for b in plant.GetBodiesKinematicallyAffectedBy(list(plant.GetJointIndices(arm_instance))))
    index = []
    for j in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(j))
        if j not in arm_joints and int(joint.child_body().index()) in moved:
            index.extend(range(joint.position_start(), joint.position_start() + joint.num_positions()))
    return np.asarray(index, int)
