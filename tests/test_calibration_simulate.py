"""End-to-end test of ``vfdrake calibrate --simulate`` (vfdrake/calibration/simulate.py, issue 3).

The station renders both cameras while the arm carries the chessboard through 6 poses; the
corners come from the rendered images. About 15 s on one core.
"""
import json

import pytest


@pytest.mark.slow
def test_simulated_calibration_on_rendered_images(tmp_path):
    from vfdrake.cli import main

    out = tmp_path / "sim"
    assert main(["calibrate", "--simulate", "--poses", "6", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert "error" not in m, m.get("error")
    assert m["num_views"] == 6 and m["skipped_views"] == [], m["skipped_views"]
    assert m["X_BC1_translation_error_mm"] < 10.0, (
        f"X_BC1 translation error {m['X_BC1_translation_error_mm']:.2f} mm (thesis: within 10 mm)")
    assert m["X_BC1_rotation_error_deg"] < 1.0, (
        f"X_BC1 rotation error {m['X_BC1_rotation_error_deg']:.3f} deg (thesis: within 1 deg)")
    for k in (1, 2):
        assert m[f"cam{k}_alpha_rel_error_pct"] < 1.0, f"cam{k} alpha off by {m[f'cam{k}_alpha_rel_error_pct']:.2f} %"
    assert m["max_error_over_std"] < 3.0, (
        f"{m['max_error_over_std_key']}: error {m['max_error_over_std']:.2f} x its reported std")
    assert m["corner_order_prediction_agreement"] == 1.0
    for name in ("calibration.yaml", "corners.npz", "scenario.yaml", "camera1_pose0.png", "camera2_pose0.png"):
        assert (out / name).is_file(), f"{name} not written"
