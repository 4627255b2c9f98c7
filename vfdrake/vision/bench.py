"""Vision benchmarks of issue 4 (``vfdrake bench vision``), on pluggable images.

Every measurement takes its images from a callable, so the same code runs on the synthetic
images made here (the default) and on images rendered by the Drake station:

* centroid sources: ``source(rng) -> (gray (H, W) uint8, true_uv (N, 2))``, noise-free; the
  benchmark adds the gray-level noise itself;
* tracking sources: ``source(rate_hz, rng) -> iterable of (gray, true_uv (N, 2),
  image_velocity_command (N, 2))`` where the command is ``J'' rdot(k)`` (px/s) sent at that frame;
* grasp sources: ``source(rng) -> GraspScene`` (noise-free images of the object's dots and the
  true projections of the gripper's aligned-pose points).

The synthetic images are exact: each pixel's gray level is the supersampled coverage of the
dot (anti-aliasing), optionally under a linear brightness gradient; planar dots are rendered
through the true homography, so a tilted dot is an exact perspective ellipse.

:func:`run_vision_benchmarks` returns the flat dict of metrics (``metrics.json`` keys).
"""
from __future__ import annotations

import math
import time
from typing import NamedTuple

import cv2
import numpy as np

from ..camera import make_K, project_points
from ..geometry import invert_pose, make_pose, rotation_from_rotvec
from .dots import DEFAULT_THRESHOLD, DEFAULT_WEIGHTING, DEFAULT_WINDOW, extract_dots, extract_dots_per_window
from .grasp_spec import grasp_reference_from_pose, grasp_reference_planar
from .image_noise import add_image_noise
from .kalman import ImageFeatureKalman, KalmanParameters

__all__ = [
    "render_dots", "render_planar_dots", "synthetic_dot_image", "synthetic_tracking_sequence",
    "GraspScene", "synthetic_grasp_scene", "look_at_pose",
    "interleaved_median_ms", "extract_4dots_median_ms", "fullframe_cc_median_ms", "extraction_speed",
    "batched_vs_per_window_max_px", "centroid_errors_px",
    "centroid_rms_px_noise_free", "centroid_rms_px_noise2", "tracking_prediction_errors",
    "kalman_prediction_rms_px", "previous_position_prediction_rms_px", "grasp_reference_errors_px",
    "grasp_reference_error_px_noise_free", "grasp_reference_error_px_noisy", "run_vision_benchmarks",
]

DEFAULT_SHAPE = (240, 320)


# ----------------------------------------------------------------------------- rendering

def _subpixel_offsets(supersample):
    return (np.arange(supersample) + 0.5) / supersample - 0.5


def _background(shape, background, gradient):
    height, width = shape
    v, u = np.indices(shape, dtype=float)
    return background + gradient[0] * (u - width / 2.0) + gradient[1] * (v - height / 2.0)


