"""Calibration files (DESIGN.md section 4): ``corners.npz``, ``calibration.yaml``, image folders.

* ``corners.npz``: ``object_points`` (M, 3) target frame, metres, z = 0; ``image_points``
  (C, N, M, 2) pixels, NaN where missing; ``X_BG`` (N, 4, 4) optional; ``image_size`` [w, h];
  ``setup`` string; optional ``view_names``, ``camera_names``.
* ``calibration.yaml`` (ours; SI units, poses ``X_AB`` = pose of frame B in frame A as 4x4 lists
  of rows, OpenCV's pixel convention: pixel centres at integers). Schema:

  - ``setup``: "eye-to-hand" (default), "eye-in-hand" or "camera-only".
  - ``image_size``: [width, height], px (optional when every camera has an ``intrinsics_file``
    that gives it).
  - ``cameras``: a list, camera 1 first; each entry has ``name``; either ``K`` (3x3
    [[alpha, gamma, u0], [0, beta, v0], [0, 0, 1]], px) with optional ``dist`` (up to 5:
    [k1, k2, p1, p2, k3], the rest 0), or ``intrinsics_file`` (an OpenCV ``cv::FileStorage`` or a
    ROS ``camera_info`` file, path relative to calibration.yaml's folder:
    :func:`read_camera_intrinsics`; its image size must be ``image_size``), not both; ``X_C1C``
    (the camera in camera 1; the identity for camera 1; optional for camera 2 when ``X_C1C2``
    is given); ``X_BC`` (eye-to-hand) or ``X_GC`` (eye-in-hand), written for reading only.
  - ``X_C1C2``: camera 2 in camera 1. ``X_BC1`` (eye-to-hand) or ``X_GC1`` (eye-in-hand):
    camera 1 in the robot base / gripper; ``X_GT`` (eye-to-hand) or ``X_BT`` (eye-in-hand): the
    target on the gripper / in the base.
  - ``rms_px``: reprojection RMS, px; ``std``: standard deviations per camera (``alpha_px``, ...,
    ``k1``, ``k2``, ``p1``, ``p2``, ``k3`` for the estimated coefficients) and per pose
    (``rotation_rad``, ``translation_m``). ``length_unit``: present when the translations are not
    metres (a camera-only board given in its own unit, e.g. ``--square 1``). Other keys are ignored.
  - Checked when read (:func:`read_calibration_yaml`): focal lengths in pixels (0.1-100 times the
    image's larger side), translations within 10 m unless ``length_unit`` is given (millimetres
    are named), and duplicates that agree within 0.1 mm / 1e-4 rad: camera 2's ``X_C1C`` with
    ``X_C1C2``, each camera's read-only ``X_BC`` / ``X_GC`` with ``X_BC1 X_C1C`` / ``X_GC1 X_C1C``.

* ``opencv/cameraN.yml``, ``ros/cameraN.yaml``: each camera for OpenCV and ROS
  (:func:`export_camera_files`, ``vfdrake calibrate --export opencv,ros``); read back with
  :func:`read_camera_intrinsics` (``intrinsics_file`` above).
* Image folders of a real rig: ``DIR/cam1/*.png|jpg``, optional ``DIR/cam2/*``, optional
  ``DIR/poses.txt`` (one row-major 4x4 gripper-in-base pose ``X_BG`` per view, 16 numbers a line,
  translation in m or mm as the caller says). Views pair by sorted file name.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
import cv2

from ..camera import distortion_coefficients
from ..errors import BadInputError, millimetre_hint, one_line
from ..geometry import check_pose, orthonormalize
from .corners import (detect_chessboard_corners, is_symmetric_pattern, largest_pattern_found,
                      resolve_corner_order, resolve_orders_with_robot_poses)
from .observations import (SETUPS, CalibrationError, CalibrationEstimate, CalibrationObservations,
                           NotEnoughViewsError, ObservationFormatError, setup_frame_names)
from .pipeline import chessboard_object_points

__all__ = [
    "CalibrationFileError", "IMAGE_SUFFIXES", "save_corners_npz", "load_corners_npz", "write_calibration_yaml",
    "read_calibration_yaml", "check_calibration_for_cameras", "load_calibration", "read_poses_txt", "ImageFolderReport",
    "load_image_folder", "image_folder_setup", "image_file_damage", "EXPORT_FORMATS", "export_camera_files",
    "read_camera_intrinsics",
]

class CalibrationFileError(ObservationFormatError, BadInputError):
    """A calibration input file (corners.npz, calibration.yaml, poses.txt, image folder) is
    malformed; the message names the file (and line), the field and what was expected."""


#: Largest plausible gripper distance from the robot base in poses.txt, m (larger: mm given as m).
MAX_POSE_DISTANCE_M = 5.0
#: Poses read as mm whose grippers all lie within this of the base were written in metres, m.
MIN_POSE_SPREAD_M = 0.01

#: Plausible focal lengths alpha, beta of K as multiples of the image's larger side (0.1: a
#: 157-degree field of view; 100: 0.6 degrees), and in pixels when the image size is unknown.
FOCAL_RANGE_IMAGE_SIDES = (0.1, 100.0)
FOCAL_RANGE_PX = (10.0, 1.0e6)
#: Largest plausible translation of a calibration.yaml pose (a camera from the robot base, a
#: camera from camera 1, the target on the gripper), m; larger: millimetres given as metres.
MAX_CALIBRATION_TRANSLATION_M = 10.0
#: How far two poses of calibration.yaml that must be the same may differ (X_C1C2 vs camera 2's
#: X_C1C; a camera's X_BC, written for reading only, vs X_BC1 X_C1C): m and rad.
DUPLICATE_POSE_TOLERANCE = (1e-4, 1e-4)

#: Views per camera in which :func:`load_image_folder` looks for a larger board than ``pattern``.
PATTERN_CHECK_VIEWS = 2

#: File suffixes read as images (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


# ------------------------------------------------------------------------------ corners.npz
def save_corners_npz(path, observations: CalibrationObservations):
    """Write observations to ``corners.npz`` (DESIGN.md section 4)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = dict(object_points=observations.object_points, image_points=observations.image_points,
                  image_size=np.array(observations.image_size, dtype=int), setup=np.array(observations.setup),
                  view_names=np.array(observations.view_names), camera_names=np.array(observations.camera_names))
    if observations.X_BG is not None:
        arrays["X_BG"] = observations.X_BG
    np.savez(path, **arrays)
    return path


