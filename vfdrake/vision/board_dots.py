"""Full-frame detection of the whiteboard's dots in both cameras (thesis 3.3).

Plain numpy/scipy/OpenCV, no Drake import. With the held pen turned toward the board and the
arm at rest, every dark blob of both images is found; the blobs of the tool itself (gripper
dots, pen dots, the tip and its marker, predicted from the measured joints and the calibration)
and blobs cut by the image border are dropped; the rest are matched between the cameras by
stereo consistency and coplanarity (:func:`stereo_match_coplanar`) and triangulated with the
calibration. The dots are put in drawing order by nearest neighbour from the pen tip.

Lens distortion (``dists``, the calibration's [k1, k2, p1, p2, k3] per camera): the blob
centroids are undistorted (:func:`vfdrake.camera.undistort_pixels`) before matching and
triangulation, so every pixel result is in ideal-pinhole pixels; the border test is made in the
raw image (:func:`vfdrake.camera.distort_pixels` maps a result back into it).
:class:`vfdrake.systems.BoardDotDetector` runs this inside the diagram.
"""
from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

from ..camera import project_points
from .detection import Blobs, blobs_in, match_to_predictions, undistorted_blobs
from .triangulation import triangulate_points

__all__ = ["BoardDots", "detect_board_dots", "stereo_match_coplanar", "held_pen_in_tool_frame"]

#: Below this (m) the marker's triangulated position is not trusted over the nominal grasp: the
#: marker disk's blob centroid, seen obliquely, is about 1.2 mm from the image of its centre on
#: the default rig (measured with the true calibration), the rendered calibration adds ~0.5 mm.
HELD_PEN_GATE_M = 0.002
#: Most dots per camera the stereo matcher pairs (it scores every one-to-one assignment, n!).
MAX_MATCHED_DOTS = 7


class BoardDots(NamedTuple):
    """What :func:`detect_board_dots` found.

    Attributes
    ----------
    marker_uv : numpy.ndarray, shape (2, 2)
        The pen's tracking marker in each camera, px (NaN where not found).
    dots_B : numpy.ndarray, shape (n, 3)
        Triangulated board dots in drawing order, base frame, m.
    dots_uv : list of numpy.ndarray, each shape (n, 2)
        The dots reprojected into each camera, ideal-pinhole px.
    dots_uv_measured : list of numpy.ndarray, each shape (n, 2)
        The dots' blob centroids in each camera, ideal-pinhole px (the reprojection where unmatched).
    dots_radius_px : list of numpy.ndarray, each shape (n,)
        Blob radius per dot and camera, px.
    plane_fit : numpy.ndarray, shape (3,), or None
        Least-squares (p1, p2, p4) through the triangulated dots (horizontal through their mean
        with fewer than 3 dots; None with fewer than 2).
    problems : tuple of str
        One line per thing not found (empty when the dots and the marker were found).
    tip_uv : numpy.ndarray, shape (2, 2)
        The pen tip's blob in each camera, ideal-pinhole px (NaN where not found).
    held_pen_B : numpy.ndarray, shape (2, 3)
        The held pen's tip centre and marker triangulated from their blobs, base frame, m (NaN
        rows where a blob was missing in a camera): how the grasp actually holds the pen.
    """

    marker_uv: np.ndarray
    dots_B: np.ndarray
    dots_uv: list
    dots_uv_measured: list
    dots_radius_px: list
    plane_fit: object
    problems: tuple
    tip_uv: np.ndarray = np.full((2, 2), np.nan)
    held_pen_B: np.ndarray = np.full((2, 3), np.nan)