def _compose(base, background, dot_level, coverage_patches):
    """Blend dots into a background field: I = B + (D - B) c with D = dot_level * B / background."""
    image = base.copy()
    for (v0, v1, u0, u1), coverage in coverage_patches:
        b = base[v0:v1, u0:u1]
        image[v0:v1, u0:u1] = b + (dot_level * b / background - b) * coverage
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def render_dots(centres, radii, shape=DEFAULT_SHAPE, background=200.0, dot_level=20.0,
                gradient=(0.0, 0.0), supersample=8):
    """Anti-aliased dark disks on a light background (exact supersampled coverage).

    Parameters
    ----------
    centres : array_like, shape (N, 2)
        Disk centres (u, v) in pixels (OpenCV convention, pixel centres at integers).
    radii : float or array_like, shape (N,)
        Radii in pixels.
    shape : (int, int)
        Image (H, W).
    background, dot_level : float
        Gray levels of the surface and of the dot at the image centre.
    gradient : (float, float)
        Brightness gradient of the illumination in gray levels per pixel along u and v (the dot
        darkens proportionally: same illumination, lower reflectance).
    supersample : int
        Samples per pixel side.

    Returns
    -------
    numpy.ndarray, shape (H, W), uint8
    """
    centres = np.atleast_2d(np.asarray(centres, dtype=float))
    radii = np.broadcast_to(np.asarray(radii, dtype=float), (centres.shape[0],))
    height, width = shape
    offsets = _subpixel_offsets(supersample)
    patches = []
    for (cu, cv), r in zip(centres, radii):
        u0, u1 = max(int(np.floor(cu - r - 1)), 0), min(int(np.ceil(cu + r + 2)), width)
        v0, v1 = max(int(np.floor(cv - r - 1)), 0), min(int(np.ceil(cv + r + 2)), height)
        if u1 <= u0 or v1 <= v0:
            continue
        us = (np.arange(u0, u1)[:, None] + offsets).ravel()
        vs = (np.arange(v0, v1)[:, None] + offsets).ravel()
        inside = (us[None, :] - cu) ** 2 + (vs[:, None] - cv) ** 2 <= r * r
        coverage = inside.reshape(v1 - v0, supersample, u1 - u0, supersample).mean(axis=(1, 3))
        patches.append(((v0, v1, u0, u1), coverage))
    return _compose(_background(shape, background, gradient), background, dot_level, patches)


def render_planar_dots(H, dots_xy, radius, shape=DEFAULT_SHAPE, background=200.0, dot_level=20.0,
                       supersample=8):
    """Render circular dots of a plane seen through the homography H (exact perspective ellipses).

    Parameters
    ----------
    H : array_like, shape (3, 3)
        Plane-to-image homography (plane coordinates in metres to pixels).
    dots_xy : array_like, shape (N, 2)
        Dot centres in the plane, metres.
    radius : float
        Dot radius in metres.
    shape, background, dot_level, supersample
        As in :func:`render_dots`.

    Returns
    -------
    numpy.ndarray, shape (H, W), uint8
    """
    H = np.asarray(H, dtype=float)
    H_inv = np.linalg.inv(H)
    height, width = shape
    offsets = _subpixel_offsets(supersample)
    angles = np.linspace(0, 2 * np.pi, 33)[:-1]
    patches = []
    for cx, cy in np.asarray(dots_xy, dtype=float):
        rim = np.column_stack([cx + radius * np.cos(angles), cy + radius * np.sin(angles), np.ones(32)])
        q = rim @ H.T
        rim_uv = q[:, :2] / q[:, 2:3]
        low = np.floor(rim_uv.min(axis=0) - 1).astype(int)
        high = np.ceil(rim_uv.max(axis=0) + 2).astype(int)
        u0, u1 = max(low[0], 0), min(high[0], width)
        v0, v1 = max(low[1], 0), min(high[1], height)
        if u1 <= u0 or v1 <= v0:
            continue
        us = (np.arange(u0, u1)[:, None] + offsets).ravel()
        vs = (np.arange(v0, v1)[:, None] + offsets).ravel()
        grid_u, grid_v = np.meshgrid(us, vs)
        p = np.stack([grid_u, grid_v, np.ones_like(grid_u)], axis=-1) @ H_inv.T
        x, y = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
        inside = (x - cx) ** 2 + (y - cy) ** 2 <= radius * radius
        coverage = inside.reshape(v1 - v0, supersample, u1 - u0, supersample).mean(axis=(1, 3))
        patches.append(((v0, v1, u0, u1), coverage))
    return _compose(_background(shape, background, (0.0, 0.0)), background, dot_level, patches)


