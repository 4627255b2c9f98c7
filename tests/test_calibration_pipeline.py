"""Tests of the three-step calibration (thesis 2.2) against truth, the CRB and real photographs."""
from pathlib import Path

import numpy as np
import pytest

from vfdrake.calibration.bundle import cramer_rao_bound
from vfdrake.calibration.io import load_image_folder
from vfdrake.calibration.observations import CalibrationError
from vfdrake.calibration.opencv_reference import opencv_calibrate_camera
from vfdrake.calibration.pipeline import calibrate, compare_with_truth, make_synthetic_dataset

REAL_IMAGES = Path(__file__).resolve().parent / "data" / "opencv_stereo"  # OpenCV sample photographs
ISSUE_KEYS = [f"cam{k}_{m}" for k in (1, 2) for m in ("alpha_rel_error_pct", "beta_rel_error_pct",
                                                       "gamma_abs_error", "principal_point_error_px")] + [
    f"{p}_{m}" for p in ("X_BC1", "X_C1C2", "X_GT") for m in ("translation_error_mm", "rotation_error_deg")]


def _mean_metrics(trials, sigma, seed0):
    rows = []
    for trial in range(trials):
        observations, truth, _ = make_synthetic_dataset(8, sigma, seed=seed0 + trial)
        rows.append(compare_with_truth(calibrate(observations), truth))
    return {key: float(np.mean([row[key] for row in rows])) for key in rows[0]}, observations, truth


@pytest.fixture(scope="module")
def twenty_draws():
    return _mean_metrics(20, 0.1, 0)


def test_metric_keys_of_issue_3(twenty_draws):
    mean, _, _ = twenty_draws
    missing = [key for key in ISSUE_KEYS + ["rms_px", "solve_wall_seconds"] if key not in mean]
    assert not missing, f"missing metrics: {missing}"
    assert all(f"before_{key}" in mean for key in ISSUE_KEYS)


def test_thesis_accuracy_at_0p1_px_over_20_draws(twenty_draws):
    mean, _, _ = twenty_draws
    for k in (1, 2):
        for name in ("alpha", "beta"):
            value = mean[f"cam{k}_{name}_rel_error_pct"]
            assert value < 0.7, f"camera {k} {name}: mean error {value:.3f} % (thesis: within 0.7 %)"
    for pose in ("X_BC1", "X_C1C2"):
        assert mean[f"{pose}_translation_error_mm"] < 10.0, f"{pose}: {mean[f'{pose}_translation_error_mm']:.2f} mm"
        assert mean[f"{pose}_rotation_error_deg"] < 1.0, f"{pose}: {mean[f'{pose}_rotation_error_deg']:.3f} deg"
    for metric in ("translation_error_mm", "rotation_error_deg"):
        before, after = mean[f"before_X_GT_{metric}"], mean[f"X_GT_{metric}"]
        assert after < 0.2 * before, f"X_GT {metric}: final step {after:.4f} vs steps 1-2 {before:.4f}"
    assert abs(mean["rms_px"] / (0.1 * np.sqrt(2)) - 1) < 0.1, f"RMS {mean['rms_px']:.4f} px for sigma 0.1"


def test_errors_within_1p25_of_the_cramer_rao_bound():
    # The joint optimization is the ML estimator; started at the truth it finds the same optimum
    # as the full pipeline (checked above) in a tenth of the time, so 200 draws fit in seconds.
    # (The mean of |error| over only 20 draws scatters by ~17 % for a scalar metric.)
    from vfdrake.calibration.bundle import bundle_adjust
    from vfdrake.calibration.pipeline import estimate_errors

    rows = []
    for trial in range(200):
        observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=5000 + trial)
        rows.append(estimate_errors(bundle_adjust(observations, truth).estimate, truth))
    mean = {key: float(np.mean([row[key] for row in rows])) for key in rows[0]}
    crb = cramer_rao_bound(observations, truth, 0.1, samples=50000).mean_abs_errors
    ratios = {key: mean[key] / crb[key] for key in ISSUE_KEYS}
    too_large = {key: round(r, 2) for key, r in ratios.items() if r > 1.25}
    assert not too_large, f"mean error / CRB-predicted mean error above 1.25: {too_large}"
    too_small = {key: round(r, 2) for key, r in ratios.items() if r < 0.75}
    assert not too_small, f"errors far below the bound (the bound or the metrics are wrong): {too_small}"


@pytest.mark.parametrize("setup,cameras", [("eye-to-hand", [0]), ("eye-in-hand", None), ("eye-in-hand", [0]),
                                           ("camera-only", None)])
