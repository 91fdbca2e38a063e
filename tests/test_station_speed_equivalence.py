"""The station's Cartesian controller and F/T sensor against their earlier implementation (kept verbatim below from
commit 612553f, as ``OldCartesianController`` and ``OldFtSensor`` with their helper functions): the same outputs on
fixed input sequences (NaN inputs, joint limits, a wrist singularity, unconnected inputs, re-initialisation), the same
noise sequences for a seed, the same closed-loop station trajectories, and outputs that depend on state only."""
import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.tree import JacobianWrtVariable, JointIndex
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, LeafSystem

import diagrams.station as station_module
from diagrams.station import HoleConfig, ObjectConfig, StationConfig, make_station
from leafsystems.sensing import cartesian, wrench
from leafsystems.sensing.cartesian_controller import CartesianConfig, CartesianController
from leafsystems.sensing.ft_sensor import FtSensor, FtSensorConfig, mini45

# ---------------------------------------------------------------------------------------------------------------------
# The earlier implementation (612553f), unchanged but for the names.
# ---------------------------------------------------------------------------------------------------------------------

def _old_clamp_twist(V: np.ndarray, max_angular: float, max_linear: float) -> np.ndarray:
    """Scales the angular and linear parts of ``V`` (6,) down to the speed limits (directions kept)."""
    V = np.array(V, float)
    for sl, vmax in ((slice(0, 3), max_angular), (slice(3, 6), max_linear)):
        n = np.linalg.norm(V[sl])
        if n > vmax:
            V[sl] *= vmax / n
    return V


def _old_admittance_twist(V_cmd, W_cmd, W_env, compliance) -> np.ndarray:
    """V = V_cmd + c ⊙ (W_cmd + W_env): the force-control mode (module docstring), all (6,) in the TCP frame."""
    return np.asarray(V_cmd, float) + np.asarray(compliance, float) * (np.asarray(W_cmd, float)
                                                                        + np.asarray(W_env, float))


def _old_joint_velocity_for_twist(J: np.ndarray, V: np.ndarray, q: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray,
                             v_max: np.ndarray, dt: float, damping: float = 1e-4) -> tuple[np.ndarray, float]:
    """q̇ = α J⁺ V with the largest α ∈ [0, 1] keeping |q̇| ≤ v_max and q + q̇ dt within [q_lower, q_upper].

    Parameters
    ----------
    J : (6, n) spatial-velocity Jacobian of the TCP (world frame).  V : (6,) desired TCP twist (world frame).
    q, q_lower, q_upper, v_max : (n,).  dt : integration step (s).

    Returns
    -------
    (qdot (n,), alpha).  J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ (λ = ``damping``), i.e. J⁻¹ away from singularities.
    """
    qdot = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), V)
    alpha = 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.abs(qdot)
        lim = np.where(speed > v_max, v_max / speed, 1.0)
        alpha = min(alpha, float(np.min(lim)))
        step = qdot * dt
        room = np.where(step > 0, (q_upper - q) / step, np.where(step < 0, (q_lower - q) / step, np.inf))
        alpha = min(alpha, float(np.min(np.clip(room, 0.0, np.inf))))
    alpha = max(alpha, 0.0)
    return alpha * qdot, alpha

def _old_shift_wrench(w_A: np.ndarray, p_AB_A: np.ndarray) -> np.ndarray:
    """Moves a wrench ``[τ; f]`` applied at point A to point B (same frame): τ_B = τ_A − p_AB × f."""
    w_A = np.asarray(w_A, float)
    return SpatialForce(w_A[:3], w_A[3:]).Shift(np.asarray(p_AB_A, float)).get_coeffs().copy()


def _old_wrench_sensor_to_tcp(w_M_M: np.ndarray, X_MTcp: RigidTransform) -> np.ndarray:
    """Eq. (3.1): the wrench measured at the sensor (at Mo, in M) expressed at the TCP, in the TCP frame.

    F_Tcp = R_MTcpᵀ F_M,   τ_Tcp = R_MTcpᵀ (τ_M − p_MTcp × F_M).
    """
    w_Tcp_M = _old_shift_wrench(w_M_M, X_MTcp.translation())
    R_TcpM = X_MTcp.rotation().inverse()
    return np.concatenate([R_TcpM @ w_Tcp_M[:3], R_TcpM @ w_Tcp_M[3:]])


def _old_gravity_wrench(mass: float, p_MoMcm_M: np.ndarray, R_WM, g_W=(0.0, 0.0, -9.81)) -> np.ndarray:
    """The weight of a body of ``mass`` with COM at ``p_MoMcm_M``, as a wrench about Mo expressed in M."""
    f_M = mass * (R_WM.inverse() @ np.asarray(g_W, float))
    return np.concatenate([np.cross(p_MoMcm_M, f_M), f_M])


def _old_lowpass_gain(period: float, time_constant: float) -> float:
    """Gain a of the discrete first-order low-pass y ← y + a (u − y) (backward Euler of τ ẏ = u − y)."""
    return 1.0 if time_constant <= 0 else period / (time_constant + period)

class OldCartesianController(LeafSystem):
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
        V_T = _old_clamp_twist(_old_admittance_twist(V_cmd, W_cmd, W_env, c), cfg.max_angular_speed,
                               cfg.max_linear_speed)
        self._plant.SetPositions(self._ctx, self._arm, q)
        R_WT = self._tcp.CalcPoseInWorld(self._ctx).rotation().matrix()
        V_W = np.concatenate([R_WT @ V_T[:3], R_WT @ V_T[3:]])
        J = self._plant.CalcJacobianSpatialVelocity(self._ctx, JacobianWrtVariable.kV, self._tcp, np.zeros(3),
                                                    self._plant.world_frame(), self._plant.world_frame())
        J = J[:, self._v_index]
        qdot, _ = _old_joint_velocity_for_twist(J, V_W, q, self._q_lo, self._q_hi, self._v_max, cfg.period, cfg.damping)
        q_next = q + qdot * cfg.period
        discrete_state.set_value(self._xd, np.concatenate([q_next, qdot, self._gravity(q_next), [1.0]]))

    def _calc_X_WTcp(self, context, output):
        self._plant.SetPositionsAndVelocities(self._ctx, self._state.Eval(context))
        output.set_value(self._tcp.CalcPoseInWorld(self._ctx))

class OldFtSensor(LeafSystem):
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
        self._a = _old_lowpass_gain(config.period, config.filter_time_constant)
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
            w = w - _old_gravity_wrench(M.get_mass(), M.get_com(), R_WM)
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
        output.SetFromVector(_old_wrench_sensor_to_tcp(w_M, self._X_MTcp))

    def _calc_X_MTcp(self, context, output):
        output.set_value(self._X_MTcp)


# ---------------------------------------------------------------------------------------------------------------------
# Tests.
# ---------------------------------------------------------------------------------------------------------------------

T = 1e-3


def _close(new, old, scale: float, rtol: float = 1e-9):
    """new == old to ``rtol`` relative to the signal's ``scale`` (entries near zero compare absolutely)."""
    np.testing.assert_allclose(np.asarray(new, float), np.asarray(old, float), rtol=rtol, atol=rtol * scale)


def _station(tool: str, arms: int = 1):
    config = StationConfig(tool=tool, arms=arms, hole=HoleConfig(enabled=arms == 1))
    station = make_station(config)
    return station, station.GetSubsystemByName("plant"), config


def _arm(plant, arm: str):
    return plant.GetModelInstanceByName(arm), plant.GetFrameByName("tcp", plant.GetModelInstanceByName(f"{arm}_tool"))


def _random_state(plant, rng, q_arm, instance, velocity_scale=0.3):
    """A plant state with the arm at ``q_arm``, every other position randomised a little about its default."""
    q = np.asarray(plant.GetDefaultPositions()) + rng.normal(0, 1e-3, plant.num_positions())  # no free bodies here
    plant.SetPositionsInArray(instance, q_arm, q)
    return np.concatenate([q, rng.normal(0, velocity_scale, plant.num_velocities())])


def _controller_inputs(rng, n: int):
    """(twist, wrench_command, compliance, wrench_tcp) sequences, (n, 6) each, with the cases the controller handles:
    large twists (clamped), non-finite entries in each input, a negative compliance."""
    t = np.arange(n) * T
    twist = np.column_stack([0.3 * np.sin(3 * t + k) for k in range(3)] + [0.08 * np.cos(2 * t + k) for k in range(3)])
    twist[40:60] *= 12.0  # beyond 1 rad/s and 0.25 m/s: clamped
    wrench_cmd = rng.normal(0, 5.0, (n, 6))
    compliance = np.abs(rng.normal(0, 2e-4, (n, 6)))
    wrench_tcp = rng.normal(0, 5.0, (n, 6))
    twist[70, 2] = np.nan
    wrench_cmd[75, 4] = np.inf
    compliance[80, 0] = -1e-4
    wrench_tcp[85, 5] = -np.inf
    compliance[90, 3] = np.nan
    return twist, wrench_cmd, compliance, wrench_tcp


