"""Tests for vfdrake.analysis.stereo_error: eq. (2.44) against the servo converging with image errors."""
import dataclasses as dc

import numpy as np
import pytest

from vfdrake.analysis.stereo_error import (
    parallel_rig, report_section, rig_from_cameras, run_cell, run_grid, simulate_servo, station_rig,
    summarize_grid, toed_in_rig, worst_case_servo_errors,
)
from vfdrake.scenario import Scenario


@pytest.mark.parametrize("baseline, distance", [(0.35, 2.5), (1.0, 1.0)])
def test_servo_monte_carlo_agrees_with_eq_2_44_on_the_parallel_rig(baseline, distance):
    cell = run_cell(parallel_rig(baseline, distance), sigma_px=0.5, trials=12, seed=3)
    assert cell.converged_trials == cell.trials, f"{cell.trials - cell.converged_trials} servo runs did not stop"
    for axis in ("dX", "dY", "dZ"):
        ratio = cell.ratio["first_order"][axis]
        assert abs(ratio - 1.0) < 0.2, (f"b {baseline} m, D {distance} m: servo MC RMS {axis} "
                                        f"{cell.mc_rms_m[axis] * 1e3:.3f} mm is {ratio:.3f} x eq. 2.44")
        # closed form for sigma: 12 trials scatter by ~ 1/sqrt(24) = 20 %, so a looser bound
        assert 0.5 < cell.ratio["sigma_formula"][axis] < 1.5
    # The servo stops where the exact 2.43 solve says (its fixed point is y = y_r).
    assert cell.max_servo_vs_exact_m < 1e-7, f"servo vs 2.43 solve {cell.max_servo_vs_exact_m:.2e} m"


def test_toe_in_scales_the_error_by_range_squared_over_distance_squared():
    # b = D = 1 m: R^2 / D^2 = 1.25, outside the 20 % of eq. 2.44; the rig's linearization matches.
    cell = run_cell(toed_in_rig(1.0, 1.0), sigma_px=0.5, trials=8, seed=4)
    for axis in ("dX", "dZ"):
        assert cell.ratio["first_order"][axis] == pytest.approx(1.25, abs=0.01), \
            f"toed-in {axis}: MC/(2.44) {cell.ratio['first_order'][axis]:.4f}, expected 1 + b^2/(4 D^2)"
        assert cell.ratio["rig_linear"][axis] == pytest.approx(1.0, abs=0.01)
    assert cell.ratio["first_order"]["dY"] == pytest.approx(np.sqrt(1.25), abs=0.01)
    summary = summarize_grid([cell])
    assert summary["toed_in_all_within_tolerance"] is False and summary["toed_in_cells_outside_tolerance"]


@pytest.mark.parametrize("make_rig", [lambda: parallel_rig(0.7, 2.0), lambda: toed_in_rig(0.5, 1.5),
                                      lambda: station_rig(Scenario())])
def test_noise_free_servo_converges_to_the_goal(make_rig):
    rig = make_rig()
    start = rig.p_BGoal + np.array([0.03, -0.02, 0.04])
    trial = simulate_servo(rig, np.zeros(4), start)
    error = np.linalg.norm(trial.p_BFinal - rig.p_BGoal)
    assert trial.converged and error < 1e-6, \
        f"{rig.name}: stopped {error:.2e} m from the goal after {trial.steps} steps"


def test_fixed_point_does_not_depend_on_the_gain():
    rig = toed_in_rig(0.7, 2.0)
    injected = np.array([0.6, -0.3, -0.4, 0.2])
    slow = simulate_servo(rig, injected, rig.p_BGoal + 0.01, gain=1.5)
    fast = simulate_servo(rig, injected, rig.p_BGoal - 0.01, gain=6.0)
    assert np.linalg.norm(slow.p_BFinal - fast.p_BFinal) < 1e-7
    assert np.linalg.norm(slow.p_BFinal - rig.p_BGoal) > 1e-4, "a 0.6 px error must move the rest point"


def test_thesis_worst_case_on_the_servo():
    # Thesis 3.3: b 0.7 m, Z 2 m, f 850, |du| = 1 px -> "dX = 3 mm and dZ = 14 mm".
    dX, dZ = worst_case_servo_errors(parallel_rig(0.7, 2.0, 850.0), 1.0)
    assert dX == pytest.approx(2.353e-3, rel=1e-3) and dZ == pytest.approx(13.536e-3, rel=1e-3), \
        f"servo worst case dX {dX * 1e3:.2f} mm, dZ {dZ * 1e3:.2f} mm"


def test_station_rig_geometry_from_the_default_scenario():
    rig = station_rig(Scenario())
    assert rig.baseline == pytest.approx(0.7, abs=1e-9)
    assert 1.8 < rig.distance < 2.0, f"board centre {rig.distance:.3f} m from the rig midpoint"
    # toe-in of each camera about 11 degrees (README)
    angle = np.degrees(np.arccos(np.clip(rig.X_BC1[:3, 2] @ rig.X_BC2[:3, 2], -1, 1))) / 2
    assert 9.0 < angle < 13.0, f"toe-in {angle:.1f} deg"


def test_bad_input_raises_clear_errors():
    with pytest.raises(ValueError, match="distance"):
        parallel_rig(0.7, -1.0)
    with pytest.raises(ValueError, match="baseline"):
        toed_in_rig(0.0, 2.0)
    with pytest.raises(ValueError, match="sigma"):
        run_cell(parallel_rig(0.7, 2.0), sigma_px=-0.5, trials=5)
    with pytest.raises(ValueError, match="trials"):
        run_cell(parallel_rig(0.7, 2.0), sigma_px=0.5, trials=1)
    with pytest.raises(ValueError, match="distances"):
        run_grid(0.5, 2, distances=(2.0, float("nan")))
    with pytest.raises(ValueError, match="behind camera 1"):
        rig = parallel_rig(0.7, 2.0)
        rig_from_cameras(rig.K1, rig.K2, rig.X_BC1, rig.X_BC2, [0.0, 0.0, -1.0])
    one_camera = dc.replace(Scenario(), cameras=Scenario().cameras[:1])
    with pytest.raises(ValueError, match="cameras"):
        station_rig(one_camera)


@pytest.mark.slow
def test_report_section(tmp_path):
    section = report_section(tmp_path, quick=True)
    assert (tmp_path / "stereo_error.png").stat().st_size > 10_000
    assert "](stereo_error.png)" in section["markdown"] and section["title"]
    assert all(len(row) == 4 for row in section["thesis_rows"]) and len(section["thesis_rows"]) >= 4
    assert section["metrics"]["max_ratio_deviation_parallel_first_order"] < 0.2
