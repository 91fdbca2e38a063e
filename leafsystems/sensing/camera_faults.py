"""Depth-camera faults (issue #19): frames dropped or delayed on their way from the camera to a skill.

A camera streams frames k = 1, 2, … at a fixed period (frame k at t = k · period).  With faults on, each frame k is
independently

* **dropped** with probability ``drop_rate``: no cloud reaches the skill (an empty cloud, as a driver's missed
  frame; the skill sees fewer points than it needs and flags itself unhealthy);
* otherwise **delayed** with probability ``delay_rate`` when ``delay_frames`` = d > 0: the skill receives frame
  k − d's cloud at frame k (a stale frame from a lagging pipeline; none if k − d < 1, then it is a missed frame).

The draws of frame k on stream s (e.g. a camera's index) are two uniforms of ``default_rng([seed, s, k])``, so a
frame's fault depends on (seed, s, k) only: the same in a LeafSystem in the loop and in an offline replay of the
frames (:func:`frame_faults`, :func:`apply_camera_faults`).  Off (``drop_rate`` = 0 and ``delay_frames`` = 0) no
draw is made and the clouds pass unchanged; :class:`CameraFaults` is then the identity (its builders leave it out).
"""

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem

__all__ = ["CameraFaultConfig", "frame_fault", "frame_faults", "apply_camera_faults", "CameraFaults"]


