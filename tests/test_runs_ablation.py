"""Imperfection ablations (vfdrake.runs.ablation): what each removal changes, and the causes named."""
import math

import numpy as np
import pytest

from vfdrake.runs.ablation import (CONTROLLER_ABLATIONS, IMPERFECTION_GROUPS, ablation_calibration,
                                   explain_differences, without_imperfection)
from vfdrake.scenario import load_scenario


@pytest.fixture(scope="module")
def default():
    return load_scenario()


def test_the_default_scenario_has_every_imperfection_the_ablations_remove(default):
    r = default.robot
    assert r.servo_delay_s > 0 and r.link_length_error_m and r.joint_offset_error_deg
    assert default.control.pen_stiffness_N_per_m != default.pen.tip_stiffness_N_per_m
    assert all(c.distortion for c in default.cameras) and default.image.full_well_electrons > 0
    assert not default.force_sensor.average_samples and default.pen.grasp_offset_m
    assert default.whiteboard.tilt_stiffness_Nm_per_rad > 0


def test_each_removal_changes_only_its_own_group(default):
    servo = without_imperfection(default, "servo")
    assert servo.robot.servo_delay_s == 0 and not servo.robot.joint_speed_limit_deg_s
    assert servo.control.servo_dead_time_s == 0 and servo.robot.link_length_error_m == default.robot.link_length_error_m
    kin = without_imperfection(default, "kinematics")
    assert not kin.robot.link_length_error_m and not kin.robot.joint_offset_error_deg
    assert kin.robot.servo_delay_s == default.robot.servo_delay_s
    k = without_imperfection(default, "pen stiffness")
    assert k.control.pen_stiffness_N_per_m == default.pen.tip_stiffness_N_per_m
    lens = without_imperfection(default, "lens")
    assert all(not c.distortion for c in lens.cameras) and lens.image == default.image
    sensor = without_imperfection(default, "image sensor")
    assert sensor.image.full_well_electrons == 0 and all(c.capture_jitter_s == 0 for c in sensor.cameras)
    assert all(c.distortion for c in sensor.cameras)
    ft = without_imperfection(default, "F/T read")
    assert ft.force_sensor.average_samples and not ft.force_sensor.synchronized
    grasp = without_imperfection(default, "grasp offset")
    assert not grasp.pen.grasp_offset_m and grasp.pen.grasp_offset_deg == 0.0
    board = without_imperfection(default, "board flexibility")
    assert board.whiteboard.tilt_stiffness_Nm_per_rad == 0.0 and board.whiteboard.dots == default.whiteboard.dots
    for name in CONTROLLER_ABLATIONS:
        assert without_imperfection(default, name) is default
    with pytest.raises(KeyError, match="unknown imperfection 'gravity'.*kinematics"):
        without_imperfection(default, "gravity")
    assert set(IMPERFECTION_GROUPS) == {"servo", "kinematics", "pen stiffness", "lens", "image sensor", "F/T read",
                                        "grasp offset", "board flexibility"}


def test_the_lens_and_calibration_ablations_change_the_controllers_calibration():
    calibration = {"K1": np.eye(3), "dist1": np.array([-0.3, 0, 0, 0, 0]), "dist2": np.array([-0.28, 0, 0, 0, 0])}
    truth = {"K1": 2 * np.eye(3), "dist1": np.zeros(5), "dist2": np.zeros(5)}
    assert ablation_calibration("calibration", calibration, truth)["K1"][0, 0] == 2.0
    lens = ablation_calibration("lens", calibration, truth)
    assert not np.any(lens["dist1"]) and calibration["dist1"][0] == -0.3, "the original is not modified"
    assert ablation_calibration("servo", calibration, truth) is calibration


FIGURES = [("a", "figure a", 2.0, "thesis cause a"), ("b", "figure b", 1.0, "thesis cause b"),
           ("c", "figure c", 1.0, "thesis cause c"), ("d", "figure d", 1.0, "thesis cause d")]


def test_a_figure_above_the_thesis_is_explained_by_the_removal_that_closes_the_gap():
    base = {"a": 10.0, "b": 0.2, "c": 1.5, "d": None}
    ablations = {"servo": {"a": 9.0, "b": 0.21}, "lens": {"a": 2.5, "b": 0.19, "c": 1.4}}
    rows = {r["key"]: r for r in explain_differences(FIGURES, base, ablations)}
    a = rows["a"]
    assert a["differs"] and a["cause"] == "lens" and a["without"] == 2.5 and a["explained"]
    assert a["ratio"] == pytest.approx(5.0) and "without lens: 2.5" in a["text"]
    b = rows["b"]
    assert b["differs"] and not b["explained"] and "5.0x smaller than the thesis" in b["text"]
    assert "thesis cause b" in b["text"], "a figure better than the thesis names the thesis's own cause"
    assert not rows["c"]["differs"] and "within 2x" in rows["c"]["text"]
    assert rows["d"]["text"] == "not measured"


