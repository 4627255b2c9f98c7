"""Tests of the OpenCV reference calibration and the vfdrake-vs-OpenCV comparison."""
from pathlib import Path

import numpy as np
import pytest

from vfdrake.calibration.io import load_image_folder
from vfdrake.calibration.opencv_reference import (compare_with_opencv, opencv_flags, opencv_reference_calibration,
                                                  opencv_stereo_calibration)
from vfdrake.calibration.pipeline import estimate_errors, calibrate, make_synthetic_dataset

POSES = ("X_BC1", "X_C1C2", "X_GT")
#: OpenCV's stereo sample photographs (9x6 board, 13 views per camera; tests/data/opencv_stereo/README.md).
REAL_IMAGES = Path(__file__).resolve().parent / "data" / "opencv_stereo"


@pytest.fixture(scope="module")
def real_stereo():
    observations, _ = load_image_folder(REAL_IMAGES, (9, 6), 1.0, setup="camera-only")
    return observations


@pytest.mark.parametrize("setup", ["eye-to-hand", "eye-in-hand", "camera-only"])
def test_opencv_chain_conventions_on_exact_data(setup):
    observations, truth, _ = make_synthetic_dataset(8, 0.0, seed=0, setup=setup)
    estimate, details = opencv_reference_calibration(observations)
    errors = estimate_errors(estimate, truth)
    pose_errors = {k: v for k, v in errors.items() if k.startswith("X_")}
    assert pose_errors and max(pose_errors.values()) < 0.05, f"{setup}: OpenCV poses off: {pose_errors}"
    assert max(details["camera_rms_px"]) < 1e-3


def test_flags_by_name():
    import cv2
    assert opencv_flags("none") & cv2.CALIB_FIX_K1 and not opencv_flags("radial") & cv2.CALIB_FIX_K1
    assert opencv_flags("k1") & cv2.CALIB_FIX_K2 and not opencv_flags("k1") & cv2.CALIB_FIX_K1
    assert opencv_flags("opencv5") == 0, "all five coefficients free is OpenCV's default"
    with pytest.raises(ValueError, match="distortion"):
        opencv_flags("fisheye")


def test_vfdrake_errors_are_no_larger_than_opencv():
    ours, theirs = {}, {}
    for seed in range(10):
        observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=300 + seed)
        for store, errors in ((ours, estimate_errors(calibrate(observations).final, truth)),
                              (theirs, estimate_errors(opencv_reference_calibration(observations)[0], truth))):
            for key, value in errors.items():
                store.setdefault(key, []).append(value)
    ratios = {}
    for pose in POSES:
        for metric in ("translation_error_mm", "rotation_error_deg"):
            key = f"{pose}_{metric}"
            ratios[key] = np.mean(ours[key]) / np.mean(theirs[key])
    larger = {key: round(r, 3) for key, r in ratios.items() if r > 1.0}
    assert not larger, f"vfdrake / OpenCV error ratios above 1: {larger}"


@pytest.mark.parametrize("distortion", ["radial", "opencv5"])
def test_real_stereo_pair_equals_opencvs_stereo_calibrate(real_stereo, distortion):
    # Issue 17 "Must show": the same problem (one rigid X_C1C2, a target pose per view, the same
    # lens model, no skew) as cv2.stereoCalibrate: focal lengths within 0.5 %, RMS at most 2 % above.
    # Measured: equal to 3e-5 % (radial) / 1e-6 % (opencv5), RMS 0.2228 / 0.2150 px both.
    result = calibrate(real_stereo, distortion=distortion, skew=False)
    comparison = compare_with_opencv(result, real_stereo)
    assert comparison["opencv_views"] == 13 and comparison["views"] == 13
    focal, above = comparison["focal_length_max_difference_pct"], comparison["rms_above_opencv_pct"]
    assert focal < 0.5 and above < 2.0, f"{distortion}: focal lengths {focal:.3f} % apart, RMS {above:+.2f} % vs OpenCV"
    assert focal < 1e-3 and abs(above) < 1e-3, (
        f"{distortion}: the same model should give OpenCV's optimum: focal {focal:.2e} %, RMS {above:+.2e} %")
    expected_rms = {"radial": 0.2228, "opencv5": 0.2150}[distortion]
    assert abs(comparison["rms_px"] - expected_rms) < 5e-4, f"RMS {comparison['rms_px']:.4f} px"
    for k in (1, 2):
        ours, theirs = np.array(comparison[f"cam{k}_dist"]), np.array(comparison[f"cam{k}_opencv_dist"])
        assert ours.shape == (5,) and theirs.shape == (5,)
        # k1, k2 (and p1, p2, k3) of OpenCV's fit (issue 17 item 5).
        np.testing.assert_allclose(ours[[0, 1, 4]], theirs[[0, 1, 4]], rtol=0, atol=1e-4,
                                   err_msg=f"camera {k} k1, k2, k3 differ from OpenCV's")
        np.testing.assert_allclose(ours[2:4], theirs[2:4], rtol=0, atol=1e-6,
                                   err_msg=f"camera {k} p1, p2 differ from OpenCV's")
        assert -0.31 < ours[0] < -0.27, f"camera {k}: k1 {ours[0]:.3f} (barrel distortion, OpenCV ~ -0.29)"


def test_with_skew_the_real_stereo_pair_stays_at_opencvs_focal_lengths(real_stereo):
    # vfdrake's default estimates the skew that OpenCV lacks: one more parameter per camera, so
    # the RMS is at most OpenCV's (measured 0.2216 vs 0.2228 px) and the focal lengths move 0.06 %.
    comparison = compare_with_opencv(calibrate(real_stereo, distortion="radial"), real_stereo)
    assert comparison["skew_estimated"]
    assert comparison["rms_above_opencv_pct"] < 0.0, f"RMS {comparison['rms_above_opencv_pct']:+.2f} % vs OpenCV"
    assert comparison["focal_length_max_difference_pct"] < 0.1, comparison["focal_length_max_difference_pct"]


def test_opencv_stereo_calibration_on_exact_synthetic_data():
    observations, truth, _ = make_synthetic_dataset(8, 0.0, seed=0, setup="camera-only")
    reference = opencv_stereo_calibration(observations, "none")
    assert reference["rms_px"] < 1e-3, f"OpenCV RMS {reference['rms_px']} px on exact data"
    relative = abs(reference["K"][1][0, 0] / truth.K[1][0, 0] - 1)
    assert relative < 1e-3, f"camera 2 fx {100 * relative:.3f} % off"
    assert np.linalg.norm(reference["X_C1C2"][:3, 3] - truth.X_C1C[1][:3, 3]) < 1e-3, "X_C1C2 convention"
