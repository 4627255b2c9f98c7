"""Annotated camera views: what the cameras saw with the tracking drawn on it (ViSP's
``vpDisplay`` / ``vpServoDisplay`` in spirit), and a video of a run from both cameras.

Plain numpy/cv2 (no Drake). A view is both cameras side by side, each upscaled by an integer
factor with nearest-neighbour sampling (every camera pixel a ``scale`` x ``scale`` block), the
overlays drawn at the upscaled resolution (one pixel wide, not anti-aliased: exact colours), and a
legend strip below naming the colours:

- tracked features: crosses (``feature``), their 15x15 extraction windows (``window``, thesis
  sec. 2.3, centred on the feature);
- the references y_r (``reference``, circles);
- the detected board dots or chessboard corners (``detected``, small circles);
- the planned segments (``plan``, lines between consecutive targets);
- the pen marker's path in the image so far (``path``, a polyline).

Coordinates are raw image pixels in OpenCV's convention (pixel centres at integers); pixel
(u, v) of the camera is drawn at ``((u + 0.5) scale - 0.5, (v + 0.5) scale - 0.5)`` of the view.
Points with a NaN coordinate are not drawn.
"""
from __future__ import annotations

import dataclasses as dc
import itertools
import warnings
from pathlib import Path
from typing import Iterable, Optional, Sequence

import cv2
import numpy as np

__all__ = ["COLOURS", "CameraOverlay", "to_view_pixels", "annotate_camera", "legend_strip", "compose_view",
           "write_video", "WINDOW_SIZE_PX", "BACKGROUND_NOTE_WINDOWED", "BACKGROUND_NOTE_PROJECTED"]

#: BGR colours of the overlays (OpenCV order), and the legend's labels.
COLOURS = {
    "feature": (0, 200, 0),          # green crosses
    "window": (255, 200, 0),         # light blue squares
    "reference": (255, 0, 255),      # magenta circles
    "detected": (0, 140, 255),       # orange circles
    "plan": (255, 0, 0),             # blue lines
    "path": (0, 0, 230),             # red polyline
}
LABELS = {
    "feature": "tracked feature",
    "window": "15x15 window",
    "reference": "reference y_r",
    "detected": "detected dot",
    "plan": "planned segment",
    "path": "pen path",
}
#: The tracker's extraction window (thesis sec. 2.3), px.
WINDOW_SIZE_PX = 15
#: Legend notes on the background of a view.
BACKGROUND_NOTE_WINDOWED = "white/grey outside the windows: not rendered (windowed rendering)"
BACKGROUND_NOTE_PROJECTED = "projected features: no image was rendered, overlays on a blank background"


@dc.dataclass
class CameraOverlay:
    """What to draw on one camera's image; every array in raw image px, NaN rows skipped.

    Attributes
    ----------
    features : (P, 2) tracked feature positions.
    references : (R, 2) references y_r.
    detected : (D, 2) detected dots (board dots, chessboard corners).
    plan : (S, 2) planned targets, drawn as the polyline through them.
    path : (T, 2) the pen marker's path so far.
    window_size_px : int, side of the window drawn around each feature.
    """
    features: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 2)))
    references: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 2)))
    detected: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 2)))
    plan: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 2)))
    path: np.ndarray = dc.field(default_factory=lambda: np.zeros((0, 2)))
    window_size_px: int = WINDOW_SIZE_PX


def _points(array) -> np.ndarray:
    a = np.asarray(array, dtype=float)
    if a.size == 0:
        return np.zeros((0, 2))
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"camera_views: points must have shape (N, 2), got {a.shape}")
    return a


def to_view_pixels(uv, scale: int) -> np.ndarray:
    """Camera pixels (N, 2) -> the upscaled view's pixels (N, 2) (pixel centres preserved)."""
    return (np.asarray(uv, dtype=float) + 0.5) * scale - 0.5


def _finite(uv):
    return uv[np.all(np.isfinite(uv), axis=1)]


