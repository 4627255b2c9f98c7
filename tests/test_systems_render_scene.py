"""The render SceneGraph mirror renders what a renderer in the plant's SceneGraph renders."""
import numpy as np
import pytest
from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, MakeRenderEngineVtk,
                              RenderCameraCore, RenderEngineVtkParams, Role, Box, Sphere)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from vfdrake.systems.render_scene import add_render_scene_graph


def _scene(mirrored):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), builder)
    body = plant.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.2, 0.05))
    plant.RegisterVisualGeometry(body, RigidTransform([0.02, 0.0, 0.0]), Box(0.1, 0.2, 0.05), "box_visual",
                                 np.array([0.8, 0.2, 0.1, 1.0]))
    plant.RegisterVisualGeometry(body, RigidTransform([0.0, 0.1, 0.05]), Sphere(0.03), "ball_visual",
                                 np.array([0.1, 0.1, 0.9, 1.0]))
    plant.RegisterVisualGeometry(plant.world_body(), RigidTransform([0.0, 0.0, -0.2]), Box(2.0, 2.0, 0.02), "floor",
                                 np.array([0.9, 0.9, 0.9, 1.0]))
    plant.Finalize()
    if mirrored:
        render_sg, _ = add_render_scene_graph(builder, scene_graph, plant.get_geometry_pose_output_port(), "vtk",
                                              MakeRenderEngineVtk(RenderEngineVtkParams()))
    else:
        scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
        render_sg = scene_graph
    core = RenderCameraCore("vtk", CameraInfo(160, 120, 200.0, 200.0, 80.0, 60.0), ClippingRange(0.05, 10.0),
                            RigidTransform())
    X_WC = RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.0, 0.0, 1.0])    # looking straight down
    sensor = builder.AddSystem(RgbdSensor(render_sg.world_frame_id(), X_WC, ColorRenderCamera(core, False),
                                          DepthRenderCamera(core, DepthRange(0.06, 10.0))))
    builder.Connect(render_sg.get_query_output_port(), sensor.query_object_input_port())
    builder.ExportOutput(sensor.color_image_output_port(), "color")
    builder.ExportOutput(sensor.label_image_output_port(), "label")
    diagram = builder.Build()
    return diagram, plant, scene_graph, body


@pytest.mark.parametrize("pose", [([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), ([0.1, -0.05, 0.1], [0.3, -0.2, 0.8])])
def test_mirrored_render_scene_graph_renders_the_same_images(pose):
    images = {}
    for mirrored in (False, True):
        diagram, plant, _, body = _scene(mirrored)
        context = diagram.CreateDefaultContext()
        plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context), body,
                              RigidTransform(RollPitchYaw(pose[1]), pose[0]))
        images[mirrored] = [np.array(diagram.GetOutputPort(name).Eval(context).data) for name in ("color", "label")]
    for k, name in enumerate(("color", "label")):
        diff = np.abs(images[True][k].astype(int) - images[False][k].astype(int))
        assert diff.max() == 0, \
            f"{name} image differs from the single-SceneGraph render at {diff.astype(bool).sum()} px"
    # the pose mattered: the box is in the picture
    assert (images[True][0][:, :, 0] > 150).sum() > 100, "the orange box is not in the rendered image"


def test_plant_scene_graph_keeps_its_geometry_and_owns_no_renderer():
    diagram, plant, scene_graph, _ = _scene(mirrored=True)
    assert scene_graph.RendererCount() == 0, "the plant's SceneGraph must own no renderer (it is posed every step)"
    assert scene_graph.model_inspector().NumGeometriesWithRole(Role.kPerception) == 3
    render_sg = [s for s in diagram.GetSystems() if s.get_name() == "render_scene_graph"][0]
    assert render_sg.RendererCount() == 1
    assert render_sg.model_inspector().NumGeometriesWithRole(Role.kPerception) == 3


def test_station_cameras_look_into_the_render_scene_graph():
    from vfdrake.scenario import load_scenario
    from vfdrake.station import build_station
    station = build_station(load_scenario(None), cameras=True)
    assert station.scene_graph.RendererCount() == 0
    render_sg = [s for s in station.diagram.GetSystems() if s.get_name() == "render_scene_graph"][0]
    inspector = station.scene_graph.model_inspector()
    # The plant's perception geometry, and the ink's dashes the cameras see (vfdrake.systems.ink).
    assert station.ink is not None and station.ink.num_dashes > 0
    assert render_sg.model_inspector().NumGeometriesWithRole(Role.kPerception) == \
        inspector.NumGeometriesWithRole(Role.kPerception) + station.ink.num_dashes


def test_a_plant_scene_graph_that_already_renders_is_refused():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), builder)
    plant.Finalize()
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    with pytest.raises(ValueError, match="already owns a renderer"):
        add_render_scene_graph(builder, scene_graph, plant.get_geometry_pose_output_port(), "vtk2",
                               MakeRenderEngineVtk(RenderEngineVtkParams()))