def synthetic_dot_image(rng, shape=DEFAULT_SHAPE, n_dots=4, radius_range=(3.0, 6.0), gradient_max=0.0,
                        background=200.0, dot_level=20.0):
    """Default centroid source: N dots at random sub-pixel positions and radii.

    Returns
    -------
    gray : numpy.ndarray, shape (H, W), uint8
    true_uv : numpy.ndarray, shape (N, 2)
    """
    height, width = shape
    centres = []
    while len(centres) < n_dots:
        c = rng.uniform([15, 15], [width - 15, height - 15])
        if all(np.linalg.norm(c - other) > 25 for other in centres):
            centres.append(c)
    centres = np.array(centres)
    radii = rng.uniform(*radius_range, size=n_dots)
    gradient = rng.uniform(-gradient_max, gradient_max, size=2) if gradient_max > 0 else (0.0, 0.0)
    return render_dots(centres, radii, shape, background, dot_level, gradient), centres


# ----------------------------------------------------------------------------- speed

def _default_four_dot_frame():
    centres = np.array([[100.3, 100.7], [140.2, 101.1], [100.9, 141.4], [141.5, 139.8]])
    return render_dots(centres, 4.0), centres + np.array([1.2, -0.8])


def _median_ms(function, repeats):
    times = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        function()
        times[i] = time.perf_counter() - start
    return float(np.median(times) * 1e3)


def interleaved_median_ms(functions, repeats, warmup=1, block=50):
    """Median wall times (ms) of several functions measured in alternating blocks of calls.

    The functions take turns: ``block`` timed calls of the first, ``block`` of the second, ...,
    then the first again, until each has ``repeats`` timed calls. A change of machine load
    during the measurement so affects them alike (their ratio is a same-run, same-input figure
    even on a busy machine), while each is timed with its own data in the caches, as in a loop
    of its own (a 0.05 ms call timed right after a full-frame pass measured twice as long).

    Parameters
    ----------
    functions : sequence of callable
    repeats : int
        Timed calls of each function.
    warmup : int
        Untimed calls of each function first.
    block : int
        Consecutive calls of one function.

    Returns
    -------
    list of float
        One median (ms) per function.
    """
    repeats, block = int(repeats), int(block)
    if repeats < 1 or block < 1:
        raise ValueError(f"repeats and block must be at least 1, got {repeats} and {block}")
    for function in functions:
        for _ in range(warmup):
            function()
    times = np.empty((len(functions), repeats))
    clock = time.perf_counter
    for first in range(0, repeats, block):
        for j, function in enumerate(functions):
            for i in range(first, min(first + block, repeats)):
                start = clock()
                function()
                times[j, i] = clock() - start
    return [float(m) for m in np.median(times, axis=1) * 1e3]


def extract_4dots_median_ms(gray=None, predicted_uvs=None, repeats=1000, window=DEFAULT_WINDOW,
                            threshold=DEFAULT_THRESHOLD, weighting=None):
    """Median wall time (ms) of :func:`extract_dots` for the dots of one frame (default: 4 dots, 320x240)."""
    if gray is None:
        gray, predicted_uvs = _default_four_dot_frame()
    extract_dots(gray, predicted_uvs, window, threshold, weighting)  # warm caches
    return _median_ms(lambda: extract_dots(gray, predicted_uvs, window, threshold, weighting), repeats)


def fullframe_cc_median_ms(gray=None, repeats=1000, threshold=DEFAULT_THRESHOLD):
    """Median wall time (ms) of thresholding a full frame + ``cv2.connectedComponentsWithStats``."""
    if gray is None:
        gray, _ = _default_four_dot_frame()

    def run():
        dark = (gray < threshold).view(np.uint8)
        cv2.connectedComponentsWithStats(dark, connectivity=4)

    return _median_ms(run, repeats)


