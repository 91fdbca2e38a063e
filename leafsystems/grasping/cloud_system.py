"""The perception systems of the grasping cell: background masking of a depth image and the fusion of the cameras'
point clouds (the maths: :mod:`leafsystems.grasping.segmentation`).

Wiring per camera: ``RgbdSensor.depth_image_32F`` → :class:`BackgroundMask` → Drake ``DepthImageToPointCloud``
(with ``RgbdSensor.body_pose_in_world`` as its camera pose) → one input of :class:`CloudFusion`.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from leafsystems.grasping.segmentation import fuse_clouds, mask_background

__all__ = ["BackgroundMask", "CloudFusion"]


class BackgroundMask(LeafSystem):
    """Sets every depth pixel that is not in front of the empty-workspace capture to NaN (Sec. 5.4, Fig. 5.4b).

    Input
    -----
    depth_image : ImageDepth32F (m).

    State
    -----
    background (abstract): (H, W) float32 depth of the empty workspace (m), or None (then nothing is masked);
    set with :meth:`set_background`.

    Output
    ------
    depth_image : ImageDepth32F (m), masked pixels NaN (``DepthImageToPointCloud`` turns them into NaN points).
    """

    def __init__(self, width: int, height: int, min_height: float = 0.003):
        super().__init__()
        if not (int(width) > 0 and int(height) > 0):
            raise ValueError(f"width and height must be > 0 pixels, got {width}, {height}")
        if not (np.isfinite(min_height) and min_height > 0):
            raise ValueError(f"min_height must be > 0 (m), got {min_height!r}")
        self._w, self._h, self._min_height = int(width), int(height), float(min_height)
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(self._w, self._h)))
        self._bg = self.DeclareAbstractState(AbstractValue.Make(None))
        self.DeclareAbstractOutputPort("depth_image", lambda: AbstractValue.Make(ImageDepth32F(self._w, self._h)),
                                       self._calc, prerequisites_of_calc={self.all_sources_ticket()})

    def set_background(self, context, depth) -> None:
        """Stores the empty-workspace depth (H, W) (m) in this system's ``context``; None clears it."""
        if depth is not None:
            depth = np.asarray(depth, dtype=np.float32).reshape(self._h, self._w).copy()
        context.get_mutable_abstract_state(int(self._bg)).set_value(depth)

    def _calc(self, context, output):
        d = np.asarray(self._depth.Eval(context).data, dtype=np.float32).reshape(self._h, self._w)
        bg = context.get_abstract_state(int(self._bg)).get_value()
        masked = d if bg is None else mask_background(d, bg, self._min_height)
        img = ImageDepth32F(self._w, self._h)
        img.mutable_data[:, :, 0] = masked
        output.set_value(img)


class CloudFusion(LeafSystem):
    """The finite points of ``n`` world-frame point clouds inside a workspace box, as one cloud.

    Inputs
    ------
    point_cloud_0 … point_cloud_{n-1} : abstract PointCloud, world frame (m), e.g. ``DepthImageToPointCloud``.

    Output
    ------
    point_cloud : abstract PointCloud (xyz), world frame, m: the fused foreground (K points).
    """

    def __init__(self, n: int, workspace_lo, workspace_hi):
        super().__init__()
        if int(n) < 1:
            raise ValueError(f"n must be >= 1 cloud, got {n}")
        self._lo, self._hi = np.asarray(workspace_lo, float).reshape(3), np.asarray(workspace_hi, float).reshape(3)
        if np.any(self._hi <= self._lo):
            raise ValueError("workspace_hi must exceed workspace_lo on every axis")
        self._in = [self.DeclareAbstractInputPort(f"point_cloud_{i}", AbstractValue.Make(PointCloud()))
                    for i in range(int(n))]
        self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc)

    def points(self, context) -> np.ndarray:
        """The fused cloud as an array (K, 3), world frame, m."""
        return fuse_clouds([p.Eval(context).xyzs().T for p in self._in], self._lo, self._hi)

    def _calc(self, context, output):
        P = self.points(context)
        pc = PointCloud(len(P), Fields(BaseField.kXYZs))
        pc.mutable_xyzs()[:] = P.T.astype(np.float32)
        output.set_value(pc)
