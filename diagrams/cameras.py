"""Depth cameras of the cells: Drake ``RgbdSensor``s on the headless VTK renderer."""

from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, MakeRenderEngineVtk,
                              RenderCameraCore, RenderEngineVtkParams)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from leafsystems.deformable.perception import CameraConfig

__all__ = ["RENDERER", "add_rope_camera", "add_depth_camera", "look_at"]


RENDERER = "rope_vtk"



def add_rope_camera(builder, scene_graph, camera: CameraConfig = CameraConfig()) -> RgbdSensor:
    """Adds the VTK renderer (headless: ``MakeRenderEngineVtk(RenderEngineVtkParams())``) if absent and an
    ``RgbdSensor`` fixed in the world at ``camera.X_WC()``, connected to the scene graph's query port."""
    if not scene_graph.HasRenderer(RENDERER):
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
    core = RenderCameraCore(RENDERER, camera.info(), ClippingRange(camera.near, camera.far), RigidTransform())
    depth = DepthRenderCamera(core, DepthRange(camera.near * 1.01, camera.far * 0.99))
    color = ColorRenderCamera(core, False)
    sensor = builder.AddSystem(RgbdSensor(scene_graph.world_frame_id(), camera.X_WC(), color, depth))
    sensor.set_name("rope_camera")
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> RigidTransform:
    """X_WC of a camera at ``eye`` looking at ``target`` (world, m) in Drake's camera convention: z_C along the optical
    axis, x_C to the image's right, y_C down the image (``up`` appears up in the image)."""
    import numpy as np

    eye, target, up = (np.asarray(v, float).reshape(3) for v in (eye, target, up))
    z = target - eye
    if not np.linalg.norm(z) > 0:
        raise ValueError("look_at: eye and target must differ")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if not np.linalg.norm(x) > 1e-9:
        raise ValueError("look_at: the optical axis must not be parallel to up")
    x /= np.linalg.norm(x)
    return RigidTransform(RotationMatrix(np.c_[x, np.cross(z, x), z]), eye)


def add_depth_camera(builder, scene_graph, X_WC: RigidTransform, info: CameraInfo, near: float = 0.1,
                     far: float = 3.0, name: str = "camera") -> RgbdSensor:
    """Adds the VTK renderer (headless) if absent and an ``RgbdSensor`` named ``name`` fixed in the world at
    ``X_WC`` (e.g. :func:`look_at`), with the intrinsics ``info`` and the clipping range [near, far] (m), connected
    to the scene graph's query port."""
    if not (0 < near < far):
        raise ValueError(f"near and far must satisfy 0 < near < far (m), got {near}, {far}")
    if not scene_graph.HasRenderer(RENDERER):
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
    core = RenderCameraCore(RENDERER, info, ClippingRange(near, far), RigidTransform())
    depth = DepthRenderCamera(core, DepthRange(near * 1.01, far * 0.99))
    sensor = builder.AddSystem(RgbdSensor(scene_graph.world_frame_id(), X_WC, ColorRenderCamera(core, False), depth))
    sensor.set_name(name)
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor
