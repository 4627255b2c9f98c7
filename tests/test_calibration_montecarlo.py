"""Tests of the Monte Carlo figures (thesis Figures 3.1-3.5) and the subset tables (3.1-3.4)."""
import json

import numpy as np
import pytest

from vfdrake.calibration.montecarlo import run_monte_carlo, subset_comparison, write_monte_carlo_outputs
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
