"""Tests of the FeatureTracker LeafSystem (windowed extraction + Kalman tracking, two cameras)."""
import cv2
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageGrey8U, ImageRgba8U

from vfdrake.systems.feature_tracker import FeatureTracker
from vfdrake.vision.dots import (REASON_BAD_IMAGE, REASON_TOUCHES_BORDER, REASON_WRONG_SIZE,
                                 extract_dots_per_window)
from vfdrake.vision.kalman import (TRACK_GATED, TRACK_LOST, TRACK_MEASURED, TRACK_MISSED,
                                   TRACK_REASONS, TRACK_UNINITIALIZED)

H = 1.0 / 15.0
BASE = np.array([[100.3, 100.7], [140.2, 101.1], [100.9, 141.4], [141.5, 139.8]])
OFFSET_CAM2 = np.array([25.0, -8.0])


def draw(centres, size=(320, 240)):
    """Anti-aliased dark disks (radius 4 px) on a light background, cv2 1/16 px fixed point."""
    image = np.full((size[1], size[0]), 200, np.uint8)
    for c in np.atleast_2d(centres):
        cv2.circle(image, (int(round(c[0] * 16)), int(round(c[1] * 16))), 64, 20, -1,
                   lineType=cv2.LINE_AA, shift=4)
    return image


def rgba(gray):
    image = ImageRgba8U(gray.shape[1], gray.shape[0])
    image.mutable_data[:, :, :3] = gray[:, :, None]
    image.mutable_data[:, :, 3] = 255
    return image


def quantized(centres):
    return np.round(np.asarray(centres) * 16) / 16


def make(initial=True, **kwargs):
    start = np.stack([BASE + [0.8, -0.6], BASE + OFFSET_CAM2 + [-0.7, 0.9]]) if initial else None
    system = FeatureTracker(4, H, initial_positions=start, **kwargs)
    context = system.CreateDefaultContext()
    return system, context


def outputs(system, context):
    return {name: system.GetOutputPort(name).Eval(context)
            for name in ("feature_positions", "feature_valid", "feature_covariance",
                         "predicted_feature_positions", "feature_status")}


def test_port_names_and_sizes():
    system, _ = make()
    assert [system.get_input_port(i).get_name() for i in range(system.num_input_ports())] == [
        "camera1_image", "camera2_image", "predicted_image_velocity", "track_initialization",
        "camera1_capture_time", "camera2_capture_time", "camera1_rendered_window", "camera2_rendered_window"]
    assert system.GetInputPort("predicted_image_velocity").size() == 16
    sizes = {system.get_output_port(i).get_name(): system.get_output_port(i).size()
             for i in range(system.num_output_ports())}
    assert sizes == {"feature_positions": 16, "feature_valid": 8, "feature_covariance": 16,
                     "predicted_feature_positions": 16, "feature_status": 8, "render_window_request": 10}


def test_static_dots_are_measured_in_both_cameras():
    system, context = make()
    system.GetInputPort("camera1_image").FixValue(context, rgba(draw(BASE)))
    system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2)))
    Simulator(system, context).AdvanceTo(4.5 * H)
    out = outputs(system, context)
    truth = quantized(np.vstack([BASE, BASE + OFFSET_CAM2]))
    assert np.abs(out["feature_positions"].reshape(-1, 2) - truth).max() < 0.2
    assert out["feature_valid"].tolist() == [1.0] * 8
    assert np.all(out["feature_status"] == TRACK_REASONS.index(TRACK_MEASURED))
    assert np.all((out["feature_covariance"] > 0) & (out["feature_covariance"] < 2.0))
    assert system.feature_reasons(context) == [TRACK_MEASURED] * 8


