"""The observer's first estimate from the first point cloud alone (no ground truth): the rope's nodes from its cloud.

The SPR observer (:mod:`.observer`) tracks frame to frame from its last estimate; the first frame has none.  A
rope lying on a table without crossing itself is a curve whose points a Euclidean minimum spanning tree links along
the rope, so the tree's longest path (its diameter) runs from one end of the rope to the other:

0. Stray points (a depth camera's outliers) are dropped first: DBSCAN (scikit-learn) with radius ``cluster_eps``
   (by default 2.5 × the cloud's median point spacing) keeps the core points of the clusters of at least
   ``min_cluster`` of them (the rope, in one piece or cut by an occluder).
1. The Euclidean minimum spanning tree of the cloud Y (M, 3) (scipy's ``minimum_spanning_tree`` on the dense
   distance matrix: a gap left by an occluder is bridged by the shortest edge across it).
2. Its diameter path: the farthest point (tree distance, ``scipy.sparse.csgraph.dijkstra``) from any point is one
   end a; the farthest from a is the other end b; the path a → b from the predecessors.
3. Every cloud point gets the arc coordinate of its nearest path vertex; the points are averaged in arc bins of
   width ``link_length`` to a smooth centre curve (the path itself zigzags across the rope's width).
4. N nodes at spacing L along the centre curve, centred on it, then re-placed by the observer's own end-anchored
   resampling (:func:`.observer.end_anchored_resample`: spacing L, anchored at the cloud's ends).
5. Which end is node 0 is a convention the caller states (``first_end_near``: node 0 is the end nearer that world
   point; by default the end with the smaller x), as an operator would when starting the tracker.

The cloud of an overhead depth camera is the rope's top surface; ``surface_offset`` (m) moves the nodes down by that
much (the rope's radius for a camera looking straight down).  A rope that crosses itself in the first frame has no
such tree path; that case is not handled (the first frame of every scenario is a rope lying flat).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.sparse.csgraph import dijkstra, minimum_spanning_tree
from scipy.spatial.distance import cdist
from sklearn.cluster import DBSCAN

from leafsystems.common.checks import as_points, check_count, check_scalar
from leafsystems.deformable.observer import end_anchored_resample

MAX_POINTS = 2000  # the dense distance matrix is M × M


def _diameter_path(Y: np.ndarray) -> np.ndarray:
    """Indices (K,) of the longest path of the Euclidean minimum spanning tree of Y (M, d), from one end to the
    other."""
    tree = minimum_spanning_tree(cdist(Y, Y))
    tree = tree + tree.T
    d0 = dijkstra(tree, indices=0)
    a = int(np.argmax(d0))
    da, pred = dijkstra(tree, indices=a, return_predecessors=True)
    b = int(np.argmax(da))
    path = [b]
    while path[-1] != a:
        path.append(int(pred[path[-1]]))
    return np.array(path[::-1])


def centre_curve(Y: np.ndarray, bin_width: float) -> np.ndarray:
    """The cloud's centre curve (K, 3), ordered from one end to the other: the points averaged in bins of width
    ``bin_width`` (m) of the arc coordinate of their nearest vertex on the spanning tree's diameter path."""
    path = _diameter_path(Y)
    P = Y[path]
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    nearest = np.argmin(cdist(Y, P), axis=1)
    s = arc[nearest]
    bins = np.floor(s / bin_width).astype(int)
    C = np.array([Y[bins == k].mean(axis=0) for k in np.unique(bins)])
    return C


