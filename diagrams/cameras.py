"""Depth cameras of the cells: Drake ``RgbdSensor``s on the headless VTK renderer."""

from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, MakeRenderEngineVtk,
                              RenderCameraCore, RenderEngineVtkParams)
from pydrake.math import RigidTransform
from pydrake.systems.sensors import RgbdSensor

from leafsystems.deformable.perception import CameraConfig

__all__ = ["RENDERER", "add_rope_camera"]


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