def test_other_setups_recover_the_truth(setup, cameras):
    observations, truth, _ = make_synthetic_dataset(8, 0.0, seed=0, setup=setup)
    result = calibrate(observations, cameras=cameras)
    metrics = compare_with_truth(result, truth)
    errors = {key: value for key, value in metrics.items() if key.endswith(("_mm", "_deg", "_pct", "_px", "error"))
              and not key.startswith("before") and key != "rms_px"}
    worst = max(errors, key=errors.get)
    assert errors[worst] < 1e-4, f"{setup} cameras {cameras}: {worst} = {errors[worst]}"


def test_radial_distortion_is_estimated():
    observations, truth, _ = make_synthetic_dataset(8, 0.0, seed=2, dist=[(-0.8, 0.3), (0.6, -0.2)])
    plain = calibrate(observations)
    radial = calibrate(observations, distortion="radial")
    assert radial.rms_px < 1e-6 < 1e-3 < plain.rms_px, (
        f"RMS pinhole {plain.rms_px:.2e}, radial {radial.rms_px:.2e} px on exact distorted data")
    assert np.allclose(radial.final.dist[0], [-0.8, 0.3, 0, 0, 0], atol=1e-4), f"k1, k2 = {radial.final.dist[0]}"
    assert np.allclose(radial.final.dist[1], [0.6, -0.2, 0, 0, 0], atol=1e-4), f"k1, k2 = {radial.final.dist[1]}"


def test_truth_as_dict_and_bad_setup():
    observations, truth, _ = make_synthetic_dataset(8, 0.0, seed=0)
    result = calibrate(observations)
    metrics = compare_with_truth(result, {"K1": truth.K[0], "K2": truth.K[1], "X_BC1": truth.X_RC1,
                                          "X_C1C2": truth.X_C1C[1], "X_GT": truth.X_ST})
    assert metrics["X_GT_translation_error_mm"] < 1e-6
    with pytest.raises(CalibrationError, match="unknown setup"):
        calibrate(observations, setup="hand-in-eye")


@pytest.fixture(scope="module")
def real_observations():
    observations, report = load_image_folder(REAL_IMAGES, (9, 6), 1.0)
    return observations


def test_real_photographs_match_opencv_without_distortion(real_observations):
    for k in range(2):
        mono = real_observations.cameras([k])
        reference = opencv_calibrate_camera(mono, 0, "none")
        ours = calibrate(mono, skew=False)
        for i, name in ((0, "fx"), (4, "fy")):
            relative = abs(ours.final.K[0].flat[i] / reference["K"].flat[i] - 1)
            assert relative < 0.005, f"camera {k + 1} {name}: {100 * relative:.3f} % from cv2.calibrateCamera"


def test_real_photographs_radial_rms_close_to_opencv(real_observations):
    for k in range(2):
        mono = real_observations.cameras([k])
        reference = opencv_calibrate_camera(mono, 0, "radial")
        ours = calibrate(mono, skew=False, distortion="radial")
        assert ours.rms_px < 1.05 * reference["rms_px"], (
            f"camera {k + 1}: RMS {ours.rms_px:.4f} px vs OpenCV k1,k2 fit {reference['rms_px']:.4f} px")
        assert ours.rms_px < 0.3, f"camera {k + 1}: radial model RMS {ours.rms_px:.3f} px (pinhole ~1.6 px)"


def test_real_stereo_pair_camera_only(real_observations):
    result = calibrate(real_observations, distortion="radial", skew=False)
    baseline = np.linalg.norm(result.final.X_C1C2[:3, 3])
    assert result.rms_px < 0.3, f"stereo RMS {result.rms_px:.3f} px"
    assert 3.0 < baseline < 3.7, f"baseline {baseline:.2f} squares"


@pytest.mark.parametrize("seed", [4006, 4008])
def test_strong_noise_still_reaches_the_global_optimum(seed):
    # At 1 px noise the small board's closed form can fail or be absurd (these seeds did); the
    # fallbacks (zero skew, centred principal point, per-camera refinement, robot-aided focal
    # length) must still lead the joint optimization to the optimum found from the truth. The
    # discarded starts' degenerate solutions raise no undetermined-parameter warning.
    import warnings

    from vfdrake.calibration.bundle import UndeterminedParametersWarning, bundle_adjust

    observations, truth, _ = make_synthetic_dataset(8, 1.0, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UndeterminedParametersWarning)
        result = calibrate(observations)
    assert result.bundle.undetermined == []
    reference = bundle_adjust(observations, truth)
    assert abs(result.rms_px - reference.rms_px) < 1e-6 * reference.rms_px, (
        f"seed {seed}: RMS {result.rms_px:.5f} px vs {reference.rms_px:.5f} px from the truth "
        f"(closed forms {result.options['closed_form_models']})")