def load_corners_npz(path, setup=None):
    """Read ``corners.npz`` into :class:`CalibrationObservations`; errors name the file and field.

    Parameters
    ----------
    path : str or Path
    setup : str, optional
        Override the file's ``setup`` (default "eye-to-hand" with poses, "camera-only" without).
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationFileError(f"{path}: file not found")
    expected = "expected the NumPy .npz archive of corners that `vfdrake calibrate` writes (numpy.savez)"
    with open(path, "rb") as stream:
        head = stream.read(6)
    if head == b"\x93NUMPY":
        raise CalibrationFileError(f"{path}: a single NumPy array (.npy), not an .npz archive: {expected}")
    if not head.startswith(b"PK"):
        kind = "an empty file" if not head else ("a text file" if _looks_like_text(path) else "not a zip archive")
        raise CalibrationFileError(f"{path}: not an .npz file ({kind}): {expected}")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as error:  # noqa: BLE001 - any unreadable file
        raise CalibrationFileError(f"{path}: not a readable .npz file ({one_line(error)}): {expected}") from None
    with data:
        for key in ("object_points", "image_points", "image_size"):
            if key not in data.files:
                raise CalibrationFileError(f"{path}: missing field '{key}' (has {sorted(data.files)})")
        X_BG = data["X_BG"] if "X_BG" in data.files else None
        file_setup = str(data["setup"]) if "setup" in data.files else None
        setup = setup or file_setup or ("eye-to-hand" if X_BG is not None else "camera-only")
        kwargs = dict(object_points=data["object_points"], image_points=data["image_points"],
                      image_size=tuple(np.asarray(data["image_size"]).ravel().tolist()), X_BG=X_BG,
                      setup=setup)
        if "view_names" in data.files:
            kwargs["view_names"] = [str(s) for s in data["view_names"]]
        if "camera_names" in data.files:
            kwargs["camera_names"] = [str(s) for s in data["camera_names"]]
    try:
        observations = CalibrationObservations(**kwargs)
    except ValueError as error:  # ObservationFormatError, or a non-rigid X_BG (check_pose)
        raise CalibrationFileError(f"{path}: {error}") from None
    if observations.X_BG is not None and len(observations.X_BG):
        reach = np.linalg.norm(observations.X_BG[:, :3, 3], axis=1)
        i = int(np.argmax(reach))
        if reach[i] > MAX_POSE_DISTANCE_M:
            raise CalibrationFileError(
                f"{path}: X_BG[{i}] ({observations.view_name(i)}): a gripper {reach[i]:g} m from the robot base is "
                f"implausible (expected within {MAX_POSE_DISTANCE_M:g} m; corners.npz is in metres)"
                f"{millimetre_hint(reach[i], MAX_POSE_DISTANCE_M)}")
    return observations


def _looks_like_text(path, size=512):
    """Whether the first bytes of ``path`` decode as UTF-8 text without control characters."""
    with open(path, "rb") as stream:
        head = stream.read(size)
    text = head.decode("utf-8", errors="ignore")  # (a character cut at the end is no binary byte)
    return bool(text) and all(c.isprintable() or c in "\r\n\t" for c in text)


# ------------------------------------------------------------------------------ calibration.yaml
def _matrix(M):
    return [[float(v) for v in row] for row in np.asarray(M, dtype=float)]


def _std_tree(std, setup, num_cameras):
    """Nest the flat parameter std dict into cameras / poses (units in the key names)."""
    if not std:
        return None
    tree = {}
    for k in range(num_cameras):
        cam = f"cam{k + 1}"
        entry = {}
        for name in ("alpha", "beta", "gamma", "u0", "v0"):
            if f"{cam}_{name}" in std:
                entry[f"{name}_px"] = float(std[f"{cam}_{name}"])
        for name in ("k1", "k2", "p1", "p2", "k3"):
            if f"{cam}_{name}" in std:
                entry[name] = float(std[f"{cam}_{name}"])
        tree[cam] = entry
    for prefix in sorted({key.rsplit("_", 1)[0] for key in std if key.startswith("X_") and "[" not in key}):
        tree[prefix] = {
            "rotation_rad": [float(std[f"{prefix}_r{a}"]) for a in "xyz"],
            "translation_m": [float(std[f"{prefix}_t{a}"]) for a in "xyz"],
        }
    return tree


def write_calibration_yaml(path, result, camera_names=None, image_size=None, extra=None):
    """Write ``calibration.yaml`` from a CalibrationResult (or a CalibrationEstimate).

    Parameters
    ----------
    path : str or Path
    result : CalibrationResult or CalibrationEstimate
    camera_names, image_size : optional
        Needed only for a bare CalibrationEstimate.
    extra : dict, optional
        More top-level keys (plain YAML types).
    """
    from .pipeline import CalibrationResult

    if isinstance(result, CalibrationResult):
        estimate, std, rms = result.final, result.std, result.rms_px
        camera_names = result.camera_names
        image_size = result.image_size
    elif isinstance(result, CalibrationEstimate):
        estimate, std, rms = result, None, None
    else:
        raise CalibrationError(f"calibration.yaml: cannot write a {type(result).__name__}")
    camera_names = camera_names or [f"cam{k + 1}" for k in range(estimate.num_cameras)]
    name_rc, name_st = setup_frame_names(estimate.setup)
    pose_key = {"eye-to-hand": "X_BC", "eye-in-hand": "X_GC"}.get(estimate.setup)
    cameras = []
    for k in range(estimate.num_cameras):
        entry = {"name": camera_names[k], "K": _matrix(estimate.K[k]),
                 "dist": [float(d) for d in distortion_coefficients(estimate.dist[k])],  # all 5, never cut
                 "X_C1C": _matrix(estimate.X_C1C[k])}
        if pose_key and estimate.X_RC1 is not None:
            entry[pose_key] = _matrix(estimate.camera_pose_in_reference(k))
        cameras.append(entry)
    document = {"setup": estimate.setup,
                "image_size": [int(v) for v in image_size] if image_size is not None else None,
                "cameras": cameras}
    if estimate.num_cameras > 1:
        document["X_C1C2"] = _matrix(estimate.X_C1C[1])
    if name_st and estimate.X_ST is not None:
        document[name_st] = _matrix(estimate.X_ST)
    if name_rc and estimate.X_RC1 is not None:
        document[name_rc] = _matrix(estimate.X_RC1)
    if rms is not None:
        document["rms_px"] = float(rms)
    tree = _std_tree(std, estimate.setup, estimate.num_cameras)
    if tree:
        document["std"] = tree
    if extra:
        document.update(extra)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as stream:
        stream.write("# vfdrake calibration (thesis 2.2): SI units, poses X_AB = pose of B in A, "
                     "OpenCV pixel convention\n")
        yaml.safe_dump(document, stream, sort_keys=False, default_flow_style=None)
    return path


def _read_matrix(value, shape, where):
    try:
        M = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{where}: not a numeric matrix") from None
    if shape is not None and M.shape != shape:
        raise CalibrationFileError(f"{where}: expected shape {shape}, got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise CalibrationFileError(f"{where}: contains NaN or infinite values")
    return M


def _read_pose(value, where, metres=True):
    """A rigid 4x4 pose from a YAML field; errors name ``where``.

    ``metres``: the translation is in metres, so one longer than
    :data:`MAX_CALIBRATION_TRANSLATION_M` is an error (with a millimetre hint); False for a
    file with a ``length_unit`` (a camera-only board unit).
    """
    M = _read_matrix(value, (4, 4), where)
    if metres:
        distance = float(np.linalg.norm(M[:3, 3]))
        if distance > MAX_CALIBRATION_TRANSLATION_M:
            hint = millimetre_hint(distance, MAX_CALIBRATION_TRANSLATION_M)
            raise CalibrationFileError(
                f"{where}: translation {M[:3, 3].tolist()} is {distance:g} m long, implausible for a calibration "
                f"(expected within {MAX_CALIBRATION_TRANSLATION_M:g} m; calibration.yaml is in metres){hint}")
    return check_pose(M, where, tol=1e-5, error=CalibrationFileError)


def _pose_difference(X_a, X_b):
    """(translation difference, m; rotation angle between the two, rad) of two poses (4, 4)."""
    R = X_a[:3, :3].T @ X_b[:3, :3]
    sine = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    angle = math.atan2(sine, (np.trace(R) - 1.0) / 2.0)  # (acos alone is inexact near 0)
    return float(np.linalg.norm(X_a[:3, 3] - X_b[:3, 3])), angle


def _check_same_pose(path, X_a, name_a, X_b, name_b, advice):
    """Raise unless two poses of the file that must be equal are (:data:`DUPLICATE_POSE_TOLERANCE`)."""
    distance, angle = _pose_difference(X_a, X_b)
    if distance > DUPLICATE_POSE_TOLERANCE[0] or angle > DUPLICATE_POSE_TOLERANCE[1]:
        raise CalibrationFileError(f"{path}: {name_a} and {name_b} disagree by {1000 * distance:.3g} mm and "
                                   f"{math.degrees(angle):.3g} deg: {advice}")


def _read_K(value, where, image_size):
    """A camera matrix K (3, 3): positive focal lengths, [0 0 1] last row, zero below the diagonal."""
    K = _read_matrix(value, (3, 3), where)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise CalibrationFileError(f"{where}: focal lengths K[0][0] = {K[0, 0]:g}, K[1][1] = {K[1, 1]:g} px must be "
                                   "positive")
    if np.abs(K[2] - [0.0, 0.0, 1.0]).max() > 1e-9 or abs(K[1, 0]) > 1e-9:
        raise CalibrationFileError(f"{where}: expected [[alpha, gamma, u0], [0, beta, v0], [0, 0, 1]] (pixels), "
                                   f"got {K.tolist()}")
    if image_size is not None:
        side = max(image_size)
        low, high = (factor * side for factor in FOCAL_RANGE_IMAGE_SIDES)
        for_image = f" for a {image_size[0]}x{image_size[1]} image"
    else:
        (low, high), for_image = FOCAL_RANGE_PX, ""
    if not (low <= K[0, 0] <= high and low <= K[1, 1] <= high):
        unit = (" (a focal length in metres or millimetres? K holds pixels: the focal length over the pixel "
                "pitch, e.g. 4 mm / 5 um = 800 px)" if min(K[0, 0], K[1, 1]) < low else "")
        raise CalibrationFileError(f"{where}: focal lengths K[0][0] = {K[0, 0]:g}, K[1][1] = {K[1, 1]:g} px are "
                                   f"implausible: expected {low:g}-{high:g} px{for_image}{unit}")
    if image_size is not None:
        w, h = image_size
        if not (0 <= K[0, 2] <= w and 0 <= K[1, 2] <= h):
            raise CalibrationFileError(f"{where}: principal point ({K[0, 2]:g}, {K[1, 2]:g}) px lies outside the "
                                       f"{w}x{h} image")
    return K


def _read_image_size(value, where):
    if value is None:
        return None
    try:
        size = [float(v) for v in value]
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{where}: expected [width, height] in pixels, got {value!r}") from None
    if len(size) != 2 or not all(math.isfinite(v) and v == int(v) and v > 0 for v in size):
        raise CalibrationFileError(f"{where}: expected [width, height] positive whole pixels, got {value!r}")
    return [int(size[0]), int(size[1])]


def _camera_pose_in_camera1(path, document, camera, k, where, metres=True):
    """X_C1C of camera k and the field it came from: its ``X_C1C``, the identity for camera 1,
    or the document's ``X_C1C2``; camera 2's ``X_C1C`` and ``X_C1C2`` must agree when both are given."""
    if "X_C1C" in camera:
        X_C1C = _read_pose(camera["X_C1C"], f"{where}.X_C1C", metres)
        if k == 1 and "X_C1C2" in document:
            X_C1C2 = _read_pose(document["X_C1C2"], f"{path}: X_C1C2", metres)
            _check_same_pose(path, X_C1C, "cameras[1].X_C1C", X_C1C2, "X_C1C2",
                             "both are camera 2's pose in camera 1: give one, or the same")
        return X_C1C, f"cameras[{k}].X_C1C"
    if k == 0:
        return np.eye(4), None
    if k == 1 and "X_C1C2" in document:
        return _read_pose(document["X_C1C2"], f"{path}: X_C1C2", metres), "X_C1C2"
    raise CalibrationFileError(f"{where}: missing field 'X_C1C'")


def _intrinsics_from_file(path, camera, where, image_size):
    """K, dist (5,) and the image size of a camera entry with ``intrinsics_file``.

    The file's path is relative to the calibration file's folder; ``K``/``dist`` may not be given
    too; the file's image size must be the calibration's (when both give one).
    """
    both = [key for key in ("K", "dist") if key in camera]
    if both:
        raise CalibrationFileError(f"{where}: give either intrinsics_file or {'/'.join(both)}, not both")
    name = camera["intrinsics_file"]
    if not isinstance(name, str) or not name:
        raise CalibrationFileError(f"{where}.intrinsics_file: expected a file path, got {name!r}")
    file = Path(name) if Path(name).is_absolute() else path.parent / name
    try:
        intrinsics = read_camera_intrinsics(file)
    except CalibrationFileError as error:
        raise CalibrationFileError(f"{where}.intrinsics_file: {error}") from None
    size = intrinsics["image_size"]
    if size is not None and image_size is not None and list(size) != list(image_size):
        raise CalibrationFileError(f"{where}.intrinsics_file: {file}: image_width, image_height {size[0]}x{size[1]} "
                                   f"differ from image_size {image_size[0]}x{image_size[1]} of {path}")
    if image_size is not None:
        _read_K(intrinsics["K"], f"{where}.intrinsics_file: {file}: camera_matrix", image_size)
    return intrinsics["K"], intrinsics["dist"], image_size if image_size is not None else size


def read_calibration_yaml(path):
    """Read ``calibration.yaml``.

    Returns
    -------
    dict
        ``setup``, ``image_size``, ``camera_names``, ``estimate`` (CalibrationEstimate), ``rms_px``,
        ``std`` and the raw ``document``; matrices as numpy arrays.

    Raises
    ------
    CalibrationFileError
        Missing file or field, YAML syntax (with the line), wrong shapes, NaN/inf, a K with a
        focal length outside :data:`FOCAL_RANGE_IMAGE_SIDES` (pixels: a focal length in metres
        or millimetres is named) or a principal point outside the image, a non-rigid pose
        (X_C1C, X_C1C2, X_BC1/X_GC1, X_GT/X_BT, cameras[k].X_BC/X_GC), a translation longer than
        :data:`MAX_CALIBRATION_TRANSLATION_M` (with a millimetre hint; not checked with a
        ``length_unit``), duplicate poses that disagree (cameras[1].X_C1C vs X_C1C2; a camera's
        X_BC/X_GC, written for reading only, vs X_BC1/X_GC1 times its X_C1C). The message names
        the file and the field(s).
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationFileError(f"{path}: calibration file not found")
    try:
        with open(path) as stream:
            document = yaml.safe_load(stream)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
        problem = getattr(error, "problem", None) or str(error)
        raise CalibrationFileError(" ".join(f"{where}: YAML syntax error: {problem}".split())) from None
    except (OSError, UnicodeDecodeError) as error:
        raise CalibrationFileError(f"{path}: cannot read the calibration file ({error})") from None
    if not isinstance(document, dict):
        raise CalibrationFileError(f"{path}: expected a mapping with 'cameras' (calibration.yaml of vfdrake calibrate)")
    if "cameras" not in document:
        raise CalibrationFileError(f"{path}: missing field 'cameras' (has {sorted(map(str, document))})")
    setup = document.get("setup", "eye-to-hand")
    if setup not in SETUPS:
        raise CalibrationFileError(f"{path}: setup: unknown setup {setup!r}; expected one of {SETUPS}")
    image_size = _read_image_size(document.get("image_size"), f"{path}: image_size")
    cameras = document["cameras"]
    if not isinstance(cameras, list) or not cameras:
        raise CalibrationFileError(f"{path}: cameras: expected a non-empty list")
    pose_key = {"eye-to-hand": "X_BC", "eye-in-hand": "X_GC"}.get(setup)
    metres = "length_unit" not in document  # a camera-only board unit: no metre bound on translations
    K, dist, X_C1C, names, sources, read_only = [], [], [], [], [], {}
    for k, camera in enumerate(cameras):
        where = f"{path}: cameras[{k}]"
        if isinstance(camera, dict) and "intrinsics_file" in camera:
            K_k, d, image_size = _intrinsics_from_file(path, camera, where, image_size)
        elif not isinstance(camera, dict) or "K" not in camera:
            raise CalibrationFileError(f"{where}: missing field 'K' (or 'intrinsics_file')")
        else:
            K_k = _read_K(camera["K"], f"{where}.K", image_size)
            d = np.asarray(_read_matrix([camera.get("dist", [0.0, 0.0])], None, f"{where}.dist")).ravel()
            if d.size > 5:
                raise CalibrationFileError(f"{where}.dist: expected at most 5 coefficients [k1, k2, p1, p2, k3], "
                                           f"got {d.size}")
        K.append(K_k)
        dist.append(d)
        names.append(str(camera.get("name", f"cam{k + 1}")))
        X_C1C_k, source = _camera_pose_in_camera1(path, document, camera, k, where, metres)
        X_C1C.append(X_C1C_k)
        sources.append(source)
        if pose_key and pose_key in camera:
            read_only[k] = _read_pose(camera[pose_key], f"{where}.{pose_key}", metres)
    if np.abs(X_C1C[0] - np.eye(4)).max() > 1e-6:
        raise CalibrationFileError(f"{path}: cameras[0].X_C1C: camera 1's pose in itself must be the identity")
    name_rc, name_st = setup_frame_names(setup)
    estimate = CalibrationEstimate(setup=setup, K=K, dist=dist, X_C1C=np.array(X_C1C))
    if name_rc:
        if name_rc in document:
            estimate.X_RC1 = _read_pose(document[name_rc], f"{path}: {name_rc}", metres)
            rc1_name = name_rc
        elif pose_key in cameras[0]:
            estimate.X_RC1 = read_only[0]
            rc1_name = f"cameras[0].{pose_key}"
        if name_st in document:
            estimate.X_ST = _read_pose(document[name_st], f"{path}: {name_st}", metres)
        if estimate.X_RC1 is not None:
            _check_read_only_poses(path, estimate.X_RC1, rc1_name, X_C1C, sources, read_only, pose_key)
    rms = document.get("rms_px")
    if rms is not None and (isinstance(rms, bool) or not isinstance(rms, (int, float)) or not rms >= 0):
        raise CalibrationFileError(f"{path}: rms_px: expected a number >= 0 (pixels), got {rms!r}")
    return {"setup": setup, "image_size": image_size, "camera_names": names,
            "estimate": estimate, "rms_px": rms, "std": document.get("std"),
            "document": document}