def _pt(p):
    return int(round(p[0])), int(round(p[1]))


def annotate_camera(image: Optional[np.ndarray], overlay: CameraOverlay, image_size: Sequence[int],
                    scale: int = 2, title: str = "") -> np.ndarray:
    """One camera's annotated, upscaled image.

    Parameters
    ----------
    image : (H, W) uint8 gray, (H, W, 3) uint8 BGR, or None
        The camera's frame; None: a blank (light gray) background (projected features).
    overlay : CameraOverlay
    image_size : (W, H)
        The camera's image size, px.
    scale : int
        Integer upscale factor (nearest neighbour), >= 1.
    title : str
        Drawn in the top-left corner.

    Returns
    -------
    (H scale, W scale, 3) uint8 BGR image.
    """
    if int(scale) != scale or scale < 1:
        raise ValueError(f"annotate_camera: scale must be an integer >= 1, got {scale}")
    scale = int(scale)
    width, height = int(image_size[0]), int(image_size[1])
    if image is None:
        base = np.full((height, width, 3), 235, np.uint8)
    else:
        image = np.asarray(image)
        if image.shape[:2] != (height, width):
            raise ValueError(f"annotate_camera: image is {image.shape[1]}x{image.shape[0]}, expected {width}x{height}")
        if image.dtype != np.uint8:
            raise ValueError(f"annotate_camera: image must be uint8, got {image.dtype}")
        base = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    view = cv2.resize(base, (width * scale, height * scale), interpolation=cv2.INTER_NEAREST)
    half = overlay.window_size_px / 2.0
    plan = to_view_pixels(_points(overlay.plan), scale)
    for a, b in zip(plan[:-1], plan[1:]):
        if np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
            cv2.line(view, _pt(a), _pt(b), COLOURS["plan"], 1)
    path = _finite(to_view_pixels(_points(overlay.path), scale))          # over the plan it follows
    if len(path) >= 2:
        cv2.polylines(view, [np.round(path).astype(np.int32).reshape(-1, 1, 2)], False, COLOURS["path"], 1)
    for p in _finite(to_view_pixels(_points(overlay.detected), scale)):
        cv2.circle(view, _pt(p), 2 * scale + 2, COLOURS["detected"], 1)
    for p in _finite(to_view_pixels(_points(overlay.references), scale)):
        cv2.circle(view, _pt(p), 3 * scale, COLOURS["reference"], 1)
    for uv in _finite(_points(overlay.features)):
        # The window covers camera pixels uv +- 7 (15 pixel centres): its outline is the blocks' edge.
        top_left = (uv - half + 0.5) * scale - 0.5
        bottom_right = (uv + half + 0.5) * scale - 0.5
        cv2.rectangle(view, _pt(top_left), _pt(bottom_right), COLOURS["window"], 1)
        c = to_view_pixels(uv[None], scale)[0]
        arm = 2 * scale + 1
        cv2.line(view, _pt(c - [arm, 0]), _pt(c + [arm, 0]), COLOURS["feature"], 1)
        cv2.line(view, _pt(c - [0, arm]), _pt(c + [0, arm]), COLOURS["feature"], 1)
    if title:
        cv2.putText(view, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 3, cv2.LINE_AA)
        cv2.putText(view, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return view


def legend_strip(width: int, items: Sequence[str] = tuple(COLOURS), notes: Sequence[str] = ()) -> np.ndarray:
    """A white strip (rows of 22 px) naming each overlay's colour, then one line per note.

    Parameters
    ----------
    width : int
        Strip width, px.
    items : sequence of str
        Keys of :data:`COLOURS` to list.
    notes : sequence of str
        Free text lines (e.g. :data:`BACKGROUND_NOTE_WINDOWED`).

    Returns
    -------
    (22 (1 + len(notes)), width, 3) uint8 BGR image.
    """
    unknown = [item for item in items if item not in COLOURS]
    if unknown:
        raise ValueError(f"legend_strip: unknown overlay {unknown}; known: {sorted(COLOURS)}")
    row = 22
    strip = np.full((row * (1 + len(notes)), int(width), 3), 255, np.uint8)
    x = 8
    for item in items:
        colour = COLOURS[item]
        cv2.rectangle(strip, (x, 6), (x + 12, 16), colour, -1)
        x += 16
        cv2.putText(strip, LABELS[item], (x, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        x += cv2.getTextSize(LABELS[item], cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)[0][0] + 14
    for k, note in enumerate(notes, start=1):
        cv2.putText(strip, note, (8, row * k + 15), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    return strip


def compose_view(images: Sequence[Optional[np.ndarray]], overlays: Sequence[CameraOverlay], image_size: Sequence[int],
                 scale: int = 2, titles: Sequence[str] = (), items: Sequence[str] = tuple(COLOURS),
                 notes: Sequence[str] = (), legend: Optional[np.ndarray] = None) -> np.ndarray:
    """The cameras side by side (a 4 px dark gap between them) above a legend strip.

    Parameters
    ----------
    images : sequence of (H, W) uint8 or None, one per camera
    overlays : sequence of CameraOverlay, one per camera
    image_size, scale : as :func:`annotate_camera`
    titles : one per camera (default "camera 1", "camera 2", ...)
    items, notes : as :func:`legend_strip`
    legend : (L, C W scale + 4 (C - 1), 3) uint8, optional
        A legend strip made before (:func:`legend_strip`; a video's frames share it); then
        ``items`` and ``notes`` are not used.

    Returns
    -------
    (H scale + legend height, C W scale + 4 (C - 1), 3) uint8 BGR image.
    """
    if len(images) != len(overlays) or not len(images):
        raise ValueError(f"compose_view: need one overlay per image, got {len(images)} images and "
                         f"{len(overlays)} overlays")
    titles = list(titles) or [f"camera {k + 1}" for k in range(len(images))]
    panels = [annotate_camera(im, ov, image_size, scale, title) for im, ov, title in zip(images, overlays, titles)]
    height, width = panels[0].shape[:2]
    total = len(panels) * width + 4 * (len(panels) - 1)
    if legend is None:
        legend = legend_strip(total, items, notes)
    elif legend.shape[1:] != (total, 3):
        raise ValueError(f"compose_view: the legend is {legend.shape[1]} px wide, the view {total} px")
    view = np.full((height + legend.shape[0], total, 3), 40, np.uint8)        # the gaps dark
    for k, panel in enumerate(panels):
        view[:height, k * (width + 4):k * (width + 4) + width] = panel
    view[height:] = legend
    return view


def write_video(path, frames: Iterable[np.ndarray], fps: float) -> Path:
    """Write ``frames`` (BGR uint8, all one size; any iterable, consumed one frame at a time, so a
    long run is never held in memory) as an MP4 (fourcc 'mp4v'); where OpenCV cannot open that
    writer, an MJPG ``.avi`` next to it instead, with a warning.

    Returns
    -------
    Path
        The file written.
    """
    if not fps > 0:
        raise ValueError(f"write_video: fps must be > 0, got {fps}")
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise ValueError("write_video: no frames")
    height, width = first.shape[:2]
    path = Path(path)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
    if not writer.isOpened():
        writer.release()
        fallback = path.with_suffix(".avi")
        warnings.warn(f"write_video: OpenCV cannot write 'mp4v' here; writing MJPG {fallback.name} instead")
        path = fallback
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), float(fps), (width, height))
        if not writer.isOpened():
            raise RuntimeError(f"write_video: OpenCV can open neither an mp4v nor an MJPG writer for {path}")
    try:
        for k, frame in enumerate(itertools.chain([first], frames)):
            if frame.shape[:2] != (height, width) or frame.dtype != np.uint8:
                raise ValueError(f"write_video: frame {k} is {frame.shape} {frame.dtype}, expected "
                                 f"({height}, {width}, 3) uint8")
            writer.write(frame)
    finally:
        writer.release()
    return path
