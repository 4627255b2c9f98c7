"""Full-frame detection in the diagram: one rendered station frame through the board-dot
detection and stereo matching, the dot mask it drives, and the pen detector's outputs."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from vfdrake.camera import distort_pixels
from vfdrake.geometry import transform_points
from vfdrake.scenario import load_scenario


def full_frames(scenario):
    """The scenario without windowed rendering: the mask tests look at the whole raw frame after
    the detection, of which windowed rendering renders only the pen marker's window."""
    import dataclasses as dc
    return dc.replace(scenario, image=dc.replace(scenario.image, windowed_rendering=False))


def draw_at(scenario, t=0.45):
    from vfdrake.diagrams.draw import build_draw_diagram
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.station import build_station
    draw = build_draw_diagram(scenario, calibration_from_station(build_station(scenario, cameras=False)))
    simulator = Simulator(draw.diagram)
    simulator.AdvanceTo(t)                      # ready (0.3 s), request at 1/3 s, detection and plan at 0.4 s
    return draw, simulator.get_context()


@pytest.fixture(scope="module")
def draw_after_detection():
    return draw_at(load_scenario())


@pytest.fixture(scope="module")
def draw_after_detection_full_frames():
    return draw_at(full_frames(load_scenario()))


def test_board_dots_are_found_triangulated_and_ordered_from_one_rendered_frame(draw_after_detection):
    draw, context = draw_after_detection
    detector = draw.blocks.detector
    served, dots, q = detector.result(detector.GetMyContextFromRoot(context))
    assert served == 1 and dots is not None and not dots.problems, dots and dots.problems
    station = draw.station
    true = transform_points(station.X_WBoard, [[d.x, d.y, 0.0] for d in station.scenario.whiteboard.dots])
    assert len(dots.dots_B) == len(true) == 4
    nearest = np.array([np.min(np.linalg.norm(true - p, axis=1)) for p in dots.dots_B])
    assert nearest.max() < 2e-3, f"triangulated dots within 2 mm of the true ones: {nearest * 1000} mm"
    # Drawing order: nearest neighbour from the pen tip (ground truth for the check only).
    tip = station.kinematics.fk_tool(q)[:3, 3]
    order, rest = [], list(range(4))
    current = tip
    while rest:
        j = min(rest, key=lambda i: np.linalg.norm((true[i] - current)[:2] if not order else true[i] - current))
        order.append(j)
        rest.remove(j)
        current = true[j]
    assert np.allclose(dots.dots_B, true[order], atol=2e-3), "the detected dots in nearest-neighbour order"
    # The tool's own blobs (gripper dots, pen dots, tip, marker) are not board dots.
    X_BG = station.kinematics.fk_tool(q)
    assert np.min(np.linalg.norm(dots.dots_B - X_BG[:3, 3], axis=1)) > 0.06
    assert np.all(np.isfinite(dots.marker_uv)), "the pen's marker is found in both cameras"


def test_the_detection_sees_full_frames_and_the_frames_after_it_are_windows_around_the_marker(draw_after_detection):
    draw, context = draw_after_detection
    detector = draw.blocks.detector
    detector_context = detector.GetMyContextFromRoot(context)
    (request, time, problems), = detector.history(detector_context)
    assert request == 1 and abs(time - 0.4) < 1e-6 and not problems, detector.history(detector_context)
    assert detector.GetOutputPort("full_frame_request").Eval(detector_context)[0] == 0.0, "answered: no full frames"
    station_context = draw.station.diagram.GetMyContextFromRoot(context)
    windows = [draw.station.diagram.GetOutputPort(f"camera{k}_rendered_window").Eval(station_context) for k in (1, 2)]
    assert any((w[2] - w[0]) * (w[3] - w[1]) < 0.2 * 320 * 240 for w in windows), \
        f"tracking the marker, a camera renders only a window: {windows}"