def _check_read_only_poses(path, X_RC1, rc1_name, X_C1C, sources, read_only, pose_key):
    """Each camera's ``X_BC`` / ``X_GC`` (written for reading only) must be the pose the file's
    X_BC1 and X_C1C give (``X_RC1 X_C1C[k]``), which the readers use; the error names both."""
    for k, X_RCk in read_only.items():
        if k == 0 and rc1_name == f"cameras[0].{pose_key}":
            continue
        computed = rc1_name if k == 0 or sources[k] is None else f"{rc1_name} {sources[k]}"
        _check_same_pose(path, X_RCk, f"cameras[{k}].{pose_key} (written for reading only)", X_RC1 @ X_C1C[k],
                         computed, f"the readers use {computed}: correct cameras[{k}].{pose_key} or delete it")


def check_calibration_for_cameras(path, calibration, image_sizes):
    """Check that a calibration read from ``path`` fits the station's cameras.

    Parameters
    ----------
    path : str or Path
        The file (for the message).
    calibration : dict
        :func:`read_calibration_yaml`'s result.
    image_sizes : list of (int, int)
        (width, height) of each camera of the scenario, pixels.

    Raises
    ------
    CalibrationFileError
        Not an eye-to-hand calibration with X_BC1, fewer cameras than the scenario, or an image
        size that differs from the cameras' (a calibration of another rig or resolution).
    """
    estimate = calibration["estimate"]
    if calibration["setup"] != "eye-to-hand" or estimate.X_RC1 is None:
        raise CalibrationFileError(f"{path}: setup: the servo needs an eye-to-hand calibration with X_BC1 "
                                   f"(got setup '{calibration['setup']}'"
                                   f"{'' if estimate.X_RC1 is not None else ' without X_BC1'})")
    if estimate.num_cameras < len(image_sizes):
        raise CalibrationFileError(f"{path}: cameras: {estimate.num_cameras} camera(s) calibrated but the scenario "
                                   f"has {len(image_sizes)}")
    size = calibration["image_size"]
    for k, expected in enumerate(image_sizes):
        if size is not None and tuple(size) != tuple(expected):
            raise CalibrationFileError(f"{path}: image_size: calibrated for {size[0]}x{size[1]} images but camera "
                                       f"{k + 1} of the scenario captures {expected[0]}x{expected[1]}")
    return calibration