def test_measurements_equal_the_per_window_reference_extraction():
    # The tracker's batched extraction (all windows of a frame at once) measures what the
    # per-window reference measures in the same windows: one dot cut by the image border, one
    # missing, one whose window is cut by the dot (border retry), one plain.
    start = np.array([[5.0, 100.0], [200.0, 200.0], [100.0, 106.0], [150.3, 60.2]])
    system = FeatureTracker(4, H, initial_positions=np.stack([start, start]), num_cameras=2)
    context = system.CreateDefaultContext()
    gray = draw(np.array([[4.0, 100.0], [100.0, 110.0], [150.0, 60.0]]))
    for port in ("camera1_image", "camera2_image"):
        system.GetInputPort(port).FixValue(context, rgba(gray))
    prediction = system.GetOutputPort("predicted_feature_positions").Eval(context).reshape(2, 4, 2)[0].copy()
    Simulator(system, context).AdvanceTo(0.5 * H)
    reference = extract_dots_per_window(cv2.cvtColor(rgba(gray).data, cv2.COLOR_RGBA2GRAY), prediction,
                                        border_retry_window=31)
    assert extract_dots_per_window(gray, prediction).reasons[2] == REASON_TOUCHES_BORDER, "no retry exercised"
    out = outputs(system, context)
    assert out["feature_valid"][:4].tolist() == reference.valid.astype(float).tolist() == [0, 0, 1, 1], \
        system.feature_reasons(context)
    measured = out["feature_positions"].reshape(2, 4, 2)[0]
    assert np.abs(measured[reference.valid] - reference.uv[reference.valid]).max() < 1e-9
    reasons = system.feature_reasons(context)[:4]
    assert [reason in text or reason == "ok" for reason, text in zip(reference.reasons, reasons)] == [True] * 4, \
        (reference.reasons, reasons)


def run_motion(system, context, n_frames, hidden=(), velocity_input=True, speed=85.0):
    """Dots move at `speed` px/s along u; frames k in `hidden` show no dot in camera 1."""
    simulator = Simulator(system, context)
    if velocity_input:
        system.GetInputPort("predicted_image_velocity").FixValue(context, np.tile([speed, 0.0], 8))
    log = []
    for k in range(n_frames):
        shift = np.array([speed * H * k, 0.0])
        image1 = draw(np.zeros((0, 2))) if k in hidden else draw(BASE + shift)
        system.GetInputPort("camera1_image").FixValue(context, rgba(image1))
        system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2 + shift)))
        simulator.AdvanceTo((k + 0.5) * H)
        out = outputs(system, context)
        next_truth = np.vstack([BASE, BASE + OFFSET_CAM2]) + [speed * H * (k + 1), 0.0]
        log.append((out, next_truth))
    return log


def test_moving_dots_tracked_with_commanded_image_velocity():
    system, context = make()
    # Start with the dots already moving (the filter starts at velocity 0 -> initial transient).
    log = run_motion(system, context, 20)
    errors = [np.abs(out["predicted_feature_positions"].reshape(-1, 2) - truth).max()
              for out, truth in log[6:]]
    assert all(out["feature_valid"].min() == 1.0 for out, _ in log), "a dot was lost while moving"
    assert max(errors) < 0.5, f"prediction error up to {max(errors):.2f} px with the command fed in"
    step = 85.0 * H
    assert step > 10 * max(errors), "previous-position prediction would be off by a whole step"


def test_hidden_three_frames_coasts_and_reacquires_longer_is_lost():
    system, context = make()
    log = run_motion(system, context, 20, hidden=range(8, 11))
    status = np.array([out["feature_status"][:4] for out, _ in log])
    valid = np.array([out["feature_valid"] for out, _ in log])
    assert np.all(status[8:11] == TRACK_REASONS.index(TRACK_MISSED)), status[6:13]
    assert np.all(status[11:] == TRACK_REASONS.index(TRACK_MEASURED)), "not reacquired"
    assert np.all(valid[8:11, :4] == 0) and np.all(valid[:, 4:] == 1), "camera 2 must be unaffected"
    variance = np.array([out["feature_covariance"][0] for out, _ in log])
    assert variance[8] < variance[9] < variance[10], "covariance should grow while coasting"
    coast = np.array([out["feature_positions"][:2] for out, _ in log[8:11]])
    truth = np.array([BASE[0] + [85.0 * H * k, 0.0] for k in range(8, 11)])
    assert np.abs(coast - truth).max() < 1.0, "coasted positions drifted"

    system, context = make()
    log = run_motion(system, context, 16, hidden=range(5, 16))
    status = np.array([out["feature_status"][:4] for out, _ in log])
    assert np.all(status[9:] == TRACK_REASONS.index(TRACK_LOST)), status[:, 0]
    assert "lost" in system.feature_reasons(context)[0]