def _held_pen(Ks, X_BCs, tip_uv, marker_uv):
    """The tip centre and the marker triangulated (2, 3), NaN rows where not seen by both cameras.

    The tip is a sphere: its blob's centroid is the image of its centre (to first order), so the
    triangulated point is the centre; the marker is a flat disk on the pen's side."""
    out = np.full((2, 3), np.nan)
    for row, uv in enumerate((tip_uv, marker_uv)):
        if np.all(np.isfinite(uv)):
            tri = triangulate_points(Ks[0], X_BCs[0], uv[:1], Ks[1], X_BCs[1], uv[1:])
            if bool(np.all(tri.valid)) and float(np.nanmax(tri.reprojection_error_px)) < 2.0:
                out[row] = np.asarray(tri.p_W[0])
    return out


def held_pen_in_tool_frame(X_BG, held_pen_B, tip_G, marker_G, gate_m=HELD_PEN_GATE_M):
    """Where the grasp actually holds the pen, from the triangulated marker (thesis 3.3, our addition).

    The pen's marker triangulated at the ready pose (:attr:`BoardDots.held_pen_B`) is compared
    with where the nominal grasp puts it; when they differ by more than ``gate_m`` (larger than
    the marker's own measurement error, see :data:`HELD_PEN_GATE_M`) the pen is taken as shifted
    by that difference in the tool frame: tip and marker move together (a rotation in the grasp
    is not observable from one point). The tip's own blob is not used: the nib hides part of the
    dark sphere and its centroid lies ~6 mm from the image of its centre.

    Parameters
    ----------
    X_BG : array_like, shape (4, 4)
        The tool pose from the measured joints at the detection.
    held_pen_B : array_like, shape (2, 3)
        Triangulated [tip, marker], base frame, m (NaN where not seen).
    tip_G, marker_G : array_like, shape (3,)
        The nominal grasp's tip centre and marker in G, m.

    Returns
    -------
    tip_G, marker_G : numpy.ndarray, shape (3,)
        Corrected (or nominal) points in G.
    shift_G : numpy.ndarray, shape (3,)
        The correction applied (zeros when none), m.
    """
    X_BG = np.asarray(X_BG, float)
    tip_G, marker_G = np.asarray(tip_G, float), np.asarray(marker_G, float)
    marker_B = np.asarray(held_pen_B, float).reshape(2, 3)[1]
    if not np.all(np.isfinite(marker_B)):
        return tip_G.copy(), marker_G.copy(), np.zeros(3)
    measured_G = X_BG[:3, :3].T @ (marker_B - X_BG[:3, 3])
    shift = measured_G - marker_G
    if np.linalg.norm(shift) <= gate_m:
        return tip_G.copy(), marker_G.copy(), np.zeros(3)
    return tip_G + shift, marker_G + shift, shift