def load_calibration(path):
    """The servo's calibration from a ``calibration.yaml`` written by ``vfdrake calibrate``.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        ``K1``, ``K2`` (3, 3) OpenCV convention (pixel centres at integers); ``dist1``, ``dist2``
        (5,): the lens distortion [k1, k2, p1, p2, k3] of each camera (the file's ``dist``, padded
        with zeros; zeros when it has none); ``X_BC1``, ``X_BC2`` (4, 4) camera poses in the robot
        base frame B (``X_BC2 = X_BC1 X_C1C2``); ``source`` (the path as a string).

    Raises
    ------
    CalibrationFileError
        A malformed file (:func:`read_calibration_yaml`).
    CalibrationError
        Not an eye-to-hand stereo calibration with X_BC.
    """
    data = read_calibration_yaml(path)
    estimate = data["estimate"]
    if data["setup"] != "eye-to-hand" or estimate.X_RC1 is None or estimate.num_cameras < 2:
        raise CalibrationError(f"{path}: the servo needs an eye-to-hand stereo calibration with X_BC "
                               f"(got setup '{data['setup']}' with {estimate.num_cameras} camera(s))")
    X_BC1 = np.asarray(estimate.X_RC1, float)
    dist = [distortion_coefficients(estimate.dist[k] if k < len(estimate.dist) else None) for k in (0, 1)]
    return {"K1": np.asarray(estimate.K[0], float), "K2": np.asarray(estimate.K[1], float),
            "dist1": dist[0], "dist2": dist[1], "X_BC1": X_BC1,
            "X_BC2": X_BC1 @ np.asarray(estimate.X_C1C[1], float), "source": str(path)}