def test_a_repeated_frame_with_the_same_capture_time_coasts_instead_of_measuring_old_data():
    """A dropped frame (the grabber repeats the last image and its capture time) is no new data."""
    system, context = make()
    simulator = Simulator(system, context)
    speed = 85.0
    system.GetInputPort("predicted_image_velocity").FixValue(context, np.tile([speed, 0.0], 8))
    repeated = (6, 7)
    image1, time1 = None, None
    for k in range(10):
        shift = np.array([speed * H * k, 0.0])
        if k not in repeated:
            image1, time1 = rgba(draw(BASE + shift)), k * H
        system.GetInputPort("camera1_image").FixValue(context, image1)
        system.GetInputPort("camera1_capture_time").FixValue(context, [time1])
        system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2 + shift)))
        system.GetInputPort("camera2_capture_time").FixValue(context, [k * H])
        simulator.AdvanceTo((k + 0.5) * H)
        out = outputs(system, context)
        if k in repeated:
            assert np.all(out["feature_status"][:4] == TRACK_REASONS.index(TRACK_MISSED)), out["feature_status"]
            assert np.all(out["feature_valid"][:4] == 0.0) and np.all(out["feature_valid"][4:] == 1.0)
            assert "no new frame" in system.feature_reasons(context)[0]
            error = np.abs(out["feature_positions"][:8].reshape(-1, 2) - (BASE + shift)).max()
            assert error < 1.0, f"coasted {error:.2f} px from the dots (the old frame is {speed * H:.1f} px behind)"
        else:
            assert np.all(out["feature_valid"] == 1.0), f"frame {k}: {system.feature_reasons(context)}"


@pytest.mark.parametrize("level", [0, 255])
def test_a_blinded_camera_black_or_white_measures_nothing(level):
    """A black frame is one dark region filling every window: without the uniform-image check the
    extraction would report a 'dot' at each prediction and the tracker would believe its own guess."""
    system, context = make()
    system.GetInputPort("camera1_image").FixValue(context, rgba(np.full((240, 320), level, np.uint8)))
    system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2)))
    Simulator(system, context).AdvanceTo(1.5 * H)
    out = outputs(system, context)
    assert np.all(out["feature_valid"][:4] == 0.0) and np.all(out["feature_valid"][4:] == 1.0), out["feature_valid"]
    assert "uniform image" in system.feature_reasons(context)[0]


def test_bad_images_give_invalid_features_with_reasons_not_exceptions():
    system, context = make()
    system.GetInputPort("camera1_image").FixValue(context, rgba(draw(BASE, size=(640, 480))))
    simulator = Simulator(system, context)
    system.GetInputPort("predicted_image_velocity").FixValue(context, np.full(16, np.nan))
    simulator.AdvanceTo(0.5 * H)  # camera 2 not connected, NaN velocity
    out = outputs(system, context)
    reasons = system.feature_reasons(context)
    assert out["feature_valid"].tolist() == [0.0] * 8
    assert all(REASON_WRONG_SIZE in r for r in reasons[:4]), reasons
    assert all("not connected" in r for r in reasons[4:]), reasons
    assert np.isfinite(out["feature_positions"]).all() and np.isfinite(out["feature_covariance"]).all()
    system.GetInputPort("camera1_image").FixValue(context, ImageRgba8U(0, 0))
    system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2)))
    simulator.AdvanceTo(1.5 * H)
    out = outputs(system, context)
    reasons = system.feature_reasons(context)
    assert all(REASON_BAD_IMAGE in r or REASON_WRONG_SIZE in r for r in reasons[:4]), reasons
    assert out["feature_valid"].tolist() == [0.0] * 4 + [1.0] * 4


