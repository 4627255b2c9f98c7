"""A second SceneGraph that holds only what the cameras render, posed on demand.

Why: in Drake 1.51 every pose update of a SceneGraph that owns a render engine also moves every
dynamic geometry in that engine (``GeometryState::FinalizePoseUpdate``). The plant's contact query
pulls a pose update at each 1 ms step, so a renderer in the plant's SceneGraph costs about
0.2 ms per step on these machines (measured: plant + servo with a renderer and no render at all
drops from about 6x to about 2.5x real time), more than the renders themselves at 2 x 30 Hz.

So the plant's SceneGraph keeps proximity and illustration (and its perception-role geometry,
for inspection) without a renderer, and the cameras look into this *render* SceneGraph: a copy of
every perception-role geometry of the plant's SceneGraph (same shapes, poses in frame and
perception properties, so labels and colours are unchanged), whose frames are posed by
:class:`GeometryPoseMirror` from the plant's geometry poses. The mirror's output is evaluated only
when a camera renders, so the renderer's pose update happens once per render, not once per step.
The images are those a renderer in the plant's SceneGraph would give (a test compares colour and
label images pixel for pixel on a small scene).

Written here because Drake has no switch to defer a renderer's pose update.
"""
from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.geometry import FramePoseVector, GeometryFrame, GeometryInstance, Role, SceneGraph
from pydrake.systems.framework import LeafSystem

__all__ = ["GeometryPoseMirror", "add_render_scene_graph"]


class GeometryPoseMirror(LeafSystem):
    """Copies frame poses from one SceneGraph's frames onto another's (renamed frame ids).

    Parameters
    ----------
    frame_map : list of (FrameId, FrameId)
        (frame in the source SceneGraph, frame registered in the render SceneGraph).

    Ports
    -----
    source_geometry_poses (input, FramePoseVector): e.g. the plant's geometry pose output (X_WF of
        its frames, world-parented).
    render_geometry_poses (output, FramePoseVector): the same poses keyed by the render frames.
    """

    def __init__(self, frame_map):
        super().__init__()
        self._frame_map = list(frame_map)
        self.DeclareAbstractInputPort("source_geometry_poses", AbstractValue.Make(FramePoseVector()))
        self.DeclareAbstractOutputPort("render_geometry_poses", lambda: AbstractValue.Make(FramePoseVector()),
                                       self._calc)

    def _calc(self, context, output):
        poses = self.get_input_port(0).Eval(context)
        out = output.get_mutable_value()
        out.clear()
        for source_id, render_id in self._frame_map:
            out.set_value(render_id, poses.value(source_id))


def add_render_scene_graph(builder, scene_graph, geometry_poses_output_port, renderer_name, render_engine,
                           name="render_scene_graph"):
    """Add a render SceneGraph mirroring ``scene_graph``'s perception-role geometry.

    Call after the plant is finalized (its geometry registered).

    Parameters
    ----------
    builder : DiagramBuilder
    scene_graph : SceneGraph
        The plant's SceneGraph (it must own no renderer: that would defeat the purpose).
    geometry_poses_output_port : OutputPort
        The plant's ``get_geometry_pose_output_port()`` (FramePoseVector of its frames).
    renderer_name : str
    render_engine : RenderEngine
        Added to the render SceneGraph under ``renderer_name``.

    Returns
    -------
    (SceneGraph, GeometryPoseMirror)
        Connect cameras to the returned SceneGraph's query output port; its world frame id is
        the plant SceneGraph's.
    """
    if scene_graph.RendererCount() > 0:
        raise ValueError("add_render_scene_graph: the plant's SceneGraph already owns a renderer; it would still be "
                         "re-posed at every step (add the renderer only to the render SceneGraph)")
    inspector = scene_graph.model_inspector()
    render_sg = builder.AddSystem(SceneGraph())
    render_sg.set_name(name)
    render_sg.AddRenderer(renderer_name, render_engine)
    source_id = render_sg.RegisterSource("perception_mirror")
    world = inspector.world_frame_id()
    frame_map, render_frames = [], {}
    for geometry_id in inspector.GetAllGeometryIds(Role.kPerception):
        frame_id = inspector.GetFrameId(geometry_id)
        instance = GeometryInstance(inspector.GetPoseInFrame(geometry_id), inspector.GetShape(geometry_id).Clone(),
                                    inspector.GetName(geometry_id))
        instance.set_perception_properties(inspector.GetPerceptionProperties(geometry_id))
        if frame_id == world:
            render_sg.RegisterAnchoredGeometry(source_id, instance)
            continue
        if frame_id not in render_frames:
            render_frames[frame_id] = render_sg.RegisterFrame(
                source_id, GeometryFrame(inspector.GetName(frame_id), inspector.GetFrameGroup(frame_id)))
            frame_map.append((frame_id, render_frames[frame_id]))
        render_sg.RegisterGeometry(source_id, render_frames[frame_id], instance)
    mirror = builder.AddSystem(GeometryPoseMirror(frame_map))
    mirror.set_name(f"{name}_pose_mirror")
    builder.Connect(geometry_poses_output_port, mirror.get_input_port(0))
    builder.Connect(mirror.get_output_port(0), render_sg.get_source_pose_port(source_id))
    return render_sg, mirror
