"""The annotated camera views (vfdrake.analysis.camera_views): overlays at the projected pixels,
the legend, the side-by-side layout and the video."""
import warnings

import cv2
import numpy as np
import pytest

from vfdrake.analysis.camera_views import (COLOURS, CameraOverlay, annotate_camera, compose_view, legend_strip,
                                           to_view_pixels, write_video)
from vfdrake.camera import project_points

SIZE = (320, 240)
K = np.array([[850.0, 0.0, 159.5], [0.0, 850.0, 119.5], [0.0, 0.0, 1.0]])


def colour_near(view, uv, colour, radius=1):
    """Whether a pixel within ``radius`` of ``uv`` (view px) has exactly ``colour`` (BGR)."""
    u, v = int(round(uv[0])), int(round(uv[1]))
    patch = view[v - radius:v + radius + 1, u - radius:u + radius + 1].reshape(-1, 3)
    return np.any(np.all(patch == np.array(colour, np.uint8), axis=1))


def test_a_feature_cross_sits_on_the_projected_point_and_its_window_spans_15_pixels():
    # A point 2 m in front of the camera, 0.1 m right and 0.05 m down: u = 159.5 + 42.5, v = 119.5 + 21.25.
    uv = project_points(K, np.eye(4), np.array([[0.1, 0.05, 2.0]]))
    assert np.allclose(uv, [[202.0, 140.75]])
    image = np.full(SIZE[::-1], 128, np.uint8)
    scale = 3
    view = annotate_camera(image, CameraOverlay(features=uv), SIZE, scale)
    assert view.shape == (SIZE[1] * scale, SIZE[0] * scale, 3)
    centre = to_view_pixels(uv, scale)[0]
    assert colour_near(view, centre, COLOURS["feature"]), "the cross's centre is at the projected pixel"
    # The window's left edge: the outer edge of camera pixel u - 7 (15 pixel centres u-7..u+7).
    left = (uv[0, 0] - 7.5 + 0.5) * scale - 0.5
    assert colour_near(view, (left, centre[1]), COLOURS["window"]), "window edge 7.5 px left of the feature"
    right = (uv[0, 0] + 7.5 + 0.5) * scale - 0.5
    assert colour_near(view, (right, centre[1]), COLOURS["window"]), "window edge 7.5 px right of the feature"
    # Away from the overlays the image is the camera's pixels, upscaled by blocks.
    assert np.all(view[10, 10] == 128) and np.all(view[SIZE[1] * scale - 1, 0] == 128)


def test_every_overlay_is_drawn_in_its_colour_and_nan_points_are_skipped():
    overlay = CameraOverlay(references=np.array([[100.0, 100.0], [np.nan, 5.0]]),
                            detected=np.array([[60.0, 60.0]]), plan=np.array([[20.0, 200.0], [120.0, 200.0]]),
                            path=np.array([[200.0, 30.0], [260.0, 30.0], [np.nan, np.nan]]))
    scale = 2
    view = annotate_camera(np.full(SIZE[::-1], 255, np.uint8), overlay, SIZE, scale)
    ref = to_view_pixels([[100.0, 100.0]], scale)[0]
    assert colour_near(view, ref + [3 * scale, 0], COLOURS["reference"]), "reference circle, radius 3 camera px"
    dot = to_view_pixels([[60.0, 60.0]], scale)[0]
    assert colour_near(view, dot + [2 * scale + 2, 0], COLOURS["detected"])
    assert colour_near(view, to_view_pixels([[70.0, 200.0]], scale)[0], COLOURS["plan"]), "planned segment"
    assert colour_near(view, to_view_pixels([[230.0, 30.0]], scale)[0], COLOURS["path"]), "the pen's path"
    assert not colour_near(view, to_view_pixels([[0.0, 5.0]], scale)[0], COLOURS["reference"], radius=4)


def test_the_legend_names_the_colours_and_the_view_puts_the_cameras_side_by_side():
    strip = legend_strip(640, notes=["grey: not rendered"])
    assert strip.shape == (44, 640, 3)
    for colour in COLOURS.values():       # a filled swatch of each colour
        assert np.sum(np.all(strip == np.array(colour, np.uint8), axis=2)) >= 100
    assert np.any(strip[22:] < 128), "the note's text is written"
    view = compose_view([np.zeros(SIZE[::-1], np.uint8), None], [CameraOverlay(), CameraOverlay()], SIZE, 2,
                        notes=["a note"])
    assert view.shape == (240 * 2 + 44, 2 * 640 + 4, 3)
    assert np.all(view[100, 640 + 4 + 100] == 235), "no image (projected features): a blank background"
    with pytest.raises(ValueError, match="unknown overlay"):
        legend_strip(100, items=["nonsense"])
    with pytest.raises(ValueError, match="scale"):
        annotate_camera(None, CameraOverlay(), SIZE, 1.5)
    with pytest.raises(ValueError, match="320x240"):
        annotate_camera(np.zeros((10, 10), np.uint8), CameraOverlay(), SIZE)


def test_the_video_has_every_frame_at_the_view_size(tmp_path):
    frames = [compose_view([np.full(SIZE[::-1], 20 * k, np.uint8)] * 2,
                           [CameraOverlay(features=np.array([[100.0 + k, 80.0]]))] * 2, SIZE, 2) for k in range(7)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = write_video(tmp_path / "run.mp4", frames, 5.0)
    assert path.exists() and path.stat().st_size > 1000
    assert path.suffix == ".mp4", f"mp4v is available in the headless OpenCV wheel (got {path}, {caught})"
    capture = cv2.VideoCapture(str(path))
    assert capture.isOpened()
    count = 0
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        assert frame.shape == frames[0].shape
        count += 1
    capture.release()
    assert count == len(frames), f"{count} frames read, {len(frames)} written"
    assert int(cv2.VideoCapture(str(path)).get(cv2.CAP_PROP_FRAME_COUNT)) == len(frames)
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "empty.mp4", [], 5.0)