def _drive_controllers(plant, arm, tcp, q0, inputs_to_fix, n, rng, resets=()):
    """Steps an old and a new controller through the same inputs; compares every output after every update."""
    systems = [OldCartesianController(plant, arm, tcp, q0), CartesianController(plant, arm, tcp, q0)]
    sims = [Simulator(s) for s in systems]
    contexts = [sim.get_mutable_context() for sim in sims]
    for sim in sims:
        sim.Initialize()
    twist, wrench_cmd, compliance, wrench_tcp = _controller_inputs(rng, n)
    values = {"twist_command": twist, "wrench_command": wrench_cmd, "compliance": compliance, "wrench_tcp": wrench_tcp}
    q_meas = np.array(q0)
    unhealthy = 0
    for k in range(n):
        q_meas = q_meas + rng.normal(0, 1e-4, 6)
        x = _random_state(plant, rng, q_meas, arm)
        for s, c in zip(systems, contexts):
            for name in inputs_to_fix:
                s.GetInputPort(name).FixValue(c, values[name][k])
            s.GetInputPort("state").FixValue(c, x)
        if k in resets:
            for s, c in zip(systems, contexts):
                s.set_commanded_positions(c, resets[k])
        for sim in sims:
            sim.AdvanceTo(k * T + T / 2)  # the update at k T
        outs = [{p: s.GetOutputPort(p).Eval(c) for p in ("desired_state", "feedforward_torque", "position_commanded",
                                                         "healthy")} for s, c in zip(systems, contexts)]
        _close(outs[1]["desired_state"][:6], outs[0]["desired_state"][:6], 1.0)
        _close(outs[1]["desired_state"][6:], outs[0]["desired_state"][6:], 1.0)
        _close(outs[1]["feedforward_torque"], outs[0]["feedforward_torque"], 10.0)
        np.testing.assert_array_equal(outs[1]["position_commanded"], outs[1]["desired_state"][:6])
        _close(outs[1]["position_commanded"], outs[0]["position_commanded"], 1.0)
        np.testing.assert_array_equal(outs[1]["healthy"], outs[0]["healthy"])
        unhealthy += outs[1]["healthy"][0] == 0.0
        if k % 3 == 0:  # X_WTcp, interleaved with the updates (it also feeds a gripper's finger positions to τ_g)
            X = [s.GetOutputPort("X_WTcp").Eval(c).GetAsMatrix4() for s, c in zip(systems, contexts)]
            _close(X[1], X[0], 1.0)
    return unhealthy


@pytest.mark.parametrize("tool,arms,arm", [("peg", 1, "fanuc"), ("gripper", 2, "fanuc_right"), ("none", 1, "fanuc")])
def test_controller_outputs_equal_the_earlier_implementation(tool, arms, arm, monkeypatch):
    """All four command inputs fixed; q_d reset twice: next to a joint's upper limit (the step is cut, α < 1) and
    close to the wrist singularity (q5 ≈ 0: J is ill-conditioned, the damping acts)."""
    import leafsystems.sensing.cartesian_controller as module

    alphas = []
    monkeypatch.setattr(module, "step_limit", lambda *a: alphas.append(cartesian.step_limit(*a)) or alphas[-1])
    _, plant, config = _station(tool, arms)
    instance, tcp = _arm(plant, arm)
    q0 = np.radians(config.q_home_deg)
    hi = plant.GetPositionsFromArray(instance, plant.GetPositionUpperLimits())
    near_limit = q0.copy()
    near_limit[0] = hi[0] - 2e-5  # the sine twist turns joint 1 both ways
    near_singular = q0.copy()
    near_singular[4] = 1e-3
    rng = np.random.default_rng(0)
    unhealthy = _drive_controllers(plant, instance, tcp, q0, ("twist_command", "wrench_command", "compliance",
                                                               "wrench_tcp"), 300, rng,
                                   resets={120: near_limit, 200: near_singular})
    assert unhealthy == 5  # the five non-finite or negative inputs
    assert 0 < min(alphas) < 1 and max(alphas) == 1.0
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, instance, near_singular)
    J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, tcp, np.zeros(3), plant.world_frame(),
                                          plant.world_frame())
    assert np.linalg.cond(J[:, plant.GetVelocitiesFromArray(instance, np.arange(plant.num_velocities())).astype(int)]) \
        > 1e3