def extraction_speed(gray=None, predicted_uvs=None, repeats=1000, window=DEFAULT_WINDOW, threshold=DEFAULT_THRESHOLD,
                     weighting=None, border_retry_window=None):
    """The windowed extraction against the full-frame pass, interleaved on ONE frame in one run.

    Times on the same frame, in alternating blocks of 50 calls (:func:`interleaved_median_ms`):
    the batched :func:`extract_dots`, the per-window reference :func:`extract_dots_per_window`
    (same arguments) and the full-frame OpenCV pass (threshold +
    ``cv2.connectedComponentsWithStats``, 4-connectivity). Then the batched call once more,
    each time right after an (untimed) full-frame pass, i.e. with the frame-sized arrays of
    that pass in the caches, as in the tracker, where the extraction follows the frame's
    colour conversion.

    Parameters
    ----------
    gray : numpy.ndarray, shape (H, W), optional
        The frame (default: four synthetic dots in 320 x 240).
    predicted_uvs : array_like, shape (N, 2), optional
        Window centres, px (with ``gray``).
    repeats : int
        Timed rounds (after one untimed warm-up round).
    window, threshold, weighting, border_retry_window
        Extraction settings (:func:`~vfdrake.vision.dots.extract_dots`); the tracker's are
        ``border_retry_window = 2 window + 1``.

    Returns
    -------
    dict
        ``extract_4dots_median_ms`` (batched), ``extract_4dots_per_window_median_ms``,
        ``fullframe_cc_median_ms``, ``fullframe_cc_over_extract_4dots_ratio`` and
        ``extract_4dots_per_window_over_batched_ratio`` (ratios of the medians),
        ``extract_4dots_after_fullframe_median_ms`` (batched, right after a full-frame pass),
        ``extract_4dots_n_dots`` / ``extract_4dots_n_valid`` (windows / dots found) and
        ``extract_4dots_batched_vs_per_window_max_px`` (largest centroid difference of the two
        paths on this frame; they must agree).
    """
    if gray is None:
        gray, predicted_uvs = _default_four_dot_frame()
    predicted_uvs = np.asarray(predicted_uvs, dtype=float)
    repeats = int(repeats)
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    settings = dict(window=window, threshold=threshold, weighting=weighting, border_retry_window=border_retry_window)

    def fullframe():
        return cv2.connectedComponentsWithStats((gray < threshold).view(np.uint8), connectivity=4)

    functions = (lambda: extract_dots(gray, predicted_uvs, **settings),
                 lambda: extract_dots_per_window(gray, predicted_uvs, **settings), fullframe)
    batched, per_window, full = interleaved_median_ms(functions, repeats)
    after_fullframe = np.empty(repeats)
    clock = time.perf_counter
    for i in range(repeats):
        fullframe()
        start = clock()
        functions[0]()
        after_fullframe[i] = clock() - start
    result, reference = functions[0](), functions[1]()
    return {"extract_4dots_median_ms": batched, "extract_4dots_per_window_median_ms": per_window,
            "fullframe_cc_median_ms": full, "fullframe_cc_over_extract_4dots_ratio": full / batched,
            "extract_4dots_per_window_over_batched_ratio": per_window / batched,
            "extract_4dots_after_fullframe_median_ms": float(np.median(after_fullframe) * 1e3),
            "extract_4dots_n_dots": int(len(predicted_uvs)), "extract_4dots_n_valid": int(result.valid.sum()),
            "extract_4dots_batched_vs_per_window_max_px": batched_vs_per_window_max_px([(result, reference)]),
            "extract_4dots_repeats": repeats}


def batched_vs_per_window_max_px(pairs):
    """Largest centroid difference (px) between batched and per-window extraction results
    ``pairs`` = [(DotsResult, DotsResult), ...]; inf when any pair differs in validity or reasons."""
    difference = 0.0
    for a, b in pairs:
        if a.reasons != b.reasons or not np.array_equal(a.valid, b.valid):
            return math.inf
        if a.valid.any():
            difference = max(difference, float(np.abs(a.uv[a.valid] - b.uv[b.valid]).max()))
    return difference


# ----------------------------------------------------------------------------- centroid accuracy