# ------------------------------------------------------------------------------ OpenCV and ROS camera files
#: Formats of :func:`export_camera_files` (``vfdrake calibrate --export``).
EXPORT_FORMATS = ("opencv", "ros")


def _opencv_K(K):
    """K without skew (OpenCV's and ROS's pinhole has none) and the skew gamma it drops, px."""
    K = np.array(K, dtype=float)
    gamma = float(K[0, 1])
    K[0, 1] = 0.0
    return K, gamma


def export_camera_files(calibration_path, out_dir=None, formats=EXPORT_FORMATS):
    """Write each camera of a ``calibration.yaml`` as OpenCV and ROS camera files.

    Files, per camera N (1-based, in the order of ``cameras``):

    * ``opencv/cameraN.yml`` (written by ``cv2.FileStorage``, so ``cv::FileStorage`` reads it):
      ``image_width``, ``image_height``, ``camera_name``, ``camera_matrix`` (3x3),
      ``distortion_coefficients`` (5x1: k1, k2, p1, p2, k3, zero-padded); for camera 2 also the
      stereo ``R`` (3x3) and ``T`` (3x1, m) of OpenCV's ``stereoCalibrate``: x_2 = R x_1 + T
      (``X_C2C1`` = inverse of ``X_C1C2``).
    * ``ros/cameraN.yaml``: a ROS ``camera_info`` file (``camera_calibration_parsers`` layout):
      image_width, image_height, camera_name, camera_matrix {rows 3, cols 3, data},
      distortion_model plumb_bob, distortion_coefficients {rows 1, cols 5, data},
      rectification_matrix (identity), projection_matrix [K | 0].

    Neither format has a skew: a K with a non-zero gamma = K[0][1] is written with 0 there, the
    file gets ``skew_dropped_px: gamma`` and a warning says how far that moves pixels.

    Parameters
    ----------
    calibration_path : str or Path
        A ``calibration.yaml`` (:func:`read_calibration_yaml`); it must have ``image_size``.
    out_dir : str or Path, optional
        Folder of ``opencv/`` and ``ros/``; default the calibration file's folder.
    formats : sequence of {"opencv", "ros"}

    Returns
    -------
    dict
        ``files`` (list of Path written) and ``warnings`` (list of str, one per camera with skew).

    Raises
    ------
    CalibrationFileError
        A malformed calibration file, no ``image_size``, or an unknown format.
    """
    calibration_path = Path(calibration_path)
    unknown = [f for f in formats if f not in EXPORT_FORMATS]
    if unknown or not formats:
        raise CalibrationFileError(f"export formats: expected some of {', '.join(EXPORT_FORMATS)}, "
                                   f"got {', '.join(map(str, formats)) or 'none'}")
    data = read_calibration_yaml(calibration_path)
    if data["image_size"] is None:
        raise CalibrationFileError(f"{calibration_path}: image_size: needed for the camera files' image_width, "
                                   "image_height (missing)")
    width, height = data["image_size"]
    estimate = data["estimate"]
    out_dir = Path(out_dir) if out_dir is not None else calibration_path.parent
    files, warnings = [], []
    for k in range(estimate.num_cameras):
        K, gamma = _opencv_K(estimate.K[k])
        dist = distortion_coefficients(estimate.dist[k])
        name = data["camera_names"][k]
        if gamma != 0.0:
            shift = abs(gamma) * max(K[1, 2], height - K[1, 2]) / K[1, 1]
            warnings.append(f"camera{k + 1} ({name}): OpenCV/ROS have no skew: dropped gamma = {gamma:.6g} px "
                            f"(moves u by up to {shift:.3g} px at the image's top/bottom edge; calibrate with "
                            "--no-skew for an exact export)")
        if "opencv" in formats:
            path = out_dir / "opencv" / f"camera{k + 1}.yml"
            path.parent.mkdir(parents=True, exist_ok=True)
            storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
            storage.writeComment(f"vfdrake calibration {calibration_path.name}, camera {k + 1}: pixels, metres")
            storage.write("image_width", int(width))
            storage.write("image_height", int(height))
            storage.write("camera_name", name)
            storage.write("camera_matrix", K)
            storage.write("distortion_coefficients", dist.reshape(5, 1))
            if gamma != 0.0:
                storage.write("skew_dropped_px", gamma)
            if k > 0:
                X_CkC1 = np.linalg.inv(np.asarray(estimate.X_C1C[k], dtype=float))
                storage.writeComment(f"stereo (cv2.stereoCalibrate): x_{k + 1} = R x_1 + T, T in metres")
                storage.write("R", X_CkC1[:3, :3])
                storage.write("T", X_CkC1[:3, 3].reshape(3, 1))
            storage.release()
            files.append(path)
        if "ros" in formats:
            path = out_dir / "ros" / f"camera{k + 1}.yaml"
            path.parent.mkdir(parents=True, exist_ok=True)
            P = np.hstack([K, np.zeros((3, 1))])

            def matrix(M):
                M = np.atleast_2d(np.asarray(M, dtype=float))
                return {"rows": int(M.shape[0]), "cols": int(M.shape[1]), "data": [float(v) for v in M.ravel()]}

            document = {"image_width": int(width), "image_height": int(height), "camera_name": name,
                        "camera_matrix": matrix(K), "distortion_model": "plumb_bob",
                        "distortion_coefficients": matrix(dist.reshape(1, 5)),
                        "rectification_matrix": matrix(np.eye(3)), "projection_matrix": matrix(P)}
            if gamma != 0.0:
                document["skew_dropped_px"] = gamma
            with open(path, "w") as stream:
                yaml.dump(document, stream, Dumper=_FlowListDumper, sort_keys=False)
            files.append(path)
    return {"files": files, "warnings": warnings}


