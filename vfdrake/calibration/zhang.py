"""Zhang's closed-form camera calibration from planar targets (thesis section 2.2, step 1).

Implements eqs. (2.1)-(2.4) of the thesis (after Zhang 2000, the thesis's reference [15]):
per view a plane-to-image homography ``H = l K [r1 r2 t]`` (eq. 2.2), two linear constraints on
``B = K^-T K^-1`` per view (``r1' r2 = 0`` and ``r1' r1 = r2' r2``, eqs. 2.3-2.4; the thesis prints the
first one as ``r1' r1 = 0``, a typo), K from the null vector of the stacked ``v_ij`` rows, and the
extrinsics ``X_CT = [r1 r2 r1 x r2 | t]`` per view re-orthogonalized by SVD.

Hand-written because the thesis contributes it (OpenCV's ``calibrateCamera`` has no skew and hides
the closed form); the homography is :func:`vfdrake.geometry.fit_homography`, the package's one
solver (shared with the grasp specification): a normalized DLT (Hartley) with an optional geometric
refinement by :func:`scipy.optimize.least_squares`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import make_K, project_points
from ..geometry import fit_homography, invert_pose, make_pose, orthonormalize
from .observations import DegenerateViewsError, NotEnoughViewsError, ObservationFormatError

__all__ = [
    "estimate_homography", "intrinsics_from_homographies", "extrinsics_from_homography",
    "zhang_calibrate", "ZhangResult", "implausible_intrinsics",
]


def estimate_homography(object_xy, image_uv, refine=True):
    """Plane-to-image homography H with ``lambda [u v 1]' = H [X Y 1]'`` (thesis eq. 2.2).

    :func:`vfdrake.geometry.fit_homography` (the package's one solver, shared with the grasp
    specification): normalized DLT (Hartley normalization of both point sets, SVD null vector),
    optionally refined by minimizing the reprojection error in pixels (Zhang's maximum-likelihood H).

    Parameters
    ----------
    object_xy : array_like, shape (M, 2)
        Target-plane coordinates (X, Y), metres.
    image_uv : array_like, shape (M, 2)
        Pixel coordinates; M >= 4, not all collinear.
    refine : bool
        Refine H by Levenberg-Marquardt on the geometric error.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        H scaled so that ``H[2, 2] = 1`` (or unit Frobenius norm if ``H[2, 2]`` vanishes).

    Raises
    ------
    ObservationFormatError
        Object and image point counts differ.
    DegenerateViewsError
        Fewer than 4 points, non-finite values, or collinear / coincident points.
    """
    object_xy = np.asarray(object_xy, dtype=float).reshape(-1, 2)
    image_uv = np.asarray(image_uv, dtype=float).reshape(-1, 2)
    if object_xy.shape != image_uv.shape:
        raise ObservationFormatError(
            f"homography: {len(object_xy)} object points but {len(image_uv)} image points")
    H = fit_homography(object_xy, image_uv, refine=refine, error=DegenerateViewsError)
    return H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H


def _v(H, i, j):
    """Row v_ij of thesis section 2.2 (0-based column indices i, j of H)."""
    hi, hj = H[:, i], H[:, j]
    return np.array([
        hi[0] * hj[0], hi[0] * hj[1] + hi[1] * hj[0], hi[1] * hj[1],
        hi[2] * hj[0] + hi[0] * hj[2], hi[2] * hj[1] + hi[1] * hj[2], hi[2] * hj[2]])


def intrinsics_from_homographies(homographies, image_size=None, skew=True, principal_point=None):
    """K from n >= 3 homographies (n >= 2 with ``skew=False``) by Zhang's closed form.

    Stacks ``[v12'; (v11 - v22)']`` per view (thesis eqs. 2.3-2.4), takes the right singular
    vector b of the smallest singular value, and recovers K from ``B = K^-T K^-1`` (Zhang 2000,
    Appendix B). Pixel coordinates are pre-scaled by the image size for conditioning.

    Parameters
    ----------
    homographies : sequence of array_like, each (3, 3)
    image_size : (int, int), optional
        (width, height); used only to condition the linear system.
    skew : bool
        If False, add Zhang's constraint gamma = 0 (``B12 = 0``).
    principal_point : (float, float), optional
        Known principal point (implies gamma = 0): pixels are centred on it, so that
        ``B12 = B13 = B23 = 0`` and only alpha, beta remain (a fallback for weak perspective).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    homographies = [np.asarray(H, dtype=float) for H in homographies]
    minimum = 3 if skew else 2
    if len(homographies) < minimum:
        raise NotEnoughViewsError(
            f"Zhang's method needs >= {minimum} views {'with' if skew else 'without'} skew, "
            f"got {len(homographies)}")
    if principal_point is not None:
        skew = False
        minimum = 2
        centre = np.asarray(principal_point, dtype=float)
        scale = 2.0 / float(sum(image_size)) if image_size is not None else 1.0
        N = np.array([[scale, 0.0, -scale * centre[0]], [0.0, scale, -scale * centre[1]], [0.0, 0.0, 1.0]])
    elif image_size is not None:
        w, h = image_size
        scale = 2.0 / float(w + h)
        N = np.array([[scale, 0.0, -scale * w / 2.0], [0.0, scale, -scale * h / 2.0], [0.0, 0.0, 1.0]])
    else:
        N = np.eye(3)
    rows = []
    for H in homographies:
        Hn = N @ H
        Hn = Hn / np.linalg.norm(Hn)
        rows.append(_v(Hn, 0, 1))
        rows.append(_v(Hn, 0, 0) - _v(Hn, 1, 1))
    V = np.array(rows)
    if principal_point is not None:
        columns = [0, 2, 5]  # centred pixels, no skew: B12 = B13 = B23 = 0
    elif skew:
        columns = [0, 1, 2, 3, 4, 5]
    else:
        columns = [0, 2, 3, 4, 5]  # gamma = 0 <=> B12 = 0
    _, singular_values, Vt = np.linalg.svd(V[:, columns])
    if singular_values[-2] < 1e-12 * singular_values[0]:
        raise DegenerateViewsError(
            "Zhang: the views do not determine K (null space of the v_ij rows has dimension > 1; "
            "tilt the board differently between views)")
    b = np.zeros(6)
    b[columns] = Vt[-1]
    B11, B12, B22, B13, B23, B33 = b
    if B11 < 0:
        B11, B12, B22, B13, B23, B33 = -b
    denominator = B11 * B22 - B12 ** 2
    if B11 <= 0 or denominator <= 0:
        raise DegenerateViewsError(
            "Zhang: B = K^-T K^-1 is not positive definite (noise too large or views degenerate, "
            "e.g. boards nearly parallel)")
    v0 = (B12 * B13 - B11 * B23) / denominator
    lam = B33 - (B13 ** 2 + v0 * (B12 * B13 - B11 * B23)) / B11
    if lam / B11 <= 0:
        raise DegenerateViewsError(
            "Zhang: negative focal length squared (views degenerate or noise too large)")
    alpha = np.sqrt(lam / B11)
    beta = np.sqrt(lam * B11 / denominator)
    gamma = -B12 * alpha ** 2 * beta / lam
    u0 = gamma * v0 / beta - B13 * alpha ** 2 / lam
    if not skew:
        gamma = 0.0
    K_normalized = make_K(alpha, beta, u0, v0, gamma)
    K = np.linalg.solve(N, K_normalized)
    return K / K[2, 2]


def extrinsics_from_homography(K, H):
    """Target pose in the camera ``X_CT`` (4, 4) from K and a homography (thesis after eq. 2.4).

    ``r1 = K^-1 h1 / |K^-1 h1|``, ``r2 = K^-1 h2 / |K^-1 h1|``, ``r3 = r1 x r2``,
    ``t = K^-1 h4 / |K^-1 h1|`` (h4 is the third column of the 3x3 H), sign chosen so that the
    target lies in front of the camera (t_z > 0), then R re-orthogonalized by SVD.
    """
    K_inverse = np.linalg.inv(K)
    a1 = K_inverse @ H[:, 0]
    a2 = K_inverse @ H[:, 1]
    a3 = K_inverse @ H[:, 2]
    scale = 1.0 / np.linalg.norm(a1)
    if a3[2] * scale < 0:
        scale = -scale
    r1 = a1 * scale
    r2 = a2 * scale
    t = a3 * scale
    R = orthonormalize(np.column_stack([r1, r2, np.cross(r1, r2)]))
    return make_pose(R, t)


def implausible_intrinsics(K, image_size=None):
    """Why K cannot be a real camera's (str), or None if it is plausible.

    Checks: positive focal lengths, aspect ratio alpha/beta within [0.5, 2], skew below
    0.2 alpha, and (with ``image_size``) the principal point within one image size of the
    image centre.
    """
    alpha, beta, gamma, u0, v0 = float(K[0, 0]), float(K[1, 1]), float(K[0, 1]), float(K[0, 2]), float(K[1, 2])
    if not np.all(np.isfinite(K)) or alpha <= 0 or beta <= 0:
        return f"alpha {alpha:.1f}, beta {beta:.1f} px"
    if not 0.5 <= alpha / beta <= 2.0:
        return f"aspect ratio alpha/beta = {alpha / beta:.2f}"
    if abs(gamma) > 0.2 * alpha:
        return f"skew gamma {gamma:.1f} px for alpha {alpha:.1f} px"
    if image_size is not None:
        w, h = image_size
        if abs(u0 - (w - 1) / 2.0) > w or abs(v0 - (h - 1) / 2.0) > h:
            return f"principal point ({u0:.0f}, {v0:.0f}) px far outside the {w}x{h} image"
    return None


def _focal_length_search(object_points, image_points, valid, views, homographies, image_size):
    """Last-resort K: square pixels, centred principal point, focal length from a 1-D search.

    For each candidate f (geometric grid 0.2-20 image widths) the extrinsics follow from the
    homographies; the f with the smallest reprojection RMS is kept. Used when every closed form
    fails, e.g. small boards under strong noise (weak perspective); the joint optimization then
    frees all parameters again (with robot poses, known metric motion pins the focal length).
    """
    centre = ((image_size[0] - 1) / 2.0, (image_size[1] - 1) / 2.0)
    best_K, best_rms = None, np.inf
    for f in np.geomspace(0.2, 20.0, 120) * image_size[0]:
        K = make_K(f, f, centre[0], centre[1])
        errors = []
        for i in views:
            X_CT = extrinsics_from_homography(K, homographies[i])
            uv = project_points(K, invert_pose(X_CT), object_points[valid[i]])
            errors.append(((uv - image_points[i, valid[i]]) ** 2).sum(axis=1))
        rms = np.sqrt(np.concatenate(errors).mean())
        if rms < best_rms:
            best_K, best_rms = K, rms
    return best_K


@dataclass
class ZhangResult:
    """Result of :func:`zhang_calibrate` for one camera.

    Attributes
    ----------
    K : numpy.ndarray, shape (3, 3)
    X_CT : numpy.ndarray, shape (N, 4, 4)
        Target pose in the camera per view; NaN for views not used.
    homographies : numpy.ndarray, shape (N, 3, 3)
        NaN for views not used.
    views : numpy.ndarray of int
        Indices of the views used.
    rms_px : float
        Reprojection RMS of the closed-form estimate (pixels, no distortion).
    model : str
        Closed form that succeeded: "skew", "zero skew", "principal point at the image centre"
        or "focal-length search".
    """

    K: np.ndarray
    X_CT: np.ndarray
    homographies: np.ndarray
    views: np.ndarray
    rms_px: float
    model: str = "skew"


def zhang_calibrate(object_points, image_points, image_size=None, skew=True, refine_homographies=True,
                    min_corners=6, camera_name="camera", fallback=True):
    """Closed-form intrinsics and per-view extrinsics of one camera (thesis 2.2, step 1).

    Parameters
    ----------
    object_points : array_like, shape (M, 3)
        Target corners, metres, z = 0.
    image_points : array_like, shape (N, M, 2)
        Pixels; NaN where missing. Views with fewer than ``min_corners`` corners are ignored.
    image_size : (int, int), optional
    skew : bool
        Estimate the skew gamma (thesis) or force gamma = 0.
    refine_homographies : bool
        Refine each homography on the geometric error (recommended).
    camera_name : str
        Used in error messages.
    fallback : bool
        If the closed form fails (B not positive definite, or an implausible K: noise, weak
        perspective of a small board; see :func:`implausible_intrinsics`), solve it again with gamma = 0, then with the principal point at the image centre
        (``image_size`` needed), and last by a 1-D focal-length search; the model used is
        reported in ``ZhangResult.model``.

    Returns
    -------
    ZhangResult
    """
    object_points = np.asarray(object_points, dtype=float)
    image_points = np.asarray(image_points, dtype=float)
    if image_points.ndim != 3 or image_points.shape[1:] != (len(object_points), 2):
        raise ObservationFormatError(
            f"{camera_name}: image_points must be (N, {len(object_points)}, 2), got {image_points.shape}")
    n_views = image_points.shape[0]
    valid = ~np.isnan(image_points).any(axis=2)
    views = np.flatnonzero(valid.sum(axis=1) >= max(min_corners, 4))
    minimum = 3 if skew else 2
    if len(views) < minimum:
        raise NotEnoughViewsError(
            f"{camera_name}: {len(views)} usable views (>= {min_corners} corners each); "
            f"Zhang's method needs at least {minimum}")
    homographies = np.full((n_views, 3, 3), np.nan)
    for i in views:
        homographies[i] = estimate_homography(
            object_points[valid[i], :2], image_points[i, valid[i]], refine=refine_homographies)
    K, first_error, model = None, None, "skew" if skew else "zero skew"
    attempts = [dict(skew=skew)]
    if skew:
        attempts.append(dict(skew=False))
    if image_size is not None:
        attempts.append(dict(skew=False, principal_point=((image_size[0] - 1) / 2.0, (image_size[1] - 1) / 2.0)))
    for attempt in attempts if fallback else attempts[:1]:
        try:
            candidate = intrinsics_from_homographies(homographies[views], image_size=image_size, **attempt)
            problem = implausible_intrinsics(candidate, image_size) if fallback else None
            if problem:
                raise DegenerateViewsError(f"Zhang: implausible closed-form K ({problem})")
            K = candidate
            model = ("principal point at the image centre" if "principal_point" in attempt
                     else "skew" if attempt["skew"] else "zero skew")
            break
        except DegenerateViewsError as error:
            first_error = first_error or error
    if K is None and fallback and image_size is not None:
        K = _focal_length_search(object_points, image_points, valid, views, homographies, image_size)
        model = "focal-length search"
    if K is None:
        raise DegenerateViewsError(f"{camera_name}: {first_error}")
    X_CT = np.full((n_views, 4, 4), np.nan)
    squared_errors = []
    for i in views:
        X_CT[i] = extrinsics_from_homography(K, homographies[i])
        uv = project_points(K, invert_pose(X_CT[i]), object_points[valid[i]])
        squared_errors.append(((uv - image_points[i, valid[i]]) ** 2).sum(axis=1))
    rms = float(np.sqrt(np.concatenate(squared_errors).mean()))
    return ZhangResult(K=K, X_CT=X_CT, homographies=homographies, views=views, rms_px=rms, model=model)
