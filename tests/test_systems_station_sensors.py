"""Tests of CameraCapture (vfdrake/systems/station_sensors.py): the lens distortion applied to each
rendered frame, the sensor model's noise and the capture jitter, with the "render only the frames a
reader uses" logic under jitter. (The faults and the delayed camera are tested in test_station.py.)"""
import cv2
import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.sensors import ImageGrey8U, ImageRgba8U

from vfdrake.camera import make_K
from vfdrake.systems.station_sensors import CameraCapture

K = make_K(816.0, 854.0, 159.5, 119.5)
W, H = 320, 240
DIST = [-0.25, 0.1, 5e-4, -5e-4]
#: Ideal (pinhole) spot centres, corners included, px.
SPOTS = np.array([[160.3, 120.6], [10.2, 9.7], [309.6, 10.4], [9.9, 229.3], [309.1, 230.8], [80.4, 170.2]])


def spots_rgba(centres, width, height, background=200.0, depth=150.0, sigma_px=1.5):
    """A render with dark Gaussian spots (their intensity centroids are their centres)."""
    v, u = np.indices((height, width), dtype=float)
    gray = np.full(u.shape, background)
    for cu, cv in centres:
        gray -= depth * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * sigma_px ** 2))
    image = ImageRgba8U(width, height)
    image.mutable_data[:, :, :3] = np.clip(np.rint(gray), 0, 255).astype(np.uint8)[:, :, None]
    image.mutable_data[:, :, 3] = 255
    return image


def spot_centroids(gray, guesses, background=200.0, half_px=7):
    found = []
    for gu, gv in guesses:
        u0, v0 = int(round(gu)) - half_px, int(round(gv)) - half_px
        window = background - gray[v0:v0 + 2 * half_px + 1, u0:u0 + 2 * half_px + 1].astype(float)
        v, u = np.indices(window.shape, dtype=float)
        found.append([(u * window).sum() / window.sum() + u0, (v * window).sum() / window.sum() + v0])
    return np.array(found)


def captured_frame(capture, render, t=0.05):
    """The gray frame (H, W) a CameraCapture delivers at t fed a fixed render."""
    simulator = Simulator(capture)
    context = simulator.get_mutable_context()
    capture.get_input_port(0).FixValue(context, render)
    simulator.AdvanceTo(t)
    return np.asarray(capture.GetOutputPort("image").Eval(context).data)[:, :, 0].astype(float)


@pytest.mark.parametrize("margin", [(0, 0), (3, 2)])
def test_a_dot_of_the_render_moves_where_opencv_projects_it(margin):
    capture = CameraCapture(W, H, 1 / 30, 0.0, K=K, distortion=DIST, render_margin_px=margin)
    render = spots_rgba(SPOTS + margin, W + 2 * margin[0], H + 2 * margin[1])
    gray = captured_frame(capture, render)
    rays = np.column_stack([(SPOTS - K[:2, 2]) / np.diag(K)[:2], np.ones(len(SPOTS))])
    expected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, np.array(DIST + [0.0]))
    expected = expected.reshape(-1, 2)
    error = np.linalg.norm(spot_centroids(gray, expected) - expected, axis=1)
    assert np.linalg.norm(expected - SPOTS, axis=1).max() > 2.0, "the corner spots move by more than 2 px"
    assert error.max() < 0.1, f"spots {error.round(3)} px from cv2.projectPoints"
    assert gray.min() > 0, "no black border"


def test_without_a_lens_the_frame_is_the_render_and_a_margin_is_cropped():
    render = spots_rgba(SPOTS + (3, 2), W + 6, H + 4)
    cropped = captured_frame(CameraCapture(W, H, 1 / 30, 0.0, render_margin_px=(3, 2)), render)
    assert np.array_equal(cropped, np.asarray(render.data)[2:2 + H, 3:3 + W, 0])
    with pytest.raises(ValueError, match="needs the camera's K"):
        CameraCapture(W, H, 1 / 30, 0.0, distortion=DIST)


