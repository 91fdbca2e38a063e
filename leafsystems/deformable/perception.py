"""Simulated rope perception (dissertation Sec. 6.4): a depth camera over the table, segmentation, down-sampling,
and injectable sensor corruption.

Pipeline per frame (10 Hz, the Kinect rate of Sec. 6.4)::

    RgbdSensor (VTK renderer, headless)  ->  depth (H, W) float32 m  +  label (H, W) int16
    -> segment_depth: keep pixels whose label is a rope body, back-project them (pinhole, as DepthImageToPointCloud)
       and transform to the world frame                                      (K, 3), K ≈ 2000 at 640×480
    -> occlusion (optional): drop the given fraction of points nearest (in x-y) to a fixed world point, i.e. an
       occluder covering one contiguous piece of the rope
    -> voxel_down_sample (open3d), ~200 points at 8 mm
    -> Gaussian noise and uniform outliers (optional)                          (M, 3)

Segmentation is by the label image: ``MultibodyPlant`` gives each geometry the render label of its body index, so
the rope's labels are its link indices (``docs/drake_facts.md``).  Segmenting *before* back-projection is far cheaper
than transforming the full frame (``docs/notes/deformable.md``).  :func:`segment_depth` back-projects with the same
pinhole model as Drake's ``DepthImageToPointCloud`` (tested against it).  The camera sees only the rope's top
surface, so cloud points sit up to one radius (5 mm) above the centre line that the ground truth uses.  The
LeafSystem around this pipeline is :class:`leafsystems.deformable.rope_cloud.RopeCloud`.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.sensors import CameraInfo

from leafsystems.registration.shapes import add_outliers

__all__ = ["CameraConfig", "CloudCorruption", "PerceptionConfig", "segment_depth", "occlude_near", "hidden_test",
           "voxel_down_sample", "corrupt", "to_point_cloud"]


@dataclass
class CameraConfig:
    """A pinhole depth camera looking straight down at the table.

    ``position`` (m, world) is the camera's optical centre; the optical axis points along world −z, image x along
    world +x and image y along world −y.  ``fov_y_deg`` is the vertical field of view.
    """

    width: int = 640
    height: int = 480
    fov_y_deg: float = 45.0
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    near: float = 0.1
    far: float = 3.0

    def X_WC(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(math.pi, 0.0, 0.0), np.asarray(self.position, float))

    def info(self) -> CameraInfo:
        return CameraInfo(self.width, self.height, math.radians(self.fov_y_deg))


@dataclass
class CloudCorruption:
    """Injected sensor faults (all off by default).

    Attributes
    ----------
    noise_std : float
        Standard deviation (m) of isotropic Gaussian noise on every kept point.
    outlier_ratio : float
        round(ratio · M) uniform outliers in the cloud's bounding box grown by 20 %
        (:func:`leafsystems.registration.shapes.add_outliers`).
    occlusion_radius : float
        m; > 0: a fixed occluder, the vertical cylinder of this radius about ``occlusion_center``, hides every
        segmented point inside it, and the occluder the robot is told is that cylinder (a known geometry, like its
        own arm's) (:func:`occlude`).
    occlusion_fraction : float
        Fraction in [0, 1) of the segmented points removed around ``occlusion_center`` (:func:`occlude_near`): an
        occluder whose size follows the data, so the robot is told none (radius 0).  Not with ``occlusion_radius``.
    occlusion_center : list of 2 float
        World x-y point (m) the occluder is centred on.
    seed : int
        Base seed; frame k uses ``np.random.default_rng([seed, k])``.
    """

    noise_std: float = 0.0
    outlier_ratio: float = 0.0
    occlusion_fraction: float = 0.0
    occlusion_center: list[float] = field(default_factory=lambda: [0.0, 0.0])
    seed: int = 0
    occlusion_radius: float = 0.0

    def validate(self) -> None:
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"CloudCorruption.noise_std must be >= 0 (m), got {self.noise_std!r}")
        if not (math.isfinite(self.outlier_ratio) and self.outlier_ratio >= 0):
            raise ValueError(f"CloudCorruption.outlier_ratio must be >= 0, got {self.outlier_ratio!r}")
        if not (0.0 <= self.occlusion_fraction < 1.0):
            raise ValueError(f"CloudCorruption.occlusion_fraction must be in [0, 1), got {self.occlusion_fraction!r}")
        if len(self.occlusion_center) != 2:
            raise ValueError(f"CloudCorruption.occlusion_center must be an x-y pair, got {self.occlusion_center!r}")
        if not (math.isfinite(self.occlusion_radius) and self.occlusion_radius >= 0):
            raise ValueError(f"CloudCorruption.occlusion_radius must be >= 0 (m), got {self.occlusion_radius!r}")
        if self.occlusion_radius > 0 and self.occlusion_fraction > 0:
            raise ValueError("CloudCorruption.occlusion_radius and occlusion_fraction cannot both be set")


@dataclass
class PerceptionConfig:
    """Camera, down-sampling voxel (m), frame period (s) and corruption of :class:`RopeCloud`."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    voxel_size: float = 0.008
    period: float = 0.1
    corruption: CloudCorruption = field(default_factory=CloudCorruption)


def segment_depth(depth: np.ndarray, label: np.ndarray, labels, info: CameraInfo, X_WC: RigidTransform
                  ) -> np.ndarray:
    """World points of the pixels whose label is in ``labels`` (pinhole back-projection).

    p_C = ((u − c_x) z / f_x, (v − c_y) z / f_y, z) for pixel (u, v) with depth z (finite, > 0), then
    p_W = X_WC p_C — the model of ``DepthImageToPointCloud``.

    Parameters
    ----------
    depth : (H, W) or (H, W, 1) float depth image, m.  label : (H, W) or (H, W, 1) int label image.
    labels : iterable of int (the rope's render labels).  info : CameraInfo.  X_WC : camera pose.

    Returns
    -------
    (K, 3) ndarray, world frame, m.
    """
    depth = np.asarray(depth, dtype=np.float32).reshape(info.height(), info.width())
    label = np.asarray(label).reshape(info.height(), info.width())
    mask = np.isin(label, np.fromiter(labels, dtype=label.dtype)) & np.isfinite(depth) & (depth > 0)
    v, u = np.nonzero(mask)
    z = depth[v, u].astype(float)
    p_C = np.stack([(u - info.center_x()) * z / info.focal_x(), (v - info.center_y()) * z / info.focal_y(), z], 1)
    return p_C @ X_WC.rotation().matrix().T + X_WC.translation()


def occlude_near(P: np.ndarray, center_xy, fraction: float) -> tuple[np.ndarray, float]:
    """P without the round(fraction · K) points nearest in x-y to ``center_xy`` (one occluded piece).

    Returns (P_kept (K', 3), r): the occluder is the vertical cylinder of radius r (m, the largest dropped
    distance; 0 if nothing was dropped) around ``center_xy``.
    """
    n_drop = int(round(fraction * len(P)))
    if n_drop <= 0:
        return P, 0.0
    d = np.linalg.norm(P[:, :2] - np.asarray(center_xy, float), axis=1)
    order = np.argsort(d, kind="stable")
    return P[np.sort(order[n_drop:])], float(d[order[n_drop - 1]])


def occlude(P: np.ndarray, c: CloudCorruption) -> tuple[np.ndarray, np.ndarray, int]:
    """The segmented points P (K, 3) with the occluder of ``c`` applied (:class:`CloudCorruption`).

    Returns (P_kept (K', 3), occluder (3,) = (c_x, c_y, r) the robot is told, number of points hidden): with
    ``occlusion_radius`` the fixed cylinder hides the points within it and is the occluder told; with
    ``occlusion_fraction`` the nearest points are hidden (:func:`occlude_near`) and no occluder is told (r = 0: its
    size is not something the robot could know); with neither nothing is hidden.
    """
    center = np.asarray(c.occlusion_center, float)
    if c.occlusion_radius > 0:
        keep = np.hypot(P[:, 0] - center[0], P[:, 1] - center[1]) > c.occlusion_radius
        return P[keep], np.r_[center, c.occlusion_radius], int(len(P) - keep.sum())
    kept, _ = occlude_near(P, center, c.occlusion_fraction)
    return kept, np.r_[center, 0.0], int(len(P) - len(kept))


def hidden_test(camera: CameraConfig, occluder):
    """The camera's blind set as a function for :func:`leafsystems.deformable.observer.end_anchored_resample`.

    A world point is hidden if it projects outside the image or lies in the occluder cylinder ``occluder`` =
    (c_x, c_y, r) (m; r = 0: none).  Returns ``hidden(P) -> (K,) bool`` for (K, 3) points.
    """
    info, X_CW = camera.info(), camera.X_WC().inverse()
    cx, cy, r = (float(v) for v in occluder)

    def hidden(P):
        P = np.asarray(P, float)
        p_C = P @ X_CW.rotation().matrix().T + X_CW.translation()
        z = np.maximum(p_C[:, 2], 1e-9)
        u = info.focal_x() * p_C[:, 0] / z + info.center_x()
        v = info.focal_y() * p_C[:, 1] / z + info.center_y()
        outside = (p_C[:, 2] <= 0) | (u < 0) | (u > info.width() - 1) | (v < 0) | (v > info.height() - 1)
        return outside | (np.hypot(P[:, 0] - cx, P[:, 1] - cy) <= r)

    return hidden


def voxel_down_sample(P: np.ndarray, voxel_size: float) -> np.ndarray:
    """open3d's voxel-grid down-sampling (one centroid per occupied voxel).  (K, 3) -> (M, 3)."""
    import open3d as o3d

    if len(P) == 0:
        return P.reshape(0, 3)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(P, float)))
    return np.asarray(pc.voxel_down_sample(float(voxel_size)).points)


def corrupt(P: np.ndarray, rng: np.random.Generator, c: CloudCorruption) -> np.ndarray:
    """Gaussian noise on P, then uniform outliers (the occlusion is applied before down-sampling).  (M', 3)."""
    if c.noise_std > 0 and len(P):
        P = P + rng.normal(scale=c.noise_std, size=P.shape)
    if c.outlier_ratio > 0 and len(P) > 1:
        P = add_outliers(P, rng, c.outlier_ratio)
    return P


def to_point_cloud(P: np.ndarray) -> PointCloud:
    """(M, 3) array (m) -> ``pydrake.perception.PointCloud`` with xyzs."""
    P = np.asarray(P, dtype=np.float32).reshape(-1, 3)
    pc = PointCloud(len(P), Fields(BaseField.kXYZs))
    pc.mutable_xyzs()[:] = P.T
    return pc