def centroid_errors_px(source=None, n_images=50, noise_sigma=0.0, seed=0, prediction_error_px=2.0,
                       blur_sigma_px=0.0, window=DEFAULT_WINDOW, threshold=DEFAULT_THRESHOLD,
                       weighting=None):
    """Centroid errors (extracted minus true, px) over ``n_images`` frames of ``source``.

    The window is placed at the true centre plus a uniform error of +-``prediction_error_px``.

    Returns
    -------
    errors : numpy.ndarray, shape (K, 2)
        Errors of the valid extractions.
    n_invalid : int
        Extractions that returned no dot.
    """
    source = source or synthetic_dot_image
    rng = np.random.default_rng(seed)
    errors, n_invalid = [], 0
    for _ in range(n_images):
        gray, true_uv = source(rng)
        true_uv = np.asarray(true_uv, dtype=float)
        if noise_sigma > 0 or blur_sigma_px > 0:
            gray = add_image_noise(gray, noise_sigma, rng, blur_sigma_px)
        predicted = true_uv + rng.uniform(-prediction_error_px, prediction_error_px, true_uv.shape)
        result = extract_dots(gray, predicted, window, threshold, weighting)
        errors.append(result.uv[result.valid] - true_uv[result.valid])
        n_invalid += int((~result.valid).sum())
    return np.concatenate(errors), n_invalid


def _rms(errors):
    errors = np.asarray(errors, dtype=float).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(errors ** 2, axis=1)))) if len(errors) else float("nan")


def centroid_rms_px_noise_free(source=None, n_images=50, seed=0, **kwargs):
    """RMS centroid error (px) on noise-free images of ``source``."""
    return _rms(centroid_errors_px(source, n_images, 0.0, seed, **kwargs)[0])


def centroid_rms_px_noise2(source=None, n_images=50, seed=0, **kwargs):
    """RMS centroid error (px) with gray-level noise sigma = 2 added to the images of ``source``."""
    return _rms(centroid_errors_px(source, n_images, 2.0, seed, **kwargs)[0])


# ----------------------------------------------------------------------------- tracking

#: Scripted image-space motion: (duration s, direction deg, speed factor).
_SCRIPT = ((0.3, 0, 0.0), (0.8, 0, 1.0), (0.8, 90, 1.0), (0.8, 180, 1.0), (0.8, 270, 1.0),
           (0.5, 45, 1.0), (0.5, 225, 1.0), (0.3, 0, 0.0))


def synthetic_tracking_sequence(rate_hz, rng, speed_px_s=85.0, robot_time_constant=0.1, radius=4.0,
                                shape=DEFAULT_SHAPE, start=(125.0, 90.0), spacing=40.0):
    """Default tracking source: four dots moved by a scripted commanded image velocity.

    The true image velocity is the exact first-order response (time constant
    ``robot_time_constant``) to the piecewise-constant command (zero-order hold over each
    frame); positions are integrated exactly. 85 px/s is a 0.2 m/s motion at 2 m with f = 850.

    Yields
    ------
    gray : numpy.ndarray, shape (H, W), uint8 (noise-free)
    true_uv : numpy.ndarray, shape (4, 2)
    image_velocity_command : numpy.ndarray, shape (4, 2), px/s
    """
    h = 1.0 / rate_hz
    T = robot_time_constant
    a = np.exp(-h / T)
    offsets = spacing / 2.0 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    centre = np.array(start, dtype=float)
    velocity = np.zeros(2)
    t_end = np.cumsum([segment[0] for segment in _SCRIPT])
    for k in range(int(t_end[-1] * rate_hz)):
        t = k * h
        duration, angle, factor = _SCRIPT[int(np.searchsorted(t_end, t, side="right"))]
        command = factor * speed_px_s * np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
        true_uv = centre + offsets
        yield render_dots(true_uv, radius, shape), true_uv, np.tile(command, (4, 1))
        centre = centre + command * h + (velocity - command) * T * (1.0 - a)
        velocity = command + (velocity - command) * a


