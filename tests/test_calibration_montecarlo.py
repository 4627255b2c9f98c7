"""Tests of the Monte Carlo figures (thesis Figures 3.1-3.5), the subset tables (3.1-3.4) and the std check."""
import json

import numpy as np
import pytest

from vfdrake.calibration.montecarlo import (outlier_observations, run_monte_carlo, std_check, subset_comparison,
                                            write_monte_carlo_outputs)
from vfdrake.calibration.observations import CalibrationError
from vfdrake.calibration.pipeline import make_synthetic_dataset


def test_monte_carlo_errors_grow_with_noise_and_files_are_written(tmp_path):
    messages = []
    results = run_monte_carlo(sigmas=(0.05, 0.5), trials=3, progress=messages.append)
    assert len(messages) == 2 and results["failures"] == [0, 0]
    after = results["metrics"]["X_BC1_translation_error_mm"]
    assert after[1] > 3 * after[0], f"X_BC1 error should grow ~10x from 0.05 to 0.5 px: {after}"
    before = results["metrics"]["before_X_GT_translation_error_mm"]
    assert all(b > 5 * a for a, b in zip(results["metrics"]["X_GT_translation_error_mm"], before))
    crb = results["crb"]["X_BC1_translation_error_mm"]
    assert np.isclose(crb[1], 10 * crb[0]), "the CRB scales linearly with sigma"
    paths = write_monte_carlo_outputs(results, tmp_path, subsets={"x": 1})
    names = {p.name for p in paths}
    assert {"montecarlo.json", "fig3_1_intrinsics_cam1.png", "fig3_2_intrinsics_cam2.png", "fig3_3_X_C1C2.png",
            "fig3_4_X_BC1.png", "fig3_5_X_GT.png"} <= names
    assert all(p.stat().st_size > 1000 for p in paths)
    document = json.loads((tmp_path / "montecarlo.json").read_text())
    assert document["sigmas"] == [0.05, 0.5] and "subset_comparison" in document


def test_subset_comparison_tables():
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=0)
    table = subset_comparison(observations)
    assert list(table) == ["images 1-8", "odd images", "even images"]
    assert table["odd images"]["views"] == [1, 3, 5, 7]
    for entry in table.values():
        assert "error" not in entry, entry.get("error")
        alpha = entry["cam1"]["alpha"]
        assert abs(alpha / truth.K[0][0, 0] - 1) < 0.05, f"alpha {alpha:.1f} from views {entry['views']}"
        assert len(entry["T_b^c1"]["rpy_deg"]) == 3 and len(entry["T_c2^c1"]["t_m"]) == 3


def test_bad_arguments():
    with pytest.raises(CalibrationError, match="trials"):
        run_monte_carlo(trials=0)
    with pytest.raises(CalibrationError, match="draws"):
        std_check(draws=2)


def _check_ratios(document, case, low, high, class_low, class_high):
    result = document["cases"][case]
    assert low < result["min_ratio"] and result["max_ratio"] < high, (
        f"{case}: reported std / Monte Carlo spread {result['min_ratio']:.2f}-{result['max_ratio']:.2f} over the "
        f"parameters, expected within {low}-{high}")
    for name, ratio in result["class_ratio"].items():
        assert class_low < ratio < class_high, f"{case}: {name} median ratio {ratio:.2f}"


def test_outlier_case_moves_six_corners_of_camera_1s_second_view():
    corrupted, _ = outlier_observations(7)
    clean, _ = outlier_observations(7, outliers=False)
    moved = np.linalg.norm(corrupted.image_points - clean.image_points, axis=-1)
    assert np.count_nonzero(moved) == 6 and np.count_nonzero(moved[0, 1]) == 6
    assert moved.max() < 25 * np.sqrt(2) and moved[moved > 0].min() > 15 * np.sqrt(2)


def test_reported_std_matches_the_monte_carlo_spread_with_the_cauchy_loss():
    """Must-show of issue 17: on the outlier case the Cauchy loss's std is within 1.5x of the
    spread over re-draws of noise and outliers (60 draws here: measured 0.85-1.20 per parameter,
    class medians 1.03-1.09; sampling error ~9 %). The linear loss on clean data stays ~1."""
    document = std_check(draws=60, cases=(("cauchy", True), ("linear", False)))
    _check_ratios(document, "cauchy", 1 / 1.5, 1.5, 0.9, 1.2)
    _check_ratios(document, "linear_clean", 1 / 1.5, 1.5, 0.9, 1.2)


@pytest.mark.slow
def test_reported_std_matches_the_monte_carlo_spread_over_400_draws():
    """400 draws (~35 s on a quiet machine, 2 min loaded): every parameter within 10 % (measured
    Cauchy 0.94-1.02, linear on clean data 0.93-1.03; sampling error ~3.5 %)."""
    document = std_check(draws=400, cases=(("cauchy", True), ("linear", False)))
    _check_ratios(document, "cauchy", 0.9, 1.1, 0.95, 1.05)
    _check_ratios(document, "linear_clean", 0.9, 1.1, 0.95, 1.05)