def test_controller_defaults_for_unconnected_inputs_equal_the_earlier_implementation():
    """Only the twist fixed: wrench_command, compliance (the config's default) and wrench_tcp unconnected."""
    _, plant, config = _station("peg")
    instance, tcp = _arm(plant, "fanuc")
    _drive_controllers(plant, instance, tcp, np.radians(config.q_home_deg), ("twist_command",), 150,
                       np.random.default_rng(1))


def _sensor_args(station, plant, ft: str, arm: str):
    sensor = station.GetSubsystemByName(ft)
    weld = plant.get_joint(JointIndex(sensor._weld_index))
    _, tcp = _arm(plant, arm)
    return weld, tcp, [plant.get_body(b) for b in sensor._tool_bodies]


SENSOR_CONFIGS = {
    "mini45": mini45(seed=3),
    "mini45_unfiltered": mini45(seed=4, filter_time_constant=0.0),
    "plain": FtSensorConfig(),
    "uncompensated_biased": FtSensorConfig(gravity_compensation=False, bias=[0.01, -0.02, 0.0, 0.5, -1.0, 2.0],
                                           noise_force_std=0.05, seed=5),
}


@pytest.mark.parametrize("tool,arms,ft,arm", [("peg", 1, "ft", "fanuc"), ("gripper", 2, "ft_left", "fanuc_left"),
                                              ("none", 1, "ft", "fanuc")])
@pytest.mark.parametrize("config_name", list(SENSOR_CONFIGS))
def test_sensor_outputs_and_noise_equal_the_earlier_implementation(tool, arms, ft, arm, config_name):
    """The same bias draw, then over two initialisations (two simulators on the same systems: the tare is drawn at
    each) the same readings on the same reaction forces and states, a non-finite reading included."""
    station, plant, config = _station(tool, arms)
    weld, tcp, bodies = _sensor_args(station, plant, ft, arm)
    cfg = SENSOR_CONFIGS[config_name]
    systems = [OldFtSensor(plant, weld, tcp, cfg, bodies), FtSensor(plant, weld, tcp, cfg, bodies)]
    np.testing.assert_array_equal(systems[1]._bias, systems[0]._bias)
    instance, _ = _arm(plant, arm)
    rng = np.random.default_rng(2)
    q0 = np.radians(config.q_home_deg)
    for run in range(2):
        sims = [Simulator(s) for s in systems]
        contexts = [sim.get_mutable_context() for sim in sims]
        for sim in sims:
            sim.Initialize()
        for k in range(120):
            x = _random_state(plant, rng, q0 + rng.normal(0, 0.2, 6), instance)
            forces = [SpatialForce(rng.normal(0, 0.5, 3), rng.normal(0, 20.0, 3)) for _ in range(plant.num_joints())]
            if k == 60:
                forces[weld.index()] = SpatialForce(np.array([0.0, np.nan, 0.0]), np.zeros(3))
            value = plant.get_reaction_forces_output_port().Allocate()
            value.set_value(forces)
            for s, c in zip(systems, contexts):
                s.GetInputPort("reaction_forces").FixValue(c, value)
                s.GetInputPort("state").FixValue(c, x)
            for sim in sims:
                sim.AdvanceTo(k * T + T / 2)
            for port, scale in (("wrench_sensor", 20.0), ("wrench_tcp", 20.0), ("wrench_measured", 20.0)):
                _close(*(s.GetOutputPort(port).Eval(c) for s, c in reversed(list(zip(systems, contexts)))), scale)
            h = [s.GetOutputPort("healthy").Eval(c) for s, c in zip(systems, contexts)]
            np.testing.assert_array_equal(h[1], h[0])
            assert h[1][0] == (0.0 if k == 60 else 1.0)
            X = [s.GetOutputPort("X_MTcp").Eval(c).GetAsMatrix4() for s, c in zip(systems, contexts)]
            np.testing.assert_array_equal(X[1], X[0])
    # the generators are in the same state: every draw happened in the same order
    assert systems[1]._rng.bit_generator.state == systems[0]._rng.bit_generator.state


def _with_old_systems(monkeypatch):
    """Makes make_station build the earlier controller and sensor (in the current wiring; the earlier controller's
    own stored τ_g feeds the plant)."""
    monkeypatch.setattr(station_module, "CartesianController", OldCartesianController)
    monkeypatch.setattr(station_module, "FtSensor", OldFtSensor)
    monkeypatch.setattr(OldCartesianController, "gravity_from_q_d", False, raising=False)