def test_the_dot_mask_paints_exactly_the_detected_dots(draw_after_detection_full_frames):
    draw, context = draw_after_detection_full_frames
    detector_context = draw.blocks.detector.GetMyContextFromRoot(context)
    dots = draw.blocks.detector.result(detector_context)[1]
    for k, mask in enumerate(draw.blocks.masks):
        mask_context = mask.GetMyContextFromRoot(context)
        raw = np.asarray(mask.GetInputPort("image").Eval(mask_context).data)[:, :, 0].astype(int)
        masked = np.asarray(mask.GetOutputPort("masked_image").Eval(mask_context).data)[:, :, 0].astype(int)
        painted = masked != raw
        yy, xx = np.mgrid[:raw.shape[0], :raw.shape[1]]
        inside = np.zeros_like(painted)
        # The detection's dots are in ideal (undistorted) pixels; the mask paints the raw image.
        K, dist = draw.blocks.detector._Ks[k], draw.station.scenario.cameras[k].distortion
        raw_uv = distort_pixels(K, dist, dots.dots_uv[k])
        painted_at = np.asarray(mask.GetInputPort("dots").Eval(mask_context)).reshape(-1, 3)
        np.testing.assert_allclose(painted_at[:len(raw_uv), :2], raw_uv, atol=1e-9)
        for (u, v), r in zip(raw_uv, dots.dots_radius_px[k] + 1.0):
            inside |= (xx - u) ** 2 + (yy - v) ** 2 <= r * r
            assert raw[int(round(v)), int(round(u))] < 70, "a board dot is dark in the camera's image"
            assert masked[int(round(v)), int(round(u))] > 120, "and painted with the board's background"
        assert not np.any(painted & ~inside), f"camera {k + 1}: pixels changed outside the dots"


def test_the_planner_answers_the_detection_with_targets_and_a_prior(draw_after_detection):
    from vfdrake.systems.drawing_planner import unpack_drawing_plan
    draw, context = draw_after_detection
    planner = draw.blocks.planner
    planner_context = planner.GetMyContextFromRoot(context)
    plan_id, targets, dots_uv, offset, radius = unpack_drawing_plan(
        planner.GetOutputPort("drawing_plan").Eval(planner_context), planner.max_targets)
    assert plan_id == 1 and targets.shape == (5, 4) and dots_uv.shape == (4, 4)
    prior = planner.GetOutputPort("plane_prior").Eval(planner_context)
    assert prior[0] == 1 and abs(prior[3] - draw.station.scenario.whiteboard.p4) < 0.05
    assert draw.supervisor.phase_name(context) == "tare", draw.supervisor.messages(context)


#: A strong lens (k1 = -1: 1-1.3 px at the board's dots, ~11 px at the image corners), so that the
#: undistortion's effect on the triangulated dots stands out from their ~1 mm stereo noise.
STRONG_LENS = [-1.0, 0.0, 1e-3, -1e-3]


def distorted_scenario(dist):
    import dataclasses as dc
    scenario = load_scenario()
    return dc.replace(scenario, cameras=[dc.replace(c, distortion=list(dist)) for c in scenario.cameras])


@pytest.fixture(scope="module")
def draw_with_lens():
    """The dot detection of the draw diagram on distorted images, with and without undistortion."""
    from vfdrake.diagrams.draw import DrawOptions, build_draw_diagram
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.station import build_station
    scenario = full_frames(distorted_scenario(STRONG_LENS))     # the mask test reads the whole raw frame
    calibration = calibration_from_station(build_station(scenario, cameras=False))
    runs = {}
    for undistort in (True, False):
        draw = build_draw_diagram(scenario, calibration, DrawOptions(undistort=undistort))
        simulator = Simulator(draw.diagram)
        simulator.AdvanceTo(0.45)
        runs[undistort] = (draw, simulator.get_context())
    return calibration, runs


