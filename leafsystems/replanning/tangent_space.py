"""Tangent-space re-planning of a planar rope (dissertation Sec. 7.4, T-SPR, Eqs. 7.3-7.6, Theorem 5).

A planar curve is a polyline of vertices q_0 … q_N (m); segment i (from q_{i-1} to q_i, i = 1 … N) has length δ_i,
unit tangent Ψ_i = (cos θ_i, sin θ_i) and arc length s_i at its midpoint.  Its *tangent graph* (Fig. 7.13) is the
point set {(s_i, θ_i)}, θ unwrapped along the curve (and, for a sequence of frames, over time).

T-SPR transfers a training manipulation (frames t = 1 … T of the training rope) to a test rope given only at t = 1
(derivation and the reasons for each choice: ``docs/derivations/tangent_space.md``):

1. register the training graph at t = 1 onto the test graph at t = 1 by SPR
   (:func:`leafsystems.registration.spr.register`) in the plane (u, a θ), u = s / L the arc-length fraction and
   a = ``angle_scale`` (the dissertation registers the 1-D tangents φ alone, which SPR's D ∈ {2, 3} does not take);
2. transfer, Eq. (7.3):  ψ_j^t = Σ_i P̃_ij T_θ(s_i, φ_i^t),  t ≥ 2, T_θ the angle component of T and
   P̃_ij = P_ij / Σ_i P_ij ((7.3) as printed uses P unnormalised, which shrinks every angle toward zero).  The
   Cartesian variant, Eq. (7.6), uses the posteriors P' of a registration of the ropes' segment midpoints in the plane
   and transfers ψ_j^t = Σ_i P̃'_ij φ_i^t;
3. the grasp point, Eq. (7.4): j_G = argmax_j P_(i_G, j);
4. integration, Eq. (7.5):  p_k^t = p_0 + Σ_{j ≤ k} Ψ_j^t δ_j with the *test* rope's δ_j and its fixed end p_0
   ((7.5) as printed omits p_0, i.e. assumes the fixed end at the origin).

Theorem 5: |Ψ_j^t| = 1 so every frame's length is Σ_j δ_j = L_test^{t=1}, whatever the training rope's length, and
|p_{j_G}^t - p_0| ≤ Σ_{j ≤ j_G} δ_j: the rope can never be overstretched (:func:`max_stretch`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from leafsystems.registration.params import SprParams, SprResult
from leafsystems.registration.spr import register

__all__ = ["TangentGraph", "TangentTransfer", "tangent_graph", "tangent_angles", "integrate_tangents",
           "curve_length", "max_stretch", "tspr_transfer", "spr_transfer"]


@dataclass
class TangentGraph:
    """The tangent graph of a polyline (Fig. 7.13).

    Attributes
    ----------
    s : (N,) arc length at the segment midpoints (m).
    theta : (N,) unwrapped tangent angle of each segment (rad).
    delta : (N,) segment lengths δ_i (m).
    anchor : (2,) the first vertex q_0 (the fixed end).
    """

    s: np.ndarray
    theta: np.ndarray
    delta: np.ndarray
    anchor: np.ndarray

    @property
    def length(self) -> float:
        return float(self.delta.sum())

    def points(self, angle_scale: float) -> np.ndarray:
        """(N, 2) graph points (s / L, angle_scale · θ)."""
        return np.column_stack([self.s / self.length, angle_scale * self.theta])


@dataclass
class TangentTransfer:
    """A manipulation transferred to a test rope.

    Attributes
    ----------
    theta : (T, M) test tangent angles ψ_j^t (rad); row 0 is the test rope's own initial tangent.
    curves : (T, M+1, 2) test rope vertices per frame (m), Eq. (7.5) for every vertex.
    grasp_vertex : int, test vertex j_G grasped (Eq. 7.4; vertex k is the far end of segment k).
    grasp_path : (T, 2) p_{j_G}^t (m), the manipulation path.
    P : (N, M) normalised correspondence P̃ used in (7.3)/(7.6) (columns sum to one).
    result : the SprResult of the registration.
    """

    theta: np.ndarray
    curves: np.ndarray
    grasp_vertex: int
    grasp_path: np.ndarray
    P: np.ndarray
    result: SprResult


# ----------------------------------------------------------------------------------------------------------------
# Curves and tangents


def _curves(C, name: str) -> np.ndarray:
    """Validates a (..., K, 2) stack of polylines with K ≥ 2 and no zero-length segment."""
    C = np.asarray(C, dtype=float)
    if C.ndim < 2 or C.shape[-1] != 2 or C.shape[-2] < 2 or not np.all(np.isfinite(C)):
        raise ValueError(f"{name} must be a finite (..., K, 2) array of polyline vertices with K >= 2, "
                         f"got shape {C.shape}")
    if np.any(np.linalg.norm(np.diff(C, axis=-2), axis=-1) <= 1e-12):
        raise ValueError(f"{name} has a zero-length segment")
    return C


def tangent_angles(frames: np.ndarray) -> np.ndarray:
    """Unwrapped tangent angles of a sequence of polylines.

    θ is unwrapped along each curve, and the first segment's angle is unwrapped over the frames, so that the
    graphs of consecutive frames are continuous (no 2π jumps) wherever the motion is.

    Parameters
    ----------
    frames : (T, N+1, 2) or (N+1, 2) vertices.

    Returns
    -------
    (T, N) or (N,) ndarray (rad).
    """
    frames = _curves(frames, "frames")
    single = frames.ndim == 2
    F = frames[None] if single else frames
    d = np.diff(F, axis=1)
    th = np.unwrap(np.arctan2(d[..., 1], d[..., 0]), axis=1)
    th += (np.unwrap(th[:, 0]) - th[:, 0])[:, None]
    return th[0] if single else th


def tangent_graph(curve: np.ndarray) -> TangentGraph:
    """The tangent graph of one polyline (N+1, 2): midpoint arc lengths, unwrapped angles, segment lengths."""
    curve = _curves(curve, "curve")
    if curve.ndim != 2:
        raise ValueError(f"curve must be a single (N+1, 2) polyline, got shape {curve.shape}")
    delta = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    s = np.cumsum(delta) - delta / 2
    return TangentGraph(s=s, theta=tangent_angles(curve), delta=delta, anchor=curve[0].copy())


def integrate_tangents(anchor: np.ndarray, theta: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Vertices from tangents, Eq. (7.5) with the fixed end: q_k = p_0 + Σ_{j ≤ k} (cos θ_j, sin θ_j) δ_j.

    Parameters
    ----------
    anchor : (2,) p_0.  theta : (..., N) angles (rad).  delta : (N,) segment lengths (m), positive.

    Returns
    -------
    (..., N+1, 2) ndarray.
    """
    anchor = np.asarray(anchor, dtype=float)
    theta = np.asarray(theta, dtype=float)
    delta = np.asarray(delta, dtype=float)
    if anchor.shape != (2,) or not np.all(np.isfinite(anchor)):
        raise ValueError(f"anchor must be a finite (2,) point, got shape {anchor.shape}")
    if delta.ndim != 1 or not np.all(np.isfinite(delta)) or np.any(delta <= 0):
        raise ValueError(f"delta must be a (N,) array of positive lengths, got shape {delta.shape}")
    if theta.shape[-1:] != delta.shape or not np.all(np.isfinite(theta)):
        raise ValueError(f"theta must be a finite (..., {len(delta)}) array, got shape {theta.shape}")
    steps = np.stack([np.cos(theta), np.sin(theta)], axis=-1) * delta[:, None]
    zero = np.zeros(theta.shape[:-1] + (1, 2))
    return anchor + np.concatenate([zero, np.cumsum(steps, axis=-2)], axis=-2)


