"""The annotated camera views and the video of a grasp, a drawing or the whole task, from a
finished simulation's :class:`~vfdrake.systems.CameraViewLogger` samples (drawing:
:mod:`vfdrake.analysis.camera_views`).

The logged tracking state is in the controller's ideal (undistorted) pixels when it undistorts;
it is drawn on the raw images through the calibration's lens model (``K``, ``dist``), the
controller's knowledge of the lens.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..camera import distort_pixels
from .camera_views import (BACKGROUND_NOTE_PROJECTED, BACKGROUND_NOTE_WINDOWED, COLOURS, CameraOverlay, compose_view,
                           write_video)

__all__ = ["sample_stage", "sample_overlays", "render_views", "stale_background", "write_camera_views",
           "write_calibration_views", "DRAW_FROM_TASK_PHASE", "BACKGROUND_NOTE_STALE"]

#: PNG at the highest compression: a noisy 2x view is ~180 kB instead of ~730 kB.
PNG_OPTIONS = [cv2.IMWRITE_PNG_COMPRESSION, 9]
#: The task phase index (``vfdrake.TASK_PHASES``) from which on the drawing's state is drawn ("detect_dots").
DRAW_FROM_TASK_PHASE = 8


def _per_camera(vector, cameras, width=2):
    """A camera-major vector -> (C, N, width)."""
    x = np.asarray(vector, float)
    return x.reshape(cameras, -1, width)


def sample_stage(sample):
    """"grasp" or "draw": the stage whose state a sample shows: in the task by its ``task_phase``;
    a grasp diagram's samples (they have ``pen_features``) are the grasp's, a drawing's the drawing's."""
    vectors = sample.vectors
    if "task_phase" in vectors:
        return "grasp" if vectors["task_phase"][0] < DRAW_FROM_TASK_PHASE else "draw"
    return "grasp" if "pen_features" in vectors else "draw"


def _lens(points, K, dist):
    points = np.asarray(points, float).reshape(-1, 2)
    if dist is None or not len(points) or not np.any(np.asarray(dist, float) != 0):
        return points
    out = np.full_like(points, np.nan)
    good = np.all(np.isfinite(points), axis=1)
    if good.any():
        out[good] = distort_pixels(K, dist, points[good])
    return out


def sample_overlays(sample, stage, cameras, path, K=None, dist=None):
    """The overlays (one :class:`CameraOverlay` per camera) of one sample.

    Parameters
    ----------
    sample : CameraViewSample
    stage : "grasp" or "draw"
    cameras : int
    path : list of (C, 2) arrays
        The pen marker's image positions so far (ideal px), extended in place with this sample's
        valid marker in the drawing.
    K : sequence of (3, 3) arrays, optional
        The calibration's intrinsics per camera (for the lens).
    dist : sequence of arrays or None
        The lens per camera the controller undistorts with (None: the pixels are raw).

    Returns
    -------
    list of CameraOverlay
    """
    v = sample.vectors
    prefix = "grasp_" if stage == "grasp" and "grasp_features" in v else ""
    overlays = [CameraOverlay() for _ in range(cameras)]
    if f"{prefix}features" not in v:
        return overlays
    features = _per_camera(v[f"{prefix}features"], cameras)
    valid = np.asarray(v[f"{prefix}valid"], float).reshape(cameras, -1) > 0.5
    references = _per_camera(v[f"{prefix}reference"], cameras)
    detected = [np.zeros((0, 2))] * cameras
    plan = [np.zeros((0, 2))] * cameras
    if stage == "grasp" and f"{prefix}pen_features" in v:
        detected = list(_per_camera(v[f"{prefix}pen_features"], cameras))
    if stage == "draw":
        dots = np.asarray(v.get("board_dots", []), float)
        if dots.size:
            max_dots = (len(dots) - 3) // 7
            n = int(dots[1]) if np.isfinite(dots[1]) else 0
            images = dots[3 + 3 * max_dots:3 + 7 * max_dots].reshape(max_dots, 4)[:n]
            detected = [images[:, 2 * c:2 * c + 2] for c in range(cameras)]
        drawing = np.asarray(v.get("drawing_plan", []), float)
        if drawing.size:
            max_dots = (len(drawing) - 6) // 8
            count = int(drawing[1]) if np.isfinite(drawing[1]) else 0
            targets = drawing[2:2 + 4 * max_dots].reshape(max_dots, 4)[:count]
            plan = [targets[:, 2 * c:2 * c + 2] for c in range(cameras)]
        marker = np.where(valid[:, :1], features[:, 0, :], np.nan)            # (C, 2)
        if np.all(np.isfinite(marker)) and np.any(marker != 0):
            path.append(marker)
    for c in range(cameras):
        Kc = None if K is None else K[c]
        lens = None if dist is None else dist[c]
        f = np.where(valid[c][:, None] & np.any(features[c] != 0, axis=1)[:, None], features[c], np.nan)
        r = np.where(np.any(references[c] != 0, axis=1)[:, None], references[c], np.nan)
        marker_path = np.array([p[c] for p in path]).reshape(-1, 2) if stage == "draw" else np.zeros((0, 2))
        overlays[c] = CameraOverlay(
            features=_lens(f, Kc, lens), references=_lens(r, Kc, lens), detected=_lens(detected[c], Kc, lens),
            plan=_lens(plan[c], Kc, lens), path=_lens(marker_path, Kc, lens))
    return overlays


#: Legend note of a windowed frame drawn over the camera's last full frame.
BACKGROUND_NOTE_STALE = ("windowed rendering: only the bright square(s) are this frame's render; the faded "
                         "background is the camera's last full frame")


def stale_background(full, image, box):
    """A windowed frame ``image`` (H, W) uint8 with its rendered ``box`` = (u0, v0, u1, v1) pasted
    on the camera's last full frame ``full``, faded halfway to white (so it reads as old)."""
    out = (np.asarray(full, np.float32) * 0.5 + 127.5).astype(np.uint8)
    u0, v0, u1, v1 = box
    out[v0:v1, u0:u1] = image[v0:v1, u0:u1]
    return out