def dot_errors(draw, context):
    detector = draw.blocks.detector
    dots = detector.result(detector.GetMyContextFromRoot(context))[1]
    assert dots is not None and not dots.problems, dots and dots.problems
    true = transform_points(draw.station.X_WBoard, [[d.x, d.y, 0.0] for d in draw.station.scenario.whiteboard.dots])
    assert len(dots.dots_B) == len(true)
    return np.array([np.min(np.linalg.norm(true - p, axis=1)) for p in dots.dots_B])


def test_with_a_distorting_lens_the_board_dots_are_found_and_undistortion_matters(draw_with_lens):
    calibration, runs = draw_with_lens
    assert np.allclose(calibration["dist1"], STRONG_LENS + [0.0]), "the true calibration carries the lens"
    with_lens = dot_errors(*runs[True])
    without = dot_errors(*runs[False])
    assert with_lens.max() < 2e-3, f"triangulated dots within 2 mm with undistortion: {with_lens * 1000} mm"
    assert with_lens.max() < 0.6 * without.max(), \
        f"undistortion: {with_lens.max() * 1000:.2f} mm, without: {without.max() * 1000:.2f} mm"


def test_with_a_lens_the_dot_mask_is_in_raw_image_pixels(draw_with_lens):
    from vfdrake.camera import distort_pixels
    from vfdrake.vision.detection import detect_blobs
    calibration, runs = draw_with_lens
    draw, context = runs[True]
    detector = draw.blocks.detector
    detector_context = detector.GetMyContextFromRoot(context)
    dots = detector.result(detector_context)[1]
    for k, mask in enumerate(draw.blocks.masks):
        painted = detector.GetOutputPort(f"camera{k + 1}_dot_mask").Eval(detector_context).reshape(-1, 3)
        painted = painted[np.isfinite(painted[:, 0])]
        np.testing.assert_allclose(painted[:, :2], distort_pixels(calibration[f"K{k + 1}"], calibration[f"dist{k + 1}"],
                                                                  dots.dots_uv[k]), atol=1e-9)
        raw = np.asarray(mask.GetInputPort("image").Eval(mask.GetMyContextFromRoot(context)).data)[:, :, 0]
        blobs = detect_blobs(raw, threshold=70).uv
        offsets = np.array([np.min(np.linalg.norm(blobs - uv, axis=1)) for uv in painted[:, :2]])
        assert offsets.max() < 0.3, f"camera {k + 1}: mask centres {offsets.round(3)} px from the raw dots"


def test_with_a_lens_the_pen_detector_reports_ideal_pixels():
    from vfdrake.camera import project_points
    from vfdrake.diagrams.grasp import build_grasp_diagram
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.station import build_station
    from vfdrake.tool_geometry import gripper_dots_G
    scenario = distorted_scenario(STRONG_LENS)
    calibration = calibration_from_station(build_station(scenario, cameras=False))
    grasp = build_grasp_diagram(scenario, calibration)
    simulator = Simulator(grasp.diagram)
    simulator.AdvanceTo(0.6)
    served, detection, q = grasp.detector.result(grasp.detector.GetMyContextFromRoot(simulator.get_context()))
    assert served == 1 and detection.ok, detection.problems
    p_B = transform_points(grasp.station.kinematics.fk_tool(q), gripper_dots_G())
    ideal = np.stack([project_points(calibration[f"K{k}"], calibration[f"X_BC{k}"], p_B) for k in (1, 2)])
    error = np.linalg.norm(detection.gripper_uv - ideal, axis=2)
    assert error.max() < 0.3, f"gripper dots {error.round(3)} px from their ideal (pinhole) projection"
    assert np.all(np.isfinite(detection.pen_uv)), "the pen's pattern is found in both cameras"


