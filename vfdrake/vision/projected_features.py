"""Projected features: the known dots imaged through a camera model, without rendering.

Plain numpy/OpenCV, no Drake import. In the station's projected mode (``scenario.image.features:
projected``) the cameras do not render: every frame, each known dot (the gripper's, the pen's, its
marker and tip, the board's) is projected through the TRUE camera model (intrinsics, pose, lens
distortion: the camera simulation, never the controller's knowledge), tested for visibility and
given the centroid noise that the windowed extraction shows on rendered images. What the
consumers then do with the measured centroids (association to tracks, full-frame detection,
Kalman filtering, IBVS) is unchanged: only the extraction from pixels is replaced.

A frame's measurement is an array (N, 3) of ``[u, v, radius]`` per known point in the RAW
(distorted) image, pixels, NaN rows for points not visible. :func:`points_in_windows` is the
tracker's windowed extraction on such a measurement; :func:`blobs_from_points` turns it into the
:class:`~vfdrake.vision.detection.Blobs` a full-frame detection finds.

Visibility (:func:`project_features`): a point is visible when it is in front of the camera
(depth above the renderer's near clipping plane), faces the camera (a dot's outward normal within
``max_view_angle_deg`` of the line of sight; a sphere always faces it) and its whole disk lies
inside the image with ``edge_margin_px`` to spare (a dot cut by the border is no dot), and is not
occluded: its line of sight to the camera centre does not pass through any of the scene's
primitive shapes (:func:`occluded`: boxes, cylinders and spheres, the models' visual geometry).
A dot whose centre is in sight counts as wholly visible (a partly hidden dot, whose rendered
centroid would be biased or rejected, is not modelled).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..camera import project_points
from .detection import Blobs
from .dots import REASON_BAD_PREDICTION, REASON_OK

__all__ = ["project_features", "occluded", "Occluders", "OCCLUSION_START_M", "noisy_measurement", "points_in_windows", "blobs_from_points", "WindowPoints",
           "POINT_REASON_OK", "POINT_REASON_NONE_IN_WINDOW", "POINT_REASON_BAD_PREDICTION",
           "NEAR_CLIP_M"]

#: Depth below which a point is not imaged, m (the rendering cameras' near clipping plane).
NEAR_CLIP_M = 0.05

#: The line of sight is tested from this far off the dot toward the camera, m (the dot's own
#: carrier, whose surface it lies on, does not hide it).
OCCLUSION_START_M = 0.002

POINT_REASON_OK = REASON_OK
POINT_REASON_NONE_IN_WINDOW = "no projected dot in the search window"
POINT_REASON_BAD_PREDICTION = REASON_BAD_PREDICTION


def project_features(K, dist, X_WC, p_W, n_W, radius_m, image_size, edge_margin_px=2.0, max_view_angle_deg=75.0,
                     occluders=None):
    """Image positions and visibility of known points through a camera model.

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Intrinsics, OpenCV pixel convention (pixel centres at integer coordinates).
    dist : sequence of float or None
        Lens distortion [k1, k2, p1, p2, k3] (or a prefix; None or empty: an ideal pinhole).
    X_WC : array_like, shape (4, 4)
        Camera pose in the world.
    p_W : array_like, shape (N, 3)
        Point centres in the world, m.
    n_W : array_like, shape (N, 3)
        Unit outward normal of each dot in the world; NaN rows for points without one (a sphere).
    radius_m : array_like, shape (N,)
        Physical radius of each dot, m (for its image radius and the edge test).
    image_size : (int, int)
        (width, height), px.
    edge_margin_px : float
        Free pixels required between the dot's image disk and the image border.
    max_view_angle_deg : float
        Largest angle between a dot's normal and the direction to the camera.
    occluders : Occluders, optional
        Shapes that hide a dot whose line of sight they cut (:func:`occluded`); None: no occlusion.

    Returns
    -------
    uv : numpy.ndarray, shape (N, 2)
        Raw (distorted) image positions of the centres, px (NaN where not visible).
    radius_px : numpy.ndarray, shape (N,)
        Image radius f r / Z, px (NaN where not visible).
    visible : numpy.ndarray of bool, shape (N,)
    """
    K = np.asarray(K, dtype=float)
    X_WC = np.asarray(X_WC, dtype=float)
    p_W = np.atleast_2d(np.asarray(p_W, dtype=float))
    n_W = np.atleast_2d(np.asarray(n_W, dtype=float))
    radius_m = np.broadcast_to(np.asarray(radius_m, dtype=float), (len(p_W),))
    uv, Z = project_points(K, X_WC, p_W, dist=dist, return_depth=True)
    width, height = int(image_size[0]), int(image_size[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        radius_px = 0.5 * (K[0, 0] + K[1, 1]) * radius_m / Z
        to_camera = X_WC[:3, 3] - p_W
        cos_view = np.sum(n_W * to_camera, axis=1) / np.linalg.norm(to_camera, axis=1)
    facing = np.where(np.isfinite(n_W).all(axis=1), cos_view >= np.cos(np.radians(max_view_angle_deg)), True)
    edge = radius_px + float(edge_margin_px)
    inside = ((uv[:, 0] >= edge) & (uv[:, 0] <= width - 1 - edge) & (uv[:, 1] >= edge)
              & (uv[:, 1] <= height - 1 - edge))
    visible = (Z > NEAR_CLIP_M) & facing & inside & np.isfinite(uv).all(axis=1)
    if occluders is not None and visible.any():
        visible[visible] = ~occluded(p_W[visible], X_WC[:3, 3], occluders)
    uv = np.where(visible[:, None], uv, np.nan)
    return uv, np.where(visible, radius_px, np.nan), visible


class Occluders(NamedTuple):
    """Primitive shapes that can hide a dot, in the world: M shapes.

    Attributes
    ----------
    X_WS : numpy.ndarray, shape (M, 4, 4)
        Shape frames in the world (a box centred at its frame, a cylinder along its z axis).
    kind : numpy.ndarray of int, shape (M,)
        0 box, 1 cylinder, 2 sphere.
    size : numpy.ndarray, shape (M, 3)
        Box: half extents (x, y, z); cylinder: (radius, radius, half length); sphere: (radius, 0, 0), m.
    """
    X_WS: np.ndarray
    kind: np.ndarray
    size: np.ndarray


BOX, CYLINDER, SPHERE = 0, 1, 2


def _interval_in(lo, hi, a, b):
    """Per pair, whether [max(lo, a), min(hi, b)] is non-empty."""
    return np.maximum(lo, a) <= np.minimum(hi, b)


def occluded(p_W, camera_W, occluders, start_m=OCCLUSION_START_M):
    """Whether each point's line of sight to the camera centre passes through an occluder.

    Parameters
    ----------
    p_W : array_like, shape (N, 3)
        Points, world, m.
    camera_W : array_like, shape (3,)
        Camera centre, world, m.
    occluders : Occluders
    start_m : float
        The segment starts this far from the point toward the camera.

    Returns
    -------
    numpy.ndarray of bool, shape (N,)
    """
    p_W = np.atleast_2d(np.asarray(p_W, dtype=float))
    blocked = np.zeros(len(p_W), dtype=bool)
    if occluders is None or not len(occluders.kind) or not len(p_W):
        return blocked
    d_W = np.asarray(camera_W, dtype=float)[None, :] - p_W                  # (N, 3), lambda in [0, 1]
    length = np.linalg.norm(d_W, axis=1)
    lam0 = np.minimum(start_m / np.maximum(length, 1e-12), 1.0)              # (N,)
    R = occluders.X_WS[:, :3, :3]
    t = occluders.X_WS[:, :3, 3]
    # Segment in each shape's frame: o + lambda d, (N, M, 3).
    o = np.einsum("mji,nmj->nmi", R, p_W[:, None, :] - t[None, :, :])
    d = np.einsum("mji,nj->nmi", R, d_W)
    lo = np.broadcast_to(lam0[:, None], o.shape[:2])
    hi = np.ones(o.shape[:2])
    size = occluders.size[None, :, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        # Box: slab test on the three axes.
        inv = 1.0 / d
        t1, t2 = (-size - o) * inv, (size - o) * inv
        near = np.where(d == 0.0, np.where(np.abs(o) <= size, -np.inf, np.inf), np.minimum(t1, t2))
        far = np.where(d == 0.0, np.where(np.abs(o) <= size, np.inf, -np.inf), np.maximum(t1, t2))
        box = _interval_in(lo, hi, near.max(axis=2), far.min(axis=2))
        # Cylinder: the disk's quadratic in x, y and the slab in z.
        a = d[..., 0] ** 2 + d[..., 1] ** 2
        b = 2.0 * (o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1])
        c = o[..., 0] ** 2 + o[..., 1] ** 2 - size[..., 0] ** 2
        disc = b * b - 4.0 * a * c
        root = np.sqrt(np.maximum(disc, 0.0))
        r_in = np.where(a > 0, (-b - root) / (2.0 * a), np.where(c <= 0, -np.inf, np.inf))
        r_out = np.where(a > 0, (-b + root) / (2.0 * a), np.where(c <= 0, np.inf, -np.inf))
        radial = (disc >= 0) | (a == 0)
        z_near, z_far = near[..., 2], far[..., 2]
        cylinder = radial & _interval_in(lo, hi, np.maximum(r_in, z_near), np.minimum(r_out, z_far))
        # Sphere.
        a_s = np.sum(d * d, axis=2)
        b_s = 2.0 * np.sum(o * d, axis=2)
        c_s = np.sum(o * o, axis=2) - size[..., 0] ** 2
        disc_s = b_s * b_s - 4.0 * a_s * c_s
        root_s = np.sqrt(np.maximum(disc_s, 0.0))
        sphere = (disc_s >= 0) & _interval_in(lo, hi, (-b_s - root_s) / (2.0 * a_s), (-b_s + root_s) / (2.0 * a_s))
    kind = occluders.kind[None, :]
    hit = np.where(kind == BOX, box, np.where(kind == CYLINDER, cylinder, sphere))
    return hit.any(axis=1)


def noisy_measurement(uv, radius_px, sigma_px, rng):
    """The frame's measurement (N, 3) ``[u, v, radius]``: centres plus white centroid noise
    N(0, sigma_px^2) per axis (``rng``: a numpy Generator), NaN rows where not visible."""
    uv = np.asarray(uv, dtype=float)
    noise = rng.standard_normal(uv.shape) * float(sigma_px) if sigma_px > 0 else 0.0
    return np.column_stack([uv + noise, np.asarray(radius_px, dtype=float)])


class WindowPoints(NamedTuple):
    """What :func:`points_in_windows` found (one entry per prediction)."""
    uv: np.ndarray          # (P, 2) px, NaN where not found
    valid: np.ndarray       # (P,) bool
    reasons: list           # POINT_REASON_* per prediction


def points_in_windows(measurement, predictions, window):
    """The windowed extraction on a projected measurement: in the ``window`` x ``window`` box
    centred at each prediction (rounded to the pixel, as the image windows are placed), the
    measured point nearest the prediction.

    Parameters
    ----------
    measurement : array_like, shape (N, 3) or (3 N,)
        ``[u, v, radius]`` per known point, raw image px, NaN rows where not visible.
    predictions : array_like, shape (P, 2)
        Window centres, raw image px (NaN: no window).
    window : int
        Window side, px (odd).

    Returns
    -------
    WindowPoints
    """
    points = np.asarray(measurement, dtype=float).reshape(-1, 3)[:, :2]
    points = points[np.isfinite(points).all(axis=1)]
    predictions = np.atleast_2d(np.asarray(predictions, dtype=float))
    half = int(window) // 2
    uv = np.full((len(predictions), 2), np.nan)
    valid = np.zeros(len(predictions), dtype=bool)
    reasons = [POINT_REASON_OK] * len(predictions)
    for i, prediction in enumerate(predictions):
        if not np.all(np.isfinite(prediction)):
            reasons[i] = POINT_REASON_BAD_PREDICTION
            continue
        d = np.abs(points - np.round(prediction))
        inside = (d <= half + 0.5).all(axis=1) if len(points) else np.zeros(0, dtype=bool)
        if not inside.any():
            reasons[i] = POINT_REASON_NONE_IN_WINDOW
            continue
        candidates = points[inside]
        uv[i] = candidates[np.argmin(np.linalg.norm(candidates - prediction, axis=1))]
        valid[i] = True
    return WindowPoints(uv, valid, reasons)


def blobs_from_points(measurement):
    """The :class:`~vfdrake.vision.detection.Blobs` a full-frame detection would find in a frame
    whose dots are those of ``measurement`` ((N, 3) or (3 N,) ``[u, v, radius]``, raw px; NaN rows
    skipped): area pi r^2, the disk's bounding box, round and filled."""
    points = np.asarray(measurement, dtype=float).reshape(-1, 3)
    points = points[np.isfinite(points).all(axis=1)]
    uv, r = points[:, :2].copy(), points[:, 2]
    area = np.maximum(np.round(np.pi * r * r), 1).astype(int)
    bbox = np.column_stack([np.floor(uv[:, 0] - r), np.floor(uv[:, 1] - r),
                            np.ceil(2 * r) + 1, np.ceil(2 * r) + 1]).astype(int).reshape(-1, 4)
    return Blobs(uv, area, bbox, np.ones(len(uv)), np.ones(len(uv)))
