"""The thesis's numbers and the rows beside ours (vfdrake/analysis/thesis_numbers.py), shared by
report.md and each run's index.html."""
import pytest

from vfdrake.analysis.thesis_numbers import (THESIS, calibration_rig_rows, draw_rows, format_value, grasp_rows,
                                             thesis_value_by_key)


def test_the_report_uses_the_same_table():
    from vfdrake.runs import report

    assert report.THESIS is THESIS and report.grasp_rows is grasp_rows and report.draw_rows is draw_rows


def test_the_thesis_column_is_derived_from_the_thesis_table():
    values = thesis_value_by_key()
    assert values["grasp_position_error_x_mm"] == f"~{THESIS['grasp_error_mm'][0]:g} (eq. 3.3)"
    assert values["grasp_image_error_px"] == "1.7 (sec. 3.2)"
    assert values["force_reference_N"].startswith(f"{THESIS['force_reference_N']:g}")
    # sec. 3.4's final p-hat against the measured plane: 0.18 deg between the normals
    assert float(values["plane_slope_error_deg"].split()[0]) == pytest.approx(0.182, abs=0.01)
    assert float(values["force_overshoot_N"].lstrip("~").split()[0]) == pytest.approx(0.6)


def test_grasp_rows_set_eq_3_3_beside_ours():
    rows = grasp_rows({"grasp_image_error_px": 0.106, "grasp_position_error_x_mm": 0.13,
                       "grasp_position_error_y_mm": 0.01, "grasp_position_error_z_mm": 0.47,
                       "grasp_rotation_error_deg": 0.13, "grasp_success": True})
    by_quantity = {row[0]: row for row in rows}
    position = by_quantity["grasp: position error in the pen frame dX, dY, dZ (mm)"]
    assert position[1] == "~(3, 1, 2) (eq. 3.3)" and position[2] == "(0.13, 0.01, 0.47)", position


def test_calibration_rows_only_where_the_truth_is_known():
    assert calibration_rig_rows({"rms_px": 0.2}) == [], "no truth, no comparison"
    rows = calibration_rig_rows({"calibration_X_BC1_translation_error_mm": 8.15,
                                 "calibration_X_BC1_rotation_error_deg": 0.66,
                                 "calibration_cam1_alpha_rel_error_pct": -0.57, "calibration_rms_px": 0.219},
                                prefix="calibration_")
    quantities = [row[0] for row in rows]
    assert quantities == ["calibration: relative error of the focal lengths alpha, beta, largest (%)",
                          "calibration: X_BC1 error (mm; deg)", "calibration: reprojection RMS (px)"], quantities
    assert rows[0][2] == "0.57" and rows[1][1].startswith("< 10 mm; < 1 deg"), rows


def test_format_value():
    assert format_value(None) == "n/a" and format_value(float("nan")) == "n/a"
    assert format_value(True) == "yes" and format_value((1.23456, 2)) == "(1.23, 2)"