def test_the_sensor_noise_grows_with_the_signal():
    variances = []
    for level in (40, 200):
        render = ImageRgba8U(W, H)
        render.mutable_data[:] = level
        capture = CameraCapture(W, H, 1 / 30, 0.0, noise_sigma=1.0, full_well_electrons=1500.0, read_noise_gray=1.0,
                                seed=2)
        variances.append(float(np.var(captured_frame(capture, render) - level)))
    expected = [1.0 + 1.0 + level * 255 / 1500 + 1 / 12 for level in (40, 200)]
    assert np.allclose(variances, expected, rtol=0.06), f"{np.round(variances, 2)} vs {np.round(expected, 2)}"


class RecordingRenderer(LeafSystem):
    """A mid-gray 'camera' that records the times it renders (output evaluations)."""

    def __init__(self):
        super().__init__()
        self.times = []
        self.DeclareAbstractOutputPort("color", lambda: AbstractValue.Make(ImageRgba8U(32, 24)), self._calc,
                                       prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output):
        self.times.append(context.get_time())
        output.get_mutable_value().mutable_data[:] = 128


class Reader(LeafSystem):
    """A controller-like reader: a periodic DISCRETE update (it sees the state before the events of
    its own instant) that records (time, capture time, image checksum)."""

    def __init__(self, period):
        super().__init__()
        self.log = []
        self.DeclareVectorInputPort("capture_time", 1)
        self.DeclareAbstractInputPort("image", AbstractValue.Make(ImageGrey8U(32, 24)))
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, state):
        image = np.asarray(self.get_input_port(1).Eval(context).data).astype(int)
        self.log.append((context.get_time(), float(self.get_input_port(0).Eval(context)[0]),
                         int((image * np.arange(image.size).reshape(image.shape)).sum())))


def run_capture(seconds, reader_period=None, render_for_reader=False, read_times=None, **kwargs):
    """(renderer, capture, reader) after a simulation of a CameraCapture with a recording renderer."""
    builder = DiagramBuilder()
    source = builder.AddSystem(RecordingRenderer())
    capture = builder.AddSystem(CameraCapture(32, 24, 1 / 30, 0.011, noise_sigma=2.0,
                                              reader_period=reader_period if render_for_reader else None, **kwargs))
    builder.Connect(source.get_output_port(0), capture.get_input_port(0))
    reader = None
    if reader_period is not None:
        reader = builder.AddSystem(Reader(reader_period))
        builder.Connect(capture.GetOutputPort("capture_time"), reader.get_input_port(0))
        builder.Connect(capture.GetOutputPort("image"), reader.get_input_port(1))
    simulator = Simulator(builder.Build())
    if read_times is not None:
        capture.set_read_times(simulator.get_mutable_context(), read_times)
    simulator.AdvanceTo(seconds)
    return source, capture, reader, simulator


def test_capture_jitter_statistics():
    sigma, step = 0.003, 0.001
    source, capture, _, _ = run_capture(10.0, capture_jitter_s=sigma, jitter_resolution_s=step, seed=5)
    times = np.array(source.times)
    frames = np.rint((times - 0.011) * 30).astype(int)
    assert np.array_equal(frames, np.arange(len(times))) and len(times) == 300, "one render per frame, in order"
    delta = times - (0.011 + frames / 30)
    n = len(delta)
    assert abs(delta.mean()) < 3 * sigma / np.sqrt(n), f"mean jitter {delta.mean() * 1e3:.3f} ms"
    # Truncation at 3 sigma (std x 0.986) and rounding to the 1 ms step (+ step^2 / 12).
    assert delta.std() == pytest.approx(np.sqrt((0.986 * sigma) ** 2 + step ** 2 / 12), rel=0.1), \
        f"jitter std {delta.std() * 1e3:.3f} ms for {sigma * 1e3} ms"
    assert np.abs(delta).max() <= 3 * sigma + step / 2 + 1e-9
    assert np.allclose(np.abs(delta / step - np.rint(delta / step)), 0, atol=1e-6), "on the step grid"
    assert abs(np.corrcoef(delta[:-1], delta[1:])[0, 1]) < 0.2, "frame to frame independent"
    np.testing.assert_allclose([capture.capture_time_of(j) for j in frames], times, atol=1e-12)
    # Seeded by (seed, camera, frame): reproducible, another camera or seed differs.
    again = run_capture(2.0, capture_jitter_s=sigma, jitter_resolution_s=step, seed=5)[0].times
    assert np.allclose(again, times[:len(again)])
    other = run_capture(2.0, capture_jitter_s=sigma, jitter_resolution_s=step, seed=5, camera_index=1)[0].times
    assert not np.allclose(other, times[:len(other)])