def min_points(n_nodes: int) -> int:
    """The fewest cloud points :func:`initial_nodes` starts N nodes from: max(10, N / 2) (a 5 mm voxel grid gives
    about four points per 2 cm link of a fully seen rope, an occluded one fewer)."""
    return max(10, int(n_nodes) // 2)


def rope_points(Y: np.ndarray, cluster_eps: float, min_cluster: int) -> np.ndarray:
    """Y (M, 3) without its stray points: the core points (4 or more points within ``cluster_eps`` m, itself
    included) of the DBSCAN clusters with at least ``min_cluster`` of them; a stray point next to the rope is a
    border point at most, and left out."""
    db = DBSCAN(eps=cluster_eps, min_samples=4).fit(Y)
    core = np.zeros(len(Y), bool)
    core[db.core_sample_indices_] = True
    labels = np.where(core, db.labels_, -1)
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    return Y[np.isin(labels, ids[counts >= min_cluster])]


def initial_nodes(Y, n_nodes: int, link_length: float, first_end_near=None, surface_offset: float = 0.0,
                  max_distance: float | None = None, cluster_eps="auto", min_cluster: int = 5) -> np.ndarray:
    """The rope's N nodes (N, 3), m, estimated from its point cloud alone (module docstring).

    Parameters
    ----------
    Y : (M, 3) the rope's cloud in the world frame (m), M ≥ ``min_points(n_nodes)``; more than ``MAX_POINTS``
        points are thinned evenly.
    n_nodes : N ≥ 2.   link_length : L > 0 (m), the spacing of the nodes.
    first_end_near : (3,) world point or None; node 0 is the rope end nearer it (None: the end with the smaller x).
    surface_offset : m ≥ 0 subtracted from every node's z (the camera sees the top surface).
    max_distance : m, cloud points farther than this from the curve are ignored by the end anchoring (default 2 L).
    cluster_eps, min_cluster : the stray-point filter (module docstring, step 0): radius in m, "auto" (2.5 × the
        median nearest-neighbour distance of Y: 2 neighbours each way along a sampled rope) or None (no filter).
    """
    n = check_count("n_nodes", n_nodes, 2)
    L = check_scalar("link_length", link_length, positive=True)
    Y = as_points(Y, "Y", dim=3, min_points=min_points(n))
    off = float(surface_offset)
    if not (math.isfinite(off) and off >= 0):
        raise ValueError(f"surface_offset must be a finite number >= 0 (m), got {surface_offset!r}")
    if first_end_near is not None:
        hint = np.asarray(first_end_near, float)
        if hint.shape != (3,) or not np.all(np.isfinite(hint)):
            raise ValueError(f"first_end_near must be a finite (3,) point, got {first_end_near!r}")
    if len(Y) > MAX_POINTS:
        Y = Y[np.linspace(0, len(Y) - 1, MAX_POINTS).astype(int)]
    if cluster_eps is not None:
        if isinstance(cluster_eps, str):
            if cluster_eps != "auto":
                raise ValueError(f"cluster_eps must be a radius (m), 'auto' or None, got {cluster_eps!r}")
            d = cdist(Y, Y)
            np.fill_diagonal(d, np.inf)
            cluster_eps = 2.5 * float(np.median(d.min(axis=1)))
        kept = rope_points(Y, float(cluster_eps), int(min_cluster))
        if len(kept) >= min_points(n):
            Y = kept
    C = centre_curve(Y, L)
    if len(C) < 2:
        raise ValueError(f"Y spans less than one link_length ({L} m): no curve to place {n} nodes on")
    ends = C[[0, -1]]
    if first_end_near is None:
        flip = ends[1, 0] < ends[0, 0]
    else:
        flip = np.linalg.norm(ends[1] - hint) < np.linalg.norm(ends[0] - hint)
    if flip:
        C = C[::-1]
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))]
    q = 0.5 * (arc[-1] - (n - 1) * L) + L * np.arange(n)  # centred on the curve; beyond its ends: extended straight
    t0 = (C[0] - C[1]) / max(np.linalg.norm(C[0] - C[1]), 1e-12)
    t1 = (C[-1] - C[-2]) / max(np.linalg.norm(C[-1] - C[-2]), 1e-12)
    X = np.stack([np.interp(q, arc, C[:, k]) for k in range(3)], axis=1)
    X += np.minimum(q, 0.0)[:, None] * -t0 + np.maximum(q - arc[-1], 0.0)[:, None] * t1
    X, _ = end_anchored_resample(X, Y, L, 2.0 * L if max_distance is None else float(max_distance))
    X[:, 2] -= off
    return X
