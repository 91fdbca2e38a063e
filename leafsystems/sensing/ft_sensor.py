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

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from leafsystems.sensing.wrench import gravity_wrench, gravity_wrench_matrix, lowpass_gain, wrench_transform_to_tcp

__all__ = ["FtSensorConfig", "FtSensor", "DropoutProcess", "mini45"]


@dataclass
class FtSensorConfig:
    """ATI Mini45-like sensor: 1 kHz, first-order low-pass τ = 5 ms; white noise, a bias and a tare.

    The bias is ``bias`` plus, per axis, a uniform draw in ±``bias_range`` = [N·m, N] from the sensor's ``seed`` (an
    offset not zeroed since the last tool change).  With ``tare_samples`` > 0 the sensor is tared at initialisation,
    as before every real insertion: it averages that many noisy readings of the initial (resting, contact-free) state
    and removes their mean from every later reading (the trials start at rest in free space).  :func:`mini45` gives
    the datasheet resolution as noise.

    The random draws, all from one ``numpy.random.default_rng(seed)`` per sensor, come in this order: the bias (6
    uniforms) at construction, the tare (``tare_samples`` × 6 normals) at each initialisation, one normal (6,) per
    update.

    Faults (all off by default; off, they change no draw and no output): ``dropout_rate`` > 0 makes the sensor drop
    samples in bursts, as a lost packet of a real sensor's stream: a fraction ``dropout_rate`` of the updates (over a
    long run), in bursts of a uniform number of periods in [``dropout_min_s``, ``dropout_max_s``]
    (:class:`DropoutProcess`; a healthy update separates two bursts).  During a burst ``wrench_sensor`` and
    ``wrench_tcp`` are NaN (the driver's missing sample), ``healthy`` is 0 and the low-pass holds its last state; the
    noise is drawn as without the dropout, so that the noise sequence is unchanged.  The bursts are drawn from their
    own generator, ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(1,)))``.  ``bias_step`` (6, [τ; f]) is
    added to every reading from the first update at or after ``bias_step_time`` (s) on (e.g. a thermal drift or a
    knock mid-insertion; the tare taken before does not remove it).
    """

    #: The fault options, with the values that turn them off (:func:`diagrams.insertion_rig._demo_key` leaves them
    #: out of a cache key at these values).
    FAULTS_OFF: ClassVar[dict] = {"dropout_rate": 0.0, "dropout_min_s": 1e-3, "dropout_max_s": 20e-3,
                                  "bias_step": [0.0] * 6, "bias_step_time": 0.0}

    period: float = 1e-3
    filter_time_constant: float = 5e-3  # s; 0 disables the low-pass
    noise_force_std: float = 0.0  # N (Mini45 SI-290-10 resolution 1/16 N)
    noise_torque_std: float = 0.0  # N·m (1/752 N·m)
    bias: list[float] = field(default_factory=lambda: [0.0] * 6)  # [τ; f] added to the reading
    bias_range: list[float] = field(default_factory=lambda: [0.0, 0.0])  # N·m, N: uniform per-axis bias half-width
    tare_samples: int = 0  # readings averaged at rest for the tare (0: no tare)
    gravity_compensation: bool = True
    seed: int = 0
    dropout_rate: float = 0.0  # fraction of the updates in a dropout (0: none)
    dropout_min_s: float = 1e-3  # s, shortest burst
    dropout_max_s: float = 20e-3  # s, longest burst
    bias_step: list[float] = field(default_factory=lambda: [0.0] * 6)  # [τ; f] added from bias_step_time on
    bias_step_time: float = 0.0  # s