def detect_board_dots(images, Ks, X_BCs, tool_points_B, tip_B, marker_B, z_range, threshold=70.0, dists=None,
                      image_size=None):
    """Board dots from the images of both cameras (see the module docstring).

    Parameters
    ----------
    images : sequence of 2 numpy.ndarray, shape (H, W), or of 2 Blobs
        Grayscale frames, camera 1 then 2 (or their dots already extracted: a projected camera's,
        raw image px; then ``image_size`` is needed).
    Ks, X_BCs : sequences of 2 (3, 3) and (4, 4) arrays
        The calibration.
    tool_points_B : array_like, shape (m, 3)
        The tool's own dots (gripper and pen) in the base frame, m.
    tip_B, marker_B : array_like, shape (3,)
        The pen tip's centre and the tracking marker in the base frame, m.
    z_range : (float, float)
        Heights a board dot may have, m.
    threshold : float
        Dark threshold of the blob detection, gray levels.
    dists : sequence of 2 sequences of float, optional
        Per camera the lens distortion [k1, k2, p1, p2, k3] (or a prefix; None, empty or zeros: none).
    image_size : (int, int), optional
        (width, height) px; default the images' own.

    Returns
    -------
    BoardDots
    """
    tool_points_B = np.asarray(tool_points_B, float).reshape(-1, 3)
    tip_B = np.asarray(tip_B, float).reshape(1, 3)
    marker_B = np.asarray(marker_B, float).reshape(1, 3)
    problems, marker_uv, tip_uv, candidates = [], np.full((2, 2), np.nan), np.full((2, 2), np.nan), []
    raw_blobs = [blobs_in(image, threshold=threshold) for image in images]
    all_blobs = [undistorted_blobs(blobs, Ks[k], None if dists is None else dists[k])
                 for k, blobs in enumerate(raw_blobs)]
    for k, blobs in enumerate(all_blobs):
        match = match_to_predictions(blobs.uv, project_points(Ks[k], X_BCs[k], marker_B), gate_px=6.0,
                                     search_radius_px=25.0)
        if match.blob_index[0] < 0:
            problems.append(f"camera{k + 1}: pen marker not found ({match.reasons[0]})")
        marker_uv[k] = match.uv[0]
        # The tip sphere's blob beside the marker (the marker found shows where the prediction was off).
        offset = match.uv[0] - project_points(Ks[k], X_BCs[k], marker_B)[0] if match.blob_index[0] >= 0 else 0.0
        tip_match = match_to_predictions(blobs.uv, project_points(Ks[k], X_BCs[k], tip_B) + offset, gate_px=4.0,
                                         search_radius_px=6.0, estimate_offset=False)
        if tip_match.blob_index[0] >= 0 and tip_match.blob_index[0] != match.blob_index[0]:
            tip_uv[k] = tip_match.uv[0]
        # Blobs of the tool itself (gripper dots, pen dots, tip) are not board dots, nor are blobs
        # cut by the image border (a dark part of the arm at the edge; a board dot is whole).
        tool_uv = project_points(Ks[k], X_BCs[k], np.vstack([tool_points_B, tip_B]))
        if image_size is not None:
            width, height = int(image_size[0]), int(image_size[1])
        elif isinstance(images[k], Blobs):
            raise ValueError("detect_board_dots: dots given without an image need image_size (width, height)")
        else:
            height, width = np.asarray(images[k]).shape[:2]
        radius = np.sqrt(np.asarray(blobs.area, float) / np.pi)
        raw = raw_blobs[k].uv                                # the border is the raw image's
        border = np.minimum.reduce([raw[:, 0], raw[:, 1], width - 1 - raw[:, 0],
                                    height - 1 - raw[:, 1]]) if len(raw) else np.zeros(0)
        keep = [uv for i, uv in enumerate(blobs.uv)
                if i != match.blob_index[0] and np.min(np.linalg.norm(tool_uv - uv, axis=1)) >= 8.0
                and border[i] > radius[i] + 2.0]
        candidates.append(np.array(keep).reshape(-1, 2))
    dots = stereo_match_coplanar(Ks, X_BCs, candidates[0], candidates[1], problems, z_range=z_range,
                                 exclude_B=np.vstack([tool_points_B, tip_B, marker_B]))
    dots = np.array(dots).reshape(-1, 3)
    empty = [np.zeros((0, 2)), np.zeros((0, 2))]
    if len(dots) < 2:
        problems.append(f"only {len(dots)} board dot(s) found in both cameras")
        return BoardDots(marker_uv, dots, empty, empty, [np.zeros(0), np.zeros(0)], None, tuple(problems), tip_uv,
                         _held_pen(Ks, X_BCs, tip_uv, marker_uv))
    # Drawing order: nearest neighbour, starting from the dot nearest the pen tip.
    order = [int(np.argmin(np.linalg.norm(dots[:, :2] - tip_B[0, :2], axis=1)))]
    while len(order) < len(dots):
        rest = [i for i in range(len(dots)) if i not in order]
        order.append(rest[int(np.argmin(np.linalg.norm(dots[rest] - dots[order[-1]], axis=1)))])
    dots = dots[order]
    dots_uv = [project_points(Ks[k], X_BCs[k], dots) for k in range(2)]
    dots_radius_px = [np.full(len(dots), 3.5) for _ in range(2)]
    dots_uv_measured = [uv.copy() for uv in dots_uv]
    for k, blobs in enumerate(all_blobs):
        for j, uv in enumerate(dots_uv[k]):
            d = np.linalg.norm(blobs.uv - uv, axis=1) if len(blobs.uv) else np.array([np.inf])
            if d.min() < 2.0:
                dots_radius_px[k][j] = float(np.sqrt(blobs.area[int(np.argmin(d))] / np.pi))
                dots_uv_measured[k][j] = blobs.uv[int(np.argmin(d))]
    A = np.column_stack([dots[:, 0], dots[:, 1], np.ones(len(dots))])
    plane_fit = np.linalg.lstsq(A, dots[:, 2], rcond=None)[0] if len(dots) >= 3 else np.array(
        [0.0, 0.0, dots[:, 2].mean()])
    return BoardDots(marker_uv, dots, dots_uv, dots_uv_measured, dots_radius_px, plane_fit, tuple(problems), tip_uv,
                     _held_pen(Ks, X_BCs, tip_uv, marker_uv))


