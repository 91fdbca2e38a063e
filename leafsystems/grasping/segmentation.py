"""Object segmentation from two calibrated depth cameras (dissertation Sec. 5.4, Fig. 5.4).

Pipeline (the LeafSystems around it: :mod:`leafsystems.grasping.cloud_system`)::

    depth (H, W) float32, m, per camera
    -> mask_background: keep pixels at least ``min_height`` in front of the empty-workspace capture      Fig. 5.4b
    -> DepthImageToPointCloud (Drake) with the camera pose: world points, NaN for masked pixels
    -> fuse_clouds: finite points of every camera inside the workspace box                             (K, 3)
    -> segment_objects: 5 mm voxel grid (open3d), DBSCAN (scikit-learn), clusters of at least
       ``min_cluster_points`` points, largest first                                                     Fig. 5.4c

The voxel grid runs before DBSCAN here (the dissertation clusters first): on the down-sampled cloud DBSCAN's
neighbourhoods hold a few tens of points instead of thousands, and a cluster is the same set of voxels either way
as long as ``dbscan_eps`` exceeds the voxel size (``docs/notes/grasping.md``).
"""
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SegmentationConfig", "mask_background", "fuse_clouds", "segment_objects", "voxel_down_sample"]


@dataclass
class SegmentationConfig:
    """Parameters of the segmentation (m).

    ``min_height``: a pixel is foreground if its depth is at least this much in front of the background capture.
    ``workspace_lo`` / ``workspace_hi``: the world box (m) the fused cloud is cropped to.  ``voxel_size``: the grid
    step of the down-sampling (5 mm, Sec. 5.4).  ``dbscan_eps`` / ``dbscan_min_samples``: DBSCAN's neighbourhood
    radius and core-point count on the down-sampled cloud.  ``min_cluster_points``: smaller clusters are noise.
    """

    min_height: float = 0.003
    workspace_lo: list[float] = field(default_factory=lambda: [0.2, -0.4, 0.001])
    workspace_hi: list[float] = field(default_factory=lambda: [1.2, 0.4, 0.5])
    voxel_size: float = 0.005
    dbscan_eps: float = 0.02
    dbscan_min_samples: int = 3
    min_cluster_points: int = 40

    def validate(self) -> None:
        for name in ("min_height", "voxel_size", "dbscan_eps"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SegmentationConfig.{name} must be a finite number > 0 (m), got {v!r}")
        if self.dbscan_eps <= self.voxel_size:
            raise ValueError("SegmentationConfig.dbscan_eps must exceed voxel_size (neighbouring voxels must connect)")
        if len(self.workspace_lo) != 3 or len(self.workspace_hi) != 3 or np.any(
                np.asarray(self.workspace_hi) <= np.asarray(self.workspace_lo)):
            raise ValueError("SegmentationConfig.workspace_lo/hi must be 3-vectors with lo < hi")
        if int(self.dbscan_min_samples) < 1 or int(self.min_cluster_points) < 1:
            raise ValueError("SegmentationConfig.dbscan_min_samples and min_cluster_points must be >= 1")


def mask_background(depth: np.ndarray, background: np.ndarray, min_height: float) -> np.ndarray:
    """The depth image with every pixel that is not in front of the background set to NaN (Fig. 5.4b).

    A pixel is kept where ``depth < background - min_height`` (a background pixel that saw nothing, +inf, keeps
    any finite depth).  ``depth``, ``background``: (H, W) or (H, W, 1) float, m.  Returns float32 of depth's shape.
    """
    d = np.asarray(depth, dtype=np.float32)
    b = np.asarray(background, dtype=np.float32).reshape(d.shape)
    if b.shape != d.shape:
        raise ValueError(f"background must have the depth image's shape {d.shape}, got {b.shape}")
    with np.errstate(invalid="ignore"):
        keep = np.isfinite(d) & (d > 0) & ~(d >= np.where(np.isfinite(b), b, np.inf) - min_height)
    return np.where(keep, d, np.float32(np.nan)).astype(np.float32)


def fuse_clouds(clouds, lo, hi) -> np.ndarray:
    """The finite points of every cloud (each (K_i, 3), e.g. Drake's ``PointCloud.xyzs().T``) inside the world box
    [lo, hi], stacked: (K, 3)."""
    parts = []
    for i, c in enumerate(clouds):
        A = np.asarray(c, float)
        if A.ndim != 2 or A.shape[1] != 3:
            raise ValueError(f"clouds[{i}] must have shape (K, 3), got {A.shape}")
        ok = np.all(np.isfinite(A), axis=1)
        A = A[ok]
        inside = np.all((A >= np.asarray(lo)) & (A <= np.asarray(hi)), axis=1)
        parts.append(A[inside])
    return np.vstack(parts) if parts else np.zeros((0, 3))


def voxel_down_sample(P: np.ndarray, voxel_size: float) -> np.ndarray:
    """open3d's voxel grid: one centroid per occupied voxel of side ``voxel_size`` (m).  (K, 3) -> (M, 3)."""
    import open3d as o3d

    P = np.asarray(P, float).reshape(-1, 3)
    if len(P) == 0:
        return P
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    return np.asarray(pc.voxel_down_sample(float(voxel_size)).points)


def segment_objects(P: np.ndarray, config: SegmentationConfig | None = None) -> list:
    """The object clusters of a fused foreground cloud (Fig. 5.4c): voxel grid, then DBSCAN.

    Parameters
    ----------
    P : (K, 3) world points (the output of :func:`fuse_clouds`), m.  config : SegmentationConfig.

    Returns
    -------
    list of (M_k, 3) arrays, one per cluster of at least ``min_cluster_points`` points, largest first; empty for an
    empty workspace.
    """
    from sklearn.cluster import DBSCAN

    cfg = SegmentationConfig() if config is None else config
    cfg.validate()
    V = voxel_down_sample(P, cfg.voxel_size)
    if len(V) < cfg.min_cluster_points:
        return []
    labels = DBSCAN(eps=cfg.dbscan_eps, min_samples=int(cfg.dbscan_min_samples)).fit_predict(V)
    clusters = [V[labels == k] for k in np.unique(labels) if k >= 0]
    clusters = [C for C in clusters if len(C) >= cfg.min_cluster_points]
    return sorted(clusters, key=len, reverse=True)