def curve_length(curves: np.ndarray) -> np.ndarray:
    """Polyline length(s): (..., K, 2) → (...,) in m."""
    curves = np.asarray(curves, dtype=float)
    return np.linalg.norm(np.diff(curves, axis=-2), axis=-1).sum(axis=-1)


def max_stretch(grasp_path: np.ndarray, anchor: np.ndarray, rope_length: float) -> float:
    """max_t |p_G^t - p_0| / ℓ: > 1 means the grasp path must overstretch a rope of length ℓ between p_0 and p_G.

    Parameters
    ----------
    grasp_path : (T, 2) grasp positions (m).  anchor : (2,) fixed end (m).  rope_length : ℓ (m), > 0.
    """
    grasp_path = np.asarray(grasp_path, dtype=float)
    if grasp_path.ndim != 2 or grasp_path.shape[1] != 2 or not np.all(np.isfinite(grasp_path)):
        raise ValueError(f"grasp_path must be a finite (T, 2) array, got shape {grasp_path.shape}")
    if not (np.isfinite(rope_length) and rope_length > 0):
        raise ValueError(f"rope_length must be positive, got {rope_length!r}")
    return float(np.max(np.linalg.norm(grasp_path - np.asarray(anchor, float), axis=1)) / rope_length)


# ----------------------------------------------------------------------------------------------------------------
# Transfer


