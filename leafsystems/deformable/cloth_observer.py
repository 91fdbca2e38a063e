"""The SPR observer for a cloth (Sec. 6.4, Fig. 6.10): Algorithm 1 with the virtual sheet of
:mod:`leafsystems.deformable.sheet` in place of the virtual rope (plain numpy).

Per frame (:func:`cloth_observer_step`):

1. the segmented cloud is down-sampled to at most ``points`` points (open3d's voxel grid at ``voxel_size``, then
   open3d's farthest-point sampling or a random subset; the dissertation's 200 points);
2. the node estimate X̃ (N, 3) is registered onto it by SPR, warm-started from the last frame's estimate and σ²
   (:func:`leafsystems.deformable.observer.register_nodes`, the rope observer's registration);
3. the virtual sheet (the shirt's mesh, its stretch springs, the table, self-collision) is stepped one period under
   the tracking force of Eq. (6.1), f = K_P (x_reg − x̃) − K_D ẋ̃ (K_P = 10 N/m, the dissertation's; K_D = 0.02 N·s/m):
   the sheet's springs keep the mesh's lengths where the registration stretched it, the table and the layers keep
   nodes out of each other.

The first estimate comes from the first cloud, not from the truth (:func:`first_cloth_estimate`): the flat mesh
template (the observer knows the garment, as the rope observer knows the rope) placed on the cloud's centroid at the
best turn about the vertical in 5° steps (least dissimilarity (5.7), the symmetric mean nearest-point distance),
moved by rigid ICP in the table plane, then registered by SPR.
The shirt is mirror-symmetric: its cloud cannot tell the left sleeve from the right, and this estimate may label
them either way.
"""


import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from leafsystems.deformable.observer import (
    ObserverParams,
    ObserverState,
    register_nodes,
)
from leafsystems.deformable.perception import voxel_down_sample
from leafsystems.deformable.sheet import SheetParams, neighbour_pairs, sheet_step
from leafsystems.deformable.spr_settings import rope_spr_params
from leafsystems.grasping.alignment import mean_min_distance
from leafsystems.registration.params import SprParams
from models.cloth import subdivision_matrix
from models.rope_shapes import planar_fit

__all__ = [
    "ClothObserverParams",
    "ClothStepInfo",
    "cloth_observer_step",
    "downsample_cloud",
    "first_cloth_estimate",
    "grasped_nodes",
    "update_holds",
    "visible_nodes",
]


