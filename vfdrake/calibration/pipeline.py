"""The three-step calibration of the thesis (section 2.2) and its evaluation (section 3.1).

1. Zhang's closed form per camera (:mod:`.zhang`), 2. hand-target calibration per camera by
Tsai-Lenz (:mod:`.hand_target`), 3. the joint nonlinear least squares of eq. (2.8)
(:mod:`.bundle`). :func:`calibrate` keeps the "before" (steps 1-2) and "after" (step 3)
estimates; :func:`compare_with_truth` gives the error metrics of issue 3; :func:`make_synthetic_dataset`
creates observations that mirror the thesis geometry (eqs. 3.1-3.2: exact reprojection of a
known rig plus white pixel noise sigma) for tests and Monte Carlo runs.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..camera import K_parameters, make_K, project_points
from ..geometry import (invert_pose, make_pose, pose_error, rotation_from_rotvec, transform_points)
from .bundle import BundleResult, UndeterminedParametersWarning, bundle_adjust, metric_names
from .hand_target import average_poses, hand_target_calibration
from .observations import (SETUPS, CalibrationError, CalibrationEstimate, CalibrationObservations,
                           NotEnoughViewsError, setup_frame_names)
from .zhang import implausible_intrinsics, zhang_calibrate

__all__ = [
    "CalibrationResult", "initial_estimate", "calibrate", "compare_with_truth", "estimate_errors", "truth_estimate",
    "chessboard_object_points",
    "SyntheticRig", "thesis_like_rig", "synthetic_target_poses", "synthetic_observations",
    "make_synthetic_dataset",
]


def chessboard_object_points(pattern, square):
    """Inner corners of a chessboard, row-major, in the target frame (M, 3), metres, z = 0.

    Corner ``j = r * cols + c`` is at ``(c * square, r * square, 0)``, the order of
    ``cv2.findChessboardCorners`` for ``patternSize = (cols, rows)``.
    """
    cols, rows = (int(n) for n in pattern)
    if cols < 2 or rows < 2:
        raise CalibrationError(f"pattern: need at least 2x2 inner corners, got {cols}x{rows}")
    if not square > 0:
        raise CalibrationError(f"square: must be positive (metres), got {square}")
    c, r = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.column_stack([c.ravel() * square, r.ravel() * square, np.zeros(cols * rows)]).astype(float)


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    Attributes
    ----------
    setup : str
    initial : CalibrationEstimate
        After steps 1-2 (Zhang + hand-target): the thesis's "before" (dashed lines).
    final : CalibrationEstimate
        After step 3 (joint least squares): the thesis's "after" (solid lines).
    bundle : BundleResult
        Standard deviations, covariance, residuals of step 3.
    zhang : list of ZhangResult
        Step 1 per camera.
    rms_px, initial_rms_px : float
        Reprojection RMS per corner after and before step 3.
    wall_seconds : float
        Whole pipeline; ``step_seconds`` has the parts.
    """

    setup: str
    camera_names: list
    image_size: tuple
    initial: CalibrationEstimate
    final: CalibrationEstimate
    bundle: BundleResult
    zhang: list
    rms_px: float
    initial_rms_px: float
    wall_seconds: float
    step_seconds: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)

    @property
    def std(self):
        """Standard deviations of the final parameters by name (pixels, rad, m)."""
        return self.bundle.std

    @property
    def K(self):
        return self.final.K

    @property
    def X_BC1(self):
        return self.final.X_BC1

    @property
    def X_C1C2(self):
        return self.final.X_C1C2

    @property
    def X_GT(self):
        return self.final.X_GT

    def predicted_mean_abs_errors(self):
        """Mean absolute error of each metric implied by the fitted covariance (see bundle)."""
        from .bundle import predicted_mean_abs_errors
        return predicted_mean_abs_errors(self.bundle.problem, self.bundle.covariance, self.bundle.x,
                                         samples=50000)


def _stereo_pose_from_views(X_C1T, X_CkT, name):
    views = [i for i in range(len(X_C1T)) if np.all(np.isfinite(X_C1T[i])) and np.all(np.isfinite(X_CkT[i]))]
    if not views:
        return None
    return average_poses([X_C1T[i] @ invert_pose(X_CkT[i]) for i in views])