def tracking_prediction_errors(source=None, rate_hz=15.0, seed=0, noise_sigma=2.0, window=DEFAULT_WINDOW,
                               threshold=DEFAULT_THRESHOLD, params=None, weighting=None,
                               border_retry_window=2 * DEFAULT_WINDOW + 1):
    """Track a sequence with the Kalman filter and compare its predictions with "previous position".

    The tracker is initialised on the first frame from extractions at the true positions (as
    full-frame detection would give); then each frame's windows go to the Kalman prediction
    (a region touching the window border is re-extracted in a ``border_retry_window`` window).

    Returns
    -------
    dict
        ``kalman_rms_px``, ``previous_rms_px`` (prediction errors against the truth over frames
        1..K), ``n_frames``, ``n_missed`` (invalid extractions), ``all_tracked`` (no loss, no miss).
    """
    source = source or synthetic_tracking_sequence
    rng = np.random.default_rng(seed)
    params = params or KalmanParameters(period=1.0 / rate_hz)
    kalman_errors, previous_errors = [], []
    tracker, previous, n_missed, n_frames = None, None, 0, 0
    for gray, true_uv, command in source(rate_hz, rng):
        true_uv = np.asarray(true_uv, dtype=float)
        if noise_sigma > 0:
            gray = add_image_noise(gray, noise_sigma, rng)
        n_frames += 1
        if tracker is None:
            first = extract_dots(gray, true_uv, window, threshold, weighting)
            tracker = ImageFeatureKalman(len(true_uv), params)
            tracker.initialize(np.where(first.valid[:, None], first.uv, true_uv))
            previous = tracker.predicted_uv
        prediction = tracker.predicted_uv
        result = extract_dots(gray, prediction, window, threshold, weighting,
                              border_retry_window=border_retry_window)
        if n_frames > 1:
            kalman_errors.append(prediction - true_uv)
            previous_errors.append(previous - true_uv)
        n_missed += int((~result.valid).sum())
        tracker.update(result.uv, result.valid, command)
        previous = np.where(result.valid[:, None], result.uv, previous)
    return {"kalman_rms_px": _rms(kalman_errors), "previous_rms_px": _rms(previous_errors),
            "n_frames": n_frames, "n_missed": n_missed,
            "all_tracked": bool(n_missed == 0 and not tracker.lost.any())}


def kalman_prediction_rms_px(source=None, rate_hz=15.0, seed=0, **kwargs):
    """RMS (px) of the Kalman one-step prediction error during the scripted motion."""
    return tracking_prediction_errors(source, rate_hz, seed, **kwargs)["kalman_rms_px"]


def previous_position_prediction_rms_px(source=None, rate_hz=15.0, seed=0, **kwargs):
    """RMS (px) of the error of predicting each dot at its previous measured position."""
    return tracking_prediction_errors(source, rate_hz, seed, **kwargs)["previous_rms_px"]


# ----------------------------------------------------------------------------- grasp reference

class GraspScene(NamedTuple):
    """One grasp-specification test scene (C cameras).

    Attributes
    ----------
    images : list of numpy.ndarray (H, W) uint8
        Noise-free images of the object's dots.
    object_model_xy : numpy.ndarray, shape (N, 2)
        Object model points in the object frame O (z = 0), metres.
    object_predicted_uv : list of numpy.ndarray (N, 2)
        Where to place the extraction windows (pixels), e.g. a detection result.
    gripper_model_points : numpy.ndarray, shape (M, 3)
        Gripper points in the aligned pose, in O, metres (all z = 0 -> planar method).
    true_y_r : list of numpy.ndarray (M, 2)
        True projections of the gripper points, pixels.
    K : list of numpy.ndarray (3, 3) or None
        Intrinsics (needed only when gripper points are off the plane).
    """

    images: list
    object_model_xy: np.ndarray
    object_predicted_uv: list
    gripper_model_points: np.ndarray
    true_y_r: list
    K: list