def render_views(samples, image_size, cameras, K=None, dist=None, scale=2):
    """Every sample as an annotated side-by-side view, one at a time (a generator: a run's views
    are never all in memory).

    Yields
    ------
    (time s, stage, (H, W, 3) uint8 BGR view)
    """
    path = []
    last_full = [None] * cameras                 # (time, image) of each camera's last full frame
    full_box = (0, 0, int(image_size[0]), int(image_size[1]))
    for sample in samples:
        stage = sample_stage(sample)
        overlays = sample_overlays(sample, stage, cameras, path, K, dist)
        notes = []
        if not len(sample.images):
            images = [None] * cameras
            notes.append(BACKGROUND_NOTE_PROJECTED)
        else:
            images, stale = [], []
            for c, (image, window) in enumerate(zip(sample.images, np.asarray(sample.windows))):
                box = tuple(int(round(x)) for x in window)
                if box == full_box:
                    last_full[c] = (sample.time, image)
                    images.append(image)
                elif last_full[c] is not None:
                    images.append(stale_background(last_full[c][1], image, box))
                    stale.append(f"camera {c + 1}: {last_full[c][0]:.1f} s")
                else:
                    images.append(image)
            if stale:
                notes.append(BACKGROUND_NOTE_STALE + " (" + ", ".join(stale) + ")")
            elif any(tuple(int(round(x)) for x in w) != full_box for w in np.asarray(sample.windows)):
                notes.append(BACKGROUND_NOTE_WINDOWED)
            else:
                notes.append("full frames rendered")
        titles = [f"camera {c + 1}  t = {sample.time:.1f} s  ({stage})" for c in range(cameras)]
        items = ("feature", "window", "reference", "detected") + (("plan", "path") if stage == "draw" else ())
        yield sample.time, stage, compose_view(images, overlays, image_size, scale, titles, items, notes)