def _refine_single_camera(observations, k, zhang_result, skew):
    """Zhang's optional ML step (thesis, end of step 1): K and per-view poses of one camera."""
    single = observations.cameras([k])
    single = CalibrationObservations(object_points=single.object_points, image_points=single.image_points,
                                     image_size=single.image_size, setup="camera-only",
                                     view_names=single.view_names, camera_names=single.camera_names)
    start = CalibrationEstimate(setup="camera-only", K=[zhang_result.K], dist=[np.zeros(5)],
                                X_C1C=np.eye(4)[None], X_C1T=zhang_result.X_CT)
    try:
        refined = bundle_adjust(single, start, skew=skew, warn_undetermined=False).estimate
    except CalibrationError:
        return zhang_result
    if implausible_intrinsics(refined.K[0], observations.image_size) is None:
        zhang_result.K = refined.K[0]
        zhang_result.X_CT = refined.X_C1T
    return zhang_result


def initial_estimate(observations: CalibrationObservations, skew=True, refine_per_camera=False):
    """Steps 1-2 of the thesis: Zhang per camera, then hand-target (robot setups).

    With ``refine_per_camera`` each camera's K and extrinsics are first refined by maximum
    likelihood (the optional step the thesis describes after the closed form and skips).

    Returns
    -------
    (CalibrationEstimate, list of ZhangResult)
        ``X_C1Ck`` comes from the views both cameras see (mean of ``X_C1T_i X_TCk_i``) and
        otherwise from the two hand-target results; ``X_ST`` is the mean of the per-camera
        hand-target estimates, ``X_RC1`` camera 1's.
    """
    zhang = []
    for k in range(observations.num_cameras):
        zhang.append(zhang_calibrate(observations.object_points, observations.image_points[k],
                                     image_size=observations.image_size, skew=skew,
                                     camera_name=observations.camera_names[k]))
        if refine_per_camera:
            _refine_single_camera(observations, k, zhang[-1], skew)
    K = [z.K for z in zhang]
    dist = [np.zeros(5) for _ in zhang]
    setup = observations.setup
    n_views = observations.num_views
    if setup == "camera-only":
        X_C1C = [np.eye(4)]
        for k in range(1, observations.num_cameras):
            X = _stereo_pose_from_views(zhang[0].X_CT, zhang[k].X_CT, observations.camera_names[k])
            if X is None:
                raise NotEnoughViewsError(
                    f"{observations.camera_names[k]}: camera-only stereo calibration needs views that "
                    f"both {observations.camera_names[0]} and {observations.camera_names[k]} see")
            X_C1C.append(X)
        X_C1T = np.full((n_views, 4, 4), np.nan)
        for i in range(n_views):
            for k in range(observations.num_cameras):
                if np.all(np.isfinite(zhang[k].X_CT[i])):
                    X_C1T[i] = X_C1C[k] @ zhang[k].X_CT[i]
                    break
        estimate = CalibrationEstimate(setup=setup, K=K, dist=dist, X_C1C=np.array(X_C1C), X_C1T=X_C1T)
        return estimate, zhang
    X_A = observations.X_robot()
    per_camera = [hand_target_calibration(z.X_CT, X_A, name=f"X_BG ({setup}, {observations.camera_names[k]})")
                  for k, z in enumerate(zhang)]
    X_ST = average_poses([X_st for X_st, _ in per_camera])
    X_RC1 = per_camera[0][1]
    X_C1C = [np.eye(4)]
    for k in range(1, observations.num_cameras):
        X = _stereo_pose_from_views(zhang[0].X_CT, zhang[k].X_CT, observations.camera_names[k])
        X_C1C.append(X if X is not None else invert_pose(X_RC1) @ per_camera[k][1])
    X_C1T = np.einsum("ij,njk,kl->nil", invert_pose(X_RC1), X_A, X_ST)
    estimate = CalibrationEstimate(setup=setup, K=K, dist=dist, X_C1C=np.array(X_C1C), X_RC1=X_RC1,
                                   X_ST=X_ST, X_C1T=X_C1T)
    return estimate, zhang