@dataclass
class ClothObserverParams:
    """Parameters of :func:`cloth_observer_step` (SI units).  ``spr``: the registration (the dissertation's β = 2,
    λ = 3, μ = 0.1, K = 5, pinned as for the rope; ``max_iter`` EM iterations a frame); ``refine``: step the virtual
    sheet (False: the registration is the estimate); ``sheet``: the virtual sheet (by default the simulated shirt's
    model: the observer knows the cloth and its friction on the table); ``kp``, ``kd``: the tracking force of
    Eq. (6.1) (the dissertation's K_P = 10 N/m; K_D 0.02 N·s/m, not its 0.5: at 0.5 the damped pull on a 0.9 g node
    moves it less per substep than the table's friction holds it); ``period``: s a frame; ``points``,
    ``voxel_size``, ``sampling`` ("farthest" or "random"): the down-sampling (:func:`downsample_cloud`);
    ``min_points``: fewer is a missed frame (held); ``sigma2_min``: floor of the warm-start σ² (m²); ``subdivision``:
    the registration's source is the sheet refined this many times (:func:`models.cloth.subdivision_matrix`; 1: the
    nodes)."""

    spr: SprParams = field(default_factory=lambda: rope_spr_params(max_iter=8))
    refine: bool = True
    sheet: SheetParams = field(default_factory=SheetParams)
    kp: float = 10.0
    kd: float = 0.02
    period: float = 0.1
    points: int = 200
    voxel_size: float = 0.01
    min_points: int = 20
    sigma2_min: float = 1e-6
    subdivision: int = 2
    sampling: str = "farthest"

    def validate(self) -> None:
        self.spr.validate()
        self.sheet.validate()
        for name in ("kp", "kd"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"ClothObserverParams.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("period", "voxel_size", "sigma2_min"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"ClothObserverParams.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("points", "min_points", "subdivision"):
            value = getattr(self, name)
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise ValueError(f"ClothObserverParams.{name} must be an integer >= 1, got {value!r}")
        if self.sampling not in ("farthest", "random"):
            raise ValueError(f"ClothObserverParams.sampling must be 'farthest' or 'random', got {self.sampling!r}")


@dataclass
class ClothStepInfo:
    """What one :func:`cloth_observer_step` did: ``healthy`` (False: a missed frame, the estimate held),
    ``X_registered`` (N, 3), the cloud's size after down-sampling, and the wall time of each part (ms)."""

    healthy: bool
    X_registered: np.ndarray
    points: int
    registration_ms: float = 0.0
    refinement_ms: float = 0.0
    reason: str = ""


def downsample_cloud(P: np.ndarray, params: ClothObserverParams, rng: np.random.Generator) -> np.ndarray:
    """P (K, 3) → at most ``params.points`` points: voxel grid at ``params.voxel_size``, then open3d's farthest-point
    sampling (``params.sampling`` "farthest") or a random subset drawn from ``rng`` ("random")."""
    Y = voxel_down_sample(np.asarray(P, float).reshape(-1, 3), params.voxel_size)
    if len(Y) > params.points:
        if params.sampling == "farthest":
            import open3d as o3d

            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Y))
            Y = np.asarray(pc.farthest_point_down_sample(params.points).points)
        else:
            Y = Y[np.sort(rng.choice(len(Y), params.points, replace=False))]
    return Y


def _registration_params(params: ClothObserverParams, max_iter: int | None = None) -> ObserverParams:
    spr = params.spr if max_iter is None else replace(params.spr, max_iter=max_iter)
    return ObserverParams(spr=spr, sigma2_min=params.sigma2_min, refine=False, end_prior=False)


_SUBDIVISION_CACHE: dict = {}


