"""``vfdrake report`` builder (vfdrake.runs.report): the report, its thesis table and figures."""
from __future__ import annotations

import json
import re

import pytest

from vfdrake.runs import report


def _table_rows(markdown):
    """Rows of the side-by-side table (the one with the header ``| quantity | thesis | vfdrake | note |``)."""
    lines = markdown.splitlines()
    start = lines.index("| quantity | thesis | vfdrake | note |")
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in re.split(r"(?<!\\)\|", line)[1:-1]])
    return rows


def test_markdown_table_escapes_bars_and_keeps_four_columns():
    text = report.markdown_table([("|error|", "1.7", "0.1", "a | b")])
    rows = _table_rows(text)
    assert rows == [["\\|error\\|", "1.7", "0.1", "a \\| b"]], f"table rows parsed as {rows}"


def test_thesis_plane_slope_error_is_computed_from_the_quoted_vectors():
    rows = {row[0]: row for row in report.draw_rows({"p_hat": [-0.0478, 0.0155, 0.8], "p_true": [-0.0478, 0.0155, 0.8],
                                                     "plane_slope_error_deg": 0.0})}
    slope = rows["plane slope error of p-hat (deg)"]
    # p-hat (-0.0461, 0.0128) against p_r (-0.0478, 0.0155): normals 0.18 deg apart.
    assert slope[1].startswith("0.18"), f"thesis slope error computed as {slope[1]}"
    assert slope[2] == "0", f"a perfect estimate should read 0 deg, got {slope[2]}"


def test_spread_of_the_thesis_table_3_1_matches_its_numbers():
    spread = report.subset_spread(report.THESIS["table_3_1"])
    assert spread[0] == pytest.approx(828.7196 - 810.3757), f"alpha spread {spread[0]}"


def test_a_missing_or_failing_section_is_named_and_the_rest_is_written(tmp_path):
    def good(out_dir, quick):
        return {"title": "good", "markdown": "body", "thesis_rows": [("q", "1", "2", "n")], "metrics": {"x": 1.0}}

    def bad(out_dir, quick):
        raise ValueError("boom")

    metrics = report.build_report(tmp_path, quick=True, sections=[
        ("absent", "vfdrake.analysis.no_such_module:report_section"), ("bad", bad), ("good", good)])
    text = (tmp_path / "report.md").read_text()
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["report_sections"] == ["good"], saved["report_sections"]
    missing = saved["report_missing_sections"]
    assert any(m.startswith("section absent: not available (ModuleNotFoundError") for m in missing), missing
    assert any(m.startswith("section bad: failed (ValueError: boom)") for m in missing), missing
    for line in missing:
        assert line in text, f"report.md does not state '{line}'"
    assert _table_rows(text) == [["q", "1", "2", "n"]]
    assert saved["good_x"] == 1.0 and metrics["good_x"] == 1.0


@pytest.mark.slow
def test_quick_report_has_the_thesis_rows_and_every_figure(tmp_path):
    metrics = report.build_report(tmp_path, quick=True)
    text = (tmp_path / "report.md").read_text()
    own = {"calibration", "grasp", "draw"}
    assert own <= set(metrics["report_sections"]), \
        f"sections {metrics['report_sections']}; missing: {metrics['report_missing_sections']}"
    rows = {row[0]: row for row in _table_rows(text)}
    expected = ["Table 3.1 camera 1 (alpha, beta, gamma, u0, v0), px, images 1-8",
                "Table 3.2 camera 2 (alpha, beta, gamma, u0, v0), px, images 1-8",
                "Table 3.3 T_b^c1 = X_C1B (t m; Euler deg), images 1-8",
                "Table 3.4 T_c2^c1 = X_C1C2 (t m; Euler deg), images 1-8",
                "grasp: position error in the pen frame dX, dY, dZ (mm)",
                "final plane estimate p-hat = (p1, p2, -1, p4)", "true plane p_r",
                "force overshoot at the first contact (N)"]
    for quantity in expected:
        assert quantity in rows, f"the thesis table has no row '{quantity}'"
    assert rows["Table 3.1 camera 1 (alpha, beta, gamma, u0, v0), px, images 1-8"][1].startswith("(816.6, 854.3"), \
        "Table 3.1 row does not quote the thesis's alpha, beta"
    assert rows["final plane estimate p-hat = (p1, p2, -1, p4)"][1].startswith("(-0.0461, 0.0128, -1, 1.235)")
    for quantity in expected:
        assert rows[quantity][2] != "n/a", f"row '{quantity}' has no measured value"
    # The rendered-image calibration is close to the station's cameras (alpha 816 px).
    assert abs(metrics["calibration_montecarlo_sigma0.1_cam1_alpha_rel_error_pct"]) < 2.0
    assert metrics["grasp_grasp_success"], "the report's grasp did not lift the pen"
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(figures) >= 14, f"only {len(figures)} figures embedded"
    absent = [f for f in figures if not (tmp_path / f).is_file()]
    assert not absent, f"embedded figures missing on disk: {absent}"
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert "report_missing_sections" in saved and saved["report_thesis_rows"] == len(_table_rows(text))