def _robot_aided_initial(observations, zhang, skew):
    """Steps 1-2 with each camera's focal length chosen by the robot motion (weak perspective).

    When a small board's views cannot fix the focal length (Zhang's closed form and the
    per-camera refinement disagree with the data), the known robot motion can: for each candidate
    ``f`` (square pixels, principal point at the image centre) the extrinsics follow from the
    homographies, the hand-target step from them, and the candidate whose chain
    ``X_CR A_i X_ST`` reprojects best is kept.
    """
    from .zhang import extrinsics_from_homography

    w, h = observations.image_size
    centre = ((w - 1) / 2.0, (h - 1) / 2.0)
    X_A = observations.X_robot()
    valid = observations.valid_mask()
    def chain_rms(k, z, f):
        K = make_K(f, f, centre[0], centre[1])
        X_CT = np.full_like(z.X_CT, np.nan)
        for i in z.views:
            X_CT[i] = extrinsics_from_homography(K, z.homographies[i])
        try:
            X_ST, X_RC = hand_target_calibration(X_CT, X_A)
        except CalibrationError:
            return np.inf, None
        squared = []
        for i in z.views:
            p_R = transform_points(X_A[i] @ X_ST, observations.object_points[valid[k, i]])
            uv = project_points(K, X_RC, p_R)
            squared.append(((uv - observations.image_points[k, i, valid[k, i]]) ** 2).sum(axis=1))
        return float(np.sqrt(np.nanmean(np.concatenate(squared)))), (K, X_CT)

    for k, z in enumerate(zhang):
        coarse = np.geomspace(0.3, 10.0, 24) * w  # 16 % steps, then 12 steps between neighbours
        scores = [chain_rms(k, z, f)[0] for f in coarse]
        n = int(np.argmin(scores))
        fine = np.geomspace(coarse[max(n - 1, 0)], coarse[min(n + 1, len(coarse) - 1)], 12)
        best, best_rms = None, np.inf
        for f in fine:
            rms, candidate = chain_rms(k, z, f)
            if rms < best_rms:
                best, best_rms = candidate, rms
        if best is not None:
            z.K, z.X_CT = best
            z.model = "robot-aided focal-length search"
    K = [z.K for z in zhang]
    per_camera = [hand_target_calibration(z.X_CT, X_A) for z in zhang]
    X_ST = average_poses([X_st for X_st, _ in per_camera])
    X_RC1 = per_camera[0][1]
    X_C1C = [np.eye(4)] + [invert_pose(X_RC1) @ per_camera[k][1] for k in range(1, len(zhang))]
    X_C1T = np.einsum("ij,njk,kl->nil", invert_pose(X_RC1), X_A, X_ST)
    estimate = CalibrationEstimate(setup=observations.setup, K=K, dist=[np.zeros(5) for _ in K],
                                   X_C1C=np.array(X_C1C), X_RC1=X_RC1, X_ST=X_ST, X_C1T=X_C1T)
    return estimate, zhang


def _checked_bundle(observations, initial, closed_form_rms, skew, distortion, loss, f_scale_px):
    """Run step 3 and judge convergence: (BundleResult or None, failure message or None).

    A converged joint optimization reprojects at least about as well as the per-camera closed
    form (it has fewer parameters than free per-view poses but is maximum likelihood); an RMS
    above ``1.5 x`` the closed form's (+ 0.05 px) or a non-finite one means it diverged.
    """
    try:
        bundle = bundle_adjust(observations, initial, skew=skew, distortion=distortion, loss=loss,
                               f_scale_px=f_scale_px, warn_undetermined=False)  # calibrate warns once
    except CalibrationError as error:
        return None, str(error)
    limit = 1.5 * closed_form_rms + 0.05
    if not np.isfinite(bundle.rms_px) or bundle.rms_px > limit:
        return bundle, (f"reprojection RMS {bundle.rms_px:.3g} px after the joint optimization, "
                        f"closed form {closed_form_rms:.3g} px")
    return bundle, None