def test_the_capture_time_is_the_jittered_render_time():
    sigma = 0.004
    _, _, reader, _ = run_capture(3.0, reader_period=0.002, capture_jitter_s=sigma, seed=1)
    t, capture_time, _ = np.array(reader.log).T
    captured = np.unique(capture_time[np.isfinite(capture_time)])
    frames = np.rint((captured - 0.011) * 30)
    offsets = captured - (0.011 + frames / 30)
    assert np.std(offsets) > 0.5 * sigma, "the reported capture times carry the jitter"
    assert np.all(t[np.isfinite(capture_time)] >= capture_time[np.isfinite(capture_time)]), "never from the future"


@pytest.mark.parametrize("latency", [0.0, 0.02])
def test_with_jitter_a_periodic_reader_sees_the_same_frames_with_fewer_renders(latency):
    h, kwargs = 1 / 15, dict(capture_jitter_s=0.008, seed=3, latency=latency)
    all_source, _, all_reader, _ = run_capture(6.0, reader_period=h, **kwargs)
    used_source, _, used_reader, _ = run_capture(6.0, reader_period=h, render_for_reader=True, **kwargs)
    np.testing.assert_array_equal(np.array(used_reader.log), np.array(all_reader.log),
                                  err_msg="the reader must see the same frames (times and images)")
    assert len(used_source.times) < 0.75 * len(all_source.times), \
        f"{len(used_source.times)} renders for the reader vs {len(all_source.times)} for every frame"


def test_with_jitter_read_times_see_the_same_frames():
    from vfdrake.sensor_models import CameraFaultModel
    reads = [0.25, 0.5, 0.71, 1.0, 1.3, 1.31, 2.0]
    results = {}
    for gated in (False, True):
        source, capture, _, simulator = run_capture(
            0.0, capture_jitter_s=0.006, seed=4, latency=0.01, read_times=reads if gated else None,
            faults=CameraFaultModel(drop_probability=0.3, seed=2))
        context = capture.GetMyContextFromRoot(simulator.get_context())
        seen = []
        for t in reads:
            simulator.AdvanceTo(t)
            seen.append((capture.GetOutputPort("capture_time").Eval(context)[0],
                         np.asarray(capture.GetOutputPort("image").Eval(context).data).sum()))
        results[gated] = (seen, len(source.times))
    np.testing.assert_array_equal(np.array(results[True][0]), np.array(results[False][0]),
                                  err_msg="the reads see the same frames with and without the gating")
    assert results[True][1] <= 2 * len(reads) < results[False][1]


def test_bad_jitter_settings_raise():
    with pytest.raises(ValueError, match="capture_jitter_s"):
        CameraCapture(32, 24, 1 / 30, 0.0, capture_jitter_s=-0.001)
    with pytest.raises(ValueError, match="jitter_resolution_s"):
        CameraCapture(32, 24, 1 / 30, 0.0, capture_jitter_s=0.001, jitter_resolution_s=0.0)