def look_at_pose(p_WC, p_WTarget, up_W=(0.0, 0.0, 1.0)):
    """Camera pose X_WC (4, 4) at p_WC with +z towards the target, +y (image down) against ``up_W``."""
    z = np.asarray(p_WTarget, float) - np.asarray(p_WC, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_W, float))
    x /= np.linalg.norm(x)
    return make_pose(np.column_stack([x, np.cross(z, x), z]), p_WC)


_OBJECT_XY = np.array([[-0.05, -0.03], [0.05, -0.03], [0.05, 0.03], [-0.05, 0.03]])
_GRIPPER_XY = np.array([[-0.035, 0.065], [0.035, 0.065], [0.035, 0.115], [-0.035, 0.115]])


def synthetic_grasp_scene(rng, shape=DEFAULT_SHAPE, focal_px=850.0, baseline_m=0.7, distance_m=2.0,
                          dot_radius_m=0.008):
    """Default grasp source: a 10 x 6 cm four-dot object plane seen by two cameras.

    The object (random tilt up to ~20 deg, random in-plane rotation and position) faces the
    cameras, which are ``baseline_m`` apart at ``distance_m``; the gripper's four aligned-pose
    points lie in the object's plane, beside the object points (the homography extrapolates).
    """
    height, width = shape
    K = make_K(focal_px, focal_px, (width - 1) / 2.0, (height - 1) / 2.0)
    tilt = rng.uniform(-0.35, 0.35, size=2)
    R_WO = rotation_from_rotvec([np.pi + tilt[0], tilt[1], 0.0]) @ rotation_from_rotvec(
        [0.0, 0.0, rng.uniform(-0.5, 0.5)])
    X_WO = make_pose(R_WO, np.array([0.0, 0.0, 0.0]) + rng.uniform(-0.04, 0.04, size=3))
    images, predicted, truth = [], [], []
    object_points = np.column_stack([_OBJECT_XY, np.zeros(4)])
    gripper_points = np.column_stack([_GRIPPER_XY, np.zeros(4)])
    for side in (-0.5, 0.5):
        X_WC = look_at_pose([side * baseline_m, -0.3, distance_m], [0.0, 0.0, 0.0], up_W=(0.0, 1.0, 0.0))
        X_CO = invert_pose(X_WC) @ X_WO
        H = K @ np.column_stack([X_CO[:3, 0], X_CO[:3, 1], X_CO[:3, 3]])
        images.append(render_planar_dots(H, _OBJECT_XY, dot_radius_m, shape))
        uv = project_points(K, X_WC, object_points @ X_WO[:3, :3].T + X_WO[:3, 3])
        predicted.append(uv + rng.uniform(-1.5, 1.5, uv.shape))
        truth.append(project_points(K, X_WC, gripper_points @ X_WO[:3, :3].T + X_WO[:3, 3]))
    return GraspScene(images, _OBJECT_XY.copy(), predicted, gripper_points, truth, [K, K])


def grasp_reference_errors_px(source=None, n_scenes=20, noise_sigma=0.0, blur_sigma_px=0.0, seed=0,
                              window=DEFAULT_WINDOW, threshold=DEFAULT_THRESHOLD, weighting=None):
    """Errors (px) of y_r computed from extracted object dots against the true projections.

    Returns
    -------
    numpy.ndarray, shape (K,)
        Euclidean error of every gripper point in every camera of every scene (NaN where the
        object dots were not all extracted).
    """
    source = source or synthetic_grasp_scene
    rng = np.random.default_rng(seed)
    errors = []
    for _ in range(n_scenes):
        scene = source(rng)
        planar = np.allclose(scene.gripper_model_points[:, 2], 0.0)
        for c, gray in enumerate(scene.images):
            if noise_sigma > 0 or blur_sigma_px > 0:
                gray = add_image_noise(gray, noise_sigma, rng, blur_sigma_px)
            measured = extract_dots(gray, scene.object_predicted_uv[c], window, threshold, weighting)
            if not measured.valid.all():
                errors.append(np.full(len(scene.true_y_r[c]), np.nan))
                continue
            if planar:
                y_r = grasp_reference_planar(scene.object_model_xy, measured.uv, scene.gripper_model_points)
            else:
                y_r, _ = grasp_reference_from_pose(scene.K[c], scene.object_model_xy, measured.uv,
                                                   scene.gripper_model_points)
            errors.append(np.linalg.norm(y_r - scene.true_y_r[c], axis=1))
    return np.concatenate(errors)


