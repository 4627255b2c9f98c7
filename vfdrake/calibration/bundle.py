"""Joint nonlinear least squares over the whole camera/robot system (thesis section 2.2, step 3).

Implements eq. (2.8) of the thesis: minimize the reprojection error of all m corners in the n
views of every camera over ``K1, K2, T_b^c1 (= X_C1B), T_c2^c1 (= X_C1C2), T_g^t (= X_TG)``,
here parameterized by what the project reports, ``X_BC1``, ``X_C1C2`` and ``X_GT``:

    p_C1 = X_BC1^-1 X_BG_i X_GT p_T,       p_Ck = X_C1Ck^-1 p_C1,       uv = K_k pi(p_Ck) (+ distortion)

The same code serves eye-in-hand (``X_GC1``, ``X_C1C2``, ``X_BT`` with ``X_GB_i`` for ``X_BG_i``),
mono (one camera) and camera-only (no robot: per-view target poses ``X_C1T_i`` are free, the
stereo pose ``X_C1C2`` comes from simultaneous views).

Parameters (:class:`BundleProblem` lists their names):

* per camera ``alpha, beta, [gamma], u0, v0`` (pixels), optionally the lens distortion: radial
  ``k1`` or ``k1, k2`` (thesis, "Other sources of error": the improvement it names) or OpenCV's
  whole five-coefficient model ``k1, k2, p1, p2, k3`` (:func:`vfdrake.camera.distort_normalized`);
  the coefficients not estimated keep the initial estimate's values;
* per pose a local rotation vector ``w`` (rad) and a translation ``t`` (m): ``R = R_ref exp(w)``
  about the initial rotation ``R_ref``, so the rotation error of an estimate is ``|w - w_true|``.

The solver is :func:`scipy.optimize.least_squares` with an analytic Jacobian (validated against
finite differences in the tests) whose block sparsity is available as :meth:`BundleProblem.sparsity`
(used with ``jacobian="2-point"``); standard deviations come from the loss-weighted Jacobian
and residuals at the solution (:func:`robust_covariance`; for the linear loss ``s^2 (J'J)^-1``
with the residual variance ``s^2``), parameters the data do not determine are reported with an
``inf`` std and a warning (:meth:`BundleProblem.normal_inverse`), and :func:`cramer_rao_bound`
evaluates ``sigma^2 (J'J)^-1`` at the true parameters.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from ..camera import K_parameters, distortion_coefficients, make_K
from ..geometry import invert_pose, make_pose, rotation_from_rotvec, rotvec_from_rotation
from .observations import (CalibrationError, CalibrationEstimate, CalibrationObservations,
                           NotEnoughViewsError, setup_frame_names)

__all__ = [
    "DISTORTION_MODELS", "DISTORTION_NAMES", "FREE_DISTORTION", "BundleProblem", "BundleResult", "bundle_adjust",
    "cramer_rao_bound", "CramerRaoBound", "predicted_mean_abs_errors", "metric_names", "LOSSES", "loss_derivatives",
    "robust_covariance", "UndeterminedParametersWarning",
]

#: Losses of :func:`bundle_adjust` (:func:`scipy.optimize.least_squares` names).
LOSSES = ("linear", "huber", "soft_l1", "cauchy", "arctan")
#: Relative singular-value threshold below which a direction of the column-scaled ``W^1/2 J``
#: counts as not determined by the data (:meth:`BundleProblem.normal_inverse`).
UNDETERMINED_RTOL = 1e-8
#: A parameter with more than this share of its scaled unit vector in the undetermined
#: directions is reported as undetermined (``inf`` std).
NULL_SHARE = 1e-6
#: Lens models of the joint optimization.
DISTORTION_MODELS = ("none", "k1", "radial", "opencv5")
#: Names of OpenCV's five distortion coefficients, in the order of the vector ``dist``.
DISTORTION_NAMES = ("k1", "k2", "p1", "p2", "k3")
#: Indices into [k1, k2, p1, p2, k3] of the coefficients each model estimates.
FREE_DISTORTION = {"none": (), "k1": (0,), "radial": (0, 1), "opencv5": (0, 1, 2, 3, 4)}


def _skew_batch(v):
    """Skew matrices (n, 3, 3) of vectors v (n, 3)."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def _right_jacobian(w):
    """Right Jacobian J_r(w) (3, 3) of SO(3): exp(w + d) ~ exp(w) exp(J_r(w) d)."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w)
    W = _skew_batch(w)
    if theta < 1e-7:
        return np.eye(3) - 0.5 * W + W @ W / 6.0
    return (np.eye(3) - (1.0 - np.cos(theta)) / theta ** 2 * W
            + (theta - np.sin(theta)) / theta ** 3 * W @ W)


@dataclass
class _PoseBlock:
    name: str
    start: int
    R_ref: np.ndarray


class UndeterminedParametersWarning(UserWarning):
    """The data do not determine some parameters of the joint optimization (their std is inf)."""


class BundleProblem:
    """Parameter layout, residuals and analytic Jacobian of eq. (2.8) for given observations.

    Parameters
    ----------
    observations : CalibrationObservations
    initial : CalibrationEstimate
        Starting point; its rotations become the reference rotations ``R_ref``.
    skew : bool
        Estimate the skew gamma of each camera (thesis) or keep it at ``initial``'s value.
    distortion : {"none", "k1", "radial", "opencv5"}
        Estimate radial (k1, k2) per camera, k1 alone (k2 kept at its initial value: when the
        views cover only the image's centre, k1 and k2 trade off and neither is determined),
        OpenCV's five coefficients (k1, k2, p1, p2, k3), or keep the initial distortion fixed.
        Coefficients not estimated keep ``initial``'s values (any prefix of the five, the rest 0).
    """

    def __init__(self, observations: CalibrationObservations, initial: CalibrationEstimate,
                 skew=True, distortion="none"):
        if distortion not in DISTORTION_MODELS:
            raise CalibrationError(f"distortion: expected one of {DISTORTION_MODELS}, got {distortion!r}")
        if initial.setup != observations.setup:
            raise CalibrationError(
                f"setup: initial estimate is {initial.setup!r} but observations are {observations.setup!r}")
        if initial.num_cameras != observations.num_cameras:
            raise CalibrationError(
                f"cameras: initial estimate has {initial.num_cameras} cameras, observations "
                f"{observations.num_cameras}")
        self.observations = observations
        self.setup = observations.setup
        self.skew = bool(skew)
        self.distortion = distortion
        self.num_cameras = observations.num_cameras
        valid = observations.valid_mask()
        self.k_index, self.i_index, self.j_index = np.nonzero(valid)
        self.num_observations = len(self.k_index)
        self.uv_observed = observations.image_points[self.k_index, self.i_index, self.j_index]
        self.p_T = observations.object_points[self.j_index]
        self.fixed_gamma = np.array([K_parameters(K)[2] for K in initial.K])
        self.free_distortion = FREE_DISTORTION[distortion]
        self.fixed_dist = np.array([distortion_coefficients(d) for d in initial.dist])  # (C, 5)
        names = []
        self.intrinsic_start = []
        for k in range(self.num_cameras):
            self.intrinsic_start.append(len(names))
            cam = f"cam{k + 1}"
            names += [f"{cam}_alpha", f"{cam}_beta"] + ([f"{cam}_gamma"] if self.skew else []) + [
                f"{cam}_u0", f"{cam}_v0"]
        self.distortion_start = []
        for k in range(self.num_cameras):
            self.distortion_start.append(len(names))
            names += [f"cam{k + 1}_{DISTORTION_NAMES[c]}" for c in self.free_distortion]
        self.pose_blocks = {}

        def add_pose(name, X):
            self.pose_blocks[name] = _PoseBlock(name, len(names), np.array(X[:3, :3], dtype=float))
            names.extend([f"{name}_rx", f"{name}_ry", f"{name}_rz", f"{name}_tx", f"{name}_ty", f"{name}_tz"])

        for k in range(1, self.num_cameras):
            add_pose(f"X_C1C{k + 1}", initial.X_C1C[k])
        self.rc_name, self.st_name = setup_frame_names(self.setup)
        if self.setup == "camera-only":
            self.view_slots = np.full(observations.num_views, -1)
            used_views = np.unique(self.i_index)
            if initial.X_C1T is None:
                raise CalibrationError("X_C1T: camera-only calibration needs initial per-view target poses")
            for slot, i in enumerate(used_views):
                if not np.all(np.isfinite(initial.X_C1T[i])):
                    raise CalibrationError(
                        f"X_C1T: no initial target pose for {observations.view_name(i)}")
                self.view_slots[i] = slot
                add_pose(f"X_C1T[{i}]", initial.X_C1T[i])
            self.used_views = used_views
            self.first_view_start = self.pose_blocks[f"X_C1T[{used_views[0]}]"].start
        else:
            if initial.X_RC1 is None or initial.X_ST is None:
                raise CalibrationError(f"{self.rc_name}/{self.st_name}: initial estimate is missing")
            add_pose(self.rc_name, initial.X_RC1)
            add_pose(self.st_name, initial.X_ST)
            self.X_A = observations.X_robot()
        self.parameter_names = names
        self.num_parameters = len(names)
        self.num_residuals = 2 * self.num_observations
        if self.num_residuals <= self.num_parameters:
            raise NotEnoughViewsError(
                f"bundle: {self.num_residuals} residuals for {self.num_parameters} parameters; "
                "add views or corners")
        self.initial = initial

    # ----------------------------------------------------------------------------- packing
    def pack(self, estimate: CalibrationEstimate):
        """Parameter vector (P,) of an estimate (rotations relative to the reference rotations)."""
        x = np.zeros(self.num_parameters)
        for k in range(self.num_cameras):
            alpha, beta, gamma, u0, v0 = K_parameters(estimate.K[k])
            values = [alpha, beta] + ([gamma] if self.skew else []) + [u0, v0]
            s = self.intrinsic_start[k]
            x[s:s + len(values)] = values
            free = self.free_distortion
            if free:
                d = distortion_coefficients(estimate.dist[k])
                x[self.distortion_start[k]:self.distortion_start[k] + len(free)] = d[list(free)]
        for name, block in self.pose_blocks.items():
            X = self._pose_of(estimate, name)
            x[block.start:block.start + 3] = rotvec_from_rotation(block.R_ref.T @ X[:3, :3])
            x[block.start + 3:block.start + 6] = X[:3, 3]
        return x

    def _pose_of(self, estimate, name):
        if name.startswith("X_C1T["):
            return estimate.X_C1T[int(name[6:-1])]
        if name.startswith("X_C1C"):
            return estimate.X_C1C[int(name[5:]) - 1]
        if name == self.rc_name:
            return estimate.X_RC1
        return estimate.X_ST

    def _pose_from_x(self, x, name):
        block = self.pose_blocks[name]
        w = x[block.start:block.start + 3]
        R = block.R_ref @ rotation_from_rotvec(w)
        return R, x[block.start + 3:block.start + 6].copy(), w

    def intrinsics(self, x, k):
        """(alpha, beta, gamma, u0, v0, k1, k2, p1, p2, k3) of camera k from the parameter vector."""
        s = self.intrinsic_start[k]
        if self.skew:
            alpha, beta, gamma, u0, v0 = x[s:s + 5]
        else:
            alpha, beta, u0, v0 = x[s:s + 4]
            gamma = self.fixed_gamma[k]
        dist = self.fixed_dist[k].copy()
        free = self.free_distortion
        if free:
            dist[list(free)] = x[self.distortion_start[k]:self.distortion_start[k] + len(free)]
        return (alpha, beta, gamma, u0, v0, *dist)

    def unpack(self, x):
        """CalibrationEstimate of a parameter vector."""
        K, dist = [], []
        for k in range(self.num_cameras):
            alpha, beta, gamma, u0, v0, *coefficients = self.intrinsics(x, k)
            K.append(make_K(alpha, beta, u0, v0, gamma))
            dist.append(np.array(coefficients))  # (5,): k1, k2, p1, p2, k3
        X_C1C = [np.eye(4)]
        for k in range(1, self.num_cameras):
            R, t, _ = self._pose_from_x(x, f"X_C1C{k + 1}")
            X_C1C.append(make_pose(R, t))
        estimate = CalibrationEstimate(setup=self.setup, K=K, dist=dist, X_C1C=np.array(X_C1C))
        n_views = self.observations.num_views
        if self.setup == "camera-only":
            X_C1T = np.full((n_views, 4, 4), np.nan)
            for i in self.used_views:
                R, t, _ = self._pose_from_x(x, f"X_C1T[{i}]")
                X_C1T[i] = make_pose(R, t)
            estimate.X_C1T = X_C1T
        else:
            R, t, _ = self._pose_from_x(x, self.rc_name)
            estimate.X_RC1 = make_pose(R, t)
            R, t, _ = self._pose_from_x(x, self.st_name)
            estimate.X_ST = make_pose(R, t)
            estimate.X_C1T = np.einsum("ij,njk,kl->nil", invert_pose(estimate.X_RC1), self.X_A, estimate.X_ST)
        return estimate

    # ----------------------------------------------------------------------------- model
    def evaluate(self, x, jacobian=False):
        """Residuals (2n,) = predicted - observed pixels, and optionally the Jacobian (2n, P)."""
        n = self.num_observations
        p_T = self.p_T
        if self.setup == "camera-only":
            R_views = np.zeros((len(self.used_views), 3, 3))
            t_views = np.zeros((len(self.used_views), 3))
            w_views = np.zeros((len(self.used_views), 3))
            for slot, i in enumerate(self.used_views):
                R_views[slot], t_views[slot], w_views[slot] = self._pose_from_x(x, f"X_C1T[{i}]")
            slots = self.view_slots[self.i_index]
            p_1 = np.einsum("nij,nj->ni", R_views[slots], p_T) + t_views[slots]
        else:
            R_rc, t_rc, w_rc = self._pose_from_x(x, self.rc_name)
            R_st, t_st, w_st = self._pose_from_x(x, self.st_name)
            X_A = self.X_A[self.i_index]
            q = p_T @ R_st.T + t_st
            s = np.einsum("nij,nj->ni", X_A[:, :3, :3], q) + X_A[:, :3, 3]
            p_1 = (s - t_rc) @ R_rc
        p_k = p_1.copy()
        camera_rotations = [np.eye(3)]
        camera_data = [None]
        for k in range(1, self.num_cameras):
            R_c, t_c, w_c = self._pose_from_x(x, f"X_C1C{k + 1}")
            rows = self.k_index == k
            p_k[rows] = (p_1[rows] - t_c) @ R_c
            camera_rotations.append(R_c)
            camera_data.append((rows, R_c, t_c, w_c))
        intrinsics = np.array([self.intrinsics(x, k) for k in range(self.num_cameras)])[self.k_index]
        alpha, beta, gamma, u0, v0, k1, k2, p1, p2, k3 = intrinsics.T
        Z = p_k[:, 2]
        if np.any(Z <= 1e-9):
            # A point behind a camera: return a large finite residual so the solver backs off.
            Z = np.where(Z <= 1e-9, 1e-9, Z)
        xn = p_k[:, 0] / Z
        yn = p_k[:, 1] / Z
        r2 = xn ** 2 + yn ** 2
        xy = xn * yn
        f = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))  # radial factor (OpenCV's model, camera.distort_normalized)
        xd = xn * f + 2.0 * p1 * xy + p2 * (r2 + 2.0 * xn ** 2)
        yd = yn * f + p1 * (r2 + 2.0 * yn ** 2) + 2.0 * p2 * xy
        u = alpha * xd + gamma * yd + u0
        v = beta * yd + v0
        residuals = np.column_stack([u, v]) - self.uv_observed
        if not jacobian:
            return residuals.ravel()

        J = np.zeros((n, 2, self.num_parameters))
        rows_all = np.arange(n)
        # Intrinsic and distortion columns.
        for k in range(self.num_cameras):
            rows = np.flatnonzero(self.k_index == k)
            s0 = self.intrinsic_start[k]
            J[rows, 0, s0] = xd[rows]
            J[rows, 1, s0 + 1] = yd[rows]
            if self.skew:
                J[rows, 0, s0 + 2] = yd[rows]
                J[rows, 0, s0 + 3] = 1.0
                J[rows, 1, s0 + 4] = 1.0
            else:
                J[rows, 0, s0 + 2] = 1.0
                J[rows, 1, s0 + 3] = 1.0
            d0 = self.distortion_start[k]
            x_r, y_r, r2_r, xy_r = xn[rows], yn[rows], r2[rows], xy[rows]
            # d(xd, yd)/dk1 = (x, y) r2, /dk2 = (x, y) r2^2, /dk3 = (x, y) r2^3,
            # /dp1 = (2xy, r2 + 2y^2), /dp2 = (r2 + 2x^2, 2xy); then through [[a, g], [0, b]].
            derivatives = {0: (x_r * r2_r, y_r * r2_r), 1: (x_r * r2_r ** 2, y_r * r2_r ** 2),
                           2: (2.0 * xy_r, r2_r + 2.0 * y_r ** 2), 3: (r2_r + 2.0 * x_r ** 2, 2.0 * xy_r),
                           4: (x_r * r2_r ** 3, y_r * r2_r ** 3)}
            for column, coefficient in enumerate(self.free_distortion, start=d0):
                dxd, dyd = derivatives[coefficient]
                J[rows, 0, column] = alpha[rows] * dxd + gamma[rows] * dyd
                J[rows, 1, column] = beta[rows] * dyd
        # d(uv)/d(p_k): K_d (2x2) @ D_dist (2x2) @ D_norm (2x3).
        fp = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d f / d r2
        D_dist = np.empty((n, 2, 2))
        D_dist[:, 0, 0] = f + 2.0 * xn ** 2 * fp + 2.0 * p1 * yn + 6.0 * p2 * xn
        D_dist[:, 0, 1] = 2.0 * xy * fp + 2.0 * p1 * xn + 2.0 * p2 * yn
        D_dist[:, 1, 0] = D_dist[:, 0, 1]
        D_dist[:, 1, 1] = f + 2.0 * yn ** 2 * fp + 6.0 * p1 * yn + 2.0 * p2 * xn
        K_d = np.zeros((n, 2, 2))
        K_d[:, 0, 0] = alpha
        K_d[:, 0, 1] = gamma
        K_d[:, 1, 1] = beta
        D_norm = np.zeros((n, 2, 3))
        D_norm[:, 0, 0] = 1.0 / Z
        D_norm[:, 1, 1] = 1.0 / Z
        D_norm[:, 0, 2] = -xn / Z
        D_norm[:, 1, 2] = -yn / Z
        G_k = K_d @ D_dist @ D_norm  # d(uv)/d(p_k), (n, 2, 3)
        G_1 = G_k.copy()  # d(uv)/d(p_1)
        for k in range(1, self.num_cameras):
            rows, R_c, t_c, w_c = camera_data[k]
            block = self.pose_blocks[f"X_C1C{k + 1}"]
            G_1[rows] = G_k[rows] @ R_c.T
            # p_k = exp(w)^T u, u = R_ref^T (p_1 - t): dp_k/dw = exp(w)^T [u]x J_r(-w).
            u_vec = (p_1[rows] - t_c) @ block.R_ref
            E_T = rotation_from_rotvec(w_c).T
            dpk_dw = np.einsum("ij,njk->nik", E_T, _skew_batch(u_vec)) @ _right_jacobian(-w_c)
            J[rows, :, block.start:block.start + 3] = G_k[rows] @ dpk_dw
            J[rows, :, block.start + 3:block.start + 6] = G_k[rows] @ (-R_c.T)
        if self.setup == "camera-only":
            M_skew = _skew_batch(p_T)
            Jr_views = np.array([_right_jacobian(w) for w in w_views])
            dp1_dw = -np.einsum("nij,njk->nik", R_views[slots] @ M_skew, Jr_views[slots])
            columns = self.first_view_start + 6 * slots
            block_w = G_1 @ dp1_dw
            for c in range(3):
                J[rows_all, :, columns + c] = block_w[:, :, c]
                J[rows_all, :, columns + 3 + c] = G_1[:, :, c]
        else:
            block_rc = self.pose_blocks[self.rc_name]
            block_st = self.pose_blocks[self.st_name]
            u_vec = (s - t_rc) @ block_rc.R_ref
            E_T = rotation_from_rotvec(w_rc).T
            dp1_dw = np.einsum("ij,njk->nik", E_T, _skew_batch(u_vec)) @ _right_jacobian(-w_rc)
            J[:, :, block_rc.start:block_rc.start + 3] = G_1 @ dp1_dw
            J[:, :, block_rc.start + 3:block_rc.start + 6] = G_1 @ (-R_rc.T)
            G_q = G_1 @ R_rc.T @ X_A[:, :3, :3]  # d(uv)/dq, (n, 2, 3)
            dq_dw = -(R_st @ _skew_batch(p_T)) @ _right_jacobian(w_st)
            J[:, :, block_st.start:block_st.start + 3] = G_q @ dq_dw
            J[:, :, block_st.start + 3:block_st.start + 6] = G_q
        return residuals.ravel(), J.reshape(2 * n, self.num_parameters)

    def residuals(self, x):
        """Residuals (2n,) in pixels (predicted - observed)."""
        return self.evaluate(x)

    def jacobian(self, x):
        """Analytic Jacobian (2n, P) of :meth:`residuals`."""
        return self.evaluate(x, jacobian=True)[1]

    def sparsity(self):
        """Block sparsity (2n, P) of the Jacobian as a scipy sparse matrix (for ``jac_sparsity``).

        Intrinsics and distortion of camera k touch only camera k's rows; X_C1Ck only camera k's
        rows; a per-view target pose only its view's rows; X_RC1 and X_ST every row.
        """
        pattern = lil_matrix((self.num_residuals, self.num_parameters), dtype=int)
        for o in range(self.num_observations):
            k, i = self.k_index[o], self.i_index[o]
            columns = list(range(self.intrinsic_start[k], self.intrinsic_start[k] + (5 if self.skew else 4)))
            columns += [self.distortion_start[k] + c for c in range(len(self.free_distortion))]
            if k > 0:
                start = self.pose_blocks[f"X_C1C{k + 1}"].start
                columns += list(range(start, start + 6))
            if self.setup == "camera-only":
                start = self.pose_blocks[f"X_C1T[{i}]"].start
                columns += list(range(start, start + 6))
            else:
                for name in (self.rc_name, self.st_name):
                    start = self.pose_blocks[name].start
                    columns += list(range(start, start + 6))
            pattern[2 * o, columns] = 1
            pattern[2 * o + 1, columns] = 1
        return pattern.tocsr()

    def normal_inverse(self, J, weights=None, rtol=UNDETERMINED_RTOL):
        """``(J' W J)^-1`` (P, P) on the directions the data determine, and which parameters they miss.

        Computed from the SVD of the column-scaled ``W^1/2 J`` (each column divided by its
        norm, so that pixels, radians and metres compare). A singular value below ``rtol``
        times the largest is a direction the data do not determine (a gauge freedom, a camera
        that sees no corner, a motion without rotation): it is left out of the inverse, and a
        parameter with more than ``NULL_SHARE`` of its (scaled) unit vector in those directions
        is *undetermined*: its variance is ``inf`` and its covariances NaN (a pseudo-inverse
        would report a small, meaningless number for it). The threshold 1e-8 sits between
        exact null directions (~1e-16 of the largest: a camera that sees no corner, a robot
        motion without rotation) and the weakest determined direction of the thesis geometry
        (2.3e-4, with k1, k2 free); a weak but determined direction keeps its large, finite std.

        Parameters
        ----------
        J : numpy.ndarray, shape (R, P)
            Jacobian of the residuals.
        weights : numpy.ndarray, shape (R,), optional
            Non-negative weight of each residual (default 1).
        rtol : float
            Relative singular-value threshold of the null space.

        Returns
        -------
        (numpy.ndarray (P, P), numpy.ndarray (P,) of bool, int)
            The inverse, the undetermined parameters and the numerical rank.
        """
        J = np.asarray(J, dtype=float)
        if weights is not None:
            J = J * np.sqrt(np.clip(np.asarray(weights, dtype=float), 0.0, None))[:, None]
        scale = np.linalg.norm(J, axis=0)
        scale[scale == 0] = 1.0
        _, singular_values, Vt = np.linalg.svd(J / scale, full_matrices=False)
        keep = singular_values > rtol * singular_values[0]
        inverse = (Vt[keep].T / singular_values[keep] ** 2) @ Vt[keep] / np.outer(scale, scale)
        undetermined = (Vt[~keep] ** 2).sum(axis=0) > NULL_SHARE
        inverse[undetermined, :] = np.nan
        inverse[:, undetermined] = np.nan
        inverse[undetermined, undetermined] = np.inf
        return inverse, undetermined, int(keep.sum())

    def covariance(self, J, sigma2, weights=None):
        """``sigma2 (J' W J)^-1`` (P, P); undetermined parameters get ``inf`` variance (:meth:`normal_inverse`)."""
        return sigma2 * self.normal_inverse(J, weights)[0]


def loss_derivatives(residuals, loss="linear", f_scale=1.0):
    """Influence ``psi`` and its slope ``psi'`` of scipy's robust losses, per residual.

    :func:`scipy.optimize.least_squares` minimizes ``1/2 sum rho(f_i^2)`` with
    ``rho(s) = C^2 rho0(s / C^2)``, ``C = f_scale``. Per residual ``f``, with ``z = (f / C)^2``:
    ``psi(f) = d/df (rho(f^2) / 2) = rho0'(z) f`` and ``psi'(f) = rho0'(z) + 2 z rho0''(z)``
    (scipy's Gauss-Newton weight, the square of its Jacobian scaling ``J_scale``). The IRLS
    weight is ``rho0'(z) = psi / f``. Linear loss: ``psi = f``, ``psi' = 1``.

    Parameters
    ----------
    residuals : numpy.ndarray, shape (R,)
        Pixels.
    loss : {"linear", "huber", "soft_l1", "cauchy", "arctan"}
    f_scale : float
        The soft inlier threshold ``C``, pixels.

    Returns
    -------
    (numpy.ndarray (R,), numpy.ndarray (R,), numpy.ndarray (R,))
        ``psi`` (px), ``psi'`` and the IRLS weight ``rho0'``.
    """
    f = np.asarray(residuals, dtype=float)
    if loss not in LOSSES:
        raise CalibrationError(f"loss: expected one of {LOSSES}, got {loss!r}")
    if not f_scale > 0:
        raise CalibrationError(f"f_scale: must be positive (pixels), got {f_scale}")
    z = (f / f_scale) ** 2
    if loss == "linear":
        d1, d2 = np.ones_like(z), np.zeros_like(z)
    elif loss == "huber":
        inlier = z <= 1.0
        safe = np.where(inlier, 1.0, z)
        d1 = np.where(inlier, 1.0, safe ** -0.5)
        d2 = np.where(inlier, 0.0, -0.5 * safe ** -1.5)
    elif loss == "soft_l1":
        d1 = (1.0 + z) ** -0.5
        d2 = -0.5 * (1.0 + z) ** -1.5
    elif loss == "cauchy":
        d1 = 1.0 / (1.0 + z)
        d2 = -1.0 / (1.0 + z) ** 2
    else:  # arctan
        d1 = 1.0 / (1.0 + z ** 2)
        d2 = -2.0 * z / (1.0 + z ** 2) ** 2
    return d1 * f, d1 + 2.0 * z * d2, d1


def robust_covariance(problem, J, residuals, loss="linear", f_scale=1.0):
    """Covariance (P, P) of an M-estimate of eq. (2.8) and the residual scale it implies.

    Derivation. The estimate solves ``sum_i psi(f_i) grad f_i = 0`` (:func:`loss_derivatives`).
    Linearized about the true parameters, ``dx = -(J' D J)^-1 J' psi`` with
    ``D = diag(psi'_i)`` (the Gauss-Newton Hessian of the robust cost, what scipy's scaled
    Jacobian ``J_scale J`` forms), so ``Cov dx = (J'DJ)^-1 J' E[psi psi^T] J (J'DJ)^-1``. With
    i.i.d. pixel errors (Gaussian noise plus a fraction of outliers) ``E[psi psi^T] = E[psi^2] I``
    and ``J'J ~ J'DJ / mean(psi')``, which gives Huber's estimate (Robust Statistics, 1981,
    section 7.6, the second of his three forms)::

        Cov = k s^2 / m (J' D J)^-1,   s^2 = sum psi_i^2 / (R - r),   m = mean(psi'_i),
        k = 1 + (r / R) var(psi') / m^2,

    ``R`` residuals, ``r`` the numerical rank of ``J'DJ`` (the degrees of freedom the data
    determine; :meth:`BundleProblem.normal_inverse`). For the linear loss ``psi = f``,
    ``psi' = 1``, ``k = 1``: the usual ``s^2 (J'J)^-1`` with ``s^2 = |f|^2 / (R - P)``.

    Why this form: an outlier's ``psi`` is ~``C^2 / f`` (Cauchy), so it adds almost nothing to
    ``s^2``, and ``D`` leaves its rows out of the geometry (``psi' <= 0`` is clipped to 0, as
    scipy clips its weights), so outliers concentrated in one view do not count as information.
    Measured on the tests' outlier case (:func:`vfdrake.calibration.montecarlo.std_check`, 100
    draws; median over the 28 parameters of reported std / Monte Carlo spread): this form 1.035
    (0.90-1.19; 400 draws 0.94-1.02), the full sandwich ``(J'DJ)^-1 J' diag(psi^2) J (J'DJ)^-1`` 1.03 (it also
    replaces the linear loss's ``s^2 (J'J)^-1``, which is at the Cramer-Rao bound, by a noisier
    estimate), the IRLS form ``s_w^2 (J' W J)^-1`` with ``W = diag(rho0')`` and
    ``s_w^2 = sum w f^2 / (R - r)`` 1.10 (it counts each outlier as ``C^2`` in ``s_w^2`` and
    takes ``rho0' > psi'`` for the curvature at the inliers), the unweighted ``|f|^2 (J'J)^-1 /
    (R - P)`` 18.7.

    Parameters
    ----------
    problem : BundleProblem
    J : numpy.ndarray, shape (R, P)
    residuals : numpy.ndarray, shape (R,)
        Pixels, at the solution.
    loss, f_scale
        As :func:`bundle_adjust`.

    Returns
    -------
    (numpy.ndarray (P, P), float, numpy.ndarray (P,) of bool)
        Covariance (pixels, rad, m; ``inf`` variance for undetermined parameters), the
        equivalent pixel noise variance ``k s^2 / m^2`` (px^2: the covariance is about that
        variance times ``(J'J)^-1`` of the inliers; for the linear loss the residual variance
        ``s^2``) and the undetermined mask.
    """
    psi, slope, _ = loss_derivatives(residuals, loss, f_scale)
    slope = np.clip(slope, 0.0, None)
    inverse, undetermined, rank = problem.normal_inverse(J, None if loss == "linear" else slope)
    num_residuals = len(residuals)
    dof = num_residuals - rank
    if dof <= 0:
        raise NotEnoughViewsError(f"bundle: {num_residuals} residuals for {rank} determined directions")
    mean_slope = float(slope.mean())
    if not mean_slope > 0:
        raise CalibrationError(f"bundle: every residual is beyond the {loss} loss's inlier range; "
                               "no covariance can be formed")
    correction = 1.0 + rank / num_residuals * float(slope.var()) / mean_slope ** 2
    scale2 = float(psi @ psi) / dof
    return (correction * scale2 / mean_slope * inverse, correction * scale2 / mean_slope ** 2,
            undetermined)


@dataclass
class BundleResult:
    """Outcome of :func:`bundle_adjust`.

    Attributes
    ----------
    estimate : CalibrationEstimate
        The optimized parameters.
    problem : BundleProblem
    x : numpy.ndarray, shape (P,)
    covariance : numpy.ndarray, shape (P, P)
        Of the loss-weighted Jacobian and residuals (:func:`robust_covariance`); for the linear
        loss ``s^2 (J'J)^-1`` with the residual variance ``s^2 = |r|^2 / (2n - P)`` (pixels^2).
        Undetermined parameters have ``inf`` variance and NaN covariances.
    std : dict
        Standard deviation per parameter name (pixels, rad, m; ``inf``: not determined).
    rms_px : float
        Reprojection RMS per corner, ``sqrt(mean(du^2 + dv^2))``.
    sigma_px : float
        Estimated per-coordinate pixel noise ``s`` (robust losses: of the equivalent
        least-squares covariance, :func:`robust_covariance`).
    residuals_px : numpy.ndarray, shape (n, 2)
    seconds : float
        Wall time of the optimization.
    per_camera_rms_px : list of float
        Reprojection RMS per camera, px.
    per_view_rms_px : numpy.ndarray, shape (C, N)
        Reprojection RMS per camera and view, px (NaN: the camera saw no corner of the view).
    undetermined : list of str
        Parameters the data do not determine (``inf`` std; a warning names them).
    loss, f_scale_px
        The loss of the optimization and its inlier scale, px.
    """

    estimate: CalibrationEstimate
    problem: BundleProblem
    x: np.ndarray
    covariance: np.ndarray
    std: dict
    rms_px: float
    sigma_px: float
    residuals_px: np.ndarray
    initial_rms_px: float
    seconds: float
    nfev: int
    success: bool
    message: str
    per_camera_rms_px: list = field(default_factory=list)
    per_view_rms_px: np.ndarray = None
    undetermined: list = field(default_factory=list)
    loss: str = "linear"
    f_scale_px: float = 1.0


def bundle_adjust(observations, initial, skew=True, distortion="none", loss="linear", f_scale_px=1.0,
                  jacobian="analytic", max_nfev=200, tolerance=1e-10, warn_undetermined=True):
    """Joint nonlinear least squares of eq. (2.8) (thesis step 3).

    Parameters
    ----------
    observations : CalibrationObservations
    initial : CalibrationEstimate
        Steps 1-2 estimate (Zhang + hand-target), or any starting point.
    skew : bool
        Estimate gamma (5 intrinsics per camera) or keep ``initial``'s gamma (4 intrinsics).
    distortion : {"none", "k1", "radial", "opencv5"}
        Lens model (:class:`BundleProblem`): none, k1, (k1, k2), or OpenCV's (k1, k2, p1, p2, k3).
    loss : str
        :func:`scipy.optimize.least_squares` loss: "linear" (Gaussian ML), "huber", "soft_l1",
        "cauchy", "arctan"; robust losses down-weight corners beyond ``f_scale_px`` pixels.
    jacobian : {"analytic", "2-point"}
        Analytic Jacobian (default) or scipy finite differences with ``jac_sparsity``.
    warn_undetermined : bool
        Warn (:class:`UndeterminedParametersWarning`) when the data do not determine some
        parameters; ``BundleResult.undetermined`` names them either way.

    Returns
    -------
    BundleResult
    """
    start = time.perf_counter()
    problem = BundleProblem(observations, initial, skew=skew, distortion=distortion)
    x0 = problem.pack(initial)
    initial_residuals = problem.residuals(x0)
    if not np.all(np.isfinite(initial_residuals)):
        raise CalibrationError("bundle: the initial estimate projects corners to non-finite pixels")
    method = "lm" if (loss == "linear" and jacobian == "analytic") else "trf"
    kwargs = dict(method=method, x_scale="jac", xtol=tolerance, ftol=tolerance, gtol=tolerance,
                  max_nfev=max_nfev)
    if method == "trf":
        kwargs.update(loss=loss, f_scale=f_scale_px)
    if jacobian == "analytic":
        solution = least_squares(problem.residuals, x0, jac=problem.jacobian, **kwargs)
    elif jacobian == "2-point":
        kwargs["max_nfev"] = max(max_nfev, 2000)  # lsmr steps are inexact: more iterations
        solution = least_squares(problem.residuals, x0, jac="2-point", jac_sparsity=problem.sparsity(),
                                 tr_solver="lsmr", tr_options={"atol": 1e-12, "btol": 1e-12}, **kwargs)
    else:
        raise CalibrationError(f"jacobian: expected 'analytic' or '2-point', got {jacobian!r}")
    x = solution.x
    for k in range(problem.num_cameras):
        alpha, beta = problem.intrinsics(x, k)[:2]
        if alpha <= 0 or beta <= 0:
            raise CalibrationError(
                f"{observations.camera_names[k]}: the joint optimization converged to a mirrored "
                f"solution (alpha {alpha:.1f}, beta {beta:.1f} px <= 0); the initial estimate is wrong")
    residuals, J = problem.evaluate(x, jacobian=True)
    covariance, sigma2, undetermined = robust_covariance(problem, J, residuals, loss=loss, f_scale=f_scale_px)
    variances = np.diag(covariance)
    std = dict(zip(problem.parameter_names, np.sqrt(np.clip(variances, 0.0, None))))
    undetermined_names = [name for name, flag in zip(problem.parameter_names, undetermined) if flag]
    if undetermined_names and warn_undetermined:
        warnings.warn(f"bundle: the data do not determine {', '.join(undetermined_names)} (std reported as "
                      "inf); add views that constrain them or fix them", UndeterminedParametersWarning,
                      stacklevel=2)
    residuals_px = residuals.reshape(-1, 2)
    squared = (residuals_px ** 2).sum(axis=1)
    per_camera = [float(np.sqrt(squared[problem.k_index == k].mean())) if np.any(problem.k_index == k) else np.nan
                  for k in range(problem.num_cameras)]
    sums = np.zeros((problem.num_cameras, observations.num_views))
    counts = np.zeros_like(sums)
    np.add.at(sums, (problem.k_index, problem.i_index), squared)
    np.add.at(counts, (problem.k_index, problem.i_index), 1.0)
    per_view = np.full_like(sums, np.nan)
    np.sqrt(sums / np.maximum(counts, 1.0), out=per_view, where=counts > 0)
    return BundleResult(
        estimate=problem.unpack(x), problem=problem, x=x, covariance=covariance, std=std,
        rms_px=float(np.sqrt(squared.mean())), sigma_px=float(np.sqrt(sigma2)), residuals_px=residuals_px,
        initial_rms_px=float(np.sqrt((initial_residuals.reshape(-1, 2) ** 2).sum(axis=1).mean())),
        seconds=time.perf_counter() - start, nfev=int(solution.nfev), success=bool(solution.success),
        message=str(solution.message), per_camera_rms_px=per_camera, per_view_rms_px=per_view,
        undetermined=undetermined_names, loss=loss, f_scale_px=float(f_scale_px))


# ------------------------------------------------------------------------------ error metrics
def metric_names(setup, num_cameras):
    """Names of the poses whose errors are reported, e.g. ["X_BC1", "X_C1C2", "X_GT"]."""
    name_rc, name_st = setup_frame_names(setup)
    names = [name_rc] if name_rc else []
    names += [f"X_C1C{k + 1}" for k in range(1, num_cameras)]
    if name_st:
        names.append(name_st)
    return names


def _parameter_errors_to_metrics(problem, deltas, truth_x):
    """Metric samples (dict of (S,) arrays) of parameter errors ``deltas`` (S, P) about ``truth_x``.

    Uses the local rotation parameterization: the rotation error of ``R_ref exp(w)`` against the
    true ``R_ref exp(w_true)`` is ``|w - w_true|`` when ``w_true = 0`` (reference = truth), and the
    translation error is ``|t - t_true|``.
    """
    index = {name: n for n, name in enumerate(problem.parameter_names)}
    metrics = {}
    for k in range(problem.num_cameras):
        cam = f"cam{k + 1}"
        alpha, beta = truth_x[index[f"{cam}_alpha"]], truth_x[index[f"{cam}_beta"]]
        metrics[f"{cam}_alpha_rel_error_pct"] = 100.0 * np.abs(deltas[:, index[f"{cam}_alpha"]]) / alpha
        metrics[f"{cam}_beta_rel_error_pct"] = 100.0 * np.abs(deltas[:, index[f"{cam}_beta"]]) / beta
        if f"{cam}_gamma" in index:
            metrics[f"{cam}_gamma_abs_error"] = np.abs(deltas[:, index[f"{cam}_gamma"]])
        metrics[f"{cam}_principal_point_error_px"] = np.hypot(
            deltas[:, index[f"{cam}_u0"]], deltas[:, index[f"{cam}_v0"]])
    for name in metric_names(problem.setup, problem.num_cameras):
        start = problem.pose_blocks[name].start
        metrics[f"{name}_rotation_error_deg"] = np.degrees(np.linalg.norm(deltas[:, start:start + 3], axis=1))
        metrics[f"{name}_translation_error_mm"] = 1000.0 * np.linalg.norm(deltas[:, start + 3:start + 6], axis=1)
    return metrics


def predicted_mean_abs_errors(problem, covariance, x_reference=None, samples=200000, seed=0):
    """Expected value of each reported error metric for Gaussian parameter errors N(0, covariance).

    The scalar metrics have closed forms (``E|x| = sigma sqrt(2/pi)``); the norms (principal point,
    translation, rotation angle) are averaged over ``samples`` seeded draws of the relevant
    covariance block. Linear in the parameter errors, i.e. first order (exact for the
    Cramer-Rao bound's Gaussian approximation). A metric of an undetermined parameter (``inf``
    variance) is ``inf``.

    Returns
    -------
    dict
        Same keys as :func:`vfdrake.calibration.pipeline.compare_with_truth` (without rms/wall time).
    """
    x_reference = problem.pack(problem.initial) if x_reference is None else x_reference
    rng = np.random.default_rng(seed)
    determined = np.isfinite(np.diag(covariance))
    deltas = np.full((samples, problem.num_parameters), np.inf)  # undetermined: infinite error
    deltas[:, determined] = rng.multivariate_normal(
        np.zeros(int(determined.sum())), covariance[np.ix_(determined, determined)], size=samples, method="svd")
    return {name: float(values.mean()) for name, values in
            _parameter_errors_to_metrics(problem, deltas, x_reference).items()}


@dataclass
class CramerRaoBound:
    """Cramer-Rao bound of the joint calibration for one geometry.

    Attributes
    ----------
    covariance : numpy.ndarray, shape (P, P)
        ``sigma^2 (J'J)^-1`` with J evaluated at the true parameters (pixels, rad, m).
    parameter_names : list of str
    std : dict
        Square roots of the diagonal by parameter name.
    mean_abs_errors : dict
        CRB-predicted mean absolute value of each reported error metric
        (:func:`predicted_mean_abs_errors`).
    """

    covariance: np.ndarray
    parameter_names: list
    std: dict
    mean_abs_errors: dict
    sigma_px: float


def cramer_rao_bound(observations, truth, sigma_px, skew=True, distortion="none", samples=200000, seed=0):
    """Cramer-Rao bound ``sigma^2 (J'J)^-1`` at the true parameters for i.i.d. pixel noise sigma.

    The Jacobian of eq. (2.8) depends only on the geometry (true parameters, robot poses, which
    corners are seen), not on the noisy pixel values, so ``observations`` may be noisy or exact.
    Any unbiased estimator (the ML estimate of :func:`bundle_adjust` asymptotically is one) has
    covariance >= this bound; the reported metric expectations follow from it by
    :func:`predicted_mean_abs_errors`.

    Parameters
    ----------
    observations : CalibrationObservations
    truth : CalibrationEstimate
        True parameters (the reference rotations of the parameterization).
    sigma_px : float
        Standard deviation of the pixel noise per coordinate.
    """
    problem = BundleProblem(observations, truth, skew=skew, distortion=distortion)
    x_truth = problem.pack(truth)
    _, J = problem.evaluate(x_truth, jacobian=True)
    covariance = problem.covariance(J, float(sigma_px) ** 2)
    std = dict(zip(problem.parameter_names, np.sqrt(np.clip(np.diag(covariance), 0.0, None))))
    mean_abs = predicted_mean_abs_errors(problem, covariance, x_truth, samples=samples, seed=seed)
    return CramerRaoBound(covariance=covariance, parameter_names=list(problem.parameter_names), std=std,
                          mean_abs_errors=mean_abs, sigma_px=float(sigma_px))