# --------------------------------------------------------------------------- ProjectedFeatureCapture
def _projector_rig(p_BF, n_BF, X_WB, sigma_px=0.0, faults=None, period=1 / 30, distortion=DIST):
    """A plant with one body welded at X_WB and a ProjectedFeatureCapture of its points, camera at
    the world origin looking along +z (X_WC = I). Returns (diagram, projector, plant)."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import SpatialInertia
    from vfdrake.systems.station_sensors import ProjectedFeatureCapture
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    body = plant.AddRigidBody("dots", SpatialInertia.SolidSphereWithMass(0.1, 0.01))
    plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform(X_WB))
    plant.Finalize()
    n = len(p_BF)
    projector = builder.AddSystem(ProjectedFeatureCapture(
        plant.get_body_poses_output_port().Allocate(), [int(body.index())] * n, p_BF, n_BF, [0.008] * n,
        K=K, X_WC=np.eye(4), distortion=distortion, image_size=(W, H), period=period, offset=0.0, seed=3,
        faults=faults, centroid_sigma_px=sigma_px))
    builder.Connect(plant.get_body_poses_output_port(), projector.GetInputPort("body_poses"))
    return builder.Build(), projector, plant


def _features_at(diagram, projector, t):
    simulator = Simulator(diagram)
    simulator.AdvanceTo(t)
    context = projector.GetMyContextFromRoot(simulator.get_context())
    return (projector.GetOutputPort("features").Eval(context).reshape(-1, 3),
            projector.GetOutputPort("capture_time").Eval(context)[0])


def _rotated_pose():
    from pydrake.math import RollPitchYaw
    X = np.eye(4)
    X[:3, :3] = RollPitchYaw(0.2, -0.3, 0.1).ToRotationMatrix().matrix()
    X[:3, 3] = [0.05, -0.03, 1.6]
    return X


def test_a_known_point_projects_where_opencv_puts_it_with_the_lens():
    X_WB = _rotated_pose()
    p_BF = np.array([[0.0, 0.0, 0.0], [0.12, 0.08, 0.0], [-0.15, -0.1, 0.02], [0.18, -0.11, -0.01]])
    n_BF = np.tile(X_WB[:3, :3].T @ [0.0, 0.0, -1.0], (len(p_BF), 1))        # facing the camera
    diagram, projector, _ = _projector_rig(p_BF, n_BF, X_WB)
    features, capture_time = _features_at(diagram, projector, 0.05)
    p_C = p_BF @ X_WB[:3, :3].T + X_WB[:3, 3]
    expected, _ = cv2.projectPoints(p_C, np.zeros(3), np.zeros(3), K, np.array(DIST + [0.0]))
    np.testing.assert_allclose(features[:, :2], expected.reshape(-1, 2), atol=1e-6,
                               err_msg="the projected dots are not where OpenCV projects them through the lens")
    np.testing.assert_allclose(features[:, 2], 0.5 * (K[0, 0] + K[1, 1]) * 0.008 / p_C[:, 2], rtol=1e-9)
    assert capture_time == pytest.approx(1 / 30), "the capture time is not the last frame's"


def test_the_projected_centroid_noise_has_the_scenario_sigma():
    X_WB = _rotated_pose()
    p_BF = np.array([[0.0, 0.0, 0.0], [0.1, 0.05, 0.0]])
    n_BF = np.full((2, 3), np.nan)
    diagram, projector, plant = _projector_rig(p_BF, n_BF, X_WB, sigma_px=0.1)
    context = diagram.CreateDefaultContext()
    poses = plant.get_body_poses_output_port().Eval(plant.GetMyContextFromRoot(context))
    clean = _projector_rig(p_BF, n_BF, X_WB)[1].project(poses, 0)[:, :2]
    errors = np.array([projector.project(poses, k)[:, :2] - clean for k in range(4000)]).reshape(-1, 2)
    assert np.all(np.abs(errors.mean(axis=0)) < 0.005), f"biased centroid noise: mean {errors.mean(axis=0)} px"
    np.testing.assert_allclose(errors.std(axis=0), 0.1, rtol=0.05,
                               err_msg="the centroid noise's std per axis is not the 0.1 px asked for")
    assert abs(np.corrcoef(errors.T)[0, 1]) < 0.05, "u and v noise are correlated"
    np.testing.assert_array_equal(projector.project(poses, 7),
                                  _projector_rig(p_BF, n_BF, X_WB, sigma_px=0.1)[1].project(poses, 7),
                                  err_msg="frame k's noise is not a function of (seed, camera, k)")


def test_a_dropped_frame_keeps_the_previous_measurement_and_its_capture_time():
    from vfdrake.sensor_models import CameraFaultModel
    faults = CameraFaultModel(drop_probability=0.4, seed=3)
    frame = next(k for k in range(2, 100) if faults.dropped(k) and not faults.dropped(k - 1))
    X_WB = _rotated_pose()
    p_BF = np.array([[0.0, 0.0, 0.0], [0.1, 0.05, 0.0]])
    diagram, projector, plant = _projector_rig(p_BF, np.full((2, 3), np.nan), X_WB, sigma_px=0.2, faults=faults)
    features, capture_time = _features_at(diagram, projector, frame / 30 + 0.01)
    assert capture_time == pytest.approx((frame - 1) / 30), (
        f"frame {frame} was dropped: the capture time must stay frame {frame - 1}'s")
    poses = plant.get_body_poses_output_port().Eval(plant.GetMyContextFromRoot(diagram.CreateDefaultContext()))
    np.testing.assert_array_equal(features, projector.project(poses, frame - 1),
                                  err_msg="a dropped frame must keep the previous measurement")


def test_a_blinded_frame_is_new_and_sees_nothing():
    from vfdrake.sensor_models import CameraFaultModel
    faults = CameraFaultModel(blind_start=0.1, blind_duration=0.2)
    diagram, projector, _ = _projector_rig(np.zeros((1, 3)), np.full((1, 3), np.nan), _rotated_pose(), faults=faults)
    features, capture_time = _features_at(diagram, projector, 0.21)
    assert capture_time == pytest.approx(0.2) and np.isnan(features).all(), \
        f"blinded: expected a new frame with nothing visible, got t {capture_time}, {features}"
    features, _ = _features_at(diagram, projector, 0.35)
    assert np.isfinite(features).all(), "after the blinding the dot must be visible again"


def test_points_behind_outside_turned_away_or_at_the_edge_are_invalid():
    X_WB = np.eye(4)
    p_W = np.array([[0.0, 0.0, 1.5],          # visible
                    [0.0, 0.0, -1.5],         # behind the camera
                    [1.2, 0.0, 1.5],          # outside the image
                    [0.02, 0.01, 1.5],        # turned away (normal along +z, away from the camera)
                    [-0.0, 0.0, 0.03],        # in front but nearer than the clipping plane
                    [0.285, 0.0, 1.5],        # inside, but its disk reaches into the edge margin (u ~ 314 px)
                    [0.01, 0.01, 1.5]])       # a sphere (no normal): always facing
    n_W = np.array([[0, 0, -1], [0, 0, 1], [0, 0, -1], [0, 0, 1], [0, 0, -1], [0, 0, -1], [np.nan] * 3], float)
    diagram, projector, _ = _projector_rig(p_W, n_W, X_WB, distortion=[])
    features, _ = _features_at(diagram, projector, 0.05)
    valid = np.isfinite(features).all(axis=1)
    np.testing.assert_array_equal(valid, [True, False, False, False, False, False, True],
                                  err_msg="visibility: in front, inside with the margin, facing the camera")


def test_bad_projector_settings_raise():
    with pytest.raises(ValueError, match="centroid_sigma_px"):
        _projector_rig(np.zeros((1, 3)), np.full((1, 3), np.nan), _rotated_pose(), sigma_px=-1.0)