def _normalized_columns(P: np.ndarray, u_train: np.ndarray, u_test: np.ndarray) -> np.ndarray:
    """P̃ = P / Σ_i P_ij; a column with no inlier mass takes the training segment nearest in arc-length fraction."""
    P = np.asarray(P.toarray() if hasattr(P, "toarray") else P, dtype=float)
    col = P.sum(axis=0)
    empty = col <= 1e-300
    P = P / np.where(empty, 1.0, col)
    for j in np.flatnonzero(empty):
        P[:, j] = 0.0
        P[np.argmin(np.abs(u_train - u_test[j])), j] = 1.0
    return P


def _check_grasp(grasp_vertex, N: int) -> int:
    if not (isinstance(grasp_vertex, (int, np.integer)) and 1 <= grasp_vertex <= N):
        raise ValueError(f"grasp_vertex must be an integer in [1, {N}] (a vertex other than the fixed end 0), "
                         f"got {grasp_vertex!r}")
    return int(grasp_vertex)


def tspr_transfer(train_frames: np.ndarray, test_initial: np.ndarray, grasp_vertex: int, *,
                  method: str = "tangent", params: SprParams | None = None,
                  angle_scale: float = 1.0 / np.pi) -> TangentTransfer:
    """T-SPR: transfers a training manipulation to a test rope in tangent space (Sec. 7.4, Steps 1-2).

    Parameters
    ----------
    train_frames : (T, N+1, 2) training rope vertices per frame (m), vertex 0 the fixed end, T ≥ 1.
    test_initial : (M+1, 2) test rope at t = 1 (m), vertex 0 the fixed end.
    grasp_vertex : i_G ∈ [1, N], the training vertex the robot holds.
    method : ``"tangent"`` — SPR on the tangent graphs and (7.3); ``"cartesian"`` — SPR on the segment midpoints
        in the plane and (7.6).
    params : SprParams of the registration (default ``SprParams()``); N, M ≥ params.k + 1 segments.
    angle_scale : a, the weight of θ against the arc-length fraction in the tangent graph (``"tangent"`` only).

    Returns
    -------
    TangentTransfer; frame 0 is the test rope itself, frames t ≥ 1 are transferred.
    """
    train_frames = _curves(train_frames, "train_frames")
    if train_frames.ndim != 3:
        raise ValueError(f"train_frames must be a (T, N+1, 2) array, got shape {train_frames.shape}")
    test_initial = _curves(test_initial, "test_initial")
    if test_initial.ndim != 2:
        raise ValueError(f"test_initial must be a single (M+1, 2) polyline, got shape {test_initial.shape}")
    if method not in ("tangent", "cartesian"):
        raise ValueError(f"method must be 'tangent' or 'cartesian', got {method!r}")
    if not (np.isfinite(angle_scale) and angle_scale > 0):
        raise ValueError(f"angle_scale must be positive, got {angle_scale!r}")
    N = train_frames.shape[1] - 1
    i_G = _check_grasp(grasp_vertex, N)
    params = SprParams() if params is None else params
    g_train = tangent_graph(train_frames[0])
    g_test = tangent_graph(test_initial)
    phi = tangent_angles(train_frames)  # (T, N)
    psi0 = g_test.theta + 2 * np.pi * np.round((g_train.theta.mean() - g_test.theta.mean()) / (2 * np.pi))
    u_train, u_test = g_train.s / g_train.length, g_test.s / g_test.length
    if method == "tangent":
        g_test = TangentGraph(g_test.s, psi0, g_test.delta, g_test.anchor)
        result = register(g_train.points(angle_scale), g_test.points(angle_scale), params)
        P = _normalized_columns(result.P, u_train, u_test)
        mapped = np.stack([result.transform(np.column_stack([u_train, angle_scale * ph]))[:, 1] / angle_scale
                           for ph in phi[1:]]) if len(phi) > 1 else np.zeros((0, N))
        psi_rest = mapped @ P  # (7.3): ψ_j = Σ_i P̃_ij T_θ(φ_i)
    else:
        mid_train = 0.5 * (train_frames[0, 1:] + train_frames[0, :-1])
        mid_test = 0.5 * (test_initial[1:] + test_initial[:-1])
        result = register(mid_train, mid_test, params)
        P = _normalized_columns(result.P, u_train, u_test)
        psi_rest = phi[1:] @ P  # (7.6): ψ_j = Σ_i P̃'_ij φ_i
    theta = np.vstack([psi0[None], psi_rest])
    curves = integrate_tangents(g_test.anchor, theta, g_test.delta)
    j_seg = int(np.argmax(P[i_G - 1]))  # (7.4) on segments: training segment i_G - 1 ends at vertex i_G
    j_G = j_seg + 1
    return TangentTransfer(theta=theta, curves=curves, grasp_vertex=j_G, grasp_path=curves[:, j_G].copy(), P=P,
                           result=result)