@dataclass
class CameraFaultConfig:
    """Dropped and delayed depth frames (module docstring); all off by default.

    Attributes
    ----------
    drop_rate : float in [0, 1)
        Probability that a frame is lost (no cloud).
    delay_frames : int >= 0
        A delayed frame delivers the cloud of this many frames before (0: no delays).
    delay_rate : float in [0, 1]
        Probability that a frame that is not dropped is delayed, when ``delay_frames`` > 0 (1: a constant latency).
    seed : int
        Base seed of the draws (frame k of stream s: ``default_rng([seed, s, k])``).
    """

    drop_rate: float = 0.0
    delay_frames: int = 0
    delay_rate: float = 1.0
    seed: int = 0

    @property
    def enabled(self) -> bool:
        """True if any frame can be dropped or delayed."""
        return self.drop_rate > 0 or (self.delay_frames > 0 and self.delay_rate > 0)

    def validate(self) -> None:
        """ValueError naming a bad field."""
        r = self.drop_rate
        if isinstance(r, bool) or not isinstance(r, (int, float, np.number)) or not (math.isfinite(r) and 0 <= r < 1):
            raise ValueError(f"CameraFaultConfig.drop_rate must be a number in [0, 1), got {r!r}")
        d = self.delay_frames
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
            raise ValueError(f"CameraFaultConfig.delay_frames must be an integer >= 0 (frames), got {d!r}")
        r = self.delay_rate
        if isinstance(r, bool) or not isinstance(r, (int, float, np.number)) or not (math.isfinite(r) and 0 <= r <= 1):
            raise ValueError(f"CameraFaultConfig.delay_rate must be a number in [0, 1], got {r!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"CameraFaultConfig.seed must be an integer >= 0, got {self.seed!r}")


def frame_fault(config: CameraFaultConfig, k: int, stream: int = 0) -> tuple[bool, int]:
    """Frame k's fault on ``stream``: (dropped, delay in frames; 0 if dropped or on time)."""
    if not config.enabled:
        return False, 0
    u = np.random.default_rng([int(config.seed), int(stream), int(k)]).random(2)
    if u[0] < config.drop_rate:
        return True, 0
    return False, (int(config.delay_frames) if config.delay_frames > 0 and u[1] < config.delay_rate else 0)


def frame_faults(config: CameraFaultConfig, frames, stream: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`frame_fault` of every frame index in ``frames`` (F,): (dropped (F,) bool, delay (F,) int)."""
    out = [frame_fault(config, k, stream) for k in frames]
    return np.array([o[0] for o in out], bool), np.array([o[1] for o in out], int)


def apply_camera_faults(clouds: list, config: CameraFaultConfig, first_frame: int = 1, stream: int = 0
                        ) -> tuple[list, dict]:
    """The clouds a skill receives from the frames ``clouds`` (a list of (M_k, 3) arrays, or of tuples whose first
    entry is one: frame ``first_frame`` + i at position i).

    A dropped frame becomes an empty (0, 3) array, a delayed one the entry of ``delay_frames`` positions before (the
    rest of a tuple entry, e.g. an occluder, stays the current frame's); a delayed frame before the first becomes
    empty.  Returns (the delivered list, {"dropped": (F,) bool, "delay": (F,) int, "missing": (F,) bool, the frames
    that deliver no cloud}).
    """
    config.validate()
    F = len(clouds)
    dropped, delay = frame_faults(config, range(first_frame, first_frame + F), stream)
    empty = np.zeros((0, 3))
    out, missing = [], np.zeros(F, bool)
    for i, c in enumerate(clouds):
        tup = isinstance(c, tuple)
        j = i - delay[i]
        if dropped[i] or j < 0:
            P = empty
            missing[i] = True
        else:
            P = clouds[j][0] if tup else clouds[j]
        out.append((P, *c[1:]) if tup else P)
    return out, {"dropped": dropped, "delay": delay, "missing": missing}


def _point_cloud(P: np.ndarray) -> PointCloud:
    P = np.asarray(P, np.float32).reshape(-1, 3)
    pc = PointCloud(len(P), Fields(BaseField.kXYZs))
    pc.mutable_xyzs()[:] = P.T
    return pc


class CameraFaults(LeafSystem):
    """A camera's frame stream with the faults of :class:`CameraFaultConfig` between the camera and a skill.

    Input
    -----
    point_cloud : abstract PointCloud (any frame, m): the camera's cloud now.

    State (abstract, only with ``delay_frames`` > 0)
    -----
    the clouds of the last ``delay_frames`` + 1 frames, {frame index: (M, 3) array}, pushed by a periodic update at
    every frame time k · period (k ≥ 1).

    Outputs
    -------
    point_cloud : abstract PointCloud: at time t, frame k = round(t / period): empty if frame k is dropped (or
        delayed before the first frame), frame k − d's cloud if it is delayed by d, else the input; the same before
        and after frame k's push at k · period (an update event at that time sees the buffer before it).
    healthy : (1,) 1.0 if frame k is delivered on time, 0.0 if it is dropped or delayed.
    """

    def __init__(self, config: CameraFaultConfig, period: float, stream: int = 0):
        super().__init__()
        config.validate()
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period must be a frame period > 0 (s), got {period!r}")
        self._config, self._period, self._stream = config, float(period), int(stream)
        self._in = self.DeclareAbstractInputPort("point_cloud", AbstractValue.Make(PointCloud()))
        self._buffer = None
        if config.delay_frames > 0:
            self._buffer = self.DeclareAbstractState(AbstractValue.Make({}))
            self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, self._period, self._push)
        self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc)
        self.DeclareVectorOutputPort("healthy", 1, self._calc_healthy)
        self._empty = _point_cloud(np.zeros((0, 3)))

    def frame(self, context) -> int:
        """The frame index at the context's time, round(t / period)."""
        return int(round(context.get_time() / self._period))

    def fault(self, context) -> tuple[bool, int]:
        """The current frame's (dropped, delay) (:func:`frame_fault`)."""
        return frame_fault(self._config, self.frame(context), self._stream)

    def _push(self, context, state):
        k = self.frame(context)
        buf = dict(context.get_abstract_state(int(self._buffer)).get_value())
        buf[k] = self._in.Eval(context).xyzs().T.astype(float).copy()
        for old in [j for j in buf if j < k - self._config.delay_frames]:  # frame k − d is read until frame k + 1
            del buf[old]
        state.get_mutable_abstract_state(int(self._buffer)).set_value(buf)

    def _calc(self, context, output):
        dropped, delay = self.fault(context)
        if dropped:
            output.set_value(self._empty)
        elif delay > 0:
            buf = context.get_abstract_state(int(self._buffer)).get_value()
            P = buf.get(self.frame(context) - delay)
            output.set_value(self._empty if P is None else _point_cloud(P))
        else:
            output.set_value(self._in.Eval(context))

    def _calc_healthy(self, context, output):
        dropped, delay = self.fault(context)
        output.SetFromVector([0.0 if dropped or delay > 0 else 1.0])
