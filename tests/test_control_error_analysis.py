"""Tests for vfdrake.control.error_analysis (thesis eqs. 2.40-2.44 and section 3.3's numbers)."""
import numpy as np
import pytest

from vfdrake.control.error_analysis import (
    exact_position_error, first_order_position_error, monte_carlo_position_error,
    predicted_rms_position_error, project_simplified_rig, worst_case_position_error,
)

BASELINE, DISTANCE, FOCAL = 0.7, 2.0, 850.0      # thesis section 3.3: b ~ 0.7 m, Z ~ 2 m, f ~ 850


def test_thesis_worst_case_numbers():
    # Thesis 3.3: worst-case |du| = 1 px gives "dX = 3 mm and dZ = 14 mm".
    dX, dZ = worst_case_position_error(1.0, DISTANCE, BASELINE, FOCAL)
    assert dX == pytest.approx(2.0 / 850.0, rel=1e-12)                 # 2.353 mm
    assert dZ == pytest.approx(2.0 * 4.0 / (850.0 * 0.7), rel=1e-12)   # 13.445 mm
    assert abs(dZ - 14e-3) < 1e-3 and abs(dX - 3e-3) < 1e-3, \
        f"first order gives dX = {dX * 1e3:.2f} mm, dZ = {dZ * 1e3:.2f} mm against the thesis's 3 and 14 mm"
    exact_x = exact_position_error((0, 0, DISTANCE), 1.0, 0.0, 1.0, BASELINE, FOCAL)
    exact_z = exact_position_error((0, 0, DISTANCE), -1.0, 0.0, 1.0, BASELINE, FOCAL)
    assert exact_x[0] == pytest.approx(2.3529e-3, rel=1e-4) and abs(exact_x[2]) < 1e-15
    assert exact_z[2] == pytest.approx(13.536e-3, rel=1e-4), f"exact dZ {exact_z[2] * 1e3:.4f} mm"


def test_exact_solution_satisfies_perturbed_projections():
    rng = np.random.default_rng(0)
    for _ in range(20):
        point = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(1.0, 3.0)])
        du1, dv1, du2 = rng.normal(0, 2.0, 3)
        delta = exact_position_error(point, du1, dv1, du2, BASELINE, FOCAL)
        u1, v1, u2, _ = project_simplified_rig(point + delta, BASELINE, FOCAL)     # eqs. 2.42-2.43
        u1_0, v1_0, u2_0, _ = project_simplified_rig(point, BASELINE, FOCAL)
        np.testing.assert_allclose([u1 - u1_0, v1 - v1_0, u2 - u2_0], [du1, dv1, du2], atol=1e-9)


def test_first_order_matches_exact_for_small_errors():
    rng = np.random.default_rng(1)
    du1, dv1, du2 = rng.normal(0, 0.3, 3)
    exact = exact_position_error((0, 0, DISTANCE), du1, dv1, du2, BASELINE, FOCAL)
    approx = np.array(first_order_position_error(du1, du2, DISTANCE, BASELINE, FOCAL, dv1))
    np.testing.assert_allclose(approx, exact, rtol=0.01, atol=1e-7,
                               err_msg="eq. 2.44 is the first-order solution of the 3x3 system")


@pytest.mark.parametrize("baseline, distance", [(0.7, 2.0), (0.4, 1.5), (1.0, 3.0)])
def test_predicted_rms_matches_monte_carlo(baseline, distance):
    sigma = 0.5
    predicted = predicted_rms_position_error(sigma, distance, baseline, FOCAL)
    simulated = monte_carlo_position_error(sigma, distance, baseline, FOCAL, n_samples=4000, seed=2)
    for name in ("dX", "dY", "dZ"):
        p, s = getattr(predicted, name), getattr(simulated, name)
        assert s == pytest.approx(p, rel=0.05), f"{name}: predicted {p * 1e3:.3f} mm, MC {s * 1e3:.3f} mm"
    with pytest.raises(ValueError, match="Z > 0"):
        project_simplified_rig((0, 0, -1.0), baseline, FOCAL)


def test_vertical_focal_length_scales_only_dY():
    # Our station's cameras have fx 816, fy 854: dY follows f_v, dX and dZ follow f.
    point, (du1, dv1, du2) = (0.05, -0.03, 1.9), (0.4, -0.7, 0.2)
    exact = exact_position_error(point, du1, dv1, du2, 0.7, 816.0, focal_length_v=854.0)
    u1, v1, u2, _ = project_simplified_rig(np.add(point, exact), 0.7, 816.0, 854.0)
    u1_0, v1_0, u2_0, _ = project_simplified_rig(point, 0.7, 816.0, 854.0)
    np.testing.assert_allclose([u1 - u1_0, v1 - v1_0, u2 - u2_0], [du1, dv1, du2], atol=1e-9)
    square = predicted_rms_position_error(0.5, 1.9, 0.7, 816.0)
    rectangular = predicted_rms_position_error(0.5, 1.9, 0.7, 816.0, focal_length_v=854.0)
    assert rectangular.dX == square.dX and rectangular.dZ == square.dZ
    assert rectangular.dY == pytest.approx(square.dY * 816.0 / 854.0, rel=1e-12), \
        f"dY {rectangular.dY * 1e3:.4f} mm should scale with 1/f_v"
