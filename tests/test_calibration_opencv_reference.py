"""Tests of the OpenCV reference calibration and the vfdrake-vs-OpenCV comparison."""
import numpy as np
import pytest

from vfdrake.calibration.opencv_reference import opencv_flags, opencv_reference_calibration
from vfdrake.calibration.pipeline import estimate_errors, calibrate, make_synthetic_dataset

POSES = ("X_BC1", "X_C1C2", "X_GT")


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
