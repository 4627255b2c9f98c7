"""Image-based visual servoing law (thesis 2.3, eqs. 2.24-2.25, with 2.18-2.23).

Plain numpy, no Drake import.

``u_i = K_v e`` with ``e = y_r - y`` (eq. 2.24) and ``rdot = J_v^+ u_i`` (eq. 2.25), with the
stacked stereo Jacobian of :mod:`vfdrake.control.image_jacobian` in pixel units. Hand-written
additions (not in the thesis): velocity saturation that scales the whole screw (its direction is
kept), dropping invalid features, a stereo consistency check that drops a camera's feature which
is not the image of the point the other camera sees (:func:`stereo_residual_px`; e.g. a track
that jumped to another dark blob of the tool), and a hold (zero screw) with a logged reason
whenever too few features remain, the input is not finite or the Jacobian is singular.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from ..geometry import check_pose
from ..vision.triangulation import StereoTriangulator, triangulate_points
from .image_jacobian import (
    StereoCameras, damped_pinv, expand_screw, plane_constrained_jacobian, select_dof, stack_jacobian_rows,
    stack_stereo_features, stereo_jacobian,
)

__all__ = ["IBVS_MODES", "IbvsResult", "IbvsController", "saturate_screw", "stereo_residual_px"]

#: Servo modes and the number of screw components each one solves for.
IBVS_MODES = {"6dof": 6, "4dof": 4, "3dof": 3, "plane": 2}


def saturate_screw(screw, max_translational_speed=np.inf, max_angular_speed=np.inf):
    """Scale a screw ``[T; Omega]`` so that ``|T| <= v_max`` and ``|Omega| <= w_max``.

    The whole screw is multiplied by one factor, so its direction (and the straight-line motion
    of the IBVS) is preserved.

    Returns
    -------
    screw : numpy.ndarray, shape (6,)
    scale : float
        Factor applied, in (0, 1].
    """
    screw = np.asarray(screw, dtype=float).reshape(6)
    translational_speed = np.linalg.norm(screw[:3])
    angular_speed = np.linalg.norm(screw[3:])
    scale = 1.0
    if translational_speed > max_translational_speed:
        scale = min(scale, max_translational_speed / translational_speed)
    if angular_speed > max_angular_speed:
        scale = min(scale, max_angular_speed / angular_speed)
    return screw * scale, float(scale)


def stereo_residual_px(K1, X_BC1, uv1, K2, X_BC2, uv2):
    """How far each stereo pair of features is from being the two images of one point, px.

    The pair is triangulated (linear, :func:`vfdrake.vision.triangulation.triangulate_points`)
    and reprojected: the residual is ``sqrt(d1^2 + d2^2)`` of the reprojection distances in the
    two cameras. Two views of one point leave one degree of freedom unexplained, the distance
    of the pair from the epipolar geometry, so the residual is the image noise plus the
    calibration's epipolar error for a true pair and grows with the mismatch for any other
    (a camera's feature on another blob off the epipolar line).

    Parameters
    ----------
    uv1, uv2 : array_like, shape (n, 2)
        The same n features in camera 1 and camera 2, px (NaN: not measured).

    Returns
    -------
    numpy.ndarray, shape (n,)
        NaN where a feature is missing in either camera or cannot be triangulated.
    """
    uv1 = np.atleast_2d(np.asarray(uv1, dtype=float)).reshape(-1, 2)
    uv2 = np.atleast_2d(np.asarray(uv2, dtype=float)).reshape(-1, 2)
    residual = np.full(uv1.shape[0], np.nan)
    if uv1.shape != uv2.shape:
        return residual
    ok = np.all(np.isfinite(uv1), axis=1) & np.all(np.isfinite(uv2), axis=1)
    if ok.any():
        errors = triangulate_points(K1, X_BC1, uv1[ok], K2, X_BC2, uv2[ok]).reprojection_error_px
        residual[ok] = np.sqrt(np.sum(errors ** 2, axis=1))
    return residual


class IbvsResult(NamedTuple):
    """Output of :meth:`IbvsController.step`.

    Attributes
    ----------
    screw : numpy.ndarray, shape (6,)
        ``[T (m/s); Omega (rad/s)]`` in the base frame, referenced at the ``p_BR`` given to
        ``step``; unused DOF are zero; all zero on hold.
    status : str
        ``"ok"``, ``"saturated"`` (speed limit scaled the screw), ``"damped"`` (ill-conditioned
        Jacobian, damped least squares; may also be saturated) or ``"hold"``.
    message : str
        Reason / log line (empty when ``"ok"``, unless the stereo check has a note: a dropped
        feature, or an inconsistent pair it could not attribute).
    error : numpy.ndarray, shape (k,)
        Image error ``y_r - y`` of the rows used, px (empty on some holds).
    kept_rows : numpy.ndarray of int, shape (k,)
        Rows of the full feature vector ``[cam1 u1 v1 ..., cam2 u1 v1 ...]`` used.
    condition_number : float
        Of the Jacobian used (nan when not computed).
    saturation_scale : float
        Factor applied by the speed saturation (1: none).
    unconstrained_translation : numpy.ndarray, shape (3,) or None
        Plane mode only: the "look-ahead" velocity direction of eq. (2.51) for
        :class:`~vfdrake.control.plane_rls.PlaneRls`, toward y_r (the look-ahead references if
        given), no gain: the triangulated displacement, m (``lookahead="chord"``), or
        ``[J_v^3]^+ (y_r - y)`` (``"jacobian"``). None when it cannot be formed, or when a
        feature was rejected by the stereo check (the pair no longer locates the point).
    stereo_residual : numpy.ndarray, shape (n,) or None
        Per feature seen by both cameras, :func:`stereo_residual_px` of the measured pair, px
        (NaN otherwise); None when not computed (holds before the features were read).
    rejected : numpy.ndarray of bool, shape (2, n) or None
        Features the stereo check dropped: ``rejected[c, i]`` for camera c + 1, feature i.
    """

    screw: np.ndarray
    status: str
    message: str
    error: np.ndarray
    kept_rows: np.ndarray
    condition_number: float
    saturation_scale: float
    unconstrained_translation: Optional[np.ndarray] = None
    stereo_residual: Optional[np.ndarray] = None
    rejected: Optional[np.ndarray] = None


class IbvsController:
    """Proportional image-based visual servo for two fixed cameras (eqs. 2.24-2.25).

    Parameters
    ----------
    K1, K2 : array_like, shape (3, 3)
        Intrinsics of camera 1 and 2 (from the calibration).
    X_BC1, X_BC2 : array_like, shape (4, 4)
        Camera poses in the base frame (from the calibration).
    mode : {"6dof", "4dof", "3dof", "plane"}
        Full screw; T + omega_z (eq. 2.20); T only; T constrained to the estimated plane
        (eq. 2.23, needs ``p_hat`` in :meth:`step`).
    gain : float
        K_v, 1/s (> 0). The image error decays like ``exp(-K_v t)`` for small steps.
    max_translational_speed : float
        m/s (inf: no limit).
    max_angular_speed : float
        rad/s (inf: no limit).
    damping, cond_limit, singular_cond_limit : float
        Passed to :func:`~vfdrake.control.image_jacobian.damped_pinv`.
    remove_epipolar : bool
        Delete camera 2's v rows (thesis after eq. 2.19).
    lookahead : {"chord", "jacobian"}
        Plane mode's look-ahead velocity (eq. 2.51): "jacobian" is the thesis's
        ``[J_v^3]^-1 (y_r - y)``; "chord" (default) the displacement from the features to the
        references, both triangulated with the calibration. The thesis's premise is that the
        servo moves the point on the straight line between them; the Jacobian is that line's
        linearization at the current point, and over the 10-20 cm of a drawn segment at 2 m its
        direction leaves the board by about 1 deg more than the chord's on the default rig
        (drawing log, 0.2-0.5 deg for the chord beyond 10 cm from the dot).
    stereo_gate_px : float
        Stereo consistency check (our addition), px; inf: off. A feature seen by both cameras
        whose :func:`stereo_residual_px` exceeds it is not the image of one point in the two
        cameras: one camera's track is on something else. Given the features' predicted images
        (``predicted_features`` in :meth:`step`, e.g. forward kinematics of the measured joints
        through the calibration), that camera's feature is dropped when its measurement is
        more than ``stereo_gate_px`` and more than twice as far from its prediction as the
        other camera's (``rejected`` in the result); without predictions, or when neither
        camera stands out, nothing is dropped. Why: servoing on such a pair, the servo settles
        where the least-squares compromise between the two cameras leaves a residual it can
        never remove (sweep seed 4265 at commit c95737b: camera 2's pen-marker track jumped to
        the pen tip's blob, 11 px away, after the marker crossed a masked board dot; residual
        1.7 px RMS, the pen 5.8 mm from the dot until the 40 s timeout). Measured there: true
        pairs 0.05 px median, 1.0 px at most (the marker partly masked by a dot); the switched
        pair 7.3 px; the kinematic prediction within 1 px of the true features (3 px while
        transporting at speed) and 10.6 px from the switched one.
    """

    def __init__(self, K1, K2, X_BC1, X_BC2, mode="4dof", gain=1.0,
                 max_translational_speed=np.inf, max_angular_speed=np.inf,
                 damping=0.05, cond_limit=1e3, singular_cond_limit=1e8, remove_epipolar=True,
                 lookahead="chord", stereo_gate_px=3.0):
        if mode not in IBVS_MODES:
            raise ValueError(f"mode must be one of {sorted(IBVS_MODES)}, got {mode!r}")
        if not (np.isfinite(gain) and gain > 0.0):
            raise ValueError(f"gain K_v must be a positive finite number (1/s), got {gain}")
        if not (max_translational_speed > 0.0 and max_angular_speed > 0.0):
            raise ValueError("speed limits must be positive")
        self.K1 = np.asarray(K1, dtype=float)
        self.K2 = np.asarray(K2, dtype=float)
        self.X_BC1 = check_pose(X_BC1, "X_BC1")
        self.X_BC2 = check_pose(X_BC2, "X_BC2")
        # The calibration does not change: checked and inverted once, for every step.
        self.cameras = StereoCameras(self.K1, self.K2, self.X_BC1, self.X_BC2)
        self._triangulator = StereoTriangulator(self.K1, self.X_BC1, self.K2, self.X_BC2)
        self.mode = mode
        self.gain = float(gain)
        self.max_translational_speed = float(max_translational_speed)
        self.max_angular_speed = float(max_angular_speed)
        self.damping = float(damping)
        self.cond_limit = float(cond_limit)
        self.singular_cond_limit = float(singular_cond_limit)
        self.remove_epipolar = bool(remove_epipolar)
        if lookahead not in ("chord", "jacobian"):
            raise ValueError(f"lookahead must be 'chord' or 'jacobian', got {lookahead!r}")
        self.lookahead = lookahead
        if not stereo_gate_px > 0.0:
            raise ValueError(f"stereo_gate_px must be positive (inf: no check), got {stereo_gate_px}")
        self.stereo_gate_px = float(stereo_gate_px)

    def stereo_check(self, features_cam1, features_cam2, valid_cam1, valid_cam2, predicted_features=None,
                     triangulation=None):
        """The stereo consistency check (see ``stereo_gate_px``).

        ``triangulation``, optional: the :class:`~vfdrake.vision.triangulation.Triangulation` of
        the pairs ``features_cam1``, ``features_cam2`` as given (e.g. shared with the look-ahead
        chord of the same step); the residuals are then taken from it (the same values: the
        points are triangulated one by one).

        Returns
        -------
        residual : numpy.ndarray, shape (n,)
            :func:`stereo_residual_px` of the valid pairs, px (NaN where a camera misses it).
        rejected : numpy.ndarray of bool, shape (2, n)
            The camera's feature to drop.
        reasons : list of str
            One line per rejected feature, and per inconsistent pair left as it is.
        """
        uv1 = np.atleast_2d(np.asarray(features_cam1, dtype=float)).reshape(-1, 2)
        uv2 = np.atleast_2d(np.asarray(features_cam2, dtype=float)).reshape(-1, 2)
        n = uv1.shape[0]
        rejected = np.zeros((2, n), dtype=bool)
        if uv2.shape != uv1.shape:
            return np.full(n, np.nan), rejected, []
        both = np.asarray(valid_cam1, bool) & np.asarray(valid_cam2, bool)
        if triangulation is None:
            triangulation = self._triangulator.triangulate(np.where(both[:, None], uv1, np.nan),
                                                           np.where(both[:, None], uv2, np.nan), reprojection=False)
        residual = np.full(n, np.nan)
        ok = both & np.all(np.isfinite(uv1), axis=1) & np.all(np.isfinite(uv2), axis=1)
        # The reprojection of exactly the pairs stereo_residual_px would triangulate (the same
        # values to the last bit: a matrix product's rounding depends on its row count).
        rows = ok & triangulation.valid[:n]
        errors = self._triangulator.reprojection_error(triangulation.p_W[:n], uv1, uv2, rows)
        residual[ok] = np.sqrt(np.sum(errors[ok] ** 2, axis=1))
        reasons = []
        with np.errstate(invalid="ignore"):
            inconsistent = np.flatnonzero(residual > self.stereo_gate_px)
        if inconsistent.size == 0:
            return residual, rejected, reasons
        distance = np.full((2, n), np.nan)
        if predicted_features is not None:
            for c, (uv, predicted) in enumerate(((uv1, predicted_features[0]), (uv2, predicted_features[1]))):
                predicted = np.atleast_2d(np.asarray(predicted, dtype=float)).reshape(-1, 2)
                if predicted.shape == uv.shape:
                    distance[c] = np.linalg.norm(uv - predicted, axis=1)
        for i in inconsistent:
            d = distance[:, i]
            text = f"feature {i + 1}: stereo residual {residual[i]:.1f} px > {self.stereo_gate_px:g} px"
            if np.all(np.isfinite(d)):
                c = int(np.argmax(d))
                if d[c] > self.stereo_gate_px and d[c] > 2.0 * d[1 - c]:
                    rejected[c, i] = True
                    reasons.append(f"{text}: camera {c + 1}'s feature dropped ({d[c]:.1f} px from its "
                                   f"prediction, camera {2 - c}'s {d[1 - c]:.1f} px)")
                    continue
                reasons.append(f"{text}, kept: neither camera stands out (prediction {d[0]:.1f} / {d[1]:.1f} px)")
            else:
                reasons.append(f"{text}, kept: no prediction to tell the cameras apart")
        return residual, rejected, reasons

    def _stereo_chord(self, y, target, n1, points=None):
        """Mean displacement (3,) from the features to the targets, both triangulated (None if
        a feature or a target cannot be triangulated in both cameras). ``points``, optional:
        the triangulated (features (n1, 3), targets (n1, 3)), m."""
        if y.size != 4 * n1:
            return None
        if points is None:
            uv = np.concatenate([y.reshape(2, n1, 2), target.reshape(2, n1, 2)], axis=1)
            p_W = self._triangulator.triangulate(uv[0], uv[1], reprojection=False).p_W
            points = (p_W[:n1], p_W[n1:])
        chord = np.mean(points[1] - points[0], axis=0)
        return chord if np.all(np.isfinite(chord)) else None

    def jacobian_rows(self, features_cam1, features_cam2, depths_cam1, depths_cam2, p_BR=None):
        """The 6-DOF Jacobian rows of n features seen by both cameras, for :meth:`step`'s
        ``jacobian_rows`` (:meth:`vfdrake.control.image_jacobian.StereoCameras.jacobian_rows`:
        (2, n, 2, 6) rows, NaN where unusable, and the (2, n) usable mask)."""
        uv = np.stack([np.asarray(features_cam1, dtype=float).reshape(-1, 2),
                       np.asarray(features_cam2, dtype=float).reshape(-1, 2)])
        Z = np.stack([np.asarray(depths_cam1, dtype=float).reshape(-1), np.asarray(depths_cam2, dtype=float).reshape(-1)])
        return self.cameras.jacobian_rows(uv, Z, p_BR)

    def jacobian(self, features_cam1, features_cam2, depths_cam1, depths_cam2, p_BR=None,
                 valid_cam1=None, valid_cam2=None, rows=None):
        """Stacked 6-DOF stereo Jacobian and kept rows at the current features (eq. 2.18).
        ``rows``: :meth:`jacobian_rows` of the same arguments, when the caller has them."""
        uv1 = np.atleast_2d(np.asarray(features_cam1, dtype=float)).reshape(-1, 2)
        uv2 = np.atleast_2d(np.asarray(features_cam2, dtype=float)).reshape(-1, 2)
        if uv1.shape == uv2.shape and np.size(depths_cam1) == np.size(depths_cam2) == uv1.shape[0]:
            if rows is None:
                rows = self.jacobian_rows(uv1, uv2, depths_cam1, depths_cam2, p_BR)
            return stack_jacobian_rows(rows[0], rows[1], valid_cam1, valid_cam2, self.remove_epipolar)
        return stereo_jacobian(features_cam1, features_cam2, depths_cam1, depths_cam2, self.K1,
                               self.K2, self.X_BC1, self.X_BC2, p_BR, self.remove_epipolar,
                               valid_cam1, valid_cam2)

    def step(self, features_cam1, features_cam2, references_cam1, references_cam2,
             depths_cam1, depths_cam2, p_BR=None, p_hat=None, valid_cam1=None, valid_cam2=None,
             lookahead_references=None, predicted_features=None, jacobian_rows=None):
        """One control sample: velocity screw from the image error.

        Parameters
        ----------
        features_cam1, features_cam2 : array_like, shape (n1, 2), (n2, 2)
            Measured pixel coordinates y (NaN = lost).
        references_cam1, references_cam2 : array_like, shape (n1, 2), (n2, 2)
            Desired pixel coordinates y_r.
        depths_cam1, depths_cam2 : array_like, shape (n1,), (n2,)
            Feature depths, m (:func:`~vfdrake.control.image_jacobian.depths_from_points`).
        p_BR : array_like, shape (3,), optional
            Reference point of the output screw, m, base frame (normally the tool origin p_BT);
            None = base origin.
        p_hat : array_like, (p1, p2) or (p1, p2, p4), optional
            Estimated plane Z = p1 X + p2 Y + p4; required in "plane" mode.
        valid_cam1, valid_cam2 : array_like of bool, optional
            Feature validity from the tracker; invalid features are dropped from the stack.
        lookahead_references : (array_like, array_like), optional
            Plane mode: the image references (cam 1 (n1, 2), cam 2 (n2, 2)) the look-ahead
            velocity of eq. 2.51 points to, when they differ from the servo's (a servo
            reference placed on the estimated plane would only echo the estimate back to the
            RLS). Default: ``references_cam1, references_cam2``.
        predicted_features : (array_like, array_like), optional
            Where the features should be (cam 1 (n1, 2), cam 2 (n2, 2), px), e.g. the model
            points through the forward kinematics and the calibration: tells which camera's
            feature the stereo check drops (``stereo_gate_px``).
        jacobian_rows : tuple, optional
            :meth:`jacobian_rows` of these features, depths and ``p_BR`` (e.g. cached by the
            caller, which also needs them for the tracker's prediction); computed when omitted.

        Returns
        -------
        IbvsResult
        """
        n_columns = IBVS_MODES[self.mode]
        empty = np.zeros(0)
        stereo, rejected, reasons = None, None, []          # the stereo check's, once it has run

        def hold(reason, error=empty, kept=np.zeros(0, dtype=int), cond=float("nan")):
            text = "; ".join([f"hold: {reason}"] + reasons)
            return IbvsResult(np.zeros(6), "hold", text, error, kept, cond, 1.0, None, stereo, rejected)

        if self.mode == "plane":
            if p_hat is None:
                return hold("plane mode needs the plane estimate p_hat")
            p_hat = np.asarray(p_hat, dtype=float).reshape(-1)
            if p_hat.size < 2 or not np.all(np.isfinite(p_hat[:2])):
                return hold(f"invalid plane estimate p_hat={p_hat.tolist()}")
        try:
            y = stack_stereo_features(features_cam1, features_cam2)
            y_r = stack_stereo_features(references_cam1, references_cam2)
        except ValueError as error:
            return hold(f"bad feature arrays ({error})")
        if y.shape != y_r.shape:
            return hold(f"{y.size // 2} features but {y_r.size // 2} references")
        n1 = np.atleast_2d(np.asarray(features_cam1, dtype=float)).reshape(-1, 2).shape[0]
        valid1 = np.ones(n1, bool) if valid_cam1 is None else np.asarray(valid_cam1, bool).copy()
        n2 = y.size // 2 - n1
        valid2 = np.ones(n2, bool) if valid_cam2 is None else np.asarray(valid_cam2, bool).copy()
        if valid1.shape != (n1,) or valid2.shape != (n2,):
            return hold("validity masks do not match the number of features")
        reference_ok = np.all(np.isfinite(y_r.reshape(-1, 2)), axis=1)
        valid1 &= reference_ok[:n1]
        valid2 &= reference_ok[n1:]
        # One triangulation per step: the features (stereo check, look-ahead chord) and, for the
        # chord, its targets, in one call (the points are triangulated independently).
        triangulated = None
        chord_target = None
        if n1 == n2 and self.mode == "plane" and self.lookahead == "chord":
            chord_target = y_r
            if lookahead_references is not None:
                chord_target = stack_stereo_features(*lookahead_references)
            if chord_target.shape != y.shape:
                chord_target = None
        if n1 == n2 and (np.isfinite(self.stereo_gate_px) or chord_target is not None):
            pairs = [y.reshape(2, n1, 2)] + ([] if chord_target is None else [chord_target.reshape(2, n1, 2)])
            pairs = np.concatenate(pairs, axis=1)
            triangulated = self._triangulator.triangulate(pairs[0], pairs[1], reprojection=False)
        if n1 == n2 and np.isfinite(self.stereo_gate_px):
            points = y.reshape(-1, 2)
            finite = np.all(np.isfinite(points), axis=1)
            stereo, rejected, reasons = self.stereo_check(points[:n1], points[n1:], valid1 & finite[:n1],
                                                          valid2 & finite[n1:], predicted_features,
                                                          triangulation=triangulated)
            valid1 &= ~rejected[0]
            valid2 &= ~rejected[1]

        if p_BR is not None and not np.all(np.isfinite(np.asarray(p_BR, dtype=float))):
            return hold("reference point p_BR is not finite")
        try:
            stacked = self.jacobian(features_cam1, features_cam2, depths_cam1, depths_cam2, p_BR,
                                    valid1, valid2, rows=jacobian_rows)
        except ValueError as error:
            return hold(f"Jacobian not available ({error})")
        kept = stacked.kept_rows
        if kept.size < n_columns:
            return hold(f"too few valid feature rows ({kept.size}) for mode {self.mode} "
                        f"({n_columns} unknowns)", kept=kept)
        error = y_r[kept] - y[kept]
        J6 = stacked.J
        if self.mode == "plane":
            J3 = select_dof(J6, 3)
            J = plane_constrained_jacobian(J3, p_hat[0], p_hat[1])
        else:
            J = select_dof(J6, IBVS_MODES[self.mode])
        inverse = damped_pinv(J, self.damping, self.cond_limit, self.singular_cond_limit)
        if inverse.status == "singular":
            return hold(f"singular Jacobian (condition number {inverse.condition_number:.3g})",
                        error, kept, inverse.condition_number)
        u_i = self.gain * error                                   # eq. 2.24
        reduced = inverse.pinv @ u_i                              # eq. 2.25
        unconstrained = None
        if self.mode == "plane":
            screw = np.zeros(6)
            screw[0:2] = reduced
            screw[2] = p_hat[0] * reduced[0] + p_hat[1] * reduced[1]   # eq. 2.48
            target = chord_target if chord_target is not None else y_r
            if chord_target is None and lookahead_references is not None:
                target = stack_stereo_features(*lookahead_references)
            if rejected is not None and rejected.any():
                target = None                 # the pair no longer locates the point (stereo check)
            if target is not None and target.shape == y.shape and np.all(np.isfinite(target[kept])):
                if self.lookahead == "chord":
                    shared = None
                    if triangulated is not None and chord_target is not None and target is chord_target:
                        shared = (triangulated.p_W[:n1], triangulated.p_W[n1:2 * n1])
                    unconstrained = self._stereo_chord(y, target, n1, shared)
                else:
                    unconstrained = np.linalg.lstsq(J3, target[kept] - y[kept], rcond=None)[0]
        else:
            screw = expand_screw(reduced, IBVS_MODES[self.mode])
        screw, scale = saturate_screw(screw, self.max_translational_speed, self.max_angular_speed)
        messages = []
        status = "ok"
        if scale < 1.0:
            status = "saturated"
            messages.append(f"speed limit: screw scaled by {scale:.3f}")
        if inverse.status == "damped":
            status = "damped"
            messages.insert(0, f"damped least squares (condition number "
                               f"{inverse.condition_number:.3g} > {self.cond_limit:.3g})")
        messages.extend(reasons)
        return IbvsResult(screw, status, "; ".join(messages), error, kept,
                          inverse.condition_number, scale, unconstrained, stereo, rejected)