def test_a_removal_that_moves_the_figure_little_is_not_called_the_cause():
    rows = explain_differences(FIGURES[:1], {"a": 10.0}, {"servo": {"a": 9.0}})
    assert rows[0]["cause"] == "servo" and not rows[0]["explained"]
    assert "none of the modelled imperfections" in rows[0]["text"]
    # Without ablation runs nothing is named.
    rows = explain_differences(FIGURES[:1], {"a": 10.0}, {})
    assert rows[0]["cause"] is None and rows[0]["differs"] and not rows[0]["explained"]
    assert math.isclose(rows[0]["ratio"], 5.0)


def test_a_figure_above_the_thesis_that_no_removal_lowers_says_so():
    rows = explain_differences(FIGURES[:1], {"a": 10.0}, {"servo": {"a": 11.0}, "lens": {"a": 10.5}})
    assert rows[0]["differs"] and not rows[0]["explained"] and rows[0]["cause"] == "servo"
    assert "no removal of a modelled imperfection lowers it" in rows[0]["text"]


def test_a_figure_below_the_thesis_is_explained_by_the_run_that_adds_the_thesis_cause():
    # ours 0.1 against the thesis's 1.0 (10x below); adding the thesis's own cause gives 0.6:
    # log gap ln 10, what remains |ln 0.6|: 78 % closed -> explained.
    rows = explain_differences(FIGURES[1:2], {"b": 0.1},
                               {"servo": {"b": 0.09}, "thesis end-point error": {"b": 0.6}})
    b = rows[0]
    assert b["explained"] and b["cause"] == "thesis end-point error" and b["without"] == 0.6
    assert "with the thesis's 1.7 px end-point error added: 0.6" in b["text"] and "78 %" in b["text"], b["text"]
    assert "the thesis's own cause, measured: thesis cause b" in b["text"], b["text"]
    # One of our own ablations that closes the gap (our method's part in doing better) is named,
    # and the thesis's cause is then said to be not modelled.
    rows = explain_differences(FIGURES[1:2], {"b": 0.1}, {"undistortion off": {"b": 0.5}})
    assert rows[0]["explained"] and "with undistortion off: 0.5" in rows[0]["text"]
    assert "not modelled: thesis cause b" in rows[0]["text"], rows[0]["text"]
    # A run that moves it only a little toward the thesis does not explain it.
    rows = explain_differences(FIGURES[1:2], {"b": 0.1}, {"thesis end-point error": {"b": 0.2}})
    assert not rows[0]["explained"] and "not from an imperfection we model" in rows[0]["text"]


def test_a_single_run_beyond_2x_is_weighed_against_its_noise_draws():
    # This run 0.1 against the thesis's 1.0 (10x below); the same lab with other noise seeds
    # gives 0.5, 0.6, 0.7: the median with this run, 0.55, is within 2x -> the draw explains it.
    rows = explain_differences(FIGURES[1:2], {"b": 0.1}, {"servo": {"b": 0.09}}, spread={"b": [0.5, 0.6, 0.7]})
    b = rows[0]
    assert b["explained"] and b["cause"] == "noise draw" and b["without"] == 0.55, b
    assert "median 0.55" in b["text"] and "within 2x" in b["text"], b["text"]
    # Draws that stay far below the thesis leave it unexplained and are quoted.
    rows = explain_differences(FIGURES[1:2], {"b": 0.1}, {"servo": {"b": 0.09}}, spread={"b": [0.12, 0.2]})
    assert not rows[0]["explained"] and "0.1 to 0.2, median 0.12" in rows[0]["text"], rows[0]["text"]
    # A figure within 2x is left alone.
    rows = explain_differences(FIGURES[1:2], {"b": 0.8}, {}, spread={"b": [0.01]})
    assert not rows[0]["differs"] and rows[0]["text"] == "within 2x of the thesis"


def test_mean_of_draws_averages_sizes_and_needs_every_draw_to_succeed():
    from vfdrake.runs.ablation import mean_of_draws
    draws = [{"x": 1.0, "y": -3.0, "grasp_success": True, "grasp_phase": "done"},
             {"x": 3.0, "y": 1.0, "grasp_success": False, "grasp_phase": "failed"}]
    out = mean_of_draws(draws, ["x", "y", "grasp_success", "grasp_phase"])
    assert out["x"] == 2.0 and out["y"] == 2.0 and out["x_draws"] == [1.0, 3.0], out
    assert out["grasp_success"] is False and out["grasp_phase"] == "done"
