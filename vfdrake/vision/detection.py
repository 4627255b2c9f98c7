"""Full-frame dot detection and model-point matching, to initialise the windowed tracker.

Window-based tracking (thesis section 2.3, "Tracking image features") needs a first position
for every feature. This module finds candidate dots in a whole frame and decides which dot is
which model point:

* :func:`detect_blobs` - threshold (``I < I_t``) + ``cv2.connectedComponentsWithStats``, then
  shape filtering by area, elongation and ellipse fill computed from the blob's second moments,
  and a darkness-weighted sub-pixel centroid (as :mod:`vfdrake.vision.dots`).
* :func:`match_to_predictions` - given predicted image points from a coarse pose guess: a
  robust common image offset (the dominant error of a coarse guess) by consensus over all
  prediction/blob pairs, then a one-to-one assignment (``scipy.optimize.linear_sum_assignment``)
  with a distance gate and an ambiguity test. A dot hidden behind the arm is reported missing;
  a blob is never assigned when another candidate is about as close.
* :func:`order_planar_pattern` - without predictions, for a known planar pattern: every
  ordered choice of blobs is scored by its DLT homography (eq. 2.33): cheirality (all model
  points in front of the camera), optional orientation (sign of det H, see
  :func:`vfdrake.vision.grasp_spec.planar_orientation`), homography reprojection error (for
  N > 4) and the residual of the best affine map (for N = 4 every ordering has an exact
  homography, so closeness to weak perspective decides). Symmetric patterns (a square) are
  reported ambiguous instead of guessed.

None of these raise on bad image data: an unusable image gives no blobs.
"""
from __future__ import annotations

import itertools
from typing import NamedTuple

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from ..camera import has_distortion, undistort_pixels
from ..geometry import fit_homography_batch
from .dots import DEFAULT_THRESHOLD

__all__ = [
    "Blobs", "detect_blobs", "blobs_in", "undistorted_blobs", "Match", "match_to_predictions", "PatternOrder",
    "order_planar_pattern", "MATCH_OK", "MATCH_NO_PREDICTION", "MATCH_NO_BLOB_IN_GATE", "MATCH_AMBIGUOUS",
]

MATCH_OK = "matched"
MATCH_NO_PREDICTION = "prediction is NaN or infinite"
MATCH_NO_BLOB_IN_GATE = "no blob within the gate (hidden or outside the image)"
MATCH_AMBIGUOUS = "ambiguous: another blob is about as close to the prediction"


class Blobs(NamedTuple):
    """Dark blobs accepted by :func:`detect_blobs` (M blobs).

    Attributes
    ----------
    uv : numpy.ndarray, shape (M, 2)
        Darkness-weighted centroids, pixels.
    area : numpy.ndarray of int, shape (M,)
        Pixel counts.
    bbox : numpy.ndarray of int, shape (M, 4)
        (left, top, width, height) in pixels.
    elongation : numpy.ndarray, shape (M,)
        sqrt of the ratio of the second-moment eigenvalues (1 for a disk).
    ellipse_fill : numpy.ndarray, shape (M,)
        Area over the area of the moment-equivalent ellipse (about 1 for a filled ellipse).
    """

    uv: np.ndarray
    area: np.ndarray
    bbox: np.ndarray
    elongation: np.ndarray
    ellipse_fill: np.ndarray


def _empty_blobs():
    return Blobs(np.zeros((0, 2)), np.zeros(0, dtype=int), np.zeros((0, 4), dtype=int),
                 np.zeros(0), np.zeros(0))


