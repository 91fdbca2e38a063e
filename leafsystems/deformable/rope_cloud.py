"""The rope's point cloud as a LeafSystem: the depth camera's images → segmented, down-sampled, corrupted points
(the pipeline of :mod:`leafsystems.deformable.perception`)."""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.perception import PointCloud
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I

from leafsystems.deformable.perception import (PerceptionConfig, corrupt, occlude, segment_depth,
                                               to_point_cloud, voxel_down_sample)

__all__ = ["RopeCloud"]


class RopeCloud(LeafSystem):
    """The rope's segmented, down-sampled, optionally corrupted point cloud from a depth camera.

    Inputs
    ------
    depth_image : ImageDepth32F (m), from ``RgbdSensor.depth_image_32F_output_port()``.
    label_image : ImageLabel16I, from ``RgbdSensor.label_image_output_port()``.

    Output
    ------
    point_cloud : abstract PointCloud, world frame, m (M ≈ 200 points).  Computed when evaluated (e.g. by the
        observer's 10 Hz event, so the camera renders only then); the corruption of the frame at time t draws from
        ``default_rng([seed, round(t / period)])``.
    occluder : (3,) [c_x, c_y, r] of the injected occluder the robot is told (m; r = 0: none): the configured
        cylinder of ``corruption.occlusion_radius``, a known geometry like its own arm's silhouette; an occlusion by
        fraction is not told (:func:`leafsystems.deformable.perception.occlude`, ``hidden_test``).

    Parameters
    ----------
    rope_labels : iterable of int, the rope bodies' indices (render labels).  config : PerceptionConfig.
    """

    def __init__(self, rope_labels, config: PerceptionConfig | None = None):
        super().__init__()
        self._config = PerceptionConfig() if config is None else config
        self._config.corruption.validate()
        if not (math.isfinite(self._config.voxel_size) and self._config.voxel_size > 0):
            raise ValueError(f"PerceptionConfig.voxel_size must be > 0 (m), got {self._config.voxel_size!r}")
        self._labels = [int(v) for v in rope_labels]
        if not self._labels:
            raise ValueError("rope_labels must name at least one render label")
        cam = self._config.camera
        self._info, self._X_WC = cam.info(), cam.X_WC()
        self._depth = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(cam.width, cam.height)))
        self._label = self.DeclareAbstractInputPort(
            "label_image", AbstractValue.Make(ImageLabel16I(cam.width, cam.height)))
        self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc)
        self.DeclareVectorOutputPort("occluder", 3, self._calc_occluder)

    def cloud_array(self, context) -> tuple[np.ndarray, np.ndarray]:
        """The outputs as arrays: the cloud (M, 3) and the occluder (3,) = (c_x, c_y, r), m."""
        c = self._config
        P = segment_depth(self._depth.Eval(context).data, self._label.Eval(context).data, self._labels, self._info,
                          self._X_WC)
        k = int(round(context.get_time() / c.period))
        rng = np.random.default_rng([c.corruption.seed, k])
        P, occluder, _ = occlude(P, c.corruption)
        return corrupt(voxel_down_sample(P, c.voxel_size), rng, c.corruption), occluder

    def _calc(self, context, output):
        output.set_value(to_point_cloud(self.cloud_array(context)[0]))

    def _calc_occluder(self, context, output):
        output.SetFromVector(self.cloud_array(context)[1])
