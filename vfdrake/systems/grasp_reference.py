"""Drake system: image-space grasp goal y_r from measured object features (thesis eqs. 2.32-2.33).

Thin wrapper over :mod:`vfdrake.vision.grasp_spec`. Stateless: the outputs are computed from
the measured object feature positions of every camera. A camera with fewer than four valid,
non-collinear object points gives NaN for its y_r and 0 in ``grasp_reference_valid``; it never
raises inside a simulation.

Vector layout: camera-major, ``[cam1 p1 (u, v), cam1 p2, ..., cam2 p1, ...]``.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..vision.grasp_spec import grasp_reference_from_pose, grasp_reference_planar

__all__ = ["GraspReference"]


class GraspReference(LeafSystem):
    """y_r of the gripper's aligned-pose points in each camera.

    Input ports
    -----------
    object_feature_positions : vector, size 2 * N * C, px
        Measured image points of the N object model points in each of the C cameras.
    object_feature_valid : vector, size N * C, 0/1 (optional; unconnected means all valid)
        Points with 0 (or non-finite positions) are left out of the homography.

    Output ports
    ------------
    grasp_reference : vector, size 2 * M * C, px
        y_r: the gripper's M model points mapped into each image (NaN for an invalid camera).
    grasp_reference_valid : vector, size C, 0/1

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
        Radial distortion (k1, k2) per camera for ``method="pose"``.
    method : {"homography", "pose"}, optional
        "homography": the thesis's planar method (gripper points must have z = 0);
        "pose": object pose from the homography and K, then projection of 3-D gripper points.
        Default: "homography" when all gripper points have z = 0, else "pose".
    """

    def __init__(self, object_model_points, gripper_model_points, num_cameras=2, K=None, dist=None,
                 method=None):
        super().__init__()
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
        if method not in ("homography", "pose"):
            raise ValueError(f"method must be 'homography' or 'pose', got {method!r}")
        if method == "homography" and not planar:
            raise ValueError("gripper points off the object plane need method='pose' and K")
        if method == "pose" and (K is None or len(K) != num_cameras):
            raise ValueError(f"method='pose' needs K for each of the {num_cameras} cameras")
        self._model = model[:, :2]
        self._gripper = gripper
        self._C, self._N, self._M = int(num_cameras), model.shape[0], gripper.shape[0]
        self._method = method
        self._K = None if K is None else [np.asarray(k, dtype=float) for k in K]
        self._dist = dist if dist is not None else [None] * self._C
        self._positions_port = self.DeclareVectorInputPort("object_feature_positions", 2 * self._N * self._C)
        self._valid_port = self.DeclareVectorInputPort("object_feature_valid", self._N * self._C)
        self.DeclareVectorOutputPort("grasp_reference", 2 * self._M * self._C, self._calc_reference)
        self.DeclareVectorOutputPort("grasp_reference_valid", self._C, self._calc_valid)

    def compute(self, positions, valid=None):
        """y_r (C, M, 2) px and validity (C,) from object positions (2 N C,) and validity (N C,)."""
        positions = np.asarray(positions, dtype=float).reshape(self._C, self._N, 2)
        valid = (np.ones((self._C, self._N), dtype=bool) if valid is None
                 else np.asarray(valid, dtype=float).reshape(self._C, self._N) > 0.5)
        y_r = np.full((self._C, self._M, 2), np.nan)
        ok = np.zeros(self._C, dtype=bool)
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

    def _evaluate(self, context):
        positions = self._positions_port.Eval(context)
        valid = self._valid_port.Eval(context) if self._valid_port.HasValue(context) else None
        return self.compute(positions, valid)

    def _calc_reference(self, context, output):
        output.SetFromVector(self._evaluate(context)[0].ravel())

    def _calc_valid(self, context, output):
        output.SetFromVector(self._evaluate(context)[1].astype(float))