def reject_gross_corners(observations, bundle, floor_px=3.0, factor=6.0):
    """Observations with the gross outliers of a joint optimization removed (set to NaN).

    A corner whose reprojection error exceeds ``max(floor_px, factor * sigma)``, sigma the
    residuals' robust standard deviation (1.4826 MAD of the per-coordinate residuals), is a
    detection error, not noise (a misplaced corner of a lens-distorted chessboard image came out
    8.6 px off at 0.2 px noise). Returns (observations, number of corners removed).
    """
    residuals = np.asarray(bundle.residuals_px, float).reshape(-1, 2)
    sigma = 1.4826 * float(np.median(np.abs(residuals - np.median(residuals, axis=0))))
    limit = max(float(floor_px), float(factor) * sigma)
    gross = np.linalg.norm(residuals, axis=1) > limit
    if not gross.any():
        return observations, 0
    problem = bundle.problem
    image_points = np.array(observations.image_points, dtype=float, copy=True)
    image_points[problem.k_index[gross], problem.i_index[gross], problem.j_index[gross]] = np.nan
    cleaned = CalibrationObservations(
        object_points=observations.object_points, image_points=image_points, image_size=observations.image_size,
        X_BG=observations.X_BG, setup=observations.setup, view_names=observations.view_names,
        camera_names=observations.camera_names)
    return cleaned, int(gross.sum())


def calibrate(observations: CalibrationObservations, setup=None, distortion="none", skew=True,
              loss="linear", f_scale_px=1.0, cameras=None, reject_outliers=True):
    """Run the thesis's three calibration steps (section 2.2) on corner observations.

    Parameters
    ----------
    observations : CalibrationObservations
    setup : str, optional
        Override ``observations.setup`` ("eye-to-hand", "eye-in-hand", "camera-only"); mono is
        any setup with one camera (see ``cameras``).
    distortion : {"none", "k1", "radial", "opencv5"}
        Lens model of step 3 (steps 1-2 assume none): :class:`~vfdrake.calibration.bundle.BundleProblem`;
        the final ``dist`` of each camera is OpenCV's 5-vector [k1, k2, p1, p2, k3].
    skew : bool
        Estimate the skew gamma (thesis) or force gamma = 0 (OpenCV's model).
    loss : str
        Loss of step 3 (see :func:`vfdrake.calibration.bundle.bundle_adjust`).
    cameras : sequence of int, optional
        Use only these cameras (e.g. ``[0]`` for a mono calibration of camera 1).
    reject_outliers : bool
        After step 3, remove gross outliers (:func:`reject_gross_corners`) and run step 3 again
        from its result (``options["rejected_corners"]`` counts them).

    Returns
    -------
    CalibrationResult
    """
    start = time.perf_counter()
    if cameras is not None:
        observations = observations.cameras(cameras)
    if setup is not None and setup != observations.setup:
        if setup not in SETUPS:
            raise CalibrationError(f"setup: unknown setup {setup!r}; expected one of {SETUPS}")
        observations = CalibrationObservations(
            object_points=observations.object_points, image_points=observations.image_points,
            image_size=observations.image_size, X_BG=observations.X_BG, setup=setup,
            view_names=observations.view_names, camera_names=observations.camera_names)
    t0 = time.perf_counter()
    initial, zhang = initial_estimate(observations, skew=skew)
    t1 = time.perf_counter()
    refined_start = False
    closed_form_rms = max(z.rms_px for z in zhang)
    bundle, failure = _checked_bundle(observations, initial, closed_form_rms, skew, distortion, loss, f_scale_px)
    if failure is not None:
        # A poor closed form (noise, weak perspective) can lead the joint optimization astray
        # (divergence, the mirrored solution); start again from per-camera maximum-likelihood
        # estimates (K and extrinsics of each camera refined before the hand-target step).
        refined_start = True
        initial, zhang = initial_estimate(observations, skew=skew, refine_per_camera=True)
        t1 = time.perf_counter()
        closed_form_rms = max(closed_form_rms, max(z.rms_px for z in zhang))
        bundle, failure = _checked_bundle(observations, initial, closed_form_rms, skew, distortion, loss,
                                          f_scale_px)
        if failure is not None and observations.setup != "camera-only":
            # Last resort: a focal length per camera chosen by the robot motion (below).
            initial, zhang = _robot_aided_initial(observations, zhang, skew)
            t1 = time.perf_counter()
            bundle, failure = _checked_bundle(observations, initial, closed_form_rms, skew, distortion, loss,
                                              f_scale_px)
        if failure is not None:
            raise CalibrationError(f"joint optimization did not converge from any start: {failure}")
    rejected = 0
    if reject_outliers:
        cleaned, rejected = reject_gross_corners(observations, bundle)
        if rejected:
            again, failure = _checked_bundle(cleaned, bundle.estimate, closed_form_rms, skew, distortion, loss,
                                             f_scale_px)
            if failure is None:
                observations, bundle = cleaned, again
            else:
                rejected = 0
    t2 = time.perf_counter()
    if bundle.undetermined:
        warnings.warn(f"calibrate: the data do not determine {', '.join(bundle.undetermined)} (std reported as "
                      "inf); add views that constrain them or fix them", UndeterminedParametersWarning, stacklevel=2)
    return CalibrationResult(
        setup=observations.setup, camera_names=list(observations.camera_names),
        image_size=observations.image_size, initial=initial, final=bundle.estimate, bundle=bundle,
        zhang=zhang, rms_px=bundle.rms_px, initial_rms_px=bundle.initial_rms_px,
        wall_seconds=time.perf_counter() - start,
        step_seconds={"closed_form_seconds": t1 - t0, "joint_optimization_seconds": t2 - t1},
        options={"skew": bool(skew), "distortion": distortion, "loss": loss, "f_scale_px": f_scale_px,
                 "refined_start": refined_start, "closed_form_models": [z.model for z in zhang],
                 "rejected_corners": rejected})