def _closed_loop(config, fixed, duration, checkpoints, arms=("fanuc",), fts=("ft",)):
    station = make_station(config)
    kinds = {type(station.GetSubsystemByName(f"{arm}.controller")) for arm in arms} | \
        {type(station.GetSubsystemByName(ft)) for ft in fts}
    assert kinds in ({CartesianController, FtSensor}, {OldCartesianController, OldFtSensor}), kinds
    sim = Simulator(station)
    ctx = sim.get_mutable_context()
    for name, value in fixed.items():
        station.GetInputPort(name).FixValue(ctx, value)
    sim.Initialize()
    record = []
    for t in np.linspace(duration / checkpoints, duration, checkpoints):
        sim.AdvanceTo(t)
        row = {"plant.state": station.GetOutputPort("plant.state").Eval(ctx).copy()}
        for arm in arms:
            row[f"{arm}.position_commanded"] = station.GetOutputPort(f"{arm}.position_commanded").Eval(ctx).copy()
            row[f"{arm}.X_WTcp"] = station.GetOutputPort(f"{arm}.X_WTcp").Eval(ctx).GetAsMatrix4()
        for ft in fts:
            for port in ("wrench_tcp", "wrench_sensor", "wrench_measured"):
                row[f"{ft}.{port}"] = station.GetOutputPort(f"{ft}.{port}").Eval(ctx).copy()
        record.append(row)
    return record


def _compare_records(new, old):
    assert len(new) == len(old)
    for a, b in zip(new, old):
        for key in b:
            _close(a[key], b[key], 20.0 if "wrench" in key else 1.0, rtol=1e-8)


def test_station_press_on_a_plate_equals_the_earlier_implementation(monkeypatch):
    """Closed loop with contact: force mode pressing the peg on a plate with a noisy, biased, tared Mini45, at 1 ms."""
    probe = make_station(StationConfig(time_step=1e-3, hole=HoleConfig(enabled=False)))
    X = probe.GetOutputPort("fanuc.X_WTcp").Eval(probe.CreateDefaultContext())
    top = X.translation()[2] - 0.0005
    plate = ObjectConfig(name="plate", shape="box", size=[0.1, 0.1, 0.02],
                         xyz=[X.translation()[0], X.translation()[1], top - 0.01], welded=True, mu=0.3)
    config = StationConfig(time_step=1e-3, hole=HoleConfig(enabled=False), objects=[plate], ft=mini45(seed=11))
    fixed = {"fanuc.twist_command": np.array([0.02, -0.01, 0.0, 0.001, 0.0, 0.0]),
             "fanuc.wrench_command": np.array([0, 0, 0, 0, 0, 10.0]),
             "fanuc.compliance": np.array([0, 0, 0, 0, 0, 2e-4])}
    new = _closed_loop(config, fixed, 0.6, 6)
    _with_old_systems(monkeypatch)
    old = _closed_loop(config, fixed, 0.6, 6)
    assert abs(new[-1]["ft.wrench_tcp"][5] + 10.0) < 1.5  # in contact, pressing
    _compare_records(new, old)


def test_two_arm_gripper_station_equals_the_earlier_implementation(monkeypatch):
    """Two arms with grippers (their fingers enter τ_g), twists on both, X_WTcp read between chunks, at 1 ms."""
    config = StationConfig(time_step=1e-3, arms=2, tool="gripper", hole=HoleConfig(enabled=False), ft=mini45(seed=12))
    fixed = {"fanuc_left.twist_command": np.array([0.1, 0, -0.2, 0.05, 0.02, -0.03]),
             "fanuc_right.twist_command": np.array([-0.1, 0.1, 0, 0.0, -0.04, 0.03]),
             "fanuc_left.gripper_width_command": np.array([0.03]),
             "fanuc_right.gripper_width_command": np.array([0.05])}
    arms, fts = ("fanuc_left", "fanuc_right"), ("ft_left", "ft_right")
    new = _closed_loop(config, fixed, 0.4, 8, arms, fts)
    _with_old_systems(monkeypatch)
    old = _closed_loop(config, fixed, 0.4, 8, arms, fts)
    _compare_records(new, old)


