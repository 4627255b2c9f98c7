"""vision/board_dots.py: where the grasp holds the pen, from the triangulated marker."""
import numpy as np

from vfdrake.geometry import make_pose
from vfdrake.vision.board_dots import HELD_PEN_GATE_M, held_pen_in_tool_frame

R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])      # the drawing orientation
X_BG = make_pose(R, [1.0, 0.1, 1.0])
TIP_G, MARKER_G = np.array([0.135, 0.0, 0.004]), np.array([0.07, 0.0, 0.0162])


def seen(shift_G):
    """[tip, marker] in B as triangulated, the pen shifted by ``shift_G`` in the grasp."""
    return np.vstack([X_BG[:3, :3] @ (p + shift_G) + X_BG[:3, 3] for p in (TIP_G, MARKER_G)])


def test_a_grasp_offset_larger_than_the_marker_error_shifts_tip_and_marker():
    shift = np.array([0.002, -0.001, 0.0025])
    tip, marker, applied = held_pen_in_tool_frame(X_BG, seen(shift), TIP_G, MARKER_G)
    np.testing.assert_allclose(applied, shift, atol=1e-12)
    np.testing.assert_allclose(tip, TIP_G + shift, atol=1e-12)
    np.testing.assert_allclose(marker - tip, MARKER_G - TIP_G, atol=1e-12), "a translation: the offset is kept"


def test_within_the_gate_and_unseen_the_nominal_grasp_is_kept():
    small = np.array([0.0, 0.0, 0.9 * HELD_PEN_GATE_M])
    tip, marker, applied = held_pen_in_tool_frame(X_BG, seen(small), TIP_G, MARKER_G)
    assert np.array_equal(tip, TIP_G) and np.array_equal(marker, MARKER_G) and not applied.any()
    tip, _, applied = held_pen_in_tool_frame(X_BG, np.full((2, 3), np.nan), TIP_G, MARKER_G)
    assert np.array_equal(tip, TIP_G) and not applied.any()


def test_the_board_dots_are_found_among_a_projected_cameras_dots():
    """detect_board_dots on Blobs (a projected camera's dots, no image) at the drawing's ready pose:
    every board dot found and triangulated (true calibration, 0.1 px centroid noise)."""
    import dataclasses as dc
    from vfdrake.diagrams.draw import scenario_at_ready_pose
    from vfdrake.geometry import transform_points
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.scenario import load_scenario, with_features
    from vfdrake.station import build_station
    from vfdrake.systems.detectors import tool_dots_in_tool_frame
    from vfdrake.tool_geometry import X_PG_grasp, gripper_dots_G, marker_in_tool_frame, pen_dots_P, tip_in_tool_frame
    from vfdrake.vision.board_dots import detect_board_dots
    from vfdrake.vision.projected_features import blobs_from_points
    s = with_features(scenario_at_ready_pose(load_scenario()), "projected")
    station = build_station(s)
    cal = calibration_from_station(station)
    poses = station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.diagram.CreateDefaultContext()))
    blobs = [blobs_from_points(capture.project(poses, 0)) for capture in station.captures]
    X_BG = station.kinematics.fk_tool(np.radians(s.robot.q_initial_deg))
    tool_B = transform_points(X_BG, tool_dots_in_tool_frame(gripper_dots_G(), pen_dots_P(), X_PG_grasp()))
    dots = detect_board_dots(blobs, (cal["K1"], cal["K2"]), (cal["X_BC1"], cal["X_BC2"]), tool_B,
                             transform_points(X_BG, tip_in_tool_frame()[None])[0],
                             transform_points(X_BG, marker_in_tool_frame()[None])[0],
                             (s.table.height - 0.05, s.table.height + 0.6), dists=(cal["dist1"], cal["dist2"]),
                             image_size=(320, 240))
    assert dots.problems == (), dots.problems
    truth = station.known_features
    board = [i for i, name in enumerate(truth.names) if name.startswith("board_dot_")]
    true_B = transform_points(station.X_WBoard, truth.p_BF[board])
    errors = np.min(np.linalg.norm(dots.dots_B[:, None] - true_B[None], axis=2), axis=1)
    assert len(dots.dots_B) == len(board) and errors.max() < 0.002, f"dot errors {errors} m"
