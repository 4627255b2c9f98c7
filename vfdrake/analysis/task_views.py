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
from ..vision.render_window import NOT_RENDERED_GRAY
from .camera_views import (BACKGROUND_NOTE_PROJECTED, BACKGROUND_NOTE_WINDOWED, COLOURS, CameraOverlay, compose_view,
                           legend_strip, write_video)

__all__ = ["sample_stage", "sample_overlays", "render_views", "fade", "stale_background", "video_frame_rate", "write_camera_views",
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
        parts = [np.asarray(x, float).reshape(-1, 2) for x in (f, r, detected[c], plan[c], marker_path)]
        raw = np.split(_lens(np.vstack(parts), Kc, lens), np.cumsum([len(x) for x in parts])[:-1])   # one lens call
        overlays[c] = CameraOverlay(features=raw[0], references=raw[1], detected=raw[2], plan=raw[3], path=raw[4])
    return overlays


#: Legend note of a windowed frame drawn over the camera's last full frame.
BACKGROUND_NOTE_STALE = ("windowed rendering: only the bright square(s) are this frame's render; the faded "
                         "background is the camera's last full frame")


def fade(full):
    """A full frame (H, W) uint8 faded halfway to white (so it reads as old)."""
    return (np.asarray(full, np.float32) * 0.5 + 127.5).astype(np.uint8)


def stale_background(faded, crop, box, image_size=None):
    """A windowed frame's rendered pixels ``crop`` (v1 - v0, u1 - u0) uint8 of ``box`` = (u0, v0,
    u1, v1) pasted on the camera's last full frame, already faded (:func:`fade`, (H, W) uint8);
    ``faded`` None: on a not-rendered (white) frame of ``image_size`` (W, H)."""
    if faded is None:
        out = np.full((int(image_size[1]), int(image_size[0])), NOT_RENDERED_GRAY, np.uint8)
    else:
        out = np.array(faded, np.uint8)
    u0, v0, u1, v1 = box
    out[v0:v0 + crop.shape[0], u0:u0 + crop.shape[1]] = crop
    return out


def _box(window, image_size):
    u0, v0, u1, v1 = (int(round(x)) for x in window)
    width, height = int(image_size[0]), int(image_size[1])
    return max(u0, 0), max(v0, 0), min(max(u1, 0), width), min(max(v1, 0), height)


def render_views(samples, image_size, cameras, K=None, dist=None, scale=2, notes=()):
    """Every sample as an annotated side-by-side view, one at a time (a generator: a run's views
    are never all in memory).

    Each camera's image is its newest frame: a full frame as delivered; a windowed frame's
    rendered crop at full contrast on the camera's last full frame, faded (white before the
    first one); with no images (projected features) a blank background. ``notes``: more legend
    lines (e.g. that the video subsamples the frames).

    Yields
    ------
    (time s, stage, (H, W, 3) uint8 BGR view)
    """
    path, legend = [], None
    background = [None] * cameras                # (capture time, faded image) of each camera's last full frame
    current = [None] * cameras                   # (crop, box) of each camera's newest frame
    full_box = (0, 0, int(image_size[0]), int(image_size[1]))
    for sample in samples:
        stage = sample_stage(sample)
        overlays = sample_overlays(sample, stage, cameras, path, K, dist)
        lines = []
        if not len(sample.images):
            images = [None] * cameras
            lines.append(BACKGROUND_NOTE_PROJECTED)
        else:
            for c, (crop, window) in enumerate(zip(sample.images, np.asarray(sample.windows))):
                if crop is None:
                    continue                      # the same frame as the previous sample's
                box = _box(window, image_size)
                current[c] = (crop, box)
                if box == full_box:
                    background[c] = (sample.capture_times[c], fade(crop))
            images, stale = [], []
            for c in range(cameras):
                if current[c] is None:
                    images.append(None)
                elif current[c][1] == full_box:
                    images.append(current[c][0])
                else:
                    faded = background[c][1] if background[c] is not None else None
                    images.append(stale_background(faded, current[c][0], current[c][1], image_size))
                    if background[c] is not None:
                        stale.append(f"camera {c + 1}: {background[c][0]:.1f} s")
            if stale:
                lines.append(BACKGROUND_NOTE_STALE + " (" + ", ".join(stale) + ")")
            elif any(c is not None and c[1] != full_box for c in current):
                lines.append(BACKGROUND_NOTE_WINDOWED)
            else:
                lines.append("full frames rendered")
        titles = [f"camera {c + 1}  t = {sample.time:.2f} s  ({stage})" for c in range(cameras)]
        items = ("feature", "window", "reference", "detected") + (("plan", "path") if stage == "draw" else ())
        key = (items, tuple(lines) + tuple(notes))
        if legend is None or legend[0] != key:           # the legend changes once a full frame at most
            legend = (key, legend_strip(cameras * int(image_size[0]) * scale + 4 * (cameras - 1), *key))
        yield sample.time, stage, compose_view(images, overlays, image_size, scale, titles, legend=legend[1])


def video_frame_rate(samples, logger):
    """The video's frame rate, Hz: the samples' mean rate over their camera-1 capture times
    ((n - 1) / (last - first): the delivered frames' rate over the stride, so that playback is in
    real time; with capture jitter the station renders some frames a 15 Hz reader may not read
    too, so the delivered frames are not evenly spaced); with fewer than two samples, one over the
    logger's poll period times its stride."""
    times = np.array([sample.capture_times[0] for sample in samples], float)
    times = times[np.isfinite(times)]
    if len(times) >= 2 and times[-1] > times[0]:
        return float((len(times) - 1) / (times[-1] - times[0]))
    return float(1.0 / (logger.period * logger.frame_stride))


def write_camera_views(logger, context, station, calibration, out, stages=None, undistort=True, snapshots=6,
                       video_name="camera_views.mp4", scale=2):
    """Write the annotated views of a finished run: per stage a few snapshots
    (``<stage dir>/camera_views/t<seconds>.png``, evenly spaced over the stage from its first
    sample with every camera's frame to its last) and one video of all samples (``out/<video_name>``):
    every frame camera 1 delivered (each camera's newest frame in it), or every
    ``logger.frame_stride``-th one (the legend says so), at the delivered rate (real time).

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
        name relative to ``out``), ``video_frames``, ``video_fps`` (Hz), ``video_frame_stride``
        (1: every frame of camera 1), ``camera_frames`` (the frames camera 1 delivered),
        ``camera_frames_per_camera``, ``camera_frame_rate_hz`` (camera 1's delivered rate),
        ``camera_view_samples``, ``camera_view_samples_dropped``, ``camera_view_log_MB`` (the log's
        pixels and vectors).
    """
    out = Path(out)
    samples = logger.samples(context)
    frames = logger.frames(context)
    counts = {"camera_frames": frames[0] if frames else 0, "camera_frames_per_camera": frames,
              "video_frame_stride": logger.frame_stride, "camera_view_samples": len(samples),
              "camera_view_samples_dropped": logger.dropped(context),
              "camera_view_log_MB": logger.logged_bytes(context) / 1e6}
    if not samples:
        return {"camera_views": [], "video": None, "video_frames": 0, **counts}
    cameras = len(station.names)
    cam = station.scenario.cameras[0]
    size = (cam.width, cam.height)
    K = [np.asarray(calibration[f"K{c + 1}"], float) for c in range(cameras)]
    dist = ([np.asarray(calibration.get(f"dist{c + 1}", np.zeros(5)), float) for c in range(cameras)]
            if undistort else None)
    fps = video_frame_rate(samples, logger)
    notes = []
    if logger.frame_stride > 1:
        n = logger.frame_stride
        nth = f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"
        notes.append(f"video: every {nth} camera frame ({fps:.1f} of {fps * logger.frame_stride:.1f} "
                     "Hz): full frames at the camera rate would exceed the memory bound")
    sample_stages = [sample_stage(sample) for sample in samples]
    folders = {}
    for stage in dict.fromkeys(sample_stages):               # the snapshots: evenly over each stage
        index = [k for k, s in enumerate(sample_stages) if s == stage]
        # Not the samples before every camera's first frame.
        index = [k for k in index if np.all(np.isfinite(samples[k].capture_times))] or index
        for k in np.linspace(0, len(index) - 1, min(snapshots, len(index))).round().astype(int):
            folders[index[k]] = Path((stages or {}).get(stage, out)) / "camera_views"
    written, count = [], 0

    def views():
        nonlocal count
        for k, (t, _, view) in enumerate(render_views(samples, size, cameras, K, dist, scale, notes)):
            if k in folders:
                folders[k].mkdir(parents=True, exist_ok=True)
                name = folders[k] / f"t{t:06.1f}s.png"
                cv2.imwrite(str(name), view, PNG_OPTIONS)
                written.append(str(name.relative_to(out)))
            count += 1
            yield view

    video = write_video(out / video_name, views(), fps)
    return {"camera_views": written, "video": video.name, "video_frames": count, "video_fps": fps,
            "camera_frame_rate_hz": fps * logger.frame_stride, **counts, "camera_view_colours": dict(COLOURS)}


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