def test_uninitialized_until_positions_are_set():
    system, context = make(initial=False)
    system.GetInputPort("camera1_image").FixValue(context, rgba(draw(BASE)))
    system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2)))
    simulator = Simulator(system, context)
    simulator.AdvanceTo(1.5 * H)
    out = outputs(system, context)
    assert np.all(out["feature_status"] == TRACK_REASONS.index(TRACK_UNINITIALIZED))
    assert out["feature_valid"].max() == 0.0
    # A detector's answer (id 1) with camera 1's positions only: camera 2 stays uninitialized.
    init = np.concatenate([[1.0], (BASE + 0.5).ravel(), np.full(8, np.nan)])
    system.GetInputPort("track_initialization").FixValue(context, init)
    simulator.AdvanceTo(2.5 * H)
    out = outputs(system, context)
    assert out["feature_valid"].tolist() == [1.0] * 4 + [0.0] * 4
    assert np.abs(out["feature_positions"][:8].reshape(4, 2) - quantized(BASE)).max() < 0.2


def test_grey_images_and_gate_against_foreign_blob():
    system = FeatureTracker(1, H, initial_positions=[[100.0, 100.0], [100.0, 100.0]], image_type="grey")
    context = system.CreateDefaultContext()
    simulator = Simulator(system, context)

    def grey(centres):
        gray = draw(centres)
        image = ImageGrey8U(320, 240)
        image.mutable_data[:, :, 0] = gray
        return image

    system.GetInputPort("camera1_image").FixValue(context, grey([[100.0, 100.0]]))
    system.GetInputPort("camera2_image").FixValue(context, grey([[100.0, 100.0]]))
    simulator.AdvanceTo(3.5 * H)
    assert outputs(system, context)["feature_valid"].tolist() == [1.0, 1.0]
    # The dot disappears from camera 1 and another one shows 8 px away: gated, not locked on.
    system.GetInputPort("camera1_image").FixValue(context, grey([[100.0, 108.0]]))
    simulator.AdvanceTo(5.5 * H)
    out = outputs(system, context)
    assert out["feature_status"][0] == TRACK_REASONS.index(TRACK_GATED), system.feature_reasons(context)
    assert np.abs(out["predicted_feature_positions"][:2] - [100.0, 100.0]).max() < 0.5


def test_configuration_errors_raise_at_construction():
    with pytest.raises(ValueError, match="odd"):
        FeatureTracker(4, H, window=14)
    with pytest.raises(ValueError, match="image_type"):
        FeatureTracker(4, H, image_type="bgr")
    with pytest.raises(ValueError, match="num_features"):
        FeatureTracker(0, H)
    with pytest.raises(ValueError, match="render_lead_periods"):
        FeatureTracker(4, H, render_lead_periods=-1.0)


def test_with_a_lens_model_positions_are_undistorted_and_windows_sit_at_the_distorted_prediction():
    from vfdrake.camera import distort_pixels, make_K
    K = make_K(816.0, 854.0, 159.5, 119.5)
    dist = [-2.0, 0.0, 1e-3, -1e-3]         # strong, so that the raw dots lie outside the ideal windows
    ideal = np.array([[20.3, 18.7], [300.2, 20.1], [22.9, 221.4], [297.5, 219.8]])
    raw = distort_pixels(K, dist, ideal)
    assert np.linalg.norm(raw - ideal, axis=1).min() > 13.0, "each raw dot is outside a window at its ideal position"
    start = np.stack([ideal + [0.4, -0.3], ideal + [-0.2, 0.5]])
    image = rgba(draw(raw))
    lens = FeatureTracker(4, H, initial_positions=start, K=[K, K], dist=[dist, dist])
    context = lens.CreateDefaultContext()
    for port in ("camera1_image", "camera2_image"):
        lens.GetInputPort(port).FixValue(context, image)
    Simulator(lens, context).AdvanceTo(4.5 * H)
    out = outputs(lens, context)
    assert out["feature_valid"].tolist() == [1.0] * 8, lens.feature_reasons(context)
    # The centroids of the drawn disks are good to ~0.1 px; the undistortion maps them to the ideal pixels.
    for name in ("feature_positions", "predicted_feature_positions"):
        error = np.abs(out[name].reshape(-1, 2) - np.vstack([ideal, ideal])).max()
        assert error < 0.2, f"{name}: {error:.3f} px from the ideal (undistorted) positions"
    # Without the lens model a window at the ideal prediction sees no dot, or only the edge of the
    # raw (distorted) one, which it measures ~14 px from the ideal position.
    plain = FeatureTracker(4, H, initial_positions=start)
    plain_context = plain.CreateDefaultContext()
    for port in ("camera1_image", "camera2_image"):
        plain.GetInputPort(port).FixValue(plain_context, image)
    Simulator(plain, plain_context).AdvanceTo(1.5 * H)
    out = outputs(plain, plain_context)
    valid = out["feature_valid"] > 0.5
    assert valid.sum() < 8
    offsets = np.linalg.norm(out["feature_positions"].reshape(-1, 2) - np.vstack([ideal, ideal]), axis=1)
    assert np.all(offsets[valid] > 10.0), offsets