def spr_transfer(train_frames: np.ndarray, test_initial: np.ndarray, grasp_vertex: int,
                 params: SprParams | None = None) -> tuple[np.ndarray, int, np.ndarray, SprResult]:
    """The Cartesian baseline (SPR, Sec. 6.3): register the ropes' vertices at t = 1 and warp every training frame.

    Returns
    -------
    frames : (T, N+1, 2) T applied to the training frames (the shape SPR intends, in the test scene).
    grasp_vertex : int, test vertex j_G = argmax_j P_(i_G, j) (7.4).
    grasp_path : (T, 2) T(q_{i_G}^t), the warped manipulation path.
    result : SprResult.
    """
    train_frames = _curves(train_frames, "train_frames")
    if train_frames.ndim != 3:
        raise ValueError(f"train_frames must be a (T, N+1, 2) array, got shape {train_frames.shape}")
    test_initial = _curves(test_initial, "test_initial")
    i_G = _check_grasp(grasp_vertex, train_frames.shape[1] - 1)
    result = register(train_frames[0], test_initial, SprParams() if params is None else params)
    T, K = train_frames.shape[:2]
    warped = result.transform(train_frames.reshape(-1, 2)).reshape(T, K, 2)
    P = np.asarray(result.P.toarray() if hasattr(result.P, "toarray") else result.P)
    return warped, int(np.argmax(P[i_G])), warped[:, i_G].copy(), result


def _at_fractions(curve: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points of a polyline at arc-length fractions u ∈ [0, 1]."""
    c = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))]
    return np.column_stack([np.interp(u * c[-1], c, curve[:, i]) for i in range(2)])



def final_shape_error(final: np.ndarray, train_final: np.ndarray, test_initial: np.ndarray) -> float:
    """RMS distance (m) to the training's final shape scaled to the test rope and placed at its fixed end."""
    u = np.linspace(0.0, 1.0, 4 * len(test_initial))
    scale = curve_length(test_initial) / curve_length(train_final)
    target = test_initial[0] + scale * (_at_fractions(train_final, u) - train_final[0])
    return float(np.sqrt(np.mean(np.sum((_at_fractions(final, u) - target) ** 2, axis=1))))
