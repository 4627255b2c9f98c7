"""Drake system: image-space grasp goal y_r from measured object features (thesis eqs. 2.32-2.33).

Thin wrapper over :mod:`vfdrake.vision.grasp_spec`. Stateless: the outputs are computed from
the measured object feature positions of every camera (cached: in the grasp diagram they come
from the detector's state and are computed once per detection). A camera with fewer than four
valid, non-collinear object points gives NaN for its y_r and 0 in ``grasp_reference_valid``; it
never raises inside a simulation.

Vector layout: camera-major, ``[cam1 p1 (u, v), cam1 p2, ..., cam2 p1, ...]``.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import ValueProducer

from ..camera import project_points
from ..geometry import transform_points
from ..vision.grasp_spec import grasp_reference_from_pose, grasp_reference_planar, grasp_reference_stereo
from ..vision.pen_detection import refine_camera

__all__ = ["GraspReference"]


class GraspReference(LeafSystem):
    """y_r of the gripper's aligned-pose points in each camera.

    Input ports
    -----------
    object_feature_positions : vector, size 2 * N * C, px
        Measured image points of the N object model points in each of the C cameras.
    object_feature_valid : vector, size N * C, 0/1 (optional; unconnected means all valid)
        Points with 0 (or non-finite positions) are left out of the homography.
    robot_feature_positions : vector, size 2 * R * C, px (``method="stereo"``, optional)
        The robot's own dots (``robot_points_G``) as detected in each camera at the detection.
    joint_position_measured : vector, size 6, rad (``method="stereo"``, optional)
        The joints at the detection (forward kinematics of the robot's dots).

    Output ports
    ------------
    grasp_reference : vector, size 2 * M * C, px
        y_r: the gripper's M model points mapped into each image (NaN for an invalid camera).
    grasp_reference_valid : vector, size C, 0/1
    camera_rotation_correction_deg : vector, size C
        ``method="stereo"``: the rotation by which a camera was corrected before the fit (0: the
        calibration was used as it is).

    Parameters
    ----------
    object_model_points : array_like, shape (N, 2) or (N, 3) with z = 0
        Planar object model points in the object frame O, metres, N >= 4.
    gripper_model_points : array_like, shape (M, 2) or (M, 3)
        Gripper feature points in the aligned pose, in O, metres.
    num_cameras : int
    K : sequence of (3, 3) arrays, optional
        Intrinsics per camera; required for ``method="pose"``.
    dist : sequence of distortion tuples, optional
        Per camera the lens distortion [k1, k2, p1, p2, k3] (or a prefix) for ``method="pose"``.
    specification_error_px : float
        Length of an injected constant error on every y_r point, px (default 0: none); used by
        the report to measure how much of the thesis's grasp error its end-point specification
        explains.
    specification_error_seed : int
        Seed of the error's directions.
    method : {"homography", "pose", "stereo"}, optional
        "homography": the thesis's planar method (gripper points must have z = 0);
        "pose": object pose from the homography and K, then projection of 3-D gripper points;
        "stereo": the object pose fitted in all calibrated cameras at once (``X_BC`` needed),
        its normal fixed to ``normal_prior_W`` when given, then the gripper points projected
        (:func:`vfdrake.vision.grasp_spec.grasp_reference_stereo`): the pattern alone leaves
        the tilt poorly determined, which a lever arm to the gripper points would magnify.
        Default: "homography" when all gripper points have z = 0, else "pose".
    X_BC : sequence of (4, 4) arrays, optional
        Camera poses in the base frame (``method="stereo"``).
    normal_prior_W : array_like, shape (3,), optional
        The object's plane normal in the base frame (the pen lies on the table: up).
    kinematics, robot_points_G : optional
        ``method="stereo"``: forward kinematics and the robot's dots in its tool frame; with the
        ``robot_feature_positions`` and ``joint_position_measured`` inputs connected, a camera
        whose detected robot dots lie more than ``refine_camera_above_px`` (RMS) from their
        prediction is first re-estimated from them
        (:func:`vfdrake.vision.pen_detection.refine_camera`, the robot as its own target): with
        a coarse calibration (K off by 5 %, each X_BC by 2 cm and 2 degrees) the stereo fit
        would otherwise spread the broken epipolar geometry into the servoed rows (grasp errors
        of 2-5 cm). The servo's Jacobian keeps the calibration as given.
    refine_camera_above_px : float or None
        None disables the re-estimate.
    """

    def __init__(self, object_model_points, gripper_model_points, num_cameras=2, K=None, dist=None,
                 method=None, X_BC=None, normal_prior_W=None, kinematics=None, robot_points_G=None,
                 refine_camera_above_px=1.0, specification_error_px=0.0, specification_error_seed=0):
        super().__init__()
        # An injected end-point specification error (the thesis's grasp error came mostly from
        # "image-space errors of almost 2 px" in y_r, sec. 3.2): a fixed offset of this length in
        # a seeded random direction for each point in each camera; 0: none (the default).
        self._specification_error = None
        if float(specification_error_px) > 0.0:
            rng = np.random.default_rng(int(specification_error_seed))
            angles = rng.uniform(0.0, 2.0 * np.pi, (int(num_cameras), len(gripper_model_points)))
            self._specification_error = float(specification_error_px) * np.stack([np.cos(angles), np.sin(angles)], -1)
        model = np.asarray(object_model_points, dtype=float)
        if model.ndim != 2 or model.shape[1] not in (2, 3) or model.shape[0] < 4:
            raise ValueError(f"object_model_points must have shape (N >= 4, 2 or 3), got {model.shape}")
        if model.shape[1] == 3 and np.abs(model[:, 2]).max() > 1e-12:
            raise ValueError("object_model_points must lie in the plane z = 0 of the object frame")
        gripper = np.asarray(gripper_model_points, dtype=float)
        if gripper.ndim != 2 or gripper.shape[1] not in (2, 3) or gripper.shape[0] < 1:
            raise ValueError(f"gripper_model_points must have shape (M, 2 or 3), got {gripper.shape}")
        if gripper.shape[1] == 2:
            gripper = np.column_stack([gripper, np.zeros(len(gripper))])
        planar = bool(np.abs(gripper[:, 2]).max() <= 1e-12)
        method = method or ("homography" if planar else "pose")
        if method not in ("homography", "pose", "stereo"):
            raise ValueError(f"method must be 'homography', 'pose' or 'stereo', got {method!r}")
        if method == "homography" and not planar:
            raise ValueError("gripper points off the object plane need method='pose' and K")
        if method in ("pose", "stereo") and (K is None or len(K) != num_cameras):
            raise ValueError(f"method={method!r} needs K for each of the {num_cameras} cameras")
        if method == "stereo" and (X_BC is None or len(X_BC) != num_cameras):
            raise ValueError(f"method='stereo' needs X_BC for each of the {num_cameras} cameras")
        self._model = model[:, :2]
        self._gripper = gripper
        self._C, self._N, self._M = int(num_cameras), model.shape[0], gripper.shape[0]
        self._method = method
        self._K = None if K is None else [np.asarray(k, dtype=float) for k in K]
        self._dist = dist if dist is not None else [None] * self._C
        self._X_BC = None if X_BC is None else [np.asarray(x, dtype=float) for x in X_BC]
        self._normal = None if normal_prior_W is None else np.asarray(normal_prior_W, float)
        self._kin = kinematics
        self._robot_G = None if robot_points_G is None else np.asarray(robot_points_G, float).reshape(-1, 3)
        self._refine_above = refine_camera_above_px
        self._positions_port = self.DeclareVectorInputPort("object_feature_positions", 2 * self._N * self._C)
        self._valid_port = self.DeclareVectorInputPort("object_feature_valid", self._N * self._C)
        R = 0 if self._robot_G is None else len(self._robot_G)
        self._robot_port = self.DeclareVectorInputPort("robot_feature_positions", max(2 * R * self._C, 1))
        self._joints_port = self.DeclareVectorInputPort("joint_position_measured", 6)
        self._cache = self.DeclareCacheEntry("grasp reference", ValueProducer(
            allocate=lambda: AbstractValue.Make(None), calc=self._calc_cache), {self.all_input_ports_ticket()})
        after = {self._cache.ticket()}
        self.DeclareVectorOutputPort("grasp_reference", 2 * self._M * self._C, self._calc_reference,
                                     prerequisites_of_calc=after)
        self.DeclareVectorOutputPort("grasp_reference_valid", self._C, self._calc_valid, prerequisites_of_calc=after)
        self.DeclareVectorOutputPort("camera_rotation_correction_deg", self._C, lambda context, output:
                                     output.SetFromVector(self._cache.Eval(context)[2]), prerequisites_of_calc=after)

    def compute(self, positions, valid=None, robot_uv=None, q=None):
        """y_r (C, M, 2) px and validity (C,) from object positions (2 N C,) and validity (N C,)
        (``method="stereo"``: also the robot's detected dots (2 R C,) and the joints (6,))."""
        positions = np.asarray(positions, dtype=float).reshape(self._C, self._N, 2)
        valid = (np.ones((self._C, self._N), dtype=bool) if valid is None
                 else np.asarray(valid, dtype=float).reshape(self._C, self._N) > 0.5)
        y_r = np.full((self._C, self._M, 2), np.nan)
        ok = np.zeros(self._C, dtype=bool)
        if self._method == "stereo":
            return self._compute_stereo(positions, valid, robot_uv, q)
        for camera in range(self._C):
            use = valid[camera] & np.isfinite(positions[camera]).all(axis=1)
            if use.sum() < 4:
                continue
            try:
                if self._method == "homography":
                    result = grasp_reference_planar(self._model[use], positions[camera, use], self._gripper)
                else:
                    result, _ = grasp_reference_from_pose(self._K[camera], self._model[use],
                                                          positions[camera, use], self._gripper,
                                                          dist=self._dist[camera])
            except (ValueError, np.linalg.LinAlgError):
                continue  # degenerate (collinear) configuration: camera invalid
            if np.isfinite(result).all():
                y_r[camera], ok[camera] = result, True
        return y_r, ok

    def _compute_stereo(self, positions, valid, robot_uv, q):
        y_r = np.full((self._C, self._M, 2), np.nan)
        corrections = np.zeros(self._C)
        if not (valid.all() and np.isfinite(positions).all()):
            return y_r, np.zeros(self._C, dtype=bool), corrections
        Ks, Xs = list(self._K), list(self._X_BC)
        if (self._refine_above is not None and robot_uv is not None and q is not None and self._kin is not None
                and self._robot_G is not None and np.all(np.isfinite(q))):
            p_B = transform_points(self._kin.fk_tool(q), self._robot_G)
            uv_all = np.asarray(robot_uv, float).reshape(self._C, -1, 2)
            for c in range(self._C):
                found = np.isfinite(uv_all[c]).all(axis=1)
                if not found.any():
                    continue
                rms = float(np.sqrt(np.mean((uv_all[c][found] - project_points(Ks[c], Xs[c], p_B[found])) ** 2)))
                if rms > self._refine_above:
                    Ks[c], Xs[c], corrections[c] = refine_camera(Ks[c], Xs[c], p_B, uv_all[c])
        model = np.column_stack([self._model, np.zeros(self._N)])
        try:
            y, _ = grasp_reference_stereo(Ks, Xs, model, positions, self._gripper, normal_prior_W=self._normal)
        except (ValueError, np.linalg.LinAlgError):
            return y_r, np.zeros(self._C, dtype=bool), corrections
        ok = np.isfinite(y).all(axis=(1, 2))
        return np.where(ok[:, None, None], y, np.nan), ok, corrections

    def _calc_cache(self, context, value):
        positions = self._positions_port.Eval(context)
        valid = self._valid_port.Eval(context) if self._valid_port.HasValue(context) else None
        robot = self._robot_port.Eval(context) if self._robot_port.HasValue(context) else None
        q = self._joints_port.Eval(context) if self._joints_port.HasValue(context) else None
        result = self.compute(positions, valid, robot, q)
        if len(result) == 2:
            result = (*result, np.zeros(self._C))
        if self._specification_error is not None:
            result = (result[0] + self._specification_error, *result[1:])
        value.set_value(result)

    def specify(self, context):
        """(y_r (C, M, 2) px, valid (C,), camera rotation corrections (C,) deg) in ``context``."""
        return self._cache.Eval(context)

    def _calc_reference(self, context, output):
        output.SetFromVector(self._cache.Eval(context)[0].ravel())

    def _calc_valid(self, context, output):
        output.SetFromVector(self._cache.Eval(context)[1].astype(float))
