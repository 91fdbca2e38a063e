"""Human demonstrations of insertion turned into training data for the learned admittance (dissertation Sec. 3.2).

A :class:`Demonstration` is what a hand-held demonstration device records (Fig. 3.3b): the F/T sensor's wrench stream
and the motion-capture twist stream, each with its own clock.  Processing (Sec. 3.2) turns it into paired samples:

1. the wrench at the sensor is moved to the TCP by Eq. (3.1) (:func:`wrench_to_tcp`, which reuses
   :func:`leafsystems.sensing.wrench.wrench_sensor_to_tcp`);
2. the two rates (F/T 1 kHz, motion capture 960 Hz) are brought onto one uniform clock by linear interpolation
   (:func:`synchronize`);
3. both streams are smoothed by a centred moving average (:func:`moving_average`);
4. demonstrations of different speeds may be aligned onto a reference's time base by dynamic time warping
   (:func:`dtw`, :func:`warp_onto`);
5. :func:`training_data` stacks the result into ``W (N, 6)``, ``V (N, 4)`` for
   :func:`leafsystems.admittance.gmr.fit_gmr`.

Conventions (those of :mod:`leafsystems.admittance.gmr`)
--------------------------------------------
- Wrench 6-vectors in Drake's ``SpatialForce`` order ``[τx, τy, τz, fx, fy, fz]`` (N·m, N): the wrench **of the
  environment on the tool**.  Raw samples ``W_S`` are about the sensor's measurement-frame origin Mo, expressed in M.
- Twist 6-vectors in Drake's ``SpatialVelocity`` order ``[ωx, ωy, ωz, vx, vy, vz]`` (rad/s, m/s): the TCP's twist,
  expressed in the TCP frame T.
- ``X_MTcp``: pose of the TCP frame in the sensor frame M (translation ``p_MTcp`` = the offset
  ``[x_sp, y_sp, z_sp]`` of Eq. 3.1).
- Training outputs ``[v_x, v_y, ω_x, ω_y]`` (:data:`leafsystems.admittance.gmr.OUTPUT_NAMES`).

Eq. (3.1) is correct as printed: its rows give ``M_P = M_S + [[0, z, −y], [−z, 0, x], [y, −x, 0]] F = M_S − p_SP × F``
(F the force, M the moment at O_S; it writes ``[F; M]``, the order here is ``[τ; f]``) for a TCP frame parallel to the
sensor frame; :func:`leafsystems.sensing.wrench.wrench_sensor_to_tcp` also rotates into T when it is not.

CSV format of a recording (:func:`load_demonstration_csv`, :func:`save_demonstration_csv`)
----------------------------------------------------------------------------------------
One UTF-8 file per demonstration, comma separated.  Optional leading comment lines::

    # X_MTcp: px py pz qw qx qy qz        (translation in m, unit quaternion w-first; pose of T in M)
    # metadata: {"operator": "A", ...}    (a JSON object)

then the header line, exactly ``stream,t,c0,c1,c2,c3,c4,c5``, then one sample per line:

- ``wrench,t,τx,τy,τz,fx,fy,fz`` — F/T sample at the sensor (Mo, in M): t in s, torques in N·m, forces in N;
- ``twist,t,ωx,ωy,ωz,vx,vy,vz`` — motion-capture TCP twist in T: t in s, rad/s, m/s;
- ``depth,t,d,0,0,0,0,0`` — optional, at the twist stream's times: the TCP's depth below the hole's top face, m.

Lines of the two streams may interleave in any order; within each stream ``t`` must increase strictly.  Both
streams need ≥ 2 samples; every value must be a finite number.  Without an ``# X_MTcp`` line the loader needs the
``X_MTcp`` argument (it overrides the file's line when given).  Any violation raises ``ValueError`` naming the file
and line number.  Saving writes a temporary file in the target folder and renames it over the target (atomic).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from leafsystems.sensing.wrench import wrench_sensor_to_tcp
from leafsystems.common.io import atomic_write_text
from leafsystems.admittance.gmr import OUTPUT_NAMES, TWIST_NAMES

__all__ = [
    "Demonstration", "SyncedDemonstration", "wrench_to_tcp", "synchronize", "moving_average", "DtwResult", "dtw",
    "warp_onto", "process", "training_data", "load_demonstration_csv", "save_demonstration_csv",
]

_OUTPUT_COLUMNS = [TWIST_NAMES.index(n) for n in OUTPUT_NAMES]  # [v_x, v_y, ω_x, ω_y] out of [ω; v]
_CSV_HEADER = "stream,t,c0,c1,c2,c3,c4,c5"


def _check_stream(t, X, t_name: str, x_name: str, ncols: int | None = 6) -> tuple[np.ndarray, np.ndarray]:
    """Validates a sampled stream: t (n,) finite, strictly increasing, n ≥ 2; X (n, ncols) finite (any width and
    (n,) promoted to (n, 1) when ``ncols`` is None)."""
    t = np.asarray(t, dtype=float)
    X = np.asarray(X, dtype=float)
    if ncols is None and X.ndim == 1:
        X = X[:, None]
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"{t_name} must have shape (n,) with n ≥ 2, got {t.shape}")
    if X.ndim != 2 or X.shape[0] != t.size or (ncols is not None and X.shape[1] != ncols):
        raise ValueError(f"{x_name} must have shape ({t.size}, {ncols or 'd'}) (one row per entry of {t_name}), "
                         f"got {X.shape}")
    for name, a in ((t_name, t), (x_name, X)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or inf")
    if not np.all(np.diff(t) > 0):
        raise ValueError(f"{t_name} must increase strictly (first violation at index "
                         f"{int(np.argmax(np.diff(t) <= 0)) + 1})")
    return t, X


@dataclass
class Demonstration:
    """One raw recording of the demonstration device.

    Attributes
    ----------
    t_w : (n,) F/T sample times (s), strictly increasing.
    W_S : (n, 6) wrench of the environment on the tool at the sensor, ``[τ; f]`` about Mo in M (N·m, N).
    t_v : (m,) motion-capture sample times (s), strictly increasing, same clock as ``t_w``.
    V : (m, 6) TCP twist ``[ω; v]`` in the TCP frame (rad/s, m/s).
    X_MTcp : pose of the TCP in the sensor frame M (Eq. 3.1's offset, plus a rotation if any).
    metadata : free-form, JSON-serialisable (operator, initial misalignment, ...).
    depth : (m,) or None, the insertion depth of the TCP below the hole's top face (m) at the motion-capture times
        (an extra gate input of a depth-gated GMR, :mod:`leafsystems.admittance.gmr`).
    """

    t_w: np.ndarray
    W_S: np.ndarray
    t_v: np.ndarray
    V: np.ndarray
    X_MTcp: RigidTransform = field(default_factory=RigidTransform)
    metadata: dict[str, Any] = field(default_factory=dict)
    depth: np.ndarray | None = None

    def __post_init__(self):
        self.t_w, self.W_S = _check_stream(self.t_w, self.W_S, "t_w", "W_S")
        self.t_v, self.V = _check_stream(self.t_v, self.V, "t_v", "V")
        if self.depth is not None:
            self.depth = _check_stream(self.t_v, self.depth, "t_v", "depth", ncols=None)[1][:, 0]
        if not isinstance(self.X_MTcp, RigidTransform):
            raise ValueError(f"X_MTcp must be a pydrake RigidTransform, got {type(self.X_MTcp).__name__}")
        if not isinstance(self.metadata, dict):
            raise ValueError(f"metadata must be a dict, got {type(self.metadata).__name__}")


@dataclass
class SyncedDemonstration:
    """A processed demonstration: TCP wrench and TCP twist on one uniform clock.

    Attributes
    ----------
    t : (k,) common clock (s).
    W : (k, 6) wrench of the environment on the tool at the TCP, in T, ``[τ; f]`` (N·m, N).
    V : (k, 6) TCP twist ``[ω; v]`` in T (rad/s, m/s).
    metadata : carried over from the :class:`Demonstration`, plus processing parameters.
    """

    t: np.ndarray
    W: np.ndarray
    V: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    depth: np.ndarray | None = None  # (k,) m, when the recording has it

    def __post_init__(self):
        self.t, self.W = _check_stream(self.t, self.W, "t", "W")
        _, self.V = _check_stream(self.t, self.V, "t", "V")
        if self.depth is not None:
            self.depth = _check_stream(self.t, self.depth, "t", "depth", ncols=None)[1][:, 0]


def wrench_to_tcp(W_S, X_MTcp: RigidTransform) -> np.ndarray:
    """Eq. (3.1) on a batch: each sensor wrench ``[τ; f]`` (about Mo, in M) moved to the TCP and expressed in T.

    The map is linear, so its 6 × 6 matrix is built by applying
    :func:`leafsystems.sensing.wrench.wrench_sensor_to_tcp` to the unit wrenches, then applied to all rows at once.

    Parameters
    ----------
    W_S : (n, 6) or (6,) wrenches at the sensor.
    X_MTcp : pose of the TCP in the sensor frame.

    Returns
    -------
    (n, 6) or (6,) wrenches at the TCP in T.
    """
    W_S = np.asarray(W_S, dtype=float)
    if W_S.shape[-1:] != (6,) or W_S.ndim > 2:
        raise ValueError(f"W_S must have shape (6,) or (n, 6), got {W_S.shape}")
    if not np.all(np.isfinite(W_S)):
        raise ValueError("W_S contains NaN or inf")
    T = np.column_stack([wrench_sensor_to_tcp(e, X_MTcp) for e in np.eye(6)])  # (6, 6): w_Tcp = T w_S
    return W_S @ T.T


def _median_rate(t: np.ndarray) -> float:
    return 1.0 / float(np.median(np.diff(t)))


def synchronize(t_w, W, t_v, V, rate: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resamples two streams onto one uniform clock by linear interpolation (Sec. 3.2).

    The clock runs from ``max(t_w[0], t_v[0])`` in steps of ``1/rate`` up to ``min(t_w[-1], t_v[-1])`` — only where
    both streams have data, so nothing is extrapolated.

    Parameters
    ----------
    t_w : (n,) wrench times (s), strictly increasing;  W : (n, d_w).
    t_v : (m,) twist times (s), strictly increasing;  V : (m, d_v).
    rate : common rate (Hz); default the lower of the two streams' median rates (no upsampling of the slower one).

    Returns
    -------
    t : (k,) the common clock;  W_k : (k, d_w);  V_k : (k, d_v).
    """
    t_w, W = _check_stream(t_w, W, "t_w", "W", ncols=None)
    t_v, V = _check_stream(t_v, V, "t_v", "V", ncols=None)
    if rate is None:
        rate = min(_median_rate(t_w), _median_rate(t_v))
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be finite and > 0, got {rate}")
    t0, t1 = max(t_w[0], t_v[0]), min(t_w[-1], t_v[-1])
    if t1 <= t0:
        raise ValueError(f"the streams do not overlap in time (wrench [{t_w[0]}, {t_w[-1]}] s, "
                         f"twist [{t_v[0]}, {t_v[-1]}] s)")
    k = int(np.floor((t1 - t0) * rate * (1 + 1e-12))) + 1
    if k < 2:
        raise ValueError(f"the overlap {t1 - t0} s holds fewer than 2 samples at rate {rate} Hz")
    t = t0 + np.arange(k) / rate

    def interp(ts, X):
        return np.column_stack([np.interp(t, ts, X[:, c]) for c in range(X.shape[1])])

    return t, interp(t_w, W), interp(t_v, V)


def moving_average(X, window: int | None = None, *, window_s: float | None = None,
                   dt: float | None = None) -> np.ndarray:
    """Centred moving average along axis 0 (no phase lag).

    Give the window either in samples (``window``, an odd integer ≥ 1) or in seconds (``window_s`` with the sample
    period ``dt``; the window is then the odd sample count nearest ``window_s / dt``).

    Ends: the window **shrinks symmetrically** near the ends — sample i averages the ``2h_i + 1`` samples centred on
    it with ``h_i = min(h, i, n − 1 − i)`` — so the first and last samples are left as they are, the output has the
    input's length, and constant and linear signals pass unchanged everywhere.  In the interior, white noise of
    variance σ² comes out with variance σ²/window.

    Parameters
    ----------
    X : (n,) or (n, d).

    Returns
    -------
    Same shape as ``X``.
    """
    X = np.asarray(X, dtype=float)
    if X.ndim not in (1, 2) or X.shape[0] == 0:
        raise ValueError(f"X must have shape (n,) or (n, d) with n ≥ 1, got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("X contains NaN or inf")
    if (window is None) == (window_s is None):
        raise ValueError("give exactly one of window (samples) or window_s (seconds, with dt)")
    if window_s is not None:
        if dt is None or not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 when window_s is given, got {dt}")
        if not (np.isfinite(window_s) and window_s > 0):
            raise ValueError(f"window_s must be finite and > 0, got {window_s}")
        window = max(1, 2 * int(round((window_s / dt - 1) / 2)) + 1)
    if not (isinstance(window, (int, np.integer)) and window >= 1 and window % 2 == 1):
        raise ValueError(f"window must be an odd integer ≥ 1 (centred), got {window!r}")
    n, h = X.shape[0], int(window) // 2
    i = np.arange(n)
    hw = np.minimum(h, np.minimum(i, n - 1 - i))
    S = np.concatenate([np.zeros((1,) + X.shape[1:]), np.cumsum(X, axis=0)])
    width = (2 * hw + 1).reshape((-1,) + (1,) * (X.ndim - 1))
    return (S[i + hw + 1] - S[i - hw]) / width


@dataclass(frozen=True)
class DtwResult:
    """Result of :func:`dtw`.

    Attributes
    ----------
    path : (L, 2) int — index pairs (i into ``a``, j into ``b``) from (0, 0) to (n − 1, m − 1), each step one of
        (1, 0), (0, 1), (1, 1).
    cost : the sum of the local distances ‖a_i − b_j‖ along the path (minimal over all admissible paths).
    """

    path: np.ndarray
    cost: float


def dtw(a, b, band: float | None = None) -> DtwResult:
    """Dynamic time warping (Sakoe & Chiba) of two sequences, O(n m) time, O(n m) bytes of memory.

    Minimises ``Σ_(i,j) ∈ path ‖a_i − b_j‖₂`` over monotone, continuous paths from (0, 0) to (n − 1, m − 1) with
    steps (1, 0), (0, 1), (1, 1) (each visited cell counted once, unweighted).  The recurrence
    ``D[i, j] = c[i, j] + min(D[i−1, j−1], D[i−1, j], D[i, j−1])`` is swept by anti-diagonals (vectorised); ties
    prefer the diagonal step.

    Parameters
    ----------
    a : (n,) or (n, d);  b : (m,) or (m, d) with the same d.
    band : optional Sakoe-Chiba band radius in samples of ``a``: only cells with
        ``|i − j s| ≤ band``, ``s = (n − 1)/(m − 1)``, are admissible (the band follows the diagonal of the n × m
        grid, so sequences of different lengths are allowed).  Must be ≥ max(1, s/2): that keeps consecutive columns
        of the band overlapping, so a path exists (narrower bands can disconnect the grid).

    Returns
    -------
    DtwResult
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a = a[:, None] if a.ndim == 1 else a
    b = b[:, None] if b.ndim == 1 else b
    if a.ndim != 2 or a.shape[0] == 0:
        raise ValueError(f"a must have shape (n,) or (n, d) with n ≥ 1, got {a.shape}")
    if b.ndim != 2 or b.shape[0] == 0 or b.shape[1] != a.shape[1]:
        raise ValueError(f"b must have shape (m,) or (m, {a.shape[1]}) with m ≥ 1, got {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("a or b contains NaN or inf")
    n, m = a.shape[0], b.shape[0]
    slope = (n - 1) / (m - 1) if m > 1 else 0.0
    if band is not None and not (np.isfinite(band) and band >= max(1.0, slope / 2)):
        raise ValueError(f"band must be ≥ max(1, (n − 1)/(2 (m − 1))) = {max(1.0, slope / 2):g} samples of a "
                         f"(or None), got {band}")
    step = np.full((n, m), -1, dtype=np.int8)  # 0: from (i−1, j−1), 1: from (i−1, j), 2: from (i, j−1)
    # Three rotating buffers hold diagonals d−2, d−1, d, indexed by i + 1 (index 0 is the i = −1 sentinel); the
    # virtual cell (−1, −1) has cost 0, so the first cell needs no special case.  Only the span written on a buffer's
    # previous use is reset, so a banded sweep costs O(band) per diagonal.
    bufs = [np.full(n + 1, np.inf) for _ in range(3)]
    bufs[-2 % 3][0] = 0.0
    span = {0: (0, -1), 1: (-1, -1), 2: (0, -1)}  # (lo, hi) of i last written in each buffer
    for d in range(n + m - 1):
        D2, D1, D = bufs[(d - 2) % 3], bufs[(d - 1) % 3], bufs[d % 3]
        plo, phi = span[d % 3]
        D[plo + 1:phi + 2] = np.inf
        lo, hi = max(0, d - m + 1), min(n - 1, d)
        if band is not None:  # |i − (d − i) s| ≤ band  ⇔  (d s − band)/(1 + s) ≤ i ≤ (d s + band)/(1 + s)
            lo = max(lo, int(np.ceil((d * slope - band) / (1 + slope))) - 1)
            hi = min(hi, int(np.floor((d * slope + band) / (1 + slope))) + 1)
        span[d % 3] = (lo, hi)
        if lo > hi:
            continue
        i = np.arange(lo, hi + 1)
        j = d - i
        diff = a[lo:hi + 1] - b[d - hi:d - lo + 1][::-1]
        c = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        if band is not None:
            c[np.abs(i - j * slope) > band] = np.inf
        diag, up, left = D2[lo:hi + 1], D1[lo:hi + 1], D1[lo + 1:hi + 2]  # (i−1, j−1), (i−1, j), (i, j−1)
        best_ul = np.minimum(up, left)
        D[lo + 1:hi + 2] = c + np.minimum(diag, best_ul)
        step[i, j] = np.where(diag <= best_ul, 0, np.where(up <= left, 1, 2))
    D1 = bufs[(n + m - 2) % 3]
    cost = float(D1[n])
    path = [(n - 1, m - 1)]
    i, j = n - 1, m - 1
    while (i, j) != (0, 0):
        k = step[i, j]
        i, j = (i - 1, j - 1) if k == 0 else (i - 1, j) if k == 1 else (i, j - 1)
        path.append((i, j))
    return DtwResult(np.array(path[::-1], dtype=int), cost)


def _features(demo: SyncedDemonstration, features, length: float) -> np.ndarray:
    if callable(features):
        F = np.asarray(features(demo), dtype=float)
        if F.ndim not in (1, 2) or F.shape[0] != demo.t.size:
            raise ValueError(f"features(demo) must return ({demo.t.size},) or ({demo.t.size}, d), got {F.shape}")
        return F
    if features == "wrench":  # [τ/L; f] in N
        return np.hstack([demo.W[:, :3] / length, demo.W[:, 3:]])
    if features == "twist":  # [L ω; v] in m/s
        return np.hstack([demo.V[:, :3] * length, demo.V[:, 3:]])
    raise ValueError(f"features must be 'wrench', 'twist' or a callable, got {features!r}")


def warp_onto(demo: SyncedDemonstration, reference: SyncedDemonstration, *, band: float | None = None,
              features: str | Callable[[SyncedDemonstration], np.ndarray] = "wrench",
              length: float = 0.02) -> SyncedDemonstration:
    """Aligns ``demo`` onto ``reference``'s time base by DTW (Sec. 3.2, "dynamic time warping ... to synchronize").

    DTW (:func:`dtw`, reference as ``a``, ``demo`` as ``b``) runs on ``features``:

    - ``"wrench"`` (default): ``[τ/L; f]`` in N — a slower demonstration meets the same contact events with the same
      wrenches, while its velocities are scaled;
    - ``"twist"``: ``[L ω; v]`` in m/s;
    - a callable ``demo -> (k,) or (k, d)``.

    The characteristic length ``L = length`` (m) puts torques and forces on one scale.  The default 0.02 m is the
    torque/force resolution ratio of an ATI Mini45 (1/752 N·m vs 1/16 N), so both carry about the same noise; it
    beats standardising each channel, where a near-constant channel (τ_z) is pure amplified noise (measured:
    ``docs/notes/admittance.md``).  Wherever the features are flat the alignment is undetermined to within the noise.

    Each reference instant i then gets the mean of the ``demo`` samples the path matches to it.  The values are not
    rescaled by the local time stretch: a training pair (w, ẋ) is what the demonstrator did at that wrench; warping
    changes only the instant it is attributed to.

    Returns
    -------
    SyncedDemonstration with ``t = reference.t`` and ``metadata["dtw_cost"]``.
    """
    if not (isinstance(demo, SyncedDemonstration) and isinstance(reference, SyncedDemonstration)):
        raise ValueError("demo and reference must be SyncedDemonstration (see process())")
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"length must be finite and > 0 (m), got {length}")
    res = dtw(_features(reference, features, length), _features(demo, features, length), band=band)
    i, j = res.path[:, 0], res.path[:, 1]
    count = np.bincount(i, minlength=reference.t.size)[:, None]

    def mean_over(X):
        return np.column_stack([np.bincount(i, weights=X[j, c], minlength=reference.t.size)
                                for c in range(X.shape[1])]) / count

    meta = {**demo.metadata, "dtw_cost": res.cost, "dtw_features": features if isinstance(features, str) else
            getattr(features, "__name__", "callable")}
    return SyncedDemonstration(reference.t.copy(), mean_over(demo.W), mean_over(demo.V), meta)


def process(demo: Demonstration, *, rate: float | None = None, window: int | None = None,
            window_s: float | None = None) -> SyncedDemonstration:
    """Sec. 3.2 on one recording: Eq. (3.1) → synchronisation (linear interpolation) → centred moving average.

    Parameters
    ----------
    rate : common clock rate (Hz), default the lower of the two recording rates (see :func:`synchronize`).
    window, window_s : moving-average window in samples of the common clock, or in seconds (see
        :func:`moving_average`); neither means no smoothing.
    """
    if not isinstance(demo, Demonstration):
        raise ValueError(f"demo must be a Demonstration, got {type(demo).__name__}")
    W_T = wrench_to_tcp(demo.W_S, demo.X_MTcp)
    V_in = demo.V if demo.depth is None else np.column_stack([demo.V, demo.depth])  # depth rides on the twist clock
    t, W, V = synchronize(demo.t_w, W_T, demo.t_v, V_in, rate)
    if window is not None or window_s is not None:
        dt = float(t[1] - t[0])
        W = moving_average(W, window, window_s=window_s, dt=dt)
        V = moving_average(V, window, window_s=window_s, dt=dt)
    meta = {**demo.metadata, "rate_hz": 1.0 / float(t[1] - t[0]), "window": window, "window_s": window_s}
    return SyncedDemonstration(t, W, V[:, :6], meta, None if demo.depth is None else V[:, 6])


def training_data(demos: Sequence[Demonstration | SyncedDemonstration], *, rate: float | None = None,
                  window: int | None = None, window_s: float | None = None, reference: int | None = None,
                  band: float | None = None, features="wrench", length: float = 0.02
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Stacks processed demonstrations into the regression data of :func:`leafsystems.admittance.gmr.fit_gmr`.

    Raw :class:`Demonstration` items are run through :func:`process` (``rate``, ``window``, ``window_s``);
    :class:`SyncedDemonstration` items are used as they are.  With ``reference`` (an index into ``demos``) every
    demonstration is first warped onto that one's time base by :func:`warp_onto` (``band``, ``features``,
    ``length``).

    Returns
    -------
    W : (N, 6) TCP wrenches ``[τx, τy, τz, fx, fy, fz]`` (N·m, N), the environment on the tool, in T.
    V : (N, 4) ``[v_x, v_y, ω_x, ω_y]`` (m/s, rad/s) in T (:data:`leafsystems.admittance.gmr.OUTPUT_NAMES`).
    """
    demos = list(demos)
    if not demos:
        raise ValueError("demos must hold at least one demonstration")
    synced = []
    for k, d in enumerate(demos):
        if isinstance(d, Demonstration):
            d = process(d, rate=rate, window=window, window_s=window_s)
        elif not isinstance(d, SyncedDemonstration):
            raise ValueError(f"demos[{k}] must be a Demonstration or SyncedDemonstration, got {type(d).__name__}")
        synced.append(d)
    if reference is not None:
        if not (isinstance(reference, (int, np.integer)) and 0 <= reference < len(synced)):
            raise ValueError(f"reference must be an index into demos (0 … {len(synced) - 1}), got {reference!r}")
        ref = synced[reference]
        synced = [d if k == reference else warp_onto(d, ref, band=band, features=features, length=length)
                  for k, d in enumerate(synced)]
    W = np.vstack([d.W for d in synced])
    V = np.vstack([d.V[:, _OUTPUT_COLUMNS] for d in synced])
    return W, V


# ------------------------------------------------------------------------------------------------------------------
# CSV (see the module docstring for the format)
# ------------------------------------------------------------------------------------------------------------------
def _X_to_text(X: RigidTransform) -> str:
    q = X.rotation().ToQuaternion()
    return " ".join(repr(float(v)) for v in (*X.translation(), q.w(), q.x(), q.y(), q.z()))


def _X_from_text(text: str, where: str) -> RigidTransform:
    try:
        v = np.array([float(s) for s in text.split()])
    except ValueError:
        raise ValueError(f"{where}: X_MTcp must be 7 numbers 'px py pz qw qx qy qz', got {text!r}") from None
    if v.shape != (7,) or not np.all(np.isfinite(v)) or abs(np.linalg.norm(v[3:]) - 1) > 1e-6:
        raise ValueError(f"{where}: X_MTcp must be 7 finite numbers 'px py pz qw qx qy qz' with a unit "
                         f"quaternion, got {text!r}")
    return RigidTransform(RotationMatrix(Quaternion(v[3:] / np.linalg.norm(v[3:]))), v[:3])


def load_demonstration_csv(path: str | os.PathLike, X_MTcp: RigidTransform | None = None) -> Demonstration:
    """Reads a recording in the CSV format of the module docstring.

    Parameters
    ----------
    path : the CSV file.
    X_MTcp : pose of the TCP in the sensor frame; overrides the file's ``# X_MTcp`` line, required if it has none.

    Raises
    ------
    ValueError naming the file and line for a malformed file.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()  # a BOM (spreadsheet export) is dropped
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot be read ({e})") from e
    X_file, metadata, header_seen = None, {}, False
    rows: dict[str, list[tuple[int, list[float]]]] = {"wrench": [], "twist": [], "depth": []}
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        where = f"{path}:{lineno}"
        if not line:
            continue
        if line.startswith("#"):
            key, _, value = line[1:].partition(":")
            key = key.strip()
            if key == "X_MTcp":
                X_file = _X_from_text(value, where)
            elif key == "metadata":
                try:
                    metadata = json.loads(value)
                except json.JSONDecodeError as e:
                    raise ValueError(f"{where}: metadata is not valid JSON ({e})") from e
                if not isinstance(metadata, dict):
                    raise ValueError(f"{where}: metadata must be a JSON object")
            continue
        fields = [s.strip() for s in line.split(",")]
        if not header_seen:
            if ",".join(fields) != _CSV_HEADER:
                raise ValueError(f"{where}: expected the header {_CSV_HEADER!r}, got {line!r}")
            header_seen = True
            continue
        if len(fields) != 8:
            raise ValueError(f"{where}: expected 8 columns ({_CSV_HEADER}), got {len(fields)}")
        if fields[0] not in rows:
            raise ValueError(f"{where}: unknown stream {fields[0]!r} (expected 'wrench', 'twist' or 'depth')")
        try:
            values = [float(s) for s in fields[1:]]
        except ValueError:
            bad = next(s for s in fields[1:] if not _is_float(s))
            raise ValueError(f"{where}: non-numeric value {bad!r}") from None
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{where}: NaN or infinite value")
        stream = rows[fields[0]]
        if stream and values[0] <= stream[-1][1][0]:
            raise ValueError(f"{where}: {fields[0]} time {values[0]} does not increase (previous "
                             f"{stream[-1][1][0]} at line {stream[-1][0]})")
        stream.append((lineno, values))
    if not header_seen:
        raise ValueError(f"{path}: no header line {_CSV_HEADER!r}")
    for name in ("wrench", "twist"):
        if len(rows[name]) < 2:
            raise ValueError(f"{path}: the {name} stream needs ≥ 2 samples, found {len(rows[name])}")
    if X_MTcp is None:
        if X_file is None:
            raise ValueError(f"{path}: no '# X_MTcp:' line and no X_MTcp argument")
        X_MTcp = X_file
    w = np.array([v for _, v in rows["wrench"]])
    v = np.array([v for _, v in rows["twist"]])
    depth = None
    if rows["depth"]:
        d = np.array([v for _, v in rows["depth"]])
        if d.shape[0] != v.shape[0] or not np.array_equal(d[:, 0], v[:, 0]):
            raise ValueError(f"{path}: the depth stream must have the twist stream's times")
        depth = d[:, 1]
    return Demonstration(w[:, 0], w[:, 1:], v[:, 0], v[:, 1:], X_MTcp, metadata, depth)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def save_demonstration_csv(path: str | os.PathLike, demo: Demonstration) -> None:
    """Writes ``demo`` in the CSV format of the module docstring, atomically
    (:func:`leafsystems.common.io.atomic_write_text`).

    Numbers are written with ``repr`` (shortest round-trip form), so loading gives back the same floats.
    """
    if not isinstance(demo, Demonstration):
        raise ValueError(f"demo must be a Demonstration, got {type(demo).__name__}")
    try:
        meta = json.dumps(demo.metadata)
    except (TypeError, ValueError) as e:
        raise ValueError(f"demo.metadata must be JSON-serialisable to be saved ({e})") from e
    out = [f"# X_MTcp: {_X_to_text(demo.X_MTcp)}", f"# metadata: {meta}", _CSV_HEADER]
    streams = [("wrench", demo.t_w, demo.W_S), ("twist", demo.t_v, demo.V)]
    if demo.depth is not None:  # c0 the depth (m), c1…c5 zero
        streams.append(("depth", demo.t_v, np.column_stack([demo.depth, np.zeros((len(demo.depth), 5))])))
    for name, t, X in streams:
        out.extend(",".join([name, repr(float(ti))] + [repr(float(x)) for x in row]) for ti, row in zip(t, X))
    atomic_write_text(path, "\n".join(out) + "\n")
