"""Data containers and error types shared by the calibration modules (no Drake import).

Frames (thesis Figure 2.1, Drake monogram notation):

* ``B`` robot base (= world W), ``G`` gripper (tool flange), ``T`` calibration target
  (chessboard, z = 0 on the board plane), ``C1``, ``C2`` the cameras.
* Eye-to-hand (the thesis): cameras fixed, target on the gripper. The constant unknowns are
  ``X_BC1`` (thesis ``T_b^c1`` is its inverse ``X_C1B``), ``X_C1C2`` (thesis ``T_c2^c1`` is ``X_C1C2``)
  and ``X_GT`` (thesis ``T_g^t`` is ``X_TG``).
* Eye-in-hand: camera(s) on the gripper, target fixed in the base frame. The constant unknowns are
  ``X_GC1`` (the hand-eye transform), ``X_C1C2`` and ``X_BT``.
* Camera-only: no robot poses; the per-view target poses ``X_C1T`` are free.

Both robot setups share one projection chain ``p_C1 = X_C1R A_i X_ST p_T`` with a fixed
"reference" frame R that holds the cameras and a "support" frame S that holds the target:
eye-to-hand R = B, S = G, ``A_i = X_BG_i``; eye-in-hand R = G, S = B, ``A_i = X_GB_i``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import BadInputError
from ..geometry import check_pose, invert_pose

__all__ = [
    "SETUPS", "CalibrationError", "ObservationFormatError", "NotEnoughViewsError",
    "RankDeficientPosesError", "DegenerateViewsError", "CalibrationObservations",
    "CalibrationEstimate", "setup_frame_names",
]

#: Supported calibration setups.
SETUPS = ("eye-to-hand", "eye-in-hand", "camera-only")


class CalibrationError(BadInputError):
    """Base class of every calibration input or estimation error: an expected failure of the
    data a user gave (too few or degenerate views, robot poses without rotations, malformed
    observations), so every command reports it as bad input (:class:`vfdrake.errors.BadInputError`,
    a ``ValueError``): one ``error:`` line, exit 2, ``metrics.json`` with what was measured."""


class ObservationFormatError(CalibrationError):
    """An observation array or file field has the wrong shape, type or values."""


class NotEnoughViewsError(CalibrationError, BadInputError):
    """Fewer usable views than the estimation needs (3 per camera for Zhang's method).

    Bad input (:class:`vfdrake.errors.BadInputError`): the views a user gave (images, corners,
    poses) are too few; ``vfdrake calibrate`` prints one ``error:`` line, exits 2 and keeps
    ``metrics.json`` (with what was read)."""


class RankDeficientPosesError(CalibrationError):
    """Robot poses without enough rotation diversity: AX = XB is rank deficient."""


class DegenerateViewsError(CalibrationError):
    """The views do not determine the camera (e.g. all boards parallel)."""


def setup_frame_names(setup):
    """Names of the two constant unknown poses of a robot setup.

    Returns
    -------
    (str, str)
        ``("X_BC1", "X_GT")`` for eye-to-hand, ``("X_GC1", "X_BT")`` for eye-in-hand,
        ``(None, None)`` for camera-only.
    """
    if setup == "eye-to-hand":
        return "X_BC1", "X_GT"
    if setup == "eye-in-hand":
        return "X_GC1", "X_BT"
    if setup == "camera-only":
        return None, None
    raise CalibrationError(f"setup: unknown setup {setup!r}; expected one of {SETUPS}")


@dataclass
class CalibrationObservations:
    """Chessboard corner observations of C cameras in N views (DESIGN.md section 4).

    Attributes
    ----------
    object_points : numpy.ndarray, shape (M, 3)
        Corners in the target frame T, metres, z = 0, row-major board order.
    image_points : numpy.ndarray, shape (C, N, M, 2)
        Pixel coordinates (OpenCV convention); NaN where a corner or a view is missing.
    image_size : tuple of int
        (width, height) in pixels.
    X_BG : numpy.ndarray, shape (N, 4, 4), optional
        Gripper pose in the robot base per view (forward kinematics); required unless
        ``setup == "camera-only"``.
    setup : str
        "eye-to-hand", "eye-in-hand" or "camera-only".
    view_names : list of str, optional
        One name per view (e.g. image file names), used in error messages.
    camera_names : list of str, optional
        One name per camera, default "cam1", "cam2", ...
    """

    object_points: np.ndarray
    image_points: np.ndarray
    image_size: tuple
    X_BG: np.ndarray | None = None
    setup: str = "eye-to-hand"
    view_names: list = field(default_factory=list)
    camera_names: list = field(default_factory=list)

    def __post_init__(self):
        self.object_points = np.asarray(self.object_points, dtype=float)
        if self.object_points.ndim != 2 or self.object_points.shape[1] != 3:
            raise ObservationFormatError(
                f"object_points: expected shape (M, 3), got {self.object_points.shape}")
        if not np.all(np.isfinite(self.object_points)):
            raise ObservationFormatError("object_points: contains NaN or infinite values")
        if np.abs(self.object_points[:, 2]).max() > 1e-9:
            raise ObservationFormatError("object_points: the target must be planar with z = 0")
        image_points = np.asarray(self.image_points, dtype=float)
        if image_points.ndim == 3:  # one camera given as (N, M, 2)
            image_points = image_points[None]
        if image_points.ndim != 4 or image_points.shape[3] != 2:
            raise ObservationFormatError(
                f"image_points: expected shape (C, N, M, 2), got {image_points.shape}")
        if image_points.shape[2] != self.object_points.shape[0]:
            raise ObservationFormatError(
                f"image_points: {image_points.shape[2]} corners per view but object_points has "
                f"{self.object_points.shape[0]}")
        if np.any(np.isinf(image_points)):
            raise ObservationFormatError("image_points: contains infinite values (use NaN for missing)")
        # A corner is missing if either coordinate is NaN.
        missing = np.isnan(image_points).any(axis=-1)
        image_points[missing] = np.nan
        self.image_points = image_points
        size = np.asarray(self.image_size).reshape(-1)
        if size.shape != (2,) or np.any(size <= 0):
            raise ObservationFormatError(f"image_size: expected [width, height] > 0, got {self.image_size}")
        self.image_size = (int(size[0]), int(size[1]))
        if self.setup not in SETUPS:
            raise ObservationFormatError(f"setup: unknown setup {self.setup!r}; expected one of {SETUPS}")
        if self.X_BG is not None:
            X_BG = np.asarray(self.X_BG, dtype=float)
            if X_BG.ndim != 3 or X_BG.shape[1:] != (4, 4):
                raise ObservationFormatError(f"X_BG: expected shape (N, 4, 4), got {X_BG.shape}")
            if X_BG.shape[0] != self.num_views:
                raise ObservationFormatError(
                    f"X_BG: {X_BG.shape[0]} robot poses but image_points has {self.num_views} views")
            for i, X in enumerate(X_BG):
                check_pose(X, name=f"X_BG[{i}] ({self.view_name(i)})", tol=1e-5)
            self.X_BG = X_BG
        elif self.setup != "camera-only":
            raise ObservationFormatError(
                f"X_BG: setup {self.setup!r} needs robot poses X_BG (N, 4, 4); "
                "use setup 'camera-only' without robot poses")
        self.view_names = list(self.view_names) if self.view_names else [
            f"view {i}" for i in range(self.num_views)]
        if len(self.view_names) != self.num_views:
            raise ObservationFormatError(
                f"view_names: {len(self.view_names)} names for {self.num_views} views")
        self.camera_names = list(self.camera_names) if self.camera_names else [
            f"cam{k + 1}" for k in range(self.num_cameras)]
        if len(self.camera_names) != self.num_cameras:
            raise ObservationFormatError(
                f"camera_names: {len(self.camera_names)} names for {self.num_cameras} cameras")

    @property
    def num_cameras(self):
        """Number of cameras C."""
        return self.image_points.shape[0]

    @property
    def num_views(self):
        """Number of views N."""
        return self.image_points.shape[1]

    @property
    def num_corners(self):
        """Number of target corners M."""
        return self.object_points.shape[0]

    def view_name(self, i):
        """Name of view i (file name when loaded from images)."""
        return self.view_names[i] if self.view_names else f"view {i}"

    def valid_mask(self):
        """Boolean (C, N, M): True where a corner was observed."""
        return ~np.isnan(self.image_points[..., 0])

    def views_seen(self, camera, min_corners=6):
        """Indices of the views in which ``camera`` sees at least ``min_corners`` corners."""
        counts = self.valid_mask()[camera].sum(axis=1)
        return np.flatnonzero(counts >= min_corners)

    def X_robot(self):
        """Per-view robot motion ``A_i`` of the projection chain (N, 4, 4).

        ``X_BG`` for eye-to-hand, ``X_GB = X_BG^-1`` for eye-in-hand, None for camera-only.
        """
        if self.setup == "camera-only" or self.X_BG is None:
            return None
        if self.setup == "eye-to-hand":
            return self.X_BG
        return invert_pose(self.X_BG)

    def subset(self, views):
        """Observations restricted to the given view indices (keeps names and poses)."""
        views = np.asarray(views, dtype=int)
        return CalibrationObservations(
            object_points=self.object_points, image_points=self.image_points[:, views],
            image_size=self.image_size,
            X_BG=None if self.X_BG is None else self.X_BG[views], setup=self.setup,
            view_names=[self.view_names[i] for i in views], camera_names=self.camera_names)

    def cameras(self, cameras):
        """Observations of a subset of the cameras (e.g. ``[0]`` for mono)."""
        cameras = np.asarray(cameras, dtype=int)
        return CalibrationObservations(
            object_points=self.object_points, image_points=self.image_points[cameras],
            image_size=self.image_size, X_BG=self.X_BG, setup=self.setup,
            view_names=self.view_names, camera_names=[self.camera_names[k] for k in cameras])


@dataclass
class CalibrationEstimate:
    """One set of calibration parameters (the "before" or the "after" estimate).

    Attributes
    ----------
    setup : str
    K : list of numpy.ndarray, each (3, 3)
        Intrinsics per camera (OpenCV pixel convention; ``K[0, 1]`` is the skew gamma).
    dist : list of numpy.ndarray, each (5,) (or a prefix of it)
        Lens distortion per camera, OpenCV's [k1, k2, p1, p2, k3] (zeros for the pinhole model);
        a shorter vector means the rest are 0 (:func:`vfdrake.camera.distortion_coefficients`).
    X_C1C : numpy.ndarray, shape (C, 4, 4)
        Pose of camera k in camera 1 (``X_C1C[0]`` is the identity; ``X_C1C[1]`` is X_C1C2).
    X_RC1 : numpy.ndarray, shape (4, 4) or None
        Camera 1 in the robot reference frame: X_BC1 (eye-to-hand) or X_GC1 (eye-in-hand).
    X_ST : numpy.ndarray, shape (4, 4) or None
        Target in its support frame: X_GT (eye-to-hand) or X_BT (eye-in-hand).
    X_C1T : numpy.ndarray, shape (N, 4, 4) or None
        Target pose in camera 1 per view (free parameters for camera-only; NaN for views
        that no camera sees).
    """

    setup: str
    K: list
    dist: list
    X_C1C: np.ndarray
    X_RC1: np.ndarray | None = None
    X_ST: np.ndarray | None = None
    X_C1T: np.ndarray | None = None

    @property
    def num_cameras(self):
        return len(self.K)

    @property
    def X_C1C2(self):
        """Pose of camera 2 in camera 1 (4, 4); raises for a single camera."""
        if len(self.X_C1C) < 2:
            raise CalibrationError("X_C1C2: this calibration has a single camera")
        return self.X_C1C[1]

    @property
    def X_BC1(self):
        """Camera 1 in the robot base (eye-to-hand only)."""
        if self.setup != "eye-to-hand":
            raise CalibrationError(f"X_BC1: not a constant of setup {self.setup!r}")
        return self.X_RC1

    @property
    def X_GT(self):
        """Target in the gripper (eye-to-hand only)."""
        if self.setup != "eye-to-hand":
            raise CalibrationError(f"X_GT: not a constant of setup {self.setup!r}")
        return self.X_ST

    @property
    def X_GC1(self):
        """Camera 1 in the gripper (eye-in-hand only)."""
        if self.setup != "eye-in-hand":
            raise CalibrationError(f"X_GC1: not a constant of setup {self.setup!r}")
        return self.X_RC1

    @property
    def X_BT(self):
        """Target in the robot base (eye-in-hand only)."""
        if self.setup != "eye-in-hand":
            raise CalibrationError(f"X_BT: not a constant of setup {self.setup!r}")
        return self.X_ST

    def named_poses(self):
        """Dict of the constant poses by name, e.g. {"X_BC1", "X_C1C2", "X_GT"} (4x4 each)."""
        poses = {}
        name_rc, name_st = setup_frame_names(self.setup)
        if name_rc is not None and self.X_RC1 is not None:
            poses[name_rc] = self.X_RC1
        for k in range(1, len(self.X_C1C)):
            poses[f"X_C1C{k + 1}"] = self.X_C1C[k]
        if name_st is not None and self.X_ST is not None:
            poses[name_st] = self.X_ST
        return poses

    def camera_pose_in_reference(self, k):
        """Pose of camera k in the robot reference frame R (X_BCk or X_GCk); None for camera-only."""
        if self.X_RC1 is None:
            return None
        return self.X_RC1 @ self.X_C1C[k]

    def copy(self):
        """Deep copy."""
        return CalibrationEstimate(
            setup=self.setup, K=[np.array(K, dtype=float) for K in self.K],
            dist=[np.array(d, dtype=float) for d in self.dist], X_C1C=np.array(self.X_C1C, dtype=float),
            X_RC1=None if self.X_RC1 is None else np.array(self.X_RC1, dtype=float),
            X_ST=None if self.X_ST is None else np.array(self.X_ST, dtype=float),
            X_C1T=None if self.X_C1T is None else np.array(self.X_C1T, dtype=float))
