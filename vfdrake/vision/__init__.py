"""Vision core (thesis section 2.3): dot extraction, detection, Kalman tracking, grasp end-point,
stereo triangulation, the lens (distortion applied to renders) and image noise. Plain
numpy/scipy/OpenCV, no Drake import (the benchmarks on rendered station images are
:mod:`vfdrake.runs.vision_bench`).
"""
from .dots import (DEFAULT_THRESHOLD, DEFAULT_WEIGHTING, DEFAULT_WINDOW, DOT_REASONS, DotResult,
                   DotsResult, extract_dot, extract_dots, extract_dots_per_window, REASON_BAD_IMAGE,
                   REASON_BAD_PREDICTION, REASON_NO_DARK_PIXEL, REASON_OK, REASON_TOUCHES_BORDER,
                   REASON_WINDOW_OUTSIDE, REASON_WRONG_SIZE, REASON_ZERO_WEIGHT)
from .detection import (Blobs, detect_blobs, undistorted_blobs, Match, match_to_predictions,
                        PatternOrder, order_planar_pattern, MATCH_AMBIGUOUS, MATCH_NO_BLOB_IN_GATE,
                        MATCH_NO_PREDICTION, MATCH_OK)
from .kalman import (ImageFeatureKalman, KalmanParameters, TrackStep, gate_threshold, initial_state,
                     tracker_step, transition_matrices, TRACK_GATED, TRACK_LOST, TRACK_MEASURED,
                     TRACK_MISSED, TRACK_REASONS, TRACK_UNINITIALIZED)
from .grasp_spec import (apply_homography, fit_homography, fit_homography_batch, fit_object_pose_stereo,
                         grasp_reference_from_pose, grasp_reference_planar, grasp_reference_stereo,
                         homography_rms_px, planar_orientation, planar_pose_candidates, pose_from_homography,
                         PoseCandidate, select_pose_by_normal)
from .triangulation import StereoTriangulator, Triangulation, triangulate_points
from .image_noise import add_image_noise
from .lens import LensRemap, apply_lens, lens_remap, render_intrinsics, render_margin_px

__all__ = [
    "DEFAULT_THRESHOLD", "DEFAULT_WEIGHTING", "DEFAULT_WINDOW", "DOT_REASONS", "DotResult", "DotsResult",
    "extract_dot", "extract_dots", "extract_dots_per_window", "REASON_BAD_IMAGE", "REASON_BAD_PREDICTION",
    "REASON_NO_DARK_PIXEL", "REASON_OK",
    "REASON_TOUCHES_BORDER", "REASON_WINDOW_OUTSIDE", "REASON_WRONG_SIZE", "REASON_ZERO_WEIGHT",
    "Blobs", "detect_blobs", "undistorted_blobs", "Match", "match_to_predictions", "PatternOrder",
    "order_planar_pattern",
    "MATCH_AMBIGUOUS", "MATCH_NO_BLOB_IN_GATE", "MATCH_NO_PREDICTION", "MATCH_OK",
    "ImageFeatureKalman", "KalmanParameters", "TrackStep", "gate_threshold", "initial_state",
    "tracker_step", "transition_matrices", "TRACK_GATED", "TRACK_LOST", "TRACK_MEASURED",
    "TRACK_MISSED", "TRACK_REASONS", "TRACK_UNINITIALIZED",
    "apply_homography", "fit_homography", "fit_homography_batch", "grasp_reference_from_pose",
    "grasp_reference_planar", "homography_rms_px", "planar_orientation", "pose_from_homography",
    "StereoTriangulator", "Triangulation", "triangulate_points", "add_image_noise",
    "LensRemap", "apply_lens", "lens_remap", "render_intrinsics", "render_margin_px",
]
