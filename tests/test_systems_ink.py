"""InkDashes: dashes laid along the tip's path on the board while it presses, parked otherwise."""
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import SceneGraph
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from vfdrake.systems.ink import INK_PARK_W, InkDashes, register_ink_dashes

TIP_RADIUS = 0.002
X_WBoard = np.eye(4)
X_WBoard[2, 3] = 0.8          # a horizontal board at 0.8 m


def make_ink(count=10, spacing=0.0015):
    scene_graph = SceneGraph()
    _, frames = register_ink_dashes(scene_graph, count)
    poses = AbstractValue.Make([RigidTransform(), RigidTransform()])
    ink = InkDashes(frames, poses, 1, TIP_RADIUS, X_WBoard, period=0.1, spacing_m=spacing)
    return ink, frames


def set_tip(ink, context, x, force_N):
    tip = RigidTransform([x, 0.1, 0.8 + TIP_RADIUS - 0.0005])          # pressed 0.5 mm into the board
    ink.get_input_port(0).FixValue(context, AbstractValue.Make([RigidTransform(), tip]))
    ink.get_input_port(1).FixValue(context, [0.0, 0.0, force_N])


def test_dashes_follow_the_pressing_tip_every_spacing_and_stop_when_it_lifts():
    ink, frames = make_ink()
    context = ink.CreateDefaultContext()
    simulator = Simulator(ink, context)
    set_tip(ink, context, 0.0, 2.0)
    simulator.AdvanceTo(0.05)                       # t = 0: the first dash where the tip lands
    set_tip(ink, context, 0.0045, 2.0)
    simulator.AdvanceTo(0.15)                       # t = 0.1: 4.5 mm further, three more dashes
    set_tip(ink, context, 0.02, 0.0)
    simulator.AdvanceTo(0.25)                       # lifted: nothing laid
    laid, overflow = ink.GetOutputPort("ink_status").Eval(context)
    assert (laid, overflow) == (4, 0)
    poses = ink.GetOutputPort("dash_poses").Eval(context)
    xs = [poses.value(frames[k]).translation()[0] for k in range(4)]
    assert np.allclose(xs, [0.0, 0.0015, 0.003, 0.0045], atol=1e-9), xs
    z = poses.value(frames[1]).translation()[2]
    assert abs(z - 0.8002) < 1e-9, f"on the board surface, 0.2 mm above it, not at the pressed tip: {z}"
    assert np.allclose(poses.value(frames[4]).translation(), INK_PARK_W), "unused dashes are parked out of view"


def test_more_dashes_than_registered_are_counted_not_laid():
    ink, frames = make_ink(count=3)
    context = ink.CreateDefaultContext()
    simulator = Simulator(ink, context)
    set_tip(ink, context, 0.0, 2.0)
    simulator.AdvanceTo(0.05)
    set_tip(ink, context, 0.006, 2.0)
    simulator.AdvanceTo(0.15)
    assert list(ink.GetOutputPort("ink_status").Eval(context)) == [3, 2]


def test_a_light_touch_or_a_tip_off_the_board_writes_nothing():
    ink, _ = make_ink()
    context = ink.CreateDefaultContext()
    set_tip(ink, context, 0.0, 0.01)
    assert ink.contact_point(context) is None, "below the 0.05 N threshold"
    tip = RigidTransform([0.0, 0.0, 0.9])
    ink.get_input_port(0).FixValue(context, AbstractValue.Make([RigidTransform(), tip]))
    ink.get_input_port(1).FixValue(context, [0.0, 0.0, 2.0])
    assert ink.contact_point(context) is None, "10 cm above the board"