class DropoutProcess:
    """The dropout bursts of :class:`FtSensorConfig`: :meth:`step` says whether one update's sample is lost.

    A burst lasts L updates, L uniform in {``n_min`` … ``n_max``}; the update after a burst is never lost (bursts do
    not merge), and each later one starts a burst with probability p.  The fraction of lost updates of this
    alternating renewal process is L̄ / (L̄ + 1/p) with L̄ = (n_min + n_max)/2, so p = r / (L̄ (1 − r)) makes it
    ``rate`` = r (r ≤ L̄ / (L̄ + 1), where p = 1).  Draws from ``rng``: one uniform per update outside a burst but the
    first one after it, one integer at each burst's start.
    """

    def __init__(self, rate: float, n_min: int, n_max: int, rng: np.random.Generator):
        if not (1 <= n_min <= n_max):
            raise ValueError(f"dropout burst lengths must satisfy 1 <= n_min <= n_max, got {n_min}, {n_max}")
        mean = 0.5 * (n_min + n_max)
        if not (math.isfinite(rate) and 0.0 <= rate <= mean / (mean + 1.0)):
            raise ValueError(f"dropout_rate must be in [0, {mean / (mean + 1.0):.4g}] for bursts of {n_min}-{n_max} "
                             f"updates, got {rate}")
        self.rate, self.n_min, self.n_max, self._rng = float(rate), int(n_min), int(n_max), rng
        self.p_start = rate / (mean * (1.0 - rate))

    def step(self, left: int) -> tuple[bool, int]:
        """One update: (whether its sample is lost, the new ``left``), given the previous call's ``left`` (0 at the
        start): the updates of the burst still to come, or −1 right after a burst."""
        if left > 0:
            return True, (left - 1 if left > 1 else -1)
        if left == 0 and self._rng.random() < self.p_start:
            n = int(self._rng.integers(self.n_min, self.n_max + 1))
            return True, (n - 1 if n > 1 else -1)
        return False, 0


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
    Discrete state: the filtered wrench at Mo in M, (6,); health (1,); the tare offset (6,); with dropouts
    (``config.dropout_rate`` > 0) also the output wrench (6,: the filtered one, NaN during a dropout) and the updates
    left in the current burst (1,, :meth:`DropoutProcess.step`'s ``left``).
    Output ports:
        wrench_sensor: (6,) [τ; f] at the measurement frame origin Mo, expressed in M (N·m, N); NaN during a dropout.
        wrench_tcp: (6,) the same at the TCP, expressed in the TCP frame (Eq. 3.1): ``wrench_tcp_matrix @
            wrench_sensor``.
        X_MTcp: (abstract RigidTransform) pose of the TCP in the measurement frame.
        healthy: (1,) 1.0 while readings are finite; on a non-finite reading the last value is held and this is 0;
            0 during a dropout (whose wrench outputs are NaN).
        wrench_measured: (6,) the unfiltered, noise-free, bias-free wrench at Mo in M (the simulator's truth, for
            evaluations such as the sensor's rated range; no skill reads it; no fault reaches it).

    When every tool body is welded to the weld's child (peg, flange plate), the tool's spatial inertia about M is
    constant: it is computed once, and each reading evaluates only the orientation R_WM (a private plant context set
    to the state input's positions).  Otherwise (a gripper's fingers move) each reading also recomputes the spatial
    inertia at the current positions.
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
        self._T_TcpM = wrench_transform_to_tcp(self._X_MTcp)
        self._tool_bodies = [b.index() for b in (tool_bodies or [weld_joint.child_body()])]
        welded = {int(b.index()) for b in plant.GetBodiesWeldedTo(weld_joint.child_body())}
        self._G = None  # gravity_wrench_matrix of a rigid tool (None: recomputed per reading)
        if all(int(b) in welded for b in self._tool_bodies):
            M = plant.CalcSpatialInertia(self._plant_context, self._frame_M, self._tool_bodies)
            self._G = gravity_wrench_matrix(M.get_mass(), M.get_com())
        self._g_W = np.array([0.0, 0.0, -9.81])  # gravity_wrench's default
        self._G_z = None if self._G is None else self._G * self._g_W[2]
        self._config = config
        self._a = lowpass_gain(config.period, config.filter_time_constant)
        self._rng = np.random.default_rng(config.seed)
        self._noise_std = np.array([config.noise_torque_std] * 3 + [config.noise_force_std] * 3)
        self._noisy = bool(np.any(self._noise_std > 0))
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
        self._dropout = _dropout_process(config)
        self._bias_step, self._bias_step_time = _bias_step(config)
        self._one = np.ones(1)
        self._zero = np.zeros(1)
        self._zeros = np.zeros(6)
        self._nan = np.full(6, np.nan)

        self._reaction = self.DeclareAbstractInputPort(
            "reaction_forces", plant.get_reaction_forces_output_port().Allocate())
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._w = self.DeclareDiscreteState(6)
        self._health = self.DeclareDiscreteState(1)
        self._tare = self.DeclareDiscreteState(6)  # the offset removed from every reading
        self._out = self._w  # the state the wrench outputs show
        if self._dropout is not None:
            self._out = self.DeclareDiscreteState(6)  # the filtered wrench, NaN during a dropout
            self._burst = self.DeclareDiscreteState(1)  # DropoutProcess.step's ``left``
        self.DeclareStateOutputPort("wrench_sensor", self._out)
        self.DeclareVectorOutputPort("wrench_tcp", 6, self._calc_wrench_tcp,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._out)})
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

    @property
    def wrench_tcp_matrix(self) -> np.ndarray:
        """The (6, 6) map of Eq. (3.1), wrench_tcp = T wrench_sensor (:func:`wrench.wrench_transform_to_tcp`)."""
        return self._T_TcpM.copy()

    def measure(self, context) -> np.ndarray:
        """The unfiltered, noise-free reading [τ; f] at Mo in M for the plant inputs in ``context``."""
        F = self._reaction.Eval(context)[self._weld_index].get_coeffs()
        if not self._config.gravity_compensation:
            return -F
        return -(F + self._weight(context))

    def _weight(self, context) -> np.ndarray:
        """The tool's gravity wrench about Mo in M at the state input's positions, (6,)."""
        plant, ctx = self._plant, self._plant_context
        plant.SetPositionsAndVelocities(ctx, self._state.Eval(context))
        if self._G is not None:  # G R_WMᵀ g_W with g_W = (0, 0, g_z): R_WMᵀ g_W = g_z R_WM[2, :]
            return self._G_z @ self._frame_M.CalcRotationMatrixInWorld(ctx).matrix()[2]
        M = plant.CalcSpatialInertia(ctx, self._frame_M, self._tool_bodies)
        return gravity_wrench(M.get_mass(), M.get_com(), self._frame_M.CalcRotationMatrixInWorld(ctx), self._g_W)

    def _raw(self, context) -> np.ndarray:
        """One reading as the sensor's electronics give it: the measured wrench, the bias and the noise."""
        F = self._reaction.Eval(context)[self._weld_index].get_coeffs()
        w = self._bias - (F + self._weight(context)) if self._config.gravity_compensation else self._bias - F
        if self._noisy:
            w += self._rng.normal(0.0, 1.0, 6) * self._noise_std
        if self._bias_step is not None and context.get_time() >= self._bias_step_time:
            w += self._bias_step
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
        discrete_state.set_value(self._health, self._one)
        if self._dropout is not None:
            discrete_state.set_value(self._out, np.zeros(6))
            discrete_state.set_value(self._burst, self._zero)

    def _update(self, context, discrete_state):
        # Drake hands this handler the current discrete state in ``discrete_state``; it is updated in place.
        w = self._raw(context)  # drawn in a dropout too: the noise sequence does not depend on the dropouts
        w -= discrete_state.get_value(self._tare)
        if self._dropout is not None:
            lost, left = self._dropout.step(int(discrete_state.get_value(self._burst)[0]))
            discrete_state.set_value(self._burst, [float(left)])
            if lost:  # the driver reports a missing sample; the low-pass holds its state
                discrete_state.set_value(self._out, self._nan)
                discrete_state.set_value(self._health, self._zero)
                return
        y = discrete_state.get_mutable_value(self._w)
        if not math.isfinite(w.dot(self._zeros)):  # x·0 is NaN for a non-finite x, 0 otherwise
            if self._dropout is not None:
                discrete_state.set_value(self._out, y)  # the held value, as without dropouts
            discrete_state.set_value(self._health, self._zero)
            return
        y += self._a * (w - y)  # the low-pass y ← y + a (u − y)
        if self._dropout is not None:
            discrete_state.set_value(self._out, y)
        discrete_state.set_value(self._health, self._one)

    def _calc_wrench_tcp(self, context, output: BasicVector):
        output.SetFromVector(self._T_TcpM @ context.get_discrete_state(self._out).get_value())

    def _calc_X_MTcp(self, context, output):
        output.set_value(self._X_MTcp)