# ------------------------------------------------------------------------------ metrics
def truth_estimate(truth, setup):
    """CalibrationEstimate from a CalibrationEstimate or a dict (keys K or K1/K2, X_BC1, ...)."""
    if isinstance(truth, CalibrationEstimate):
        return truth
    if not isinstance(truth, dict):
        raise CalibrationError(f"truth: expected a CalibrationEstimate or a dict, got {type(truth).__name__}")
    K = truth.get("K")
    if K is None:
        K = [truth[f"K{k}"] for k in (1, 2, 3, 4) if f"K{k}" in truth]
    if not K:
        raise CalibrationError("truth: needs 'K' (list) or 'K1', 'K2'")
    X_C1C = [np.eye(4)] + [np.asarray(truth[f"X_C1C{k}"]) for k in range(2, len(K) + 1) if f"X_C1C{k}" in truth]
    name_rc, name_st = setup_frame_names(setup)
    return CalibrationEstimate(
        setup=setup, K=[np.asarray(k_, dtype=float) for k_ in K],
        dist=[np.asarray(d) for d in truth.get("dist", [np.zeros(5)] * len(K))], X_C1C=np.array(X_C1C),
        X_RC1=None if name_rc is None or name_rc not in truth else np.asarray(truth[name_rc], dtype=float),
        X_ST=None if name_st is None or name_st not in truth else np.asarray(truth[name_st], dtype=float))


def estimate_errors(estimate, truth):
    """Issue-3 error metrics of one CalibrationEstimate against the truth (see compare_with_truth)."""
    metrics = {}
    for k in range(min(estimate.num_cameras, truth.num_cameras)):
        cam = f"cam{k + 1}"
        a, b, g, u0, v0 = K_parameters(estimate.K[k])
        at, bt, gt, u0t, v0t = K_parameters(truth.K[k])
        metrics[f"{cam}_alpha_rel_error_pct"] = 100.0 * abs(a - at) / at
        metrics[f"{cam}_beta_rel_error_pct"] = 100.0 * abs(b - bt) / bt
        metrics[f"{cam}_gamma_abs_error"] = abs(g - gt)
        metrics[f"{cam}_principal_point_error_px"] = float(np.hypot(u0 - u0t, v0 - v0t))
    poses = estimate.named_poses()
    true_poses = truth.named_poses()
    for name in metric_names(estimate.setup, estimate.num_cameras):
        if name in poses and name in true_poses and poses[name] is not None and true_poses[name] is not None:
            translation, rotation = pose_error(poses[name], true_poses[name])
            metrics[f"{name}_translation_error_mm"] = 1000.0 * translation
            metrics[f"{name}_rotation_error_deg"] = rotation
    return metrics