def write_camera_views(logger, context, station, calibration, out, stages=None, undistort=True, snapshots=6,
                       video_name="camera_views.mp4", scale=2):
    """Write the annotated views of a finished run: per stage a few snapshots
    (``<stage dir>/camera_views/t<seconds>.png``, evenly spaced over the stage from its first
    sample with images to its last) and one video of all samples (``out/<video_name>``).

    Parameters
    ----------
    logger : CameraViewLogger
    context : the simulation's root Context
    station : vfdrake.station.Station
    calibration : dict
        ``K1``, ``K2`` and, with ``undistort``, ``dist1``, ``dist2``.
    out : path
        The run's folder (the video goes there).
    stages : dict stage -> folder, optional
        Where each stage's snapshots go (default: every stage into ``out``).
    undistort : bool
        Whether the controller's pixels are undistorted (then drawn through the lens).

    Returns
    -------
    dict
        ``camera_views`` (list of the written PNG paths relative to ``out``), ``video`` (the video's
        name relative to ``out``), ``video_frames``, ``video_fps``, ``camera_view_samples``,
        ``camera_view_samples_dropped``.
    """
    out = Path(out)
    samples = logger.samples(context)
    if not samples:
        return {"camera_views": [], "video": None, "video_frames": 0, "camera_view_samples": 0}
    cameras = len(station.names)
    cam = station.scenario.cameras[0]
    size = (cam.width, cam.height)
    K = [np.asarray(calibration[f"K{c + 1}"], float) for c in range(cameras)]
    dist = ([np.asarray(calibration.get(f"dist{c + 1}", np.zeros(5)), float) for c in range(cameras)]
            if undistort else None)
    sample_stages = [sample_stage(sample) for sample in samples]
    folders = {}
    for stage in dict.fromkeys(sample_stages):               # the snapshots: evenly over each stage
        index = [k for k, s in enumerate(sample_stages) if s == stage]
        # Not the samples before the cameras' first frames (their images are still white).
        index = [k for k in index if not any(image.min() == 255 for image in samples[k].images)] or index
        for k in np.linspace(0, len(index) - 1, min(snapshots, len(index))).round().astype(int):
            folders[index[k]] = Path((stages or {}).get(stage, out)) / "camera_views"
    written, count = [], 0

    def frames():
        nonlocal count
        for k, (t, _, view) in enumerate(render_views(samples, size, cameras, K, dist, scale)):
            if k in folders:
                folders[k].mkdir(parents=True, exist_ok=True)
                name = folders[k] / f"t{t:06.1f}s.png"
                cv2.imwrite(str(name), view, PNG_OPTIONS)
                written.append(str(name.relative_to(out)))
            count += 1
            yield view

    video = write_video(out / video_name, frames(), 1.0 / logger.period)
    return {"camera_views": written, "video": video.name, "video_frames": count,
            "video_fps": 1.0 / logger.period, "camera_view_samples": len(samples),
            "camera_view_samples_dropped": logger.dropped(context), "camera_view_colours": dict(COLOURS)}


def write_calibration_views(out, images, image_points, view_names, image_view_names, scale=2):
    """The calibration's views with the detected chessboard corners drawn (both cameras side by
    side): ``out/camera_views/<view>.png`` for every view.

    Parameters
    ----------
    out : path
        The calibration's folder.
    images : (N, C, H, W) uint8
        The rendered views (as simulated).
    image_points : (C, V, M, 2)
        Detected corners of the V calibrated views (NaN where missing), raw px.
    view_names : sequence of str, length V
        The calibrated views' names (index into ``image_points``).
    image_view_names : sequence of str, length N
        The names of ``images``' views.

    Returns
    -------
    list of str
        The written files relative to ``out``.
    """
    out = Path(out)
    folder = out / "camera_views"
    folder.mkdir(parents=True, exist_ok=True)
    images = np.asarray(images)
    cameras = images.shape[1]
    size = (images.shape[3], images.shape[2])
    written = []
    for i, name in enumerate(image_view_names):
        j = list(view_names).index(name) if name in view_names else None
        overlays = [CameraOverlay(detected=np.asarray(image_points[c, j], float) if j is not None else np.zeros((0, 2)))
                    for c in range(cameras)]
        found = [int(np.sum(np.all(np.isfinite(o.detected), axis=1))) for o in overlays]
        titles = [f"camera {c + 1}  {name}: {found[c]} corners" + ("" if j is not None else " (view skipped)")
                  for c in range(cameras)]
        view = compose_view(list(images[i]), overlays, size, scale, titles, items=("detected",),
                            notes=["detected = chessboard corners found in the rendered image (full frames)"])
        path = folder / f"{name}.png"
        cv2.imwrite(str(path), view, PNG_OPTIONS)
        written.append(str(path.relative_to(out)))
    return written