def detect_blobs(gray, threshold=DEFAULT_THRESHOLD, min_area=9, max_area=1000, max_elongation=3.0,
                 fill_range=(0.7, 1.3), connectivity=4):
    """Find dark, roughly elliptical blobs in a full frame.

    Parameters
    ----------
    gray : numpy.ndarray, shape (H, W)
        Grayscale image (uint8 or any real dtype), gray levels.
    threshold : float
        Dark threshold I_t (a pixel is dark when I < I_t).
    min_area, max_area : int
        Accepted blob sizes in pixels (a dot of radius 3 px has ~28 px, 18 px ~1000 px). The area
        bound is what rejects large dark rectangles: their moment ellipse fill is ~0.95.
    max_elongation : float
        Largest accepted axis ratio of the moment ellipse (a circle seen at 70 deg gives ~2.9).
    fill_range : (float, float)
        Accepted ratio of the pixel count to the moment-equivalent ellipse area
        ``4 pi sqrt(l1 l2)`` (eigenvalues l1, l2 of the pixel covariance + 1/12 px^2 per axis).
    connectivity : {4, 8}

    Returns
    -------
    Blobs
        Empty when the image is unusable (not a non-empty 2-D numeric array).
    """
    if (not isinstance(gray, np.ndarray) or gray.ndim != 2 or gray.size == 0
            or gray.dtype.kind not in "uif"):
        return _empty_blobs()
    dark = gray < threshold
    count, labels, stats, _ = cv2.connectedComponentsWithStats(dark.view(np.uint8),
                                                               connectivity=connectivity)
    if count <= 1:
        return _empty_blobs()
    flat = labels.ravel()
    height, width = gray.shape
    v_grid, u_grid = np.indices((height, width), dtype=float)
    u_flat, v_flat = u_grid.ravel(), v_grid.ravel()
    weights = np.where(dark, threshold - gray.astype(float), 0.0).ravel()

    def per_label(values):
        return np.bincount(flat, weights=values, minlength=count)

    area = stats[:, cv2.CC_STAT_AREA].astype(float)
    su, sv = per_label(u_flat), per_label(v_flat)
    suu, svv, suv = per_label(u_flat * u_flat), per_label(v_flat * v_flat), per_label(u_flat * v_flat)
    sw, swu, swv = per_label(weights), per_label(weights * u_flat), per_label(weights * v_flat)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu, mv = su / area, sv / area
        cuu = suu / area - mu ** 2 + 1.0 / 12.0
        cvv = svv / area - mv ** 2 + 1.0 / 12.0
        cuv = suv / area - mu * mv
        half_trace = 0.5 * (cuu + cvv)
        root = np.sqrt(np.maximum(0.25 * (cuu - cvv) ** 2 + cuv ** 2, 0.0))
        l1, l2 = half_trace + root, np.maximum(half_trace - root, 1e-12)
        elongation = np.sqrt(l1 / l2)
        fill = area / (4.0 * np.pi * np.sqrt(l1 * l2))
        uv = np.column_stack([swu / sw, swv / sw])
    keep = ((area >= min_area) & (area <= max_area) & (elongation <= max_elongation)
            & (fill >= fill_range[0]) & (fill <= fill_range[1]) & (sw > 0))
    keep[0] = False  # background label
    return Blobs(uv[keep], stats[keep, cv2.CC_STAT_AREA].astype(int),
                 stats[keep][:, [cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                 cv2.CC_STAT_HEIGHT]].astype(int),
                 elongation[keep], fill[keep])


def blobs_in(frame, threshold=DEFAULT_THRESHOLD):
    """The dark blobs of a frame: :func:`detect_blobs` of an image (H, W), or ``frame`` itself when it
    is already a :class:`Blobs` (a projected camera's dots,
    :func:`vfdrake.vision.projected_features.blobs_from_points`)."""
    if isinstance(frame, Blobs):
        return frame
    return detect_blobs(frame, threshold=threshold)


def undistorted_blobs(blobs, K, dist):
    """``blobs`` with the centroids undistorted to ideal-pinhole pixels.

    Parameters
    ----------
    blobs : Blobs
        Of a raw (distorted) image.
    K : array_like, shape (3, 3)
    dist : sequence of float or None
        [k1, k2, p1, p2, k3] or a prefix (:func:`vfdrake.camera.undistort_pixels`); None, empty or
        zeros: ``blobs`` unchanged.

    Returns
    -------
    Blobs
        ``uv`` in ideal pixels; ``area``, ``bbox`` and the shape measures stay those of the raw image.
    """
    if not has_distortion(dist) or not len(blobs.uv):
        return blobs
    return blobs._replace(uv=undistort_pixels(K, dist, blobs.uv))


class Match(NamedTuple):
    """Assignment of blobs to N predicted model points.

    Attributes
    ----------
    blob_index : numpy.ndarray of int, shape (N,)
        Index into the blob list, -1 where missing.
    uv : numpy.ndarray, shape (N, 2)
        Matched blob positions, pixels; NaN where missing.
    residual_px : numpy.ndarray, shape (N,)
        Distance from the offset-corrected prediction to the matched blob (NaN where missing).
    offset_px : numpy.ndarray, shape (2,)
        Estimated common image offset (blob minus prediction), pixels.
    reasons : list of str
        ``MATCH_*`` per model point.
    """

    blob_index: np.ndarray
    uv: np.ndarray
    residual_px: np.ndarray
    offset_px: np.ndarray
    reasons: list