def grasp_reference_error_px_noise_free(source=None, n_scenes=20, seed=0, weighting=None):
    """Largest y_r error (px) over all gripper points, cameras and scenes, noise-free images."""
    return float(np.max(grasp_reference_errors_px(source, n_scenes, 0.0, 0.0, seed, weighting=weighting)))


def grasp_reference_error_px_noisy(source=None, n_scenes=20, seed=0, noise_sigma=2.0, blur_sigma_px=0.7,
                                   weighting=None):
    """Largest y_r error (px) with gray-level noise (default sigma 2) and blur (0.7 px)."""
    return float(np.max(grasp_reference_errors_px(source, n_scenes, noise_sigma, blur_sigma_px, seed,
                                                  weighting=weighting)))


# ----------------------------------------------------------------------------- all

def run_vision_benchmarks(centroid_source=None, tracking_source=None, grasp_source=None, speed_frame=None,
                          repeats=1000, seed=0, weighting=None):
    """All issue-4 figures as a flat dict (``metrics.json`` keys, units in the names).

    Parameters
    ----------
    centroid_source, tracking_source, grasp_source : callable, optional
        Image sources (see the module docstring); synthetic by default.
    speed_frame : (gray, predicted_uvs), optional
        Frame and window positions for the speed figures (:func:`extraction_speed`, with the
        tracker's border retry window); default four dots in 320 x 240.
    repeats : int
        Timing repeats.
    seed : int
    weighting : str, optional
        Centroid weighting (default ``DEFAULT_WEIGHTING``), reported as ``centroid_weighting``.
    """
    weighting = DEFAULT_WEIGHTING if weighting is None else weighting
    gray, predicted = speed_frame if speed_frame is not None else _default_four_dot_frame()
    metrics = {"centroid_weighting": weighting}
    metrics.update(extraction_speed(gray, predicted, repeats, weighting=weighting,
                                    border_retry_window=2 * DEFAULT_WINDOW + 1))
    metrics["centroid_rms_px_noise_free"] = centroid_rms_px_noise_free(centroid_source, seed=seed,
                                                                       weighting=weighting)
    metrics["centroid_rms_px_noise2"] = centroid_rms_px_noise2(centroid_source, seed=seed,
                                                               weighting=weighting)
    for rate in (15, 30):
        run = tracking_prediction_errors(tracking_source, float(rate), seed, weighting=weighting)
        suffix = "" if rate == 15 else "_30hz"
        metrics["kalman_prediction_rms_px" + suffix] = run["kalman_rms_px"]
        metrics["previous_position_prediction_rms_px" + suffix] = run["previous_rms_px"]
        metrics[f"tracking_all_tracked_{rate}hz"] = run["all_tracked"]
    noise_free = grasp_reference_errors_px(grasp_source, seed=seed, weighting=weighting)
    noisy = grasp_reference_errors_px(grasp_source, noise_sigma=2.0, blur_sigma_px=0.7, seed=seed,
                                      weighting=weighting)
    metrics["grasp_reference_error_px_noise_free"] = float(np.max(noise_free))
    metrics["grasp_reference_error_px_noisy"] = float(np.max(noisy))
    metrics["grasp_reference_rms_px_noisy"] = float(np.sqrt(np.mean(noisy ** 2)))
    return metrics