def _subdivision(mesh, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """(S, S⁺) of :func:`models.cloth.subdivision_matrix`, cached for the last mesh (keyed by its grid) and level."""
    key = (mesh.grid.tobytes(), levels)
    if key not in _SUBDIVISION_CACHE:
        S = subdivision_matrix(mesh, levels)
        _SUBDIVISION_CACHE.clear()
        _SUBDIVISION_CACHE[key] = (S, np.linalg.pinv(S))
    return _SUBDIVISION_CACHE[key]


def _register_sheet(X: np.ndarray, Y: np.ndarray, sigma2, mesh, params: ClothObserverParams, max_iter=None):
    """Registers the refined sheet S X onto Y; returns the nodes' least-squares fit S⁺ (S X)_reg (N, 3) and σ²."""
    if params.subdivision == 1:
        return register_nodes(X, Y, sigma2, _registration_params(params, max_iter))
    S, S_pinv = _subdivision(mesh, params.subdivision)
    D, sigma2 = register_nodes(S @ X, Y, sigma2, _registration_params(params, max_iter))
    return S_pinv @ D, sigma2


def first_cloth_estimate(Y: np.ndarray, mesh, params: ClothObserverParams, iterations: int = 50,
                         turn_step_deg: float = 5.0, icp_iterations: int = 20) -> tuple[np.ndarray, float]:
    """The first node estimate (N, 3) and σ² (m²) from the first cloud Y (M, 3) and the flat mesh (its ``X0`` the
    template; module docstring)."""
    Y = np.asarray(Y, float)
    T = mesh.X0 - mesh.X0.mean(axis=0)
    c = Y.mean(axis=0)

    tree = cKDTree(Y)
    best = None
    for a in np.radians(np.arange(0.0, 360.0, turn_step_deg)):
        R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
        X = T @ R.T + c
        score = mean_min_distance(X, Y, tree) + mean_min_distance(Y, X)  # D(X, Y) of Eq. (5.7)
        if best is None or score < best[0]:
            best = (score, X)
    X = best[1]
    for _ in range(icp_iterations):  # rigid ICP in the table plane: Kabsch onto the nearest points
        X = np.c_[planar_fit(X, Y[tree.query(X)[1]]), X[:, 2]]
    return _register_sheet(X, Y, None, mesh, params, iterations)


def grasped_nodes(X: np.ndarray, pinch, radius: float, layer: str = "all") -> tuple[np.ndarray, np.ndarray]:
    """The estimate's nodes a gripper closing at ``pinch`` (3,) takes: ``layer`` "all", as the rig's hands take the
    true sheet's, the node nearest to the pinch point and every node within ``radius`` (m) of it in x-y (the stack
    there); "top", the nodes within ``radius`` of the pinch point in x-y that are no more than 1 cm below the highest
    of them (the layer the camera sees there: the estimate's node nearest to the pinch may be one of a lower layer).
    Returns (node indices (P,), their offsets from the pinch point (P, 3))."""
    X = np.asarray(X, float)
    pinch = np.asarray(pinch, float)
    node = int(np.argmin(np.linalg.norm(X - pinch, axis=1)))
    if layer == "top":
        near = np.linalg.norm(X[:, :2] - pinch[:2], axis=1) <= radius
        if near.any():
            near &= X[:, 2] >= X[near, 2].max() - 0.01
        sel = np.nonzero(near)[0] if near.any() else np.array([node])
    elif layer == "all":
        near = np.linalg.norm(X[:, :2] - X[node, :2], axis=1) <= radius
        sel = np.union1d(np.nonzero(near)[0], [node])
    else:
        raise ValueError(f"layer must be 'all' or 'top', got {layer!r}")
    return sel, X[sel] - pinch


def visible_nodes(X: np.ndarray, mesh, camera, tolerance: float = 0.01, occluders=None) -> np.ndarray:
    """(N,) bool: the nodes of the sheet X (N, 3) the camera sees, i.e. not behind the sheet's own nearest surface
    (nor behind ``occluders`` (S, 4) spheres) at their pixel by more than ``tolerance`` (m): the estimate rendered by
    :func:`diagrams.cloth_rig.render_depth` at the camera's resolution."""
    from diagrams.cloth_rig import render_depth

    depth, _ = render_depth(camera, X, mesh.triangles, occluders)
    info, X_WC = camera.info(), camera.X_WC()
    p_C = (np.asarray(X, float) - X_WC.translation()) @ X_WC.rotation().matrix()
    u = np.floor(info.focal_x() * p_C[:, 0] / p_C[:, 2] + info.center_x()).astype(int)
    v = np.floor(info.focal_y() * p_C[:, 1] / p_C[:, 2] + info.center_y()).astype(int)
    inside = (u >= 0) & (u < info.width()) & (v >= 0) & (v < info.height()) & (p_C[:, 2] > 0)
    seen = np.zeros(len(X), bool)
    seen[inside] = p_C[inside, 2] <= depth[v[inside], u[inside]] + tolerance
    return seen


def update_holds(holding: list, X: np.ndarray, start: np.ndarray, end: np.ndarray, layers, radius: float):
    """The grippers' holds for one frame.  ``holding`` (H,) per gripper None or (node indices, offsets) from the frame
    it closed; ``start``, ``end`` (H, 3) its pinch point at the frame's start and end (NaN: open); ``layers`` (H,)
    its pinch's layer rule.  A gripper that is open drops its hold; one that closes takes :func:`grasped_nodes` of the
    estimate X (N, 3) (a node already held by another gripper stays with that one).  Returns (the new ``holding``,
    ``held`` for :func:`cloth_observer_step`: (indices, start positions, end positions), or None)."""
    holding = list(holding)
    parts = []
    for h in range(len(holding)):
        if not np.all(np.isfinite(start[h])):
            holding[h] = None
            continue
        if holding[h] is None:
            nodes, offsets = grasped_nodes(X, start[h], radius, layers[h])
            taken = set().union(*(set(x[0].tolist()) for x in holding if x is not None))
            keep = np.array([n not in taken for n in nodes.tolist()], bool)
            holding[h] = (nodes[keep], offsets[keep])
        nodes, offsets = holding[h]
        parts.append((nodes, start[h] + offsets, end[h] + offsets))
    if not parts:
        return holding, None
    return holding, tuple(np.concatenate([part[i] for part in parts]) for i in range(3))


def cloth_observer_step(state: ObserverState, Y: np.ndarray, mesh, params: ClothObserverParams,
                        exclude: set | None = None, held=None, camera=None, occluders=None
                        ) -> tuple[ObserverState, ClothStepInfo]:
    """One frame (module docstring) on the down-sampled cloud Y (M, 3); ``exclude``: the mesh's
    :func:`leafsystems.deformable.sheet.neighbour_pairs` (computed if None).  ``held`` (optional): the nodes a
    gripper holds, (indices (P,), positions at the frame's start (P, 3), at its end (P, 3)), from the gripper's
    commanded pose (a robot knows its own gripper; :func:`grasped_nodes`): the virtual sheet moves them there,
    linearly over the frame, and the registration does not move them.  A cloud of fewer than ``min_points`` points,
    or a failed registration, holds the estimate (velocities zeroed; held nodes still follow the gripper) and reports
    ``healthy`` False."""
    Y = np.asarray(Y, float).reshape(-1, 3)

    def missed(reason):
        X = state.X.copy()
        if held is not None:
            X[held[0]] = held[2]
        return ObserverState(X, np.zeros_like(X), state.sigma2, state.X_target), ClothStepInfo(False, X, len(Y),
                                                                                               reason=reason)

    if len(Y) < params.min_points:
        return missed(f"{len(Y)} points < min_points = {params.min_points}")
    if not np.all(np.isfinite(Y)):
        return missed("non-finite cloud")
    t0 = time.perf_counter()
    try:
        X_reg, sigma2 = _register_sheet(state.X, Y, state.sigma2, mesh, params)
    except ValueError as e:
        return missed(str(e))
    if held is not None:
        X_reg[held[0]] = held[2]
    t1 = time.perf_counter()
    if not params.refine:
        new = ObserverState(X_reg, (X_reg - state.X) / params.period, sigma2, X_reg)
        return new, ClothStepInfo(True, X_reg, len(Y), registration_ms=1e3 * (t1 - t0))
    if exclude is None and params.sheet.self_collision:
        exclude = neighbour_pairs(mesh)
    pinned = positions = None
    if held is not None:
        pinned, start, end = held[0], np.asarray(held[1], float), np.asarray(held[2], float)

        def positions(tau):
            return start + (tau / params.period) * (end - start)
    kp = params.kp
    if camera is not None:  # nodes the camera cannot see (under a layer, under the gripper) are not pulled
        kp = np.where(visible_nodes(state.X, mesh, camera, occluders=occluders), params.kp, 0.0)
    X, V = sheet_step(state.X, state.V, mesh, params.sheet, params.period, pinned=pinned, pinned_positions=positions,
                      target=X_reg, kp=kp, kd=params.kd, exclude=exclude)
    t2 = time.perf_counter()
    return ObserverState(X, V, sigma2, X_reg), ClothStepInfo(True, X_reg, len(Y), registration_ms=1e3 * (t1 - t0),
                                                             refinement_ms=1e3 * (t2 - t1))