def test_a_lens_model_needs_one_distortion_and_a_K_per_camera():
    from vfdrake.camera import make_K
    K = make_K(816.0, 854.0, 159.5, 119.5)
    with pytest.raises(ValueError, match="one distortion per camera"):
        FeatureTracker(4, H, K=[K, K], dist=[[-0.2]])
    with pytest.raises(ValueError, match="K: a distortion needs the intrinsics"):
        FeatureTracker(4, H, dist=[[-0.2], [-0.2]])
    # Zero coefficients are no lens: no K needed, and today's behaviour.
    FeatureTracker(4, H, dist=[np.zeros(5), []])


def test_with_projected_points_the_tracker_follows_them_and_misses_the_hidden():
    """measurement="points": the windowed extraction is the nearest projected point in the window."""
    start = np.stack([BASE, BASE + OFFSET_CAM2])
    tracker = FeatureTracker(4, H, initial_positions=start, measurement="points", num_points=6)
    simulator = Simulator(tracker)
    context = simulator.get_mutable_context()
    shift = np.array([1.5, -1.0])
    for camera, offset in ((1, 0.0), (2, OFFSET_CAM2)):
        points = np.full((6, 3), np.nan)
        points[:4, :2] = BASE + offset + shift
        points[:4, 2] = 4.0
        points[4, :2] = [10.0, 10.0]                 # a dot no track is near
        if camera == 2:
            points[3] = np.nan                       # not visible in camera 2
        tracker.GetInputPort(f"camera{camera}_features").FixValue(context, points.ravel())
    simulator.AdvanceTo(1.5 * H)
    valid = tracker.GetOutputPort("feature_valid").Eval(context)
    np.testing.assert_array_equal(valid, [1, 1, 1, 1, 1, 1, 1, 0], err_msg="the hidden dot must be a miss")
    positions = tracker.GetOutputPort("feature_positions").Eval(context).reshape(8, 2)
    np.testing.assert_allclose(positions[:4], BASE + shift, err_msg="camera 1's tracks are not at the points")
    assert "no projected dot in the search window" in tracker.feature_reasons(context)[7]


def test_points_mode_needs_the_number_of_points():
    with pytest.raises(ValueError, match="num_points"):
        FeatureTracker(4, H, measurement="points")


def test_points_mode_has_no_render_window_ports():
    """Projected cameras render nothing: no rendered-window inputs, no render window request."""
    tracker = FeatureTracker(4, H, measurement="points", num_points=6)
    inputs = [tracker.get_input_port(i).get_name() for i in range(tracker.num_input_ports())]
    outputs = [tracker.get_output_port(i).get_name() for i in range(tracker.num_output_ports())]
    assert not any("rendered_window" in name for name in inputs), inputs
    assert "render_window_request" not in outputs, outputs