def _assign(distance, gate_px):
    """Gated one-to-one assignment: returns blob index per row (-1 if none within the gate)."""
    rows, cols = distance.shape
    index = np.full(rows, -1)
    if rows == 0 or cols == 0:
        return index
    big = 1e6
    cost = np.where(distance <= gate_px, distance, big)
    r, c = linear_sum_assignment(cost)
    ok = cost[r, c] < big
    index[r[ok]] = c[ok]
    return index


def match_to_predictions(blob_uv, predicted_uv, gate_px=5.0, search_radius_px=40.0,
                         estimate_offset=True, ambiguity_ratio=2.0):
    """Decide which blob is which model point, given predicted image points.

    Parameters
    ----------
    blob_uv : array_like, shape (M, 2)
        Candidate dot positions (e.g. ``detect_blobs(...).uv``), pixels.
    predicted_uv : array_like, shape (N, 2)
        Predicted image points of the N model points from a coarse pose guess (pixels, NaN for
        points known to be invisible).
    gate_px : float
        Largest accepted distance (px) between a blob and its offset-corrected prediction.
    search_radius_px : float
        Largest common offset (px) of the predictions that is searched for (coarse-guess error).
    estimate_offset : bool
        Estimate the common offset (consensus over every prediction/blob pair: the offset that
        brings most predictions within the gate, then refined as the mean over its matches).
        If False, predictions are used as given.
    ambiguity_ratio : float
        A match is rejected (``MATCH_AMBIGUOUS``) when a blob not matched to another point lies
        closer than ``ambiguity_ratio`` times the match distance (plus 0.5 px) to the prediction.

    Returns
    -------
    Match
    """
    blobs = np.asarray(blob_uv, dtype=float).reshape(-1, 2)
    predictions = np.asarray(predicted_uv, dtype=float).reshape(-1, 2)
    count = predictions.shape[0]
    finite = np.isfinite(predictions).all(axis=1)
    blobs = np.where(np.isfinite(blobs).all(axis=1, keepdims=True), blobs, np.inf)
    offset = np.zeros(2)
    if estimate_offset and finite.any() and blobs.shape[0] > 0:
        p = predictions[finite]
        candidates = (blobs[None, :, :] - p[:, None, :]).reshape(-1, 2)
        candidates = candidates[np.linalg.norm(candidates, axis=1) <= search_radius_px]
        candidates = np.vstack([np.zeros((1, 2)), candidates])
        # For each candidate offset: predictions with a blob inside the gate, and their distances.
        shifted = p[None, :, None, :] + candidates[:, None, None, :]          # (O, N, 1, 2)
        nearest = np.linalg.norm(shifted - blobs[None, None, :, :], axis=-1).min(axis=2)
        inside = nearest <= gate_px
        score = inside.sum(axis=1) - 1e-3 * np.where(inside, nearest, gate_px).sum(axis=1) / gate_px
        offset = candidates[int(np.argmax(score))]
        index = _assign(np.linalg.norm(p[:, None, :] + offset - blobs[None], axis=-1), gate_px)
        if (index >= 0).any():
            offset = (blobs[index[index >= 0]] - p[index >= 0]).mean(axis=0)
    shifted = predictions + offset
    distance = np.linalg.norm(shifted[:, None, :] - blobs[None, :, :], axis=-1)
    distance[~finite] = np.inf
    index = _assign(distance, gate_px)
    reasons = []
    residual = np.full(count, np.nan)
    taken = set(index[index >= 0].tolist())
    for i in range(count):
        if not finite[i]:
            reasons.append(MATCH_NO_PREDICTION)
            continue
        j = index[i]
        if j < 0:
            reasons.append(MATCH_NO_BLOB_IN_GATE)
            continue
        others = [k for k in range(blobs.shape[0]) if k != j and k not in taken]
        if others and distance[i, others].min() < ambiguity_ratio * distance[i, j] + 0.5:
            reasons.append(MATCH_AMBIGUOUS)
            index[i] = -1
            continue
        residual[i] = distance[i, j]
        reasons.append(MATCH_OK)
    uv = np.full((count, 2), np.nan)
    uv[index >= 0] = blobs[index[index >= 0]]
    return Match(index, uv, residual, offset, reasons)


class PatternOrder(NamedTuple):
    """Result of :func:`order_planar_pattern` for N model points.

    Attributes
    ----------
    valid : bool
        True when one ordering is clearly best.
    blob_index : numpy.ndarray of int, shape (N,)
        Blob index per model point (-1 everywhere when not valid).
    homography : numpy.ndarray, shape (3, 3)
        DLT homography of the best ordering (NaN when no ordering is feasible).
    rms_px : float
        Homography reprojection RMS of the best ordering (0 for N = 4).
    affine_rms_px : float
        RMS residual of the best affine model-to-image map for the best ordering.
    reason : str
    candidates : numpy.ndarray of int, shape (K, N)
        Orderings that tie with the best (for disambiguation with a prediction).
    """

    valid: bool
    blob_index: np.ndarray
    homography: np.ndarray
    rms_px: float
    affine_rms_px: float
    reason: str
    candidates: np.ndarray