def test_the_imperfection_section_names_the_measured_cause_of_each_difference(tmp_path):
    """With stand-in ablation runs (no simulation): the table has a row per ablation and every
    figure beyond 2x of the thesis gets its cause or the statement that none is modelled."""
    import shutil
    from pathlib import Path

    (tmp_path / "calibrate").mkdir()
    shutil.copy(Path(__file__).parent / "data" / "calibration_rendered.yaml", tmp_path / "calibrate" / "calibration.yaml")
    (tmp_path / "calibrate" / "metrics.json").write_text(json.dumps({"X_BC1_translation_error_mm": 8.0, "rms_px": 0.2}))
    for name, values in (("grasp", {"grasp_image_error_px": 0.1, "grasp_position_error_x_mm": 0.2,
                                    "grasp_position_error_y_mm": 0.6, "grasp_position_error_z_mm": 0.5,
                                    "grasp_rotation_error_deg": 0.1}),
                         ("draw", {"force_overshoot_N": 2.0, "plane_slope_error_deg": 0.1, "servo_delay_s": 0.014})):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps(values))

    def runner(scenario, calibration, truth, kinds, workers, out_dir, on_progress, noise_seeds):
        assert "dist1" in calibration and "calibrate" in kinds and len(noise_seeds) == 4
        return {"noise seed 1": {"draw": {"plane_slope_error_deg": 0.09, "force_overshoot_N": 2.1}},
                "noise seed 2": {"draw": {"plane_slope_error_deg": 0.12, "force_overshoot_N": 1.9}},
                "servo": {"grasp": {"grasp_position_error_x_mm": 0.19}, "draw": {"force_overshoot_N": 0.5}},
                "lens": {"grasp": {"grasp_position_error_x_mm": 0.1}, "draw": {"force_overshoot_N": 1.9},
                         "calibrate": {"X_BC1_translation_error_mm": 7.5, "rms_px": 0.19,
                                       "cal_X_C1B_translation_spread_mm": 40.0}}}

    result = report.imperfections_section(tmp_path, quick=False, runner=runner)
    text = result["markdown"]
    assert "| without servo |" in text and "| without lens |" in text and "X_BC1 error (mm)" in text
    assert "servo transport delay 0.014 s" in text
    rows = {row[0]: row for row in result["thesis_rows"]}
    overshoot = rows["first-contact force overshoot (N): ours against the thesis"]
    assert overshoot[1] == "0.6" and "without servo: 0.5" in overshoot[3], overshoot
    grasp_x = rows["grasp dX (mm): ours against the thesis"]
    assert "smaller than the thesis" in grasp_x[3] and "end point" in grasp_x[3], grasp_x
    assert "within 2x" in rows["grasp dY (mm): ours against the thesis"][3]
    figures = {f["key"]: f for f in result["metrics"]["figures"]}
    assert figures["force_overshoot_N"]["explained"] and figures["force_overshoot_N"]["cause"] == "servo"
    # No corners.npz here: the default's calibration spreads are not measured, and say so.
    assert rows["Table 3.3: spread of T_b^c1's translation, largest component (mm): ours against the thesis"][3] \
        == "not measured"
    assert "| without lens | 7.5 |" in text and "T_b^c1 t spread (mm)" in text
    # The noise draws are rows of their own, not ablations; the slope (0.1 here, 0.09 and 0.12 in
    # the draws, median 0.1 against the thesis's 0.18) is within 2x and needs no cause.
    assert "| default, noise seed 1 |" in text and "noise seed 1" not in result["metrics"]["ablations"]
    assert figures["plane_slope_error_deg"]["differs"] is False
    quick = report.imperfections_section(tmp_path, quick=True)
    assert "no ablation was run" in quick["markdown"]
    assert "cause not measured (--quick)" in dict((r[0], r[3]) for r in quick["thesis_rows"])[
        "first-contact force overshoot (N): ours against the thesis"]


def test_calibration_spreads_of_the_thesis_tables_and_of_a_subset_comparison():
    spreads = report.thesis_calibration_spreads()
    # Table 3.3: t_x 1.3130 - 1.2577 m; Table 3.4 angles: -2.2894 - (-5.8154) deg; Tables 3.1-3.2
    # alpha/beta: 828.7196 - 810.3757 px (camera 1 alpha); u0/v0: 154.0182 - 112.3556 px (camera 2 v0).
    assert spreads["cal_X_C1B_translation_spread_mm"] == pytest.approx(55.3, abs=0.01)
    assert spreads["cal_X_C1C2_rotation_spread_deg"] == pytest.approx(3.526, abs=1e-3)
    assert spreads["cal_cam_focal_spread_px"] == pytest.approx(18.3439, abs=1e-3)
    assert spreads["cal_cam_principal_point_spread_px"] == pytest.approx(41.6626, abs=1e-3)
    failed = {"images 1-8": {"error": "x"}, "odd images": {"error": "x"}, "even images": {"error": "x"}}
    assert all(v is None for v in report.calibration_spread_metrics(failed).values())