def check_exported_files(calibration_path, files, num_points=50, seed=0):
    """The round trip of :func:`export_camera_files`: each exported file read back by an
    independent reader and projected by OpenCV, against our projection.

    An OpenCV file is read with ``cv2.FileStorage`` (camera 2 placed by its stereo ``R``, ``T``),
    a ROS file with ``yaml.safe_load`` (K and D of ``camera_info``; camera 2 placed by our
    ``X_C1C2``, which camera_info does not hold); ``num_points`` seeded random points in front
    of camera 1 (within its field of view, depths 2-4 baselines or 1-3 length units) are
    projected with ``cv2.projectPoints`` and with :func:`vfdrake.camera.project_points` of
    ``calibration.yaml``'s camera with its skew set to 0 (the files cannot hold it; the dropped
    skew is reported by :func:`export_camera_files`).

    Returns
    -------
    dict
        Per file (path relative to its folder's parent, e.g. ``"opencv/camera2.yml"``) the
        largest pixel difference.
    """
    from ..camera import project_points

    data = read_calibration_yaml(calibration_path)
    estimate = data["estimate"]
    width, height = data["image_size"]
    rng = np.random.default_rng(seed)
    baseline = max((float(np.linalg.norm(np.asarray(X)[:3, 3])) for X in estimate.X_C1C[1:]), default=0.0)
    unit = baseline if baseline > 0 else 1.0
    depth = rng.uniform(2.0, 4.0, num_points) * unit
    K1 = np.asarray(estimate.K[0], float)
    uv = np.column_stack([rng.uniform(0.1, 0.9, num_points) * width, rng.uniform(0.1, 0.9, num_points) * height])
    p_C1Q = np.column_stack([(uv[:, 0] - K1[0, 2]) / K1[0, 0], (uv[:, 1] - K1[1, 2]) / K1[1, 1],
                             np.ones(num_points)]) * depth[:, None]
    errors = {}
    for path in files:
        path = Path(path)
        k = int(re.search(r"camera(\d+)", path.stem).group(1)) - 1
        X_C1C = np.asarray(estimate.X_C1C[k], float)
        if path.parent.name == "opencv":
            storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
            K = storage.getNode("camera_matrix").mat()
            dist = storage.getNode("distortion_coefficients").mat()
            R_node, T_node = storage.getNode("R"), storage.getNode("T")
            if R_node.empty():
                rvec, tvec = np.zeros(3), np.zeros(3)
            else:
                rvec, tvec = cv2.Rodrigues(R_node.mat())[0], T_node.mat()
            storage.release()
        else:
            info = yaml.safe_load(path.read_text())
            K = np.reshape(info["camera_matrix"]["data"], (3, 3))
            dist = np.asarray(info["distortion_coefficients"]["data"], float)
            X_CC1 = np.linalg.inv(X_C1C)
            rvec, tvec = cv2.Rodrigues(X_CC1[:3, :3])[0], X_CC1[:3, 3]
        uv_file = cv2.projectPoints(p_C1Q, rvec, tvec, K, dist)[0].reshape(-1, 2)
        K_ours = np.asarray(estimate.K[k], float).copy()
        K_ours[0, 1] = 0.0
        uv_ours = project_points(K_ours, X_C1C, p_C1Q, dist=estimate.dist[k])
        errors[f"{path.parent.name}/{path.name}"] = float(np.abs(uv_file - uv_ours).max())
    return errors


class _FlowListDumper(yaml.SafeDumper):
    """Block mappings, flow lists (``data: [...]``), as ROS's camera_calibration_parsers writes."""


_FlowListDumper.add_representer(
    list, lambda dumper, value: dumper.represent_sequence("tag:yaml.org,2002:seq", value, flow_style=True))


def _is_opencv_file(path, text):
    return path.suffix.lower() in (".xml", ".json") or "!!opencv-matrix" in text