def order_planar_pattern(blob_uv, model_xy, orientation=None, max_rms_px=1.0, max_candidates=20000,
                         ambiguity_margin_px=0.5, ambiguity_ratio=2.0):
    """Which blob is which point of a known planar pattern, without predictions.

    Every ordered choice of N of the M blobs is scored (vectorised). An ordering is feasible
    when the DLT homography (eq. 2.33) is non-degenerate, puts every model point in front of the
    camera (homogeneous scale w of one sign), has ``sign(det H) == orientation`` (if given) and
    reprojects within ``max_rms_px``. Feasible orderings are ranked by ``rms_px + affine_rms_px``;
    the best must beat the runner-up by ``ambiguity_margin_px`` and by the factor
    ``ambiguity_ratio``, else the result is reported ambiguous.

    Parameters
    ----------
    blob_uv : array_like, shape (M, 2)
        Candidate dots, pixels (M >= N).
    model_xy : array_like, shape (N, 2)
        Pattern points in the object plane (N >= 4), metres.
    orientation : {+1, -1, None}
        Expected sign of det H (see :func:`vfdrake.vision.grasp_spec.planar_orientation`);
        None accepts mirror images too.
    max_rms_px : float
        Homography reprojection tolerance (only restrictive for N > 4).
    max_candidates : int
        Refuse (invalid, with reason) when M! / (M - N)! exceeds this.
    ambiguity_margin_px, ambiguity_ratio : float
        See above.

    Returns
    -------
    PatternOrder
    """
    blobs = np.asarray(blob_uv, dtype=float).reshape(-1, 2)
    model_xy = np.asarray(model_xy, dtype=float)
    n_model, n_blobs = model_xy.shape[0], blobs.shape[0]
    nan_h = np.full((3, 3), np.nan)
    missing = np.full(n_model, -1)

    def fail(reason, candidates=None):
        return PatternOrder(False, missing, nan_h, float("nan"), float("nan"), reason,
                            np.zeros((0, n_model), dtype=int) if candidates is None else candidates)

    if n_model < 4:
        return fail(f"need at least 4 model points, got {n_model}")
    blobs = blobs[np.isfinite(blobs).all(axis=1)]
    n_blobs = blobs.shape[0]
    if n_blobs < n_model:
        return fail(f"only {n_blobs} finite blobs for {n_model} model points")
    n_orders = 1
    for k in range(n_model):
        n_orders *= n_blobs - k
    if n_orders > max_candidates:
        return fail(f"{n_orders} candidate orderings exceed max_candidates={max_candidates}; "
                    "filter the blobs first")
    orders = np.array(list(itertools.permutations(range(n_blobs), n_model)), dtype=int)
    image = blobs[orders]                                           # (P, N, 2)
    H, degenerate = fit_homography_batch(model_xy, image)
    X = np.column_stack([model_xy, np.ones(n_model)])               # (N, 3)
    q = X @ np.swapaxes(H, 1, 2)                                     # (P, N, 3)
    w = q[..., 2]
    in_front = (w > 0).all(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        reprojected = q[..., :2] / w[..., None]
        rms = np.sqrt(np.mean(np.sum((reprojected - image) ** 2, axis=-1), axis=1))
    affine_fit = X @ np.linalg.pinv(X)                               # projector onto affine maps
    affine_rms = np.sqrt(np.mean(np.sum((affine_fit @ image - image) ** 2, axis=-1), axis=1))
    feasible = ~degenerate & in_front & np.isfinite(rms) & (rms <= max_rms_px)
    if orientation is not None:
        feasible &= np.sign(np.linalg.det(H)) == np.sign(orientation)
    if not feasible.any():
        return fail("no ordering of the blobs fits the pattern (cheirality, orientation, rms)")
    score = np.where(feasible, rms + affine_rms, np.inf)
    ranking = np.argsort(score)
    best = ranking[0]
    ties = ranking[score[ranking] <= max(ambiguity_ratio * score[best], score[best] + ambiguity_margin_px)]
    if len(ties) > 1:
        return fail(f"ambiguous: {len(ties)} orderings fit about equally well (symmetric pattern?)",
                    orders[ties])
    return PatternOrder(True, orders[best], H[best], float(rms[best]), float(affine_rms[best]),
                        "ok", orders[ties])