def compare_with_truth(result: CalibrationResult, truth):
    """Error metrics of issue 3 for the final estimate, and ``before_``-prefixed ones for steps 1-2.

    Parameters
    ----------
    result : CalibrationResult
    truth : CalibrationEstimate or dict
        True parameters; a dict may hold ``K`` (list of 3x3) or ``K1``, ``K2``, and the poses
        ``X_BC1``, ``X_C1C2``, ``X_GT`` (eye-in-hand: ``X_GC1``, ``X_BT``).

    Returns
    -------
    dict
        For k = 1, 2: ``cam{k}_alpha_rel_error_pct``, ``cam{k}_beta_rel_error_pct``,
        ``cam{k}_gamma_abs_error`` (pixels), ``cam{k}_principal_point_error_px``; for each pose P:
        ``{P}_translation_error_mm``, ``{P}_rotation_error_deg``; ``rms_px``, ``solve_wall_seconds``;
        the same error keys prefixed ``before_`` for the steps 1-2 estimate.
    """
    truth = truth_estimate(truth, result.setup)
    metrics = estimate_errors(result.final, truth)
    metrics.update({f"before_{key}": value for key, value in estimate_errors(result.initial, truth).items()})
    metrics["rms_px"] = float(result.rms_px)
    metrics["before_rms_px"] = float(result.initial_rms_px)
    metrics["solve_wall_seconds"] = float(result.wall_seconds)
    metrics["joint_optimization_seconds"] = float(result.step_seconds.get("joint_optimization_seconds", np.nan))
    return metrics


# ------------------------------------------------------------------------------ synthetic data
@dataclass
class SyntheticRig:
    """A known camera rig, target and robot for synthetic calibration (thesis section 3.1).

    Attributes
    ----------
    truth : CalibrationEstimate
        True K (per camera), X_C1C, and X_RC1 / X_ST of ``setup``.
    object_points : numpy.ndarray, shape (M, 3)
    pattern : (int, int)
        (cols, rows) inner corners.
    square : float
        Square size, metres.
    image_size : (int, int)
    X_BC : numpy.ndarray, shape (C, 4, 4)
        Camera poses in the base (eye-to-hand).
    workspace_centre : numpy.ndarray, shape (3,)
        Where the board is shown (base frame, metres).
    """

    truth: CalibrationEstimate
    object_points: np.ndarray
    pattern: tuple
    square: float
    image_size: tuple
    X_BC: np.ndarray
    workspace_centre: np.ndarray
    setup: str = "eye-to-hand"