def read_camera_intrinsics(path):
    """Intrinsics from an OpenCV (``cv::FileStorage``) or a ROS ``camera_info`` file.

    An OpenCV file (YAML with ``!!opencv-matrix``, or ``.xml`` / ``.json``) needs
    ``camera_matrix`` (3x3) and reads ``distortion_coefficients`` (up to 5: k1, k2, p1, p2, k3),
    ``image_width``, ``image_height`` when present. A ROS file needs ``camera_matrix``
    {rows: 3, cols: 3, data: [9]} and reads ``distortion_coefficients`` {data} (distortion_model
    plumb_bob, or none when absent), ``image_width``, ``image_height``, ``camera_name``.

    Returns
    -------
    dict
        ``K`` (3, 3) px, ``dist`` (5,), ``image_size`` [w, h] or None, ``camera_name`` or None,
        ``format`` ("opencv" or "ros").

    Raises
    ------
    CalibrationFileError
        Missing or unreadable file, missing or malformed field; the message names the file and the field.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationFileError(f"{path}: intrinsics file not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise CalibrationFileError(f"{path}: cannot read the intrinsics file ({error})") from None
    if _is_opencv_file(path, text):
        fields = _read_opencv_fields(path)
        file_format = "opencv"
    else:
        fields = _read_ros_fields(path, text)
        file_format = "ros"
    size = None
    if fields["image_width"] is not None or fields["image_height"] is not None:
        size = _read_image_size([fields["image_width"], fields["image_height"]],
                                f"{path}: image_width, image_height")
    K = _read_K(fields["camera_matrix"], f"{path}: camera_matrix", size)
    where = f"{path}: distortion_coefficients"
    d = np.asarray(_read_matrix(fields["distortion_coefficients"], None, where), dtype=float).ravel()
    if d.size > 5:
        raise CalibrationFileError(f"{where}: expected at most 5 coefficients [k1, k2, p1, p2, k3] (plumb_bob), "
                                   f"got {d.size}")
    return {"K": K, "dist": distortion_coefficients(d), "image_size": size, "camera_name": fields["camera_name"],
            "format": file_format}


def _read_opencv_fields(path):
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        opened = storage.isOpened()
    except cv2.error as error:
        raise CalibrationFileError(f"{path}: not a readable OpenCV FileStorage file "
                                   f"({' '.join(str(error).split())[-120:]})") from None
    if not opened:
        raise CalibrationFileError(f"{path}: not a readable OpenCV FileStorage file")
    try:
        def matrix(key, required):
            node = storage.getNode(key)
            if node.empty():
                if required:
                    raise CalibrationFileError(f"{path}: missing field '{key}' (an OpenCV matrix)")
                return None
            value = node.mat()
            if value is None:
                raise CalibrationFileError(f"{path}: {key}: expected an OpenCV matrix (!!opencv-matrix)")
            return value

        def scalar(key, read):
            node = storage.getNode(key)
            return None if node.empty() else read(node)

        return {"camera_matrix": matrix("camera_matrix", True),
                "distortion_coefficients": matrix("distortion_coefficients", False)
                if not storage.getNode("distortion_coefficients").empty() else [0.0],
                "image_width": scalar("image_width", lambda n: n.real()),
                "image_height": scalar("image_height", lambda n: n.real()),
                "camera_name": scalar("camera_name", lambda n: n.string() or None)}
    finally:
        storage.release()


def _read_ros_fields(path, text):
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        raise CalibrationFileError(f"{where}: YAML syntax error: {getattr(error, 'problem', None) or error} "
                                   "(expected a ROS camera_info or an OpenCV FileStorage file)") from None
    if not isinstance(document, dict) or "camera_matrix" not in document:
        raise CalibrationFileError(f"{path}: missing field 'camera_matrix' (expected a ROS camera_info or an "
                                   "OpenCV FileStorage file)")

    def matrix(key, rows, cols):
        value = document[key]
        if not isinstance(value, dict) or "data" not in value:
            raise CalibrationFileError(f"{path}: {key}: expected {{rows, cols, data}} (ROS camera_info), "
                                       f"got {value!r}")
        data = _read_matrix(value["data"], None, f"{path}: {key}.data").ravel()
        rows = value.get("rows", rows)
        cols = value.get("cols", cols if cols is not None else data.size)
        if not (isinstance(rows, int) and isinstance(cols, int)) or rows * cols != data.size:
            raise CalibrationFileError(f"{path}: {key}: rows {rows!r} x cols {cols!r} does not match the "
                                       f"{data.size} numbers of data")
        return data.reshape(rows, cols)

    model = document.get("distortion_model", "plumb_bob")
    if "distortion_coefficients" in document and model != "plumb_bob":
        raise CalibrationFileError(f"{path}: distortion_model: only plumb_bob (k1, k2, p1, p2, k3) is modelled, "
                                   f"got {model!r}")
    return {"camera_matrix": matrix("camera_matrix", 3, 3),
            "distortion_coefficients": (matrix("distortion_coefficients", 1, None)
                                        if "distortion_coefficients" in document else [0.0]),
            "image_width": document.get("image_width"), "image_height": document.get("image_height"),
            "camera_name": document.get("camera_name")}


# ------------------------------------------------------------------------------ image folders
def read_poses_txt(path, units="m", expected=None):
    """Read ``poses.txt``: one row-major 4x4 pose per line (16 numbers; blank and # lines ignored).

    Parameters
    ----------
    path : str or Path
    units : {"m", "mm"}
        Units of the translations in the file; returned poses are in metres.
    expected : int, optional
        Number of views the poses must match.

    Returns
    -------
    numpy.ndarray, shape (N, 4, 4)
        Rotations re-orthonormalized (printed poses carry rounding); a rotation more than 1e-2
        from orthonormal, a bad last row, or a wrong count is an error naming the line.
    """
    path = Path(path)
    if units not in ("m", "mm"):
        raise CalibrationFileError(f"pose units: expected 'm' or 'mm', got {units!r}")
    if not path.is_file():
        raise CalibrationFileError(f"{path}: poses file not found")
    scale = 1e-3 if units == "mm" else 1.0
    poses = []
    with open(path) as stream:
        for line_number, line in enumerate(stream, start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            try:
                numbers = [float(v) for v in re.split(r"[\s,;]+", text) if v]
            except ValueError:
                raise CalibrationFileError(f"{path}:{line_number}: not a list of numbers: {text[:60]!r}") from None
            if len(numbers) != 16:
                raise CalibrationFileError(
                    f"{path}:{line_number}: expected 16 numbers (row-major 4x4 pose), got {len(numbers)}")
            X = np.array(numbers).reshape(4, 4)
            if not np.all(np.isfinite(X)):
                raise CalibrationFileError(f"{path}:{line_number}: pose contains NaN or infinite values")
            R = X[:3, :3]
            if np.abs(R.T @ R - np.eye(3)).max() > 1e-2 or np.linalg.det(R) < 0:
                raise CalibrationFileError(
                    f"{path}:{line_number}: rotation part is not a rotation matrix (row-major 4x4 expected)")
            if np.abs(X[3] - [0, 0, 0, 1]).max() > 1e-6:
                raise CalibrationFileError(f"{path}:{line_number}: last row must be 0 0 0 1, got {X[3].tolist()}")
            X[:3, :3] = orthonormalize(R)
            X[:3, 3] *= scale
            poses.append(X)
    poses = np.array(poses).reshape(-1, 4, 4)
    if len(poses):
        reach = float(np.linalg.norm(poses[:, :3, 3], axis=1).max())
        if reach > MAX_POSE_DISTANCE_M:
            hint = " (the file looks like millimetres: pass --pose-units mm)" if units == "m" else ""
            raise CalibrationFileError(
                f"{path}: a gripper {reach:g} m from the robot base is implausible (expected within "
                f"{MAX_POSE_DISTANCE_M:g} m; translations read as {units}){hint}")
        if reach < MIN_POSE_SPREAD_M and units == "mm":
            raise CalibrationFileError(
                f"{path}: every gripper within {1000 * reach:.3g} mm of the robot base is implausible: the file "
                "looks like metres (pass --pose-units m)")
    if expected is not None and len(poses) != expected:
        raise CalibrationFileError(
            f"{path}: {len(poses)} poses but {expected} images: image and pose counts disagree")
    return poses


def image_file_damage(path):
    """Why an image file is corrupt or cut short, or None when its structure is complete.

    ``cv2.imread`` decodes a truncated JPEG (libjpeg only warns, the missing rows come out
    gray), so a cut file would be reported as "board not found". A JPEG must end with its
    end-of-image marker (FF D9) after its last start-of-scan (FF DA; the entropy-coded data
    stuffs every FF, so neither appears inside it); a PNG must have its IEND chunk. Other
    formats are not checked (cv2.imread refuses most damaged ones).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    str or None
    """
    data = Path(path).read_bytes()
    if data[:2] == b"\xff\xd8":
        scan = data.rfind(b"\xff\xda")
        if scan < 0:
            return "corrupt/truncated image (a JPEG without image data: no start-of-scan marker)"
        if data.find(b"\xff\xd9", scan) < 0:
            return (f"corrupt/truncated image (the JPEG ends without its end-of-image marker after "
                    f"{len(data)} bytes: the file was cut short)")
    elif data[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND" not in data[-16:]:
        return f"corrupt/truncated image (the PNG ends without its IEND chunk after {len(data)} bytes)"
    return None


def _image_files(folder):
    return sorted(p for p in Path(folder).iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


@dataclass
class ImageFolderReport:
    """What :func:`load_image_folder` read and skipped.

    Attributes
    ----------
    skipped : list of (str, str)
        (file name, reason) for every image not used: unreadable, corrupt or truncated
        (:func:`image_file_damage`), wrong size, board not found.
    used_views : list of str
        Names of the views kept.
    relabelled : list of str
        Views whose corner order was changed by the robot-motion check.
    """

    directory: str
    image_size: tuple = None
    skipped: list = field(default_factory=list)
    used_views: list = field(default_factory=list)
    relabelled: list = field(default_factory=list)
    #: Number of views in which the board was found, per camera folder name.
    boards_found: dict = field(default_factory=dict)

    def summary(self):
        lines = [f"{self.directory}: {len(self.used_views)} usable views"]
        lines += [f"  skipped {name}: {reason}" for name, reason in self.skipped]
        if self.relabelled:
            lines.append(f"  corner order turned by the robot-motion check: {', '.join(self.relabelled)}")
        return "\n".join(lines)


def image_folder_setup(directory, setup=None):
    """The setup of an image folder: ``setup``, or eye-to-hand with ``DIR/poses.txt``, camera-only without.

    Raises
    ------
    CalibrationFileError
        An unknown setup.
    """
    if setup is None:
        setup = "eye-to-hand" if (Path(directory) / "poses.txt").is_file() else "camera-only"
    if setup not in SETUPS:
        raise CalibrationFileError(f"setup: unknown setup {setup!r}; expected one of {SETUPS}")
    return setup


def _check_pattern_is_the_board(check_images, pattern, upscale):
    """Raise if a view holds a larger grid than ``pattern`` (:func:`largest_pattern_found`)."""
    cols, rows = pattern
    for images in check_images:
        for label, image in images:
            larger = largest_pattern_found(image, pattern, upscale=upscale, name=label)
            if larger is not None:
                raise CalibrationFileError(
                    f"--pattern {cols}x{rows}: {label} holds a {larger[0]}x{larger[1]} chessboard (inner corners), "
                    f"of which {cols}x{rows} sub-grids are found too, but not at the same corners in every view, "
                    f"which biases the calibration: pass --pattern {larger[0]}x{larger[1]}")


def load_image_folder(directory, pattern, square, pose_units="m", setup=None, upscale="auto", progress=None):
    """Detect chessboard corners in a rig's image folder and build observations.

    Parameters
    ----------
    directory : str or Path
        Holds ``cam1/`` (required), ``cam2/`` (optional), ``poses.txt`` (optional).
    pattern : (int, int)
        Inner corners (cols, rows).
    square : float
        Square size in metres (robot setups: the poses are in metres); camera-only accepts any
        length unit (OpenCV's samples use 1, one square), which the translations then have.
    pose_units : {"m", "mm"}
        Units of the translations in ``poses.txt``.
    setup : str, optional
        "eye-to-hand", "eye-in-hand" or "camera-only"; default eye-to-hand with poses, camera-only
        without.
    progress : callable, optional
        Called with a message per image.

    Returns
    -------
    (CalibrationObservations, ImageFolderReport)

    Raises
    ------
    CalibrationFileError
        ``pattern`` is a sub-grid of the board: a larger grid, (cols + 1) x rows or cols x
        (rows + 1) and on, is found in one of the first views with the board
        (:data:`PATTERN_CHECK_VIEWS` per camera; :func:`largest_pattern_found`); the message
        names the grid found.
    NotEnoughViewsError
        Fewer than 3 usable views for a camera (the message lists the skipped files). This and
        every other CalibrationError raised after the images were read carries ``report`` (the
        :class:`ImageFolderReport` so far) for the run's metrics.
    ObservationFormatError
        Missing folder, counts of images (cam1 vs cam2) or poses that disagree, bad poses file.
    """
    directory = Path(directory)
    cam_folders = [directory / "cam1"]
    if not cam_folders[0].is_dir():
        raise CalibrationFileError(f"{cam_folders[0]}: folder not found (expected DIR/cam1/*.png|jpg)")
    if (directory / "cam2").is_dir() and _image_files(directory / "cam2"):
        cam_folders.append(directory / "cam2")
    files = [_image_files(folder) for folder in cam_folders]
    if not files[0]:
        raise NotEnoughViewsError(f"{cam_folders[0]}: no images ({', '.join(IMAGE_SUFFIXES)})")
    if len(files) > 1 and len(files[1]) != len(files[0]):
        raise CalibrationFileError(
            f"{directory}: cam1 has {len(files[0])} images but cam2 has {len(files[1])}: image counts "
            "disagree (views pair by sorted file name)")
    n_views = len(files[0])
    poses_path = directory / "poses.txt"
    X_BG = read_poses_txt(poses_path, pose_units, expected=n_views) if poses_path.is_file() else None
    setup = image_folder_setup(directory, setup)
    if setup != "camera-only" and X_BG is None:
        raise CalibrationFileError(f"{poses_path}: setup {setup!r} needs robot poses (file not found)")
    cols, rows = (int(n) for n in pattern)
    object_points = chessboard_object_points((cols, rows), square)
    report = ImageFolderReport(directory=str(directory))
    C = len(cam_folders)
    image_points = np.full((C, n_views, cols * rows, 2), np.nan)
    image_size = None
    check_images = [[] for _ in range(C)]  # (label, image) of the first views with the board, per camera
    for i in range(n_views):
        for k in range(C):
            path = files[k][i]
            label = f"{cam_folders[k].name}/{path.name}"
            damage = image_file_damage(path)
            image = None if damage else cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if image is None or image.size == 0:
                reason = damage or ("empty image file (0 bytes)" if path.stat().st_size == 0
                                    else "unreadable image file (not a valid image)")
                report.skipped.append((label, reason))
                if progress:
                    progress(f"{label}: {reason}, skipped")
                continue
            size = (image.shape[1], image.shape[0])
            if image_size is None:
                image_size = size
            elif size != image_size:
                report.skipped.append((label, f"image size {size[0]}x{size[1]} differs from "
                                              f"{image_size[0]}x{image_size[1]} of the first image"))
                if progress:
                    progress(f"{label}: wrong image size {size[0]}x{size[1]}, skipped")
                continue
            corners = detect_chessboard_corners(image, (cols, rows), upscale=upscale, name=label)
            if corners is None:
                report.skipped.append((label, f"chessboard {cols}x{rows} not found"))
                if progress:
                    progress(f"{label}: board not found, skipped")
                continue
            if is_symmetric_pattern((cols, rows)):
                # The detector cannot tell a symmetric board's first corner: camera 1 by the image
                # rule, further cameras like camera 1 in the same view (corners.py).
                reference = image_points[0, i] if k > 0 and not np.isnan(image_points[0, i, 0, 0]) else None
                corners, _ = resolve_corner_order(corners, (cols, rows), reference=reference)
            image_points[k, i] = corners
            if len(check_images[k]) < PATTERN_CHECK_VIEWS:
                check_images[k].append((label, image))
            if progress:
                progress(f"{label}: {cols * rows} corners")
    seen = ~np.isnan(image_points[..., 0, 0])  # (C, N)
    keep = np.flatnonzero(seen.any(axis=0))
    view_names = [files[0][i].stem if C == 1 else f"{files[0][i].stem}|{files[1][i].stem}" for i in range(n_views)]
    report.image_size = image_size
    report.used_views = [view_names[i] for i in keep]
    report.boards_found = {cam_folders[k].name: int(seen[k].sum()) for k in range(C)}
    try:
        _check_pattern_is_the_board(check_images, (cols, rows), upscale)
        for k in range(C):
            n_seen = int(seen[k].sum())
            if n_seen < 3:
                skipped = "; ".join(f"{name} ({reason})" for name, reason in report.skipped) or "none"
                raise NotEnoughViewsError(
                    f"{cam_folders[k]}: {n_seen} usable views, at least 3 are needed. Skipped: {skipped}")
        image_points = image_points[:, keep]
        X_BG = None if X_BG is None else X_BG[keep]
        view_names = [view_names[i] for i in keep]
        if X_BG is not None and setup != "camera-only":
            X_robot = X_BG if setup == "eye-to-hand" else np.linalg.inv(X_BG)
            image_points, choice = resolve_orders_with_robot_poses(
                image_points, object_points, (cols, rows), X_robot, image_size=image_size,
                camera_names=[f.name for f in cam_folders])
            report.relabelled = [f"{cam_folders[k].name}:{view_names[i]}" for k in range(C)
                                 for i in range(len(keep)) if choice[k, i] > 0]
        observations = CalibrationObservations(
            object_points=object_points, image_points=image_points, image_size=image_size,
            X_BG=X_BG, setup=setup, view_names=view_names,
            camera_names=[f.name for f in cam_folders])
    except CalibrationError as error:
        error.report = report  # what was read before the failure, for the run's metrics
        raise
    return observations, report