def test_the_render_window_request_covers_the_next_search_windows_and_is_off_without_tracks():
    system, context = make()
    system.GetInputPort("camera1_image").FixValue(context, rgba(draw(BASE)))
    system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2)))
    Simulator(system, context).AdvanceTo(3.5 * H)
    request = system.GetOutputPort("render_window_request").Eval(context).reshape(2, 5)
    predicted = system.GetOutputPort("predicted_feature_positions").Eval(context).reshape(2, 4, 2)
    half = 31 // 2 + 1                                  # the border retry's window around the rounded prediction
    for camera in range(2):
        assert request[camera, 0] == 1.0
        u_min, v_min, u_max, v_max = request[camera, 1:]
        assert u_min <= predicted[camera, :, 0].min() - half and v_min <= predicted[camera, :, 1].min() - half
        assert u_max >= predicted[camera, :, 0].max() + half and v_max >= predicted[camera, :, 1].max() + half
        assert u_max - u_min < 41.5 + 2 * half + 20, f"camera {camera + 1}: the window {request[camera]} is tight"
    idle, idle_context = make(initial=False)
    np.testing.assert_array_equal(idle.GetOutputPort("render_window_request").Eval(idle_context), np.zeros(10))


def test_a_windowed_frame_is_measured_inside_its_window_and_a_feature_outside_it_is_a_miss():
    system, context = make()
    gray = draw(BASE)
    windowed = np.full_like(gray, 255)
    box = (70, 70, 175, 125)                    # u0, v0, u1, v1: the top two dots' windows only
    windowed[box[1]:box[3], box[0]:box[2]] = gray[box[1]:box[3], box[0]:box[2]]
    system.GetInputPort("camera1_image").FixValue(context, rgba(windowed))
    system.GetInputPort("camera1_rendered_window").FixValue(context, np.array(box, float))
    system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2)))
    Simulator(system, context).AdvanceTo(0.5 * H)
    valid = system.GetOutputPort("feature_valid").Eval(context)
    assert list(valid[:4]) == [1, 1, 0, 0], f"camera 1: the top dots are measured, the bottom ones missed: {valid}"
    reasons = system.feature_reasons(context)
    assert all("search window not rendered" in r for r in reasons[2:4]), reasons[2:4]
    assert valid[4:].all(), "camera 2 (full frames) measures every dot"


def test_the_tracker_undistorts_with_all_five_coefficients_as_opencv_does():
    """Issue 17 item 3: the measured (raw) dots of a 5-coefficient lens become cv2.undistortPoints'
    ideal pixels in ``feature_positions`` (projected points, so the centroid is exact)."""
    from vfdrake.camera import distort_pixels, make_K
    K = [make_K(816.0, 854.0, 159.5, 119.5), make_K(830.0, 828.0, 161.0, 118.0)]
    dist5 = [np.array([-0.25, 0.1, 2e-3, -1.5e-3, 0.05]), np.array([-0.2, 0.06, -1e-3, 2e-3, -0.03])]
    ideal = np.array([[30.3, 25.7], [290.2, 28.1], [35.9, 215.4], [287.5, 210.8]])
    tracker = FeatureTracker(4, H, initial_positions=np.stack([ideal, ideal]), K=K, dist=dist5,
                             measurement="points", num_points=4)
    simulator = Simulator(tracker)
    context = simulator.get_mutable_context()
    expected = []
    for camera in (1, 2):
        raw = distort_pixels(K[camera - 1], dist5[camera - 1], ideal + [0.3, -0.2])   # the dots moved a little
        points = np.column_stack([raw, np.full(4, 2.0)])
        tracker.GetInputPort(f"camera{camera}_features").FixValue(context, points.ravel())
        expected.append(cv2.undistortPoints(raw.reshape(-1, 1, 2), K[camera - 1], dist5[camera - 1], P=K[camera - 1],
                                            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)))
    simulator.AdvanceTo(1.5 * H)
    assert tracker.GetOutputPort("feature_valid").Eval(context).tolist() == [1.0] * 8, tracker.feature_reasons(context)
    positions = tracker.GetOutputPort("feature_positions").Eval(context).reshape(8, 2)
    error = np.abs(positions - np.vstack(expected).reshape(8, 2)).max()
    assert error < 1e-6, f"the tracked positions are {error:.2e} px from cv2.undistortPoints"