def _look_at(position, target, up=(0.0, 0.0, 1.0)):
    """Camera pose X_BC (4, 4) at ``position`` looking at ``target`` (+z forward, +y down)."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(-np.asarray(up, float), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.column_stack([x, y, z]), position)


def thesis_like_rig(pattern=(8, 6), square=0.015, image_size=(320, 240), distance=1.7, baseline=0.7,
                    setup="eye-to-hand", num_cameras=2):
    """The thesis rig: 2 cameras ~1.7 m away, 0.7 m baseline, each toed in ~12 deg, 320x240.

    Intrinsics after thesis section 3.1 (alpha ~816, beta ~854/847 px) with the principal point
    near the image centre and zero skew (Drake's renderer has none); an 8x6-corner (48) board
    of 15 mm squares (13.5 x 10.5 cm board, the thesis's "approximately 10 x 15 cm"), carried by
    the gripper 12 cm from the flange (eye-to-hand). For ``setup="eye-in-hand"`` the camera(s)
    sit on the gripper and the board is fixed in the base frame.
    """
    object_points = chessboard_object_points(pattern, square)
    centre = np.array([0.6, 0.0, 0.45])
    K = [make_K(816.56, 854.26, 161.3, 118.4, 0.0), make_K(814.98, 846.92, 157.6, 122.1, 0.0)][:num_cameras]
    height = 0.3
    lateral = np.sqrt(max(distance ** 2 - height ** 2 - (baseline / 2) ** 2, 0.1))
    X_BC = np.array([_look_at(centre + [baseline / 2, lateral, height], centre),
                     _look_at(centre + [-baseline / 2, lateral, height], centre)][:num_cameras])
    X_C1C = np.array([invert_pose(X_BC[0]) @ X for X in X_BC])
    if setup == "eye-to-hand":
        X_GT = make_pose(rotation_from_rotvec(np.radians([70.0, -25.0, 40.0])), [0.03, -0.02, 0.12])
        truth = CalibrationEstimate(setup=setup, K=K, dist=[np.zeros(5) for _ in K], X_C1C=X_C1C,
                                    X_RC1=X_BC[0], X_ST=X_GT)
    elif setup == "eye-in-hand":
        X_GC1 = make_pose(rotation_from_rotvec(np.radians([5.0, -8.0, 92.0])), [0.05, -0.06, 0.08])
        # The board sits where the thesis cameras would look; the gripper carries the rig.
        X_BT = make_pose(_look_at(centre + [0.0, lateral, height], centre)[:3, :3], centre)
        truth = CalibrationEstimate(setup=setup, K=K, dist=[np.zeros(5) for _ in K], X_C1C=X_C1C,
                                    X_RC1=X_GC1, X_ST=X_BT)
    elif setup == "camera-only":
        truth = CalibrationEstimate(setup=setup, K=K, dist=[np.zeros(5) for _ in K], X_C1C=X_C1C)
    else:
        raise CalibrationError(f"setup: unknown setup {setup!r}")
    return SyntheticRig(truth=truth, object_points=object_points, pattern=tuple(pattern), square=square,
                        image_size=tuple(image_size), X_BC=X_BC, workspace_centre=centre, setup=setup)


# Tilt (about the board x, y axes) and spin (about its normal) of the 8 default poses, degrees.
_THESIS_TILTS_DEG = [(28, 0, 10), (-28, 5, -25), (0, 30, 40), (5, -30, -45),
                     (20, 20, 70), (-20, 22, -65), (22, -20, 95), (-18, -22, -95)]


def synthetic_target_poses(rig: SyntheticRig, num_poses=8, seed=None, margin_px=4.0):
    """Board poses in the camera-rig frame for ``num_poses`` diverse views.

    Returns poses of the board relative to a nominal board frame that faces the cameras:
    ``X_BT`` (N, 4, 4) for eye-to-hand/camera-only (board moved in front of fixed cameras),
    and for eye-in-hand the corresponding camera-1 poses ``X_BC1`` (N, 4, 4) around the fixed
    board. The first 8 poses are fixed (thesis-like); more poses (or ``seed`` given) are drawn
    at random: tilt 15-35 deg about a random in-plane axis, spin +-100 deg about the normal,
    shifts up to +-8 cm across and +-15 cm along the viewing direction (the robot moves the board
    through the workspace: known metric motion is what pins the focal lengths), all corners at
    least ``margin_px`` inside every image.
    """
    rng = np.random.default_rng(20010 if seed is None else seed)
    cols, rows = rig.pattern
    board_centre = np.array([(cols - 1) * rig.square / 2, (rows - 1) * rig.square / 2, 0.0])
    X_BC_mid = _look_at(rig.X_BC[:, :3, 3].mean(axis=0), rig.workspace_centre)
    R_nominal = X_BC_mid[:3, :3]  # board axes parallel to the mean camera axes: it faces them
    w, h = rig.image_size
    fixed = list(_THESIS_TILTS_DEG) if seed is None else []
    poses = []
    attempts = 0
    while len(poses) < num_poses:
        attempts += 1
        if attempts > 10000:
            raise CalibrationError("synthetic poses: cannot place the board inside every image")
        if fixed:
            n = len(_THESIS_TILTS_DEG) - len(fixed)
            tx, ty, spin = np.radians(fixed.pop(0))
            shift = R_nominal @ np.array([0.08 * np.sin(1.7 * n + 0.5), 0.056 * np.cos(2.3 * n),
                                          0.15 * np.sin(0.9 * n + 1.1)])
            R_tilt = rotation_from_rotvec([tx, ty, 0.0]) @ rotation_from_rotvec([0.0, 0.0, spin])
        else:
            axis_angle = rng.uniform(0, 2 * np.pi)
            tilt = np.radians(rng.uniform(15, 35))
            spin = np.radians(rng.uniform(-100, 100))
            R_tilt = (rotation_from_rotvec(tilt * np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0]))
                      @ rotation_from_rotvec([0.0, 0.0, spin]))
            shift = R_nominal @ (rng.uniform(-1.0, 1.0, size=3) * [0.08, 0.06, 0.15])
        R_BT = R_nominal @ R_tilt
        p_BT = rig.workspace_centre + shift - R_BT @ board_centre
        X_BT = make_pose(R_BT, p_BT)
        p_B = transform_points(X_BT, rig.object_points)
        ok = True
        for X_BC, K in zip(rig.X_BC, rig.truth.K):
            uv, Z = project_points(K, X_BC, p_B, return_depth=True)
            normal_C = (invert_pose(X_BC)[:3, :3] @ R_BT)[:, 2]
            if (np.any(Z <= 0) or np.any(~np.isfinite(uv)) or uv[:, 0].min() < margin_px
                    or uv[:, 1].min() < margin_px or uv[:, 0].max() > w - 1 - margin_px
                    or uv[:, 1].max() > h - 1 - margin_px or normal_C[2] < np.cos(np.radians(65))):
                ok = False
        if ok:
            poses.append(X_BT)
    return np.array(poses)


def synthetic_observations(rig: SyntheticRig, X_BT_views, sigma_px=0.0, rng=None, truth=None):
    """Noisy corner observations of a rig (thesis eqs. 3.1-3.2) for given board poses.

    Parameters
    ----------
    rig : SyntheticRig
    X_BT_views : array_like, shape (N, 4, 4)
        Board poses in front of the (nominal) cameras from :func:`synthetic_target_poses`.
    sigma_px : float
        Standard deviation of the white pixel noise per coordinate.
    rng : numpy.random.Generator, optional
    truth : CalibrationEstimate, optional
        Defaults to ``rig.truth``; the distortion in ``truth.dist`` is applied.

    Returns
    -------
    CalibrationObservations
        Eye-to-hand: ``X_BG_i = X_BT_i X_GT^-1``. Eye-in-hand: the rig moves instead, with the same
        relative board-camera geometry, ``X_BG_i = X_BT X_TC1_i X_GC1^-1``. Camera-only: no poses.
    """
    rng = np.random.default_rng() if rng is None else rng
    truth = rig.truth if truth is None else truth
    X_BT_views = np.asarray(X_BT_views, dtype=float)
    n_views = len(X_BT_views)
    n_cams = truth.num_cameras
    image_points = np.zeros((n_cams, n_views, len(rig.object_points), 2))
    for i, X_BT in enumerate(X_BT_views):
        X_C1T = invert_pose(rig.X_BC[0]) @ X_BT
        for k in range(n_cams):
            X_CkT = invert_pose(truth.X_C1C[k]) @ X_C1T
            image_points[k, i] = project_points(truth.K[k], invert_pose(X_CkT), rig.object_points,
                                                dist=truth.dist[k] if np.any(truth.dist[k]) else None)
    image_points = image_points + sigma_px * rng.standard_normal(image_points.shape)
    setup = truth.setup
    if setup == "eye-to-hand":
        X_BG = np.array([X_BT @ invert_pose(truth.X_ST) for X_BT in X_BT_views])
    elif setup == "eye-in-hand":
        X_BG = np.array([truth.X_ST @ invert_pose(invert_pose(rig.X_BC[0]) @ X_BT) @ invert_pose(truth.X_RC1)
                         for X_BT in X_BT_views])
    else:
        X_BG = None
    return CalibrationObservations(object_points=rig.object_points, image_points=image_points,
                                   image_size=rig.image_size, X_BG=X_BG, setup=setup)


def make_synthetic_dataset(num_poses=8, sigma_px=0.1, seed=0, setup="eye-to-hand", num_cameras=2,
                           dist=None, pose_seed=None):
    """Thesis-like synthetic observations and their truth in one call.

    Parameters
    ----------
    num_poses : int
        Robot poses (views); the first 8 are the fixed thesis-like set unless ``pose_seed``.
    sigma_px : float
        Pixel noise (per coordinate).
    seed : int
        Seed of the noise.
    dist : sequence of array_like, optional
        Lens distortion per camera of the truth: [k1, k2, p1, p2, k3] or a prefix of it.

    Returns
    -------
    (CalibrationObservations, CalibrationEstimate, SyntheticRig)
    """
    rig = thesis_like_rig(setup=setup, num_cameras=num_cameras)
    if dist is not None:
        rig.truth.dist = [np.asarray(d, dtype=float) for d in dist][:num_cameras]
    X_BT = synthetic_target_poses(rig, num_poses, seed=pose_seed)
    observations = synthetic_observations(rig, X_BT, sigma_px, np.random.default_rng(seed))
    return observations, rig.truth, rig