def test_a_detection_waits_for_full_frames_and_asks_for_them_meanwhile():
    from vfdrake.diagrams.grasp import grasp_model_points
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.station import build_station
    from vfdrake.systems.detectors import PenDetector
    from vfdrake.tool_geometry import gripper_dots_G
    from pydrake.systems.sensors import ImageGrey8U
    station = build_station(load_scenario(), cameras=False)
    detector = PenDetector(calibration_from_station(station), station.kinematics, gripper_dots_G(),
                           grasp_model_points()[0], 1 / 15, (320, 240))
    context = detector.CreateDefaultContext()
    blank = ImageGrey8U(320, 240)
    blank.mutable_data[:] = 200
    for k in (1, 2):
        detector.GetInputPort(f"camera{k}_image").FixValue(context, blank)
    detector.GetInputPort("joint_position_measured").FixValue(context, np.radians(station.scenario.robot.q_initial_deg))
    detector.GetInputPort("detect_request").FixValue(context, [1.0])
    detector.GetInputPort("camera1_rendered_window").FixValue(context, [0.0, 0.0, 320.0, 240.0])
    detector.GetInputPort("camera2_rendered_window").FixValue(context, [100.0, 80.0, 180.0, 140.0])
    simulator = Simulator(detector, context)
    simulator.AdvanceTo(0.2)
    assert detector.result(context)[0] == 0, "no detection on a windowed frame"
    assert detector.GetOutputPort("full_frame_request").Eval(context)[0] == 1.0, "it asks for full frames"
    detector.GetInputPort("camera2_rendered_window").FixValue(context, [0.0, 0.0, 320.0, 240.0])
    simulator.AdvanceTo(0.3)
    assert detector.result(context)[0] == 1, "the request is answered at the first sample with full frames"
    assert detector.GetOutputPort("full_frame_request").Eval(context)[0] == 0.0


def test_with_a_five_coefficient_lens_the_pen_detector_gives_opencvs_undistorted_points():
    """Issue 17 item 3, the detections: projected (noise-free) raw dots of a [k1, k2, p1, p2, k3]
    lens come out of the pen detector as cv2.undistortPoints' ideal pixels (within 1e-6 px)."""
    import dataclasses as dc

    import cv2
    from vfdrake.diagrams.grasp import build_grasp_diagram
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.scenario import with_features
    from vfdrake.station import build_station
    dist5 = [-0.25, 0.1, 2e-3, -1.5e-3, 0.05]
    scenario = with_features(distorted_scenario(dist5), "projected")
    scenario = dc.replace(scenario, image=dc.replace(scenario.image, projected_centroid_sigma_px=0.0))
    calibration = calibration_from_station(build_station(scenario, cameras=False))
    assert calibration["dist1"].tolist() == dist5
    grasp = build_grasp_diagram(scenario, calibration)
    simulator = Simulator(grasp.diagram)
    context = grasp.detector.GetMyContextFromRoot(simulator.get_context())
    for step in range(1, 16):           # just past the detector's update: its frames are still the inputs
        simulator.AdvanceTo(step * grasp.period + 1e-6)
        served, detection, _ = grasp.detector.result(context)
        if served == 1:
            break
    assert served == 1 and detection.ok, detection.problems
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    for k in (1, 2):
        # The raw dots the detector read.
        points = grasp.detector.GetInputPort(f"camera{k}_features").Eval(context).reshape(-1, 3)
        raw = points[np.isfinite(points).all(axis=1), :2]
        K, dist = calibration[f"K{k}"], np.array(dist5)
        expected = cv2.undistortPoints(raw.reshape(-1, 1, 2), K, dist, P=K, criteria=criteria).reshape(-1, 2)
        found = detection.gripper_uv[k - 1]
        error = np.array([np.abs(expected - uv).max(axis=1).min() for uv in found])
        assert error.max() < 1e-6, f"camera {k}: gripper dots {error} px from cv2.undistortPoints of the raw dots"
        radial = cv2.undistortPoints(raw.reshape(-1, 1, 2), K, np.r_[dist[:2], 0.0, 0.0, 0.0], P=K,
                                     criteria=criteria).reshape(-1, 2)
        cut = np.array([np.abs(radial - uv).max(axis=1).min() for uv in found])
        assert cut.min() > 1e-3, f"camera {k}: p1, p2, k3 should matter at this level ({cut} px)"
