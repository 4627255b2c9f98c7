"""Calibration of the camera rig and the robot (thesis section 2.2, results in 3.1); no Drake import.

Three steps, after the thesis: Zhang's closed form per camera (:mod:`.zhang`), hand-target
calibration by Tsai-Lenz (:mod:`.hand_target`), and the joint nonlinear least squares of
eq. (2.8) (:mod:`.bundle`), run by :func:`calibrate` (:mod:`.pipeline`). Corner detection and the
corner-order ambiguity of even-by-even boards: :mod:`.corners`. Files: :mod:`.io`. OpenCV's
equivalent: :mod:`.opencv_reference`. What the views determine (corner coverage, undetermined lens
coefficients): :mod:`.diagnostics`. Thesis Figures 3.1-3.5 / Tables 3.1-3.4: :mod:`.montecarlo`.
The target carried by the gripper (its truth, the planned poses, corners over the views):
:mod:`.target_views`; the simulated calibration in the station is :mod:`vfdrake.runs.calibration`.

Setups: "eye-to-hand" (the thesis: cameras fixed, target on the gripper; mono = one camera),
"eye-in-hand" (camera on the gripper, target fixed) and "camera-only" (no robot poses).
"""
from .observations import (SETUPS, CalibrationError, CalibrationEstimate, CalibrationObservations,
                           DegenerateViewsError, NotEnoughViewsError, ObservationFormatError,
                           RankDeficientPosesError)
from .corners import (detect_chessboard_corners, render_chessboard_image, resolve_corner_order,
                      resolve_orders_with_robot_poses)
from .zhang import zhang_calibrate
from .hand_target import eye_in_hand_calibration, eye_to_hand_calibration, tsai_lenz
from .bundle import BundleResult, bundle_adjust, cramer_rao_bound
from .pipeline import (CalibrationResult, calibrate, chessboard_object_points, compare_with_truth, estimate_errors,
                       initial_estimate, make_synthetic_dataset, thesis_like_rig)
from .io import (load_calibration, load_corners_npz, load_image_folder, read_calibration_yaml, read_poses_txt,
                 save_corners_npz, write_calibration_yaml)

__all__ = [
    "SETUPS", "CalibrationError", "CalibrationEstimate", "CalibrationObservations", "DegenerateViewsError",
    "NotEnoughViewsError", "ObservationFormatError", "RankDeficientPosesError",
    "detect_chessboard_corners", "render_chessboard_image", "resolve_corner_order",
    "resolve_orders_with_robot_poses", "zhang_calibrate", "eye_in_hand_calibration",
    "eye_to_hand_calibration", "tsai_lenz", "BundleResult", "bundle_adjust", "cramer_rao_bound",
    "CalibrationResult", "calibrate", "chessboard_object_points", "compare_with_truth", "estimate_errors",
    "initial_estimate",
    "make_synthetic_dataset", "thesis_like_rig", "load_calibration", "load_corners_npz", "load_image_folder",
    "read_calibration_yaml", "read_poses_txt", "save_corners_npz", "write_calibration_yaml",
]