def _dropout_process(config: FtSensorConfig) -> DropoutProcess | None:
    """The config's :class:`DropoutProcess` on its own generator (None without dropouts); ValueError naming a bad
    field."""
    rate = config.dropout_rate
    if isinstance(rate, bool) or not isinstance(rate, (int, float, np.number)) or not (
            math.isfinite(rate) and 0.0 <= rate < 1.0):
        raise ValueError(f"config.dropout_rate must be a number in [0, 1), got {rate!r}")
    lo, hi = config.dropout_min_s, config.dropout_max_s
    if not (math.isfinite(lo) and lo > 0):
        raise ValueError(f"config.dropout_min_s must be > 0 (s), got {lo!r}")
    if not (math.isfinite(hi) and hi >= lo):
        raise ValueError(f"config.dropout_max_s must be >= dropout_min_s = {lo} (s), got {hi!r}")
    n_min = max(1, math.ceil(lo / config.period - 1e-9))  # whole periods within [lo, hi]
    n_max = math.floor(hi / config.period + 1e-9)
    if n_max < n_min:
        raise ValueError(f"config.dropout_min_s, dropout_max_s = [{lo}, {hi}] s hold no whole number of periods "
                         f"({config.period} s)")
    mean = 0.5 * (n_min + n_max)
    if rate > mean / (mean + 1.0):
        raise ValueError(f"config.dropout_rate must be <= {mean / (mean + 1.0):.4g} for bursts of {lo}-{hi} s (a "
                         f"healthy sample separates two bursts), got {rate}")
    if rate == 0:
        return None
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(1,)))
    return DropoutProcess(rate, n_min, n_max, rng)


def _bias_step(config: FtSensorConfig) -> tuple[np.ndarray | None, float]:
    """(the step (6,), or None if it is zero; its time); ValueError naming a bad field."""
    step = np.asarray(config.bias_step, float)
    if step.shape != (6,) or not np.all(np.isfinite(step)):
        raise ValueError(f"config.bias_step must be 6 finite numbers [τ; f], got {config.bias_step}")
    t = config.bias_step_time
    if not (isinstance(t, (int, float, np.number)) and math.isfinite(t) and t >= 0):
        raise ValueError(f"config.bias_step_time must be a finite time >= 0 (s), got {t!r}")
    return (step if np.any(step != 0) else None), float(t)
