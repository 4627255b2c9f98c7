"""vfdrake.analysis.task_views: the logged tracking state drawn where it belongs in the raw image."""
import numpy as np

from vfdrake.analysis.task_views import (BACKGROUND_NOTE_STALE, fade, render_views, sample_overlays, sample_stage,
                                         stale_background)
from vfdrake.camera import distort_pixels
from vfdrake.systems.camera_view_logger import CameraViewSample

K = np.array([[850.0, 0.0, 159.5], [0.0, 850.0, 119.5], [0.0, 0.0, 1.0]])
DIST = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])


def draw_sample(t=1.0, images=(), windows=np.zeros((0, 4)), capture_times=(np.nan, np.nan)):
    max_dots = 3
    board_dots = np.full(3 + 7 * max_dots, np.nan)
    board_dots[:3] = [1, 2, 1]
    board_dots[3 + 3 * max_dots:3 + 3 * max_dots + 8] = [100, 50, 110, 55, 200, 60, 210, 65]   # [u1 v1 u2 v2] per dot
    plan = np.full(2 + 8 * max_dots + 4, np.nan)
    plan[:2] = [1, 2]
    plan[2:10] = [100, 40, 110, 45, 200, 50, 210, 55]
    vectors = {"features": np.array([150.0, 100.0, 160.0, 102.0]), "valid": np.array([1.0, 1.0]),
               "reference": np.array([151.0, 101.0, 0.0, 0.0]), "board_dots": board_dots, "drawing_plan": plan}
    return CameraViewSample((t, tuple(images), windows, vectors, np.array(capture_times)))


def test_the_drawings_state_is_unpacked_per_camera_and_drawn_through_the_lens():
    sample = draw_sample()
    assert sample_stage(sample) == "draw"
    path = []
    overlays = sample_overlays(sample, "draw", 2, path, [K, K], [DIST, DIST])
    expected = distort_pixels(K, DIST, np.array([[150.0, 100.0]]))
    assert np.allclose(overlays[0].features, expected), "ideal px -> raw px through the calibration's lens"
    assert np.allclose(overlays[1].detected, distort_pixels(K, DIST, np.array([[110.0, 55.0], [210.0, 65.0]])))
    assert np.allclose(overlays[0].plan, distort_pixels(K, DIST, np.array([[100.0, 40.0], [200.0, 50.0]])))
    assert np.all(np.isnan(overlays[1].references)), "a zero reference (none yet) is not drawn"
    assert len(path) == 1 and np.allclose(overlays[0].path, expected), "the marker's path so far"
    raw = sample_overlays(sample, "draw", 2, [], [K, K], None)
    assert np.allclose(raw[0].features, [[150.0, 100.0]]), "without undistortion the pixels are raw already"


def test_a_windowed_frames_crop_is_drawn_on_the_last_full_frame_faded_and_the_legend_says_so():
    full = np.full((240, 320), 100, np.uint8)
    crop = np.full((40, 40), 30, np.uint8)
    composed = stale_background(fade(full), crop, (140, 100, 180, 140))
    assert composed[120, 160] == 30 and composed[10, 10] == 177, "the window as rendered, the rest faded"
    assert composed[99, 160] == 177 and composed[140, 160] == 177, "the crop covers its box only"
    white = stale_background(None, crop, (140, 100, 180, 140), (320, 240))
    assert white[10, 10] == 255 and white[120, 160] == 30, "before any full frame: on a not-rendered frame"
    samples = [draw_sample(0.0, (full, full), np.array([[0, 0, 320, 240]] * 2), (0.0, 0.011)),
               draw_sample(0.2, (crop, crop), np.array([[140, 100, 180, 140]] * 2), (0.2, 0.211)),
               draw_sample(0.4, (crop, None), np.array([[150, 100, 190, 140], [140, 100, 180, 140]]), (0.4, 0.211))]
    views = list(render_views(samples, (320, 240), 2, [K, K], None))
    assert [v[1] for v in views] == ["draw"] * 3 and views[1][2].shape == views[0][2].shape
    assert views[1][2][2 * 10, 2 * 10].tolist() == [177, 177, 177]
    assert views[2][2][2 * 120, 2 * 185].tolist() == [30, 30, 30], "camera 1's new window"
    camera2 = 2 * 320 + 4
    assert views[2][2][2 * 120, camera2 + 2 * 145].tolist() == [30, 30, 30], "camera 2: its previous frame kept"
    assert views[2][2][2 * 120, camera2 + 2 * 185].tolist() == [177, 177, 177]
    assert BACKGROUND_NOTE_STALE.startswith("windowed rendering")