def stereo_match_coplanar(Ks, Xs, uv1, uv2, problems, z_range, exclude_B=None, max_reprojection_px=2.0,
                          max_plane_rms_m=0.004, exclude_radius_m=0.06):
    """Which dot in camera 2 is which in camera 1: the assignment whose triangulated points are
    consistent (reprojection) and coplanar.

    The cameras' epipolar lines are nearly horizontal (thesis: v1 ~ v2), so dots on one image
    row are ambiguous pairwise; every one-to-one assignment (at most 7 dots) is scored by the
    summed reprojection error plus a penalty on the RMS distance of the points from their
    least-squares plane, and points near the tool are dropped.

    Returns the triangulated points (n, 3) of the best assignment (empty, with a line appended
    to ``problems``, when none is consistent).
    """
    n1, n2 = len(uv1), len(uv2)
    if n1 == 0 or n2 == 0:
        return np.zeros((0, 3))
    if max(n1, n2) > MAX_MATCHED_DOTS:
        problems.append(f"{n1} and {n2} dot candidates: too many to match (at most {MAX_MATCHED_DOTS})")
        return np.zeros((0, 3))
    P = np.full((n1, n2, 3), np.nan)
    E = np.full((n1, n2), np.inf)
    for i in range(n1):
        tri = triangulate_points(Ks[0], Xs[0], np.repeat(uv1[i:i + 1], n2, 0), Ks[1], Xs[1], uv2)
        err = np.asarray(tri.reprojection_error_px).reshape(n2, -1).max(axis=1)
        for j in range(n2):
            p = np.asarray(tri.p_W[j])
            near_tool = exclude_B is not None and np.min(np.linalg.norm(exclude_B - p, axis=1)) < exclude_radius_m
            if err[j] < max_reprojection_px and z_range[0] < p[2] < z_range[1] and not near_tool:
                P[i, j], E[i, j] = p, err[j]
    best, best_cost = None, np.inf
    small, large = (range(n1), n2) if n1 <= n2 else (range(n2), n1)
    for perm in itertools.permutations(range(large), len(small)):
        pairs = [(i, j) if n1 <= n2 else (j, i) for i, j in zip(small, perm)]
        pairs = [(i, j) for i, j in pairs if np.isfinite(E[i, j])]
        if len(pairs) < 2:
            continue
        pts = np.array([P[i, j] for i, j in pairs])
        if len(pts) >= 3:
            A = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
            residual = pts[:, 2] - A @ np.linalg.lstsq(A, pts[:, 2], rcond=None)[0]
            plane_rms = float(np.sqrt(np.mean(residual ** 2)))
        else:
            plane_rms = 0.0
        if plane_rms > max_plane_rms_m:
            continue
        # More dots is better; then low reprojection error and flatness.
        cost = -10.0 * len(pairs) + sum(E[i, j] for i, j in pairs) + plane_rms / 0.001
        if cost < best_cost:
            best, best_cost = pts, cost
    if best is None:
        problems.append("no consistent, coplanar stereo assignment of the board dots")
        return np.zeros((0, 3))
    return best
