"""Tests for vfdrake.control.image_jacobian (thesis eqs. 2.16-2.23)."""
import numpy as np
import pytest

from vfdrake.camera import make_K, normalize_pixels, project_points
from vfdrake.control.image_jacobian import (
    StereoCameras, camera_jacobian, damped_pinv, depths_from_points, expand_screw, plane_constrained_jacobian,
    point_jacobian, point_jacobian_pixels, screw_transform, select_dof, stack_jacobian_rows,
    stack_stereo_features, stereo_jacobian,
)
from vfdrake.control.screw_trajectory import integrate_screw, screw_step_transform
from vfdrake.geometry import invert_pose, make_pose, rotation_from_rotvec, transform_points

FD_STEP = 1e-5
RELATIVE_TOLERANCE = 1e-6


def look_at(eye, target):
    """Camera pose X_BC at ``eye`` with +z toward ``target`` and +y pointing down."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z
    y /= np.linalg.norm(y)
    return make_pose(np.column_stack([np.cross(y, z), y, z]), eye)


def make_rig():
    """Two cameras ~1.8 m from the workspace with a 0.7 m baseline; camera 2 has skew."""
    target = np.array([0.6, 0.0, 0.3])
    X_BC1 = look_at([2.2, 0.35, 1.2], target)
    X_BC2 = look_at([2.2, -0.35, 1.2], target)
    K1 = make_K(850.0, 845.0, 160.0, 120.0)
    K2 = make_K(830.0, 840.0, 155.0, 125.0, gamma=2.5)
    return K1, K2, X_BC1, X_BC2


def random_tool(rng):
    """Random gripper pose near the workspace centre (z roughly down) and 4 non-coplanar points."""
    R = rotation_from_rotvec(rng.normal(0, 0.3, 3)) @ rotation_from_rotvec([np.pi, 0, 0])
    X_BG = make_pose(R, np.array([0.6, 0.0, 0.3]) + rng.uniform(-0.15, 0.15, 3))
    p_GQ = rng.uniform(-0.05, 0.05, (4, 3))
    return X_BG, p_GQ


def relative_error(J, J_fd):
    return float(np.max(np.abs(J - J_fd)) / np.max(np.abs(J)))


def fd_columns(features_of_screw, n_columns):
    """Central differences d features / d screw along each unit screw direction."""
    columns = []
    for j in range(n_columns):
        e = np.zeros(n_columns)
        e[j] = 1.0
        columns.append((features_of_screw(e, FD_STEP) - features_of_screw(e, -FD_STEP)) / (2 * FD_STEP))
    return np.column_stack(columns)


def tool_features(K_list, X_BC_list, X_BG, p_GQ, p_BR, screw_of_reduced, remove_epipolar=False):
    """Projected features of the tool points after a step h along screw_of_reduced(e)."""
    def features(e, h):
        X_new = integrate_screw(X_BG, screw_of_reduced(e), h, p_BR)
        p_BQ = transform_points(X_new, p_GQ)
        uv = [project_points(K, X_BC, p_BQ) for K, X_BC in zip(K_list, X_BC_list)]
        y = stack_stereo_features(*uv) if len(uv) == 2 else uv[0].reshape(-1)
        return y
    return features


def test_point_jacobian_matches_textbook_interaction_matrix():
    # Chaumette & Hutchinson (2006), eq. (11), at x = 0.1, y = -0.2, Z = 1.5, written out:
    # L_x = [[-1/Z, 0, x/Z, x y, -(1 + x^2), y], [0, -1/Z, y/Z, 1 + y^2, -x y, -x]]
    L_x = np.array([[-0.6666666666666666, 0.0, 0.06666666666666667, -0.02, -1.01, -0.2],
                    [0.0, -0.6666666666666666, -0.13333333333333333, 1.04, 0.02, -0.1]])
    J = point_jacobian(0.1, -0.2, 1.5)
    assert J.shape == (2, 6)
    np.testing.assert_allclose(J, -L_x, rtol=0, atol=1e-15,
                               err_msg="thesis J (moving point) must equal -L_x (moving camera)")


def test_point_jacobian_normalized_and_pixels_match_finite_differences():
    rng = np.random.default_rng(1)
    for _ in range(5):
        p_CQ = np.column_stack([rng.uniform(-0.4, 0.4, 3), rng.uniform(-0.3, 0.3, 3),
                                rng.uniform(1.0, 3.0, 3)])
        K = make_K(*rng.uniform(700, 900, 2), *rng.uniform(100, 200, 2), gamma=rng.uniform(-3, 3))

        def moved(e, h):
            return transform_points(screw_step_transform(e, h), p_CQ)   # camera-frame screw

        normalized = fd_columns(lambda e, h: (moved(e, h)[:, :2] / moved(e, h)[:, 2:]).reshape(-1), 6)
        J = point_jacobian(p_CQ[:, 0] / p_CQ[:, 2], p_CQ[:, 1] / p_CQ[:, 2], p_CQ[:, 2]).reshape(-1, 6)
        assert relative_error(J, normalized) < RELATIVE_TOLERANCE, "normalized J (2.16) vs FD"

        pixels = fd_columns(lambda e, h: project_points(K, np.eye(4), moved(e, h)).reshape(-1), 6)
        uv = project_points(K, np.eye(4), p_CQ)
        J_px = point_jacobian_pixels(K, uv, p_CQ[:, 2]).reshape(-1, 6)
        assert relative_error(J_px, pixels) < RELATIVE_TOLERANCE, "pixel J (K chain rule, skew) vs FD"


@pytest.mark.parametrize("reference", ["tool", "base", "random"])
def test_screw_transform_camera_jacobian_matches_finite_differences(reference):
    rng = np.random.default_rng(2)
    K1, _, X_BC1, _ = make_rig()
    for _ in range(5):
        X_BG, p_GQ = random_tool(rng)
        p_BR = {"tool": X_BG[:3, 3], "base": None, "random": rng.normal(0, 0.5, 3)}[reference]
        p_BQ = transform_points(X_BG, p_GQ)
        uv = project_points(K1, X_BC1, p_BQ)
        J = camera_jacobian(uv, depths_from_points(p_BQ, X_BC1), K1, X_BC1, p_BR)
        J_fd = fd_columns(tool_features([K1], [X_BC1], X_BG, p_GQ, p_BR, lambda e: e), 6)
        assert relative_error(J, J_fd) < RELATIVE_TOLERANCE, f"J M_b^c vs FD, reference {reference}"


def test_screw_transform_base_origin_is_thesis_form():
    rng = np.random.default_rng(3)
    X_CB = invert_pose(make_rig()[2])
    R, t = X_CB[:3, :3], X_CB[:3, 3]
    S = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    M_thesis = np.block([[R, S @ R], [np.zeros((3, 3)), R]])                 # eq. 2.17
    np.testing.assert_allclose(screw_transform(X_CB), M_thesis, atol=1e-14)
    # Referencing at R = base origin shifted: M(p_BR) r_R == M(0) r_0 with T_0 = T_R - Omega x p_BR
    p_BR = rng.normal(0, 1, 3)
    r_R = rng.normal(0, 1, 6)
    r_0 = np.concatenate([r_R[:3] - np.cross(r_R[3:], p_BR), r_R[3:]])
    np.testing.assert_allclose(screw_transform(X_CB, p_BR) @ r_R, screw_transform(X_CB) @ r_0,
                               atol=1e-12, err_msg="reference-point change must be consistent")


def test_depths_from_points():
    rng = np.random.default_rng(4)
    K1, _, X_BC1, _ = make_rig()
    p_BQ = rng.normal([0.6, 0, 0.3], 0.1, (6, 3))
    _, Z = project_points(K1, X_BC1, p_BQ, return_depth=True)
    np.testing.assert_allclose(depths_from_points(p_BQ, X_BC1), Z, atol=1e-12)
    assert np.all((Z > 1.5) & (Z < 2.2)), f"rig should put the workspace ~1.8 m away, got {Z}"


@pytest.mark.parametrize("remove_epipolar", [False, True])
def test_stereo_jacobian_and_reduced_variants_match_finite_differences(remove_epipolar):
    rng = np.random.default_rng(5)
    K1, K2, X_BC1, X_BC2 = make_rig()
    for _ in range(4):
        X_BG, p_GQ = random_tool(rng)
        p_BG = X_BG[:3, 3]
        p_BQ = transform_points(X_BG, p_GQ)
        uv1, uv2 = project_points(K1, X_BC1, p_BQ), project_points(K2, X_BC2, p_BQ)
        J6, kept = stereo_jacobian(uv1, uv2, depths_from_points(p_BQ, X_BC1),
                                   depths_from_points(p_BQ, X_BC2), K1, K2, X_BC1, X_BC2, p_BG,
                                   remove_epipolar=remove_epipolar)
        n = len(p_GQ)
        expected_rows = 3 * n if remove_epipolar else 4 * n
        assert J6.shape == (expected_rows, 6) and kept.shape == (expected_rows,)
        if remove_epipolar:
            assert not np.any(np.isin(2 * n + 2 * np.arange(n) + 1, kept)), "cam2 v rows must be gone"
        for dof, n_columns in ((6, 6), (4, 4), (3, 3)):
            features = tool_features([K1, K2], [X_BC1, X_BC2], X_BG, p_GQ, p_BG,
                                     lambda e, dof=dof: expand_screw(e, dof))
            J_fd = fd_columns(lambda e, h: features(e, h)[kept], n_columns)
            J = select_dof(J6, dof)
            assert J.shape == (expected_rows, n_columns)
            assert relative_error(J, J_fd) < RELATIVE_TOLERANCE, f"{dof}-DOF stacked J vs FD"
        # plane-constrained (eq. 2.23): (Xdot, Ydot) with Zdot = p1 Xdot + p2 Ydot
        p1, p2 = rng.uniform(-0.1, 0.1, 2)
        features = tool_features([K1, K2], [X_BC1, X_BC2], X_BG, p_GQ, p_BG,
                                 lambda e: np.array([e[0], e[1], p1 * e[0] + p2 * e[1], 0, 0, 0]))
        J_fd = fd_columns(lambda e, h: features(e, h)[kept], 2)
        Jc = plane_constrained_jacobian(select_dof(J6, 3), p1, p2)
        assert relative_error(Jc, J_fd) < RELATIVE_TOLERANCE, "plane-constrained J vs FD"


def test_stereo_jacobian_drops_invalid_features_and_maps_rows():
    rng = np.random.default_rng(6)
    K1, K2, X_BC1, X_BC2 = make_rig()
    X_BG, p_GQ = random_tool(rng)
    p_BQ = transform_points(X_BG, p_GQ)
    uv1, uv2 = project_points(K1, X_BC1, p_BQ), project_points(K2, X_BC2, p_BQ)
    Z1, Z2 = depths_from_points(p_BQ, X_BC1), depths_from_points(p_BQ, X_BC2)
    full, full_rows = stereo_jacobian(uv1, uv2, Z1, Z2, K1, K2, X_BC1, X_BC2, X_BG[:3, 3])
    uv1_lost = uv1.copy()
    uv1_lost[1] = np.nan                        # feature 2 lost in camera 1
    J, rows = stereo_jacobian(uv1_lost, uv2, Z1, Z2, K1, K2, X_BC1, X_BC2, X_BG[:3, 3],
                              valid_cam2=[True, True, True, False])
    # The lost cam1 point drops its 2 rows but keeps camera 2's v row (no longer redundant); the
    # invalid cam2 point drops its u row.
    assert J.shape[0] == full.shape[0] - 2 + 1 - 1
    assert not np.any(np.isin([2, 3, 8 + 6], rows))
    assert 8 + 3 in rows, "camera 2's v row of a point camera 1 lost must be kept"
    all_rows, all_ids = stereo_jacobian(uv1, uv2, Z1, Z2, K1, K2, X_BC1, X_BC2, X_BG[:3, 3], remove_epipolar=False)
    np.testing.assert_allclose(J, all_rows[np.isin(all_ids, rows)], atol=1e-12)
    assert np.all(np.isfinite(J))


def test_select_dof_rejects_bad_input():
    with pytest.raises(ValueError, match="dof"):
        select_dof(np.zeros((4, 6)), 5)
    with pytest.raises(ValueError, match=r"\(k, 6\)"):
        select_dof(np.zeros((4, 3)), 3)
    with pytest.raises(ValueError, match="depth"):
        point_jacobian(0.0, 0.0, -1.0)
    np.testing.assert_array_equal(expand_screw([1, 2, 3, 4], "4dof"), [1, 2, 3, 0, 0, 4])


def test_damped_pinv_statuses():
    rng = np.random.default_rng(7)
    J = rng.normal(size=(9, 4))
    result = damped_pinv(J)
    assert result.status == "ok"
    np.testing.assert_allclose(result.pinv, np.linalg.pinv(J), atol=1e-12)
    # ill-conditioned: damped, bounded gain
    U, _, Vt = np.linalg.svd(J, full_matrices=False)
    J_ill = U @ np.diag([10.0, 5.0, 1.0, 1e-4]) @ Vt
    result = damped_pinv(J_ill, damping=0.05, cond_limit=1e3)
    assert result.status == "damped", result
    assert result.condition_number == pytest.approx(1e5, rel=1e-6)
    assert np.linalg.norm(result.pinv, 2) <= 1.0 / (2 * 0.05 * 10.0) + 1e-9, "damped gain must be bounded"
    # exactly singular / underdetermined
    J_sing = J.copy()
    J_sing[:, 3] = J_sing[:, 2]
    assert damped_pinv(J_sing).status == "singular"
    assert damped_pinv(rng.normal(size=(2, 4))).status == "singular"
    with pytest.raises(ValueError, match="NaN"):
        damped_pinv(np.full((3, 3), np.nan))


def test_normalize_then_jacobian_consistent_with_pixel_version():
    K1, *_ = make_rig()
    uv = np.array([[100.0, 80.0], [200.0, 150.0]])
    Z = np.array([1.7, 1.9])
    xn = normalize_pixels(K1, uv)
    np.testing.assert_allclose(point_jacobian_pixels(K1, uv, Z),
                               np.einsum("ij,njk->nik", K1[:2, :2], point_jacobian(xn[:, 0], xn[:, 1], Z)))


def matrix_with_singular_values(rng, k, m, singular_values):
    """Random (k, m) matrix with the given singular values (random orthonormal factors).

    Parameters
    ----------
    rng : numpy.random.Generator
    k, m : int
        Shape of the matrix.
    singular_values : array_like, shape (min(k, m),)

    Returns
    -------
    numpy.ndarray, shape (k, m)
    """
    s = np.asarray(singular_values, dtype=float)
    U = np.linalg.qr(rng.normal(size=(k, k)))[0][:, :len(s)]
    V = np.linalg.qr(rng.normal(size=(m, m)))[0][:, :len(s)]
    return (U * s) @ V.T


def damped_formula(J, lam):
    """Damped least-squares inverse ``J^T (J J^T + lam^2 I)^-1`` by a linear solve (no SVD).

    Parameters
    ----------
    J : array_like, shape (k, m)
    lam : float
        Absolute damping lambda, units of J.

    Returns
    -------
    numpy.ndarray, shape (m, k)
    """
    J = np.asarray(J, dtype=float)
    return np.linalg.solve(J @ J.T + lam ** 2 * np.eye(J.shape[0]), J).T


def max_relative_difference(A, B):
    """``max |A - B| / max |B|`` (scale-free comparison of two matrices)."""
    return float(np.max(np.abs(A - B)) / np.max(np.abs(B)))


@pytest.mark.parametrize("shape, singular_values, damping, status", [
    ((4, 6), [40.0, 20.0, 5.0, 1.0], 0.05, "singular"),            # wide: fewer rows than unknowns
    ((6, 6), [100.0, 50.0, 10.0, 3.0, 0.5, 1e-3], 0.05, "damped"),  # square, cond 1e5
    ((9, 4), [10.0, 5.0, 1.0, 1e-8], 0.05, "singular"),             # tall, near singular, cond 1e9
    ((9, 4), [10.0, 5.0, 1.0, 1e-4], 0.2, "damped"),                # another damping value
    ((6, 6), [3.0, 2.0, 1.0, 1.0, 0.5, 1e-9], 0.01, "singular"),    # square, near singular
])
def test_damped_pinv_equals_the_damped_least_squares_formula(shape, singular_values, damping, status):
    # Docstring: beyond cond_limit, J^T (J J^T + lambda^2 I)^-1 with lambda = damping * s_max.
    rng = np.random.default_rng(20)
    J = matrix_with_singular_values(rng, *shape, singular_values)
    result = damped_pinv(J, damping=damping)
    assert result.status == status, result.status
    expected = damped_formula(J, damping * max(singular_values))
    difference = max_relative_difference(result.pinv, expected)
    assert difference < 1e-12, (f"{shape} J, damping {damping}: damped_pinv differs from "
                                f"J^T (J J^T + lambda^2 I)^-1 by {difference:.2e} (relative)")


def test_damping_applies_exactly_above_cond_limit():
    rng = np.random.default_rng(21)
    below = matrix_with_singular_values(rng, 8, 4, [10.0, 4.0, 1.0, 10.0 / 999.0])      # cond 999
    above = matrix_with_singular_values(rng, 8, 4, [10.0, 4.0, 1.0, 10.0 / 1001.0])     # cond 1001
    plain = damped_pinv(below, damping=0.05, cond_limit=1e3)
    assert plain.status == "ok" and plain.condition_number == pytest.approx(999.0, rel=1e-9), plain[1:]
    assert max_relative_difference(plain.pinv, np.linalg.pinv(below)) < 1e-12, "cond <= cond_limit: undamped J^+"
    damped = damped_pinv(above, damping=0.05, cond_limit=1e3)
    assert damped.status == "damped" and damped.condition_number == pytest.approx(1001.0, rel=1e-9), damped[1:]
    assert max_relative_difference(damped.pinv, damped_formula(above, 0.05 * 10.0)) < 1e-12, \
        "cond > cond_limit: damped with lambda = damping * s_max"
    assert max_relative_difference(damped.pinv, np.linalg.pinv(above)) > 0.5, "damping must change the inverse"
    # singular_cond_limit only changes the status: the same damped inverse is returned.
    flagged = damped_pinv(above, damping=0.05, cond_limit=1e3, singular_cond_limit=1000.5)
    assert flagged.status == "singular"
    np.testing.assert_array_equal(flagged.pinv, damped.pinv)


def test_damped_pinv_is_independent_of_the_pixel_scale():
    # Relative damping: lambda scales with s_max, so (c J)^+ = J^+ / c in every regime.
    rng = np.random.default_rng(22)
    for singular_values in ([10.0, 5.0, 1.0, 1e-4], [10.0, 5.0, 1.0, 0.5]):
        J = matrix_with_singular_values(rng, 9, 4, singular_values)
        for scale in (1e-3, 850.0):
            scaled = damped_pinv(scale * J)
            reference = damped_pinv(J)
            assert scaled.status == reference.status
            difference = max_relative_difference(scaled.pinv * scale, reference.pinv)
            assert difference < 1e-12, f"pixel scale {scale} changes the (damped) inverse by {difference:.2e}"


def test_pixel_jacobian_accepts_a_homogeneously_scaled_K():
    K1, *_ = make_rig()
    uv = np.array([[100.0, 80.0], [200.0, 150.0]])
    Z = np.array([1.7, 1.9])
    np.testing.assert_allclose(point_jacobian_pixels(3.0 * K1, uv, Z), point_jacobian_pixels(K1, uv, Z), rtol=1e-14,
                               err_msg="K and 3 K are the same camera")


def test_stereo_jacobian_drops_a_feature_behind_the_camera():
    rng = np.random.default_rng(23)
    K1, K2, X_BC1, X_BC2 = make_rig()
    X_BG, p_GQ = random_tool(rng)
    p_BQ = transform_points(X_BG, p_GQ)
    uv1, uv2 = project_points(K1, X_BC1, p_BQ), project_points(K2, X_BC2, p_BQ)
    Z1, Z2 = depths_from_points(p_BQ, X_BC1), depths_from_points(p_BQ, X_BC2)
    for bad_depth in (0.0, -1.5):
        Z2_bad = Z2.copy()
        Z2_bad[2] = bad_depth
        J, rows = stereo_jacobian(uv1, uv2, Z1, Z2_bad, K1, K2, X_BC1, X_BC2, X_BG[:3, 3])
        J_masked, rows_masked = stereo_jacobian(uv1, uv2, Z1, Z2, K1, K2, X_BC1, X_BC2, X_BG[:3, 3],
                                                valid_cam2=[True, True, False, True])
        assert rows.tolist() == rows_masked.tolist(), f"depth {bad_depth}: rows {rows} vs {rows_masked}"
        np.testing.assert_allclose(J, J_masked, atol=0, rtol=0)


def test_stereo_cameras_give_the_reference_functions_values_to_the_last_bit():
    """The per-sample fast path (poses inverted once, both cameras in one pass) is the same
    arithmetic as camera_jacobian / stereo_jacobian / depths_from_points / project_points: the
    closed loop must not change (issue 16 item 3)."""
    K1, K2, X_BC1, X_BC2 = make_rig()
    cameras = StereoCameras(K1, K2, X_BC1, X_BC2)
    rng = np.random.default_rng(11)
    for trial in range(200):
        X_BG, p_GQ = random_tool(rng)
        n = int(rng.integers(1, 5))
        p_BQ = transform_points(X_BG, p_GQ[:n])
        uv = [project_points(K, X, p_BQ) + rng.normal(0, 0.5, (n, 2)) for K, X in ((K1, X_BC1), (K2, X_BC2))]
        if trial % 5 == 0:
            uv[1][0] = np.nan                                  # a lost feature
        Z = cameras.depths(p_BQ)
        assert np.array_equal(Z[0], depths_from_points(p_BQ, X_BC1)) and np.array_equal(Z[1], depths_from_points(p_BQ, X_BC2))
        for c, (K, X) in enumerate(((K1, X_BC1), (K2, X_BC2))):
            assert np.array_equal(cameras.project(p_BQ)[c], project_points(K, X, p_BQ), equal_nan=True)
        rows, usable = cameras.jacobian_rows(np.stack(uv), Z, X_BG[:3, 3])
        valid = [rng.random(n) > 0.2, rng.random(n) > 0.2]
        for remove_epipolar in (True, False):
            fast = stack_jacobian_rows(rows, usable, valid[0], valid[1], remove_epipolar)
            reference = stereo_jacobian(uv[0], uv[1], Z[0], Z[1], K1, K2, X_BC1, X_BC2, X_BG[:3, 3],
                                        remove_epipolar, valid[0], valid[1])
            assert np.array_equal(fast.kept_rows, reference.kept_rows), f"trial {trial}: kept rows differ"
            assert np.array_equal(fast.J, reference.J), f"trial {trial}: Jacobian differs by " \
                f"{np.max(np.abs(fast.J - reference.J)) if fast.J.shape == reference.J.shape else 'shape'}"
        for c, (K, X) in enumerate(((K1, X_BC1), (K2, X_BC2))):
            ok = usable[c]
            if ok.any():
                assert np.array_equal(rows[c, ok].reshape(-1, 6), camera_jacobian(uv[c][ok], Z[c][ok], K, X, X_BG[:3, 3]))
            assert np.all(np.isnan(rows[c, ~ok])), "an unusable point's rows must be NaN"


def test_stereo_cameras_reject_a_bad_calibration():
    K1, K2, X_BC1, X_BC2 = make_rig()
    with pytest.raises(ValueError, match="X_BC2"):
        StereoCameras(K1, K2, X_BC1, 2.0 * X_BC2)
    with pytest.raises(ValueError, match="K1"):
        StereoCameras(np.full((3, 3), np.nan), K2, X_BC1, X_BC2)