@pytest.mark.parametrize("compensate", [False, True])
def test_time_stamped_measurements_are_predicted_to_the_update_instant(compensate):
    """Dots moving at 85 px/s; camera 2's frame is captured 30 ms before each update, camera 1's
    at it. Without compensation camera 2's features lag by 85 x 0.03 = 2.6 px (the thesis's
    system: a measurement counts as taken at the update); with ``compensate_capture_time`` both
    cameras' features are where the dots are at the update, to the filter's velocity error."""
    start = np.stack([BASE, BASE + OFFSET_CAM2])
    tracker = FeatureTracker(4, H, initial_positions=start, measurement="points", num_points=4,
                             compensate_capture_time=compensate)
    simulator = Simulator(tracker)
    context = simulator.get_mutable_context()
    speed, late = 85.0, 0.030
    tracker.GetInputPort("predicted_image_velocity").FixValue(context, np.tile([speed, 0.0], 8))
    lag = []
    for k in range(16):
        t = k * H
        for camera, offset, captured in ((1, 0.0, t), (2, OFFSET_CAM2, t - late)):
            points = np.column_stack([BASE + offset + [speed * captured, 0.0], np.full(4, 4.0)])
            tracker.GetInputPort(f"camera{camera}_features").FixValue(context, points.ravel())
            tracker.GetInputPort(f"camera{camera}_capture_time").FixValue(context, [captured])
        simulator.AdvanceTo(t + 0.5 * H)
        positions = tracker.GetOutputPort("feature_positions").Eval(context).reshape(2, 4, 2)
        assert tracker.GetOutputPort("feature_valid").Eval(context).min() == 1.0
        lag.append(positions[1, :, 0] - (BASE + OFFSET_CAM2)[:, 0] - speed * t)
    lag = np.abs(np.array(lag[8:]))                               # after the velocity has converged
    if compensate:
        assert lag.max() < 0.1, f"camera 2 still {lag.max():.2f} px behind the update instant"
    else:
        np.testing.assert_allclose(lag, speed * late, atol=1e-9, err_msg="uncompensated: the capture's position")


def test_an_idle_tracker_keeps_its_tracks_as_the_kalman_step_would():
    """With no active track the update skips the Kalman step (issue 16 item 3): the state after
    it is the one tracker_step gives for frozen tracks, reported unmeasured at their
    predictions (here two lost tracks' coasted state and an uninitialised rest)."""
    from vfdrake.vision.kalman import KalmanParameters, tracker_step
    system, context = make()
    system.GetInputPort("camera1_image").FixValue(context, rgba(draw(BASE)))
    system.GetInputPort("camera2_image").FixValue(context, rgba(draw(BASE + OFFSET_CAM2)))
    state = context.get_mutable_discrete_state(0).get_mutable_value()
    slices = system._slices
    status = state[slices["status"]]
    status[:] = TRACK_REASONS.index(TRACK_LOST)
    status[5:] = TRACK_REASONS.index(TRACK_UNINITIALIZED)
    state[slices["status"]] = status
    before = context.get_discrete_state(0).get_value().copy()
    Simulator(system, context).AdvanceTo(0.5 * H)              # one update, at t = 0
    after = context.get_discrete_state(0).get_value()
    P = 8
    x, cov = before[slices["x"]].reshape(P, 2, 2), before[slices["cov"]].reshape(P, 2, 2, 2)
    step = tracker_step(x, cov, before[slices["misses"]].astype(int), before[slices["status"]].astype(int),
                        np.full((P, 2), np.nan), np.zeros(P, bool), np.zeros((P, 2)), KalmanParameters(period=H))
    np.testing.assert_array_equal(after[slices["x"]], step.x.ravel())
    np.testing.assert_array_equal(after[slices["cov"]], step.cov.ravel())
    np.testing.assert_array_equal(after[slices["misses"]], step.misses)
    np.testing.assert_array_equal(after[slices["status"]], step.status)
    np.testing.assert_array_equal(after[slices["positions"]], x[:, :, 0].ravel())
    assert not after[slices["valid"]].any(), "an idle tracker reported a measurement"