def test_outputs_depend_on_state_only():
    """No output of the controller or the sensor has direct feedthrough from an input (the sampled-sensor loop is not
    an algebraic loop), except X_WTcp (state input) and wrench_measured (the plant inputs), as before; in the station,
    no exported output of theirs depends directly on an exported command input."""
    station, plant, config = _station("peg")
    for name in ("fanuc.controller", "ft"):
        system = station.GetSubsystemByName(name)
        for i in range(system.num_input_ports()):
            for o in range(system.num_output_ports()):
                out = system.get_output_port(o).get_name()
                expected = (out == "X_WTcp" and system.get_input_port(i).get_name() == "state") or \
                           out == "wrench_measured"
                assert system.HasDirectFeedthrough(i, o) == expected, (name, i, out)
    for i in range(station.num_input_ports()):
        for o in range(station.num_output_ports()):
            if station.get_output_port(o).get_name().split(".")[0] in ("fanuc", "ft"):
                assert not station.HasDirectFeedthrough(i, o), (station.get_input_port(i).get_name(),
                                                                 station.get_output_port(o).get_name())


def test_station_cpp_systems_give_the_leafsystem_outputs():
    """The station's C++ wrench_tcp (MatrixGain), position_commanded (Demultiplexer) and τ_g (InverseDynamics) equal
    the sensor's and controller's own ports."""
    station, plant, config = _station("peg")
    sim = Simulator(station)
    ctx = sim.get_mutable_context()
    station.GetInputPort("fanuc.twist_command").FixValue(ctx, np.array([0.1, -0.2, 0.1, 0.05, 0.02, -0.04]))
    sim.AdvanceTo(0.2)
    sensor, controller = station.GetSubsystemByName("ft"), station.GetSubsystemByName("fanuc.controller")
    sc, cc = sensor.GetMyContextFromRoot(ctx), controller.GetMyContextFromRoot(ctx)
    _close(station.GetOutputPort("ft.wrench_tcp").Eval(ctx), sensor.GetOutputPort("wrench_tcp").Eval(sc), 20.0,
           rtol=1e-12)
    np.testing.assert_array_equal(station.GetOutputPort("fanuc.position_commanded").Eval(ctx),
                                  controller.GetOutputPort("position_commanded").Eval(cc))
    ff = station.GetSubsystemByName("fanuc.gravity_feedforward_arm")
    np.testing.assert_array_equal(ff.get_output_port().Eval(ff.GetMyContextFromRoot(ctx)),
                                  controller.GetOutputPort("feedforward_torque").Eval(cc))


def test_maths_helpers_equal_the_earlier_ones():
    from pydrake.math import RollPitchYaw

    rng = np.random.default_rng(5)
    X = RigidTransform(RollPitchYaw(rng.uniform(-3, 3, 3)), rng.normal(0, 0.1, 3))
    T_M = wrench.wrench_transform_to_tcp(X)
    for _ in range(50):
        w = rng.normal(0, 10, 6)
        _close(T_M @ w, _old_wrench_sensor_to_tcp(w, X), 10.0, rtol=1e-12)
        R = RollPitchYaw(rng.uniform(-3, 3, 3)).ToRotationMatrix()
        m, p = rng.uniform(0.1, 2), rng.normal(0, 0.05, 3)
        _close(wrench.gravity_wrench(m, p, R), _old_gravity_wrench(m, p, R), 10.0, rtol=1e-12)
        _close(wrench.gravity_wrench_matrix(m, p) @ (R.matrix().T @ [0, 0, -9.81]), _old_gravity_wrench(m, p, R), 10.0,
               rtol=1e-12)
        V = rng.normal(0, 1, 6) * rng.choice([0.1, 3.0])
        np.testing.assert_allclose(cartesian.clamp_twist(V, 1.0, 0.25), _old_clamp_twist(V, 1.0, 0.25), rtol=1e-15)
        W_cmd, W_env, c = rng.normal(0, 5, 6), rng.normal(0, 5, 6), np.abs(rng.normal(0, 1e-3, 6))
        np.testing.assert_allclose(cartesian.twist_command(V, W_cmd, W_env, c, 1.0, 0.25),
                                   _old_clamp_twist(_old_admittance_twist(V, W_cmd, W_env, c), 1.0, 0.25), rtol=1e-15)
        J = rng.normal(size=(6, 6))
        q, lo, hi = rng.uniform(-1, 1, 6), -np.ones(6) * 1.001, np.ones(6) * 1.001
        vmax = rng.uniform(0.5, 3, 6)
        a = cartesian.joint_velocity_for_twist(J, V, q, lo, hi, vmax, 0.01)
        b = _old_joint_velocity_for_twist(J, V, q, lo, hi, vmax, 0.01)
        _close(a[0], b[0], 1.0, rtol=1e-12)
        assert a[1] == b[1]
