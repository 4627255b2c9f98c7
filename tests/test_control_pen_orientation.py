"""control/pen_orientation.py: the 6-DOF drawing's orientation law (thesis 5.2) in plain numpy."""
import numpy as np
import pytest

from vfdrake.control.image_jacobian import StereoCameras
from vfdrake.control.pen_orientation import (marker_shift_B, normal_alignment_rate, pen_axis_B, pen_tilt_deg,
                                             rotation_vector_between, screw_about_tip_at_reference,
                                             shift_image_references, tool_weight_change_S)
from vfdrake.control.plane_rls import plane_normal
from vfdrake.tool_geometry import R_WG_drawing, marker_offset_while_pressing
from vfdrake.vision.triangulation import StereoTriangulator


def rotation(rotation_vector):
    """Rodrigues' formula (the test's own, independent of the module)."""
    v = np.asarray(rotation_vector, float)
    angle = np.linalg.norm(v)
    if angle < 1e-15:
        return np.eye(3)
    k = v / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_the_rotation_vector_takes_one_direction_onto_the_other_without_roll():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        v = rotation_vector_between(a, b)
        assert abs(v @ a) < 1e-9 * np.linalg.norm(a), "no component about the pen's own axis"
        moved = rotation(v) @ (a / np.linalg.norm(a))
        assert np.allclose(moved, b / np.linalg.norm(b), atol=1e-9), (moved, b)
    assert np.allclose(rotation_vector_between([0, 0, 1], [0, 0, 2]), 0.0)
    flipped = rotation_vector_between([0, 0, 1], [0, 0, -1])
    assert np.isclose(np.linalg.norm(flipped), np.pi) and abs(flipped[2]) < 1e-12


def test_the_law_turns_a_vertical_pen_toward_a_tilted_boards_normal_and_converges():
    p_hat = [np.tan(np.radians(10.0)), 0.0, 0.8]                 # 10 deg about the base y axis
    R = R_WG_drawing()                                           # the pen straight down
    axis_G = [1.0, 0.0, 0.0]
    assert pen_tilt_deg(pen_axis_B(R, axis_G), plane_normal(p_hat)) == pytest.approx(10.0, abs=1e-9)
    omega = normal_alignment_rate(R, axis_G, p_hat, gain=1.0, max_rate=np.inf)
    assert np.linalg.norm(omega) == pytest.approx(np.radians(10.0), rel=1e-9), "K_w theta"
    assert np.allclose(omega[[0, 2]], 0.0) and omega[1] < 0, f"about -y for a board rising along +x: {omega}"
    limited = normal_alignment_rate(R, axis_G, p_hat, gain=1.0, max_rate=0.05)
    assert np.linalg.norm(limited) == pytest.approx(0.05) and np.allclose(limited / 0.05, omega / np.linalg.norm(omega))
    # Integrated at 15 Hz with the rate limit (10 deg at 0.1 rad/s: 1.7 s, then exp(-t)): within
    # 0.01 deg after 10 s, never overshooting.
    h, tilts = 1 / 15, []
    for _ in range(150):
        R = rotation(h * normal_alignment_rate(R, axis_G, p_hat, 1.0, 0.1)) @ R
        tilts.append(pen_tilt_deg(pen_axis_B(R, axis_G), plane_normal(p_hat)))
    assert tilts[-1] < 0.01, tilts[-1]
    assert np.all(np.diff(tilts) <= 1e-12), "monotonic"


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match="p_hat"):
        normal_alignment_rate(np.eye(3), [1, 0, 0], [np.nan, 0.0], 1.0, 0.1)
    with pytest.raises(ValueError, match="gain"):
        normal_alignment_rate(np.eye(3), [1, 0, 0], [0.0, 0.0], -1.0, 0.1)
    with pytest.raises(ValueError, match="rate limit"):
        normal_alignment_rate(np.eye(3), [1, 0, 0], [0.0, 0.0], 1.0, 0.0)
    with pytest.raises(ValueError, match="pen_axis_G"):
        pen_axis_B(np.eye(3), [0, 0, 0])


def test_a_screw_about_the_tip_leaves_the_tip_still():
    rng = np.random.default_rng(5)
    p_tip, p_G = rng.normal(size=3), rng.normal(size=3)
    v_tip, omega = rng.normal(size=3), rng.normal(size=3)
    screw = screw_about_tip_at_reference(v_tip, omega, p_tip, p_G)
    # Rigid body: the tip's velocity from the screw at G is v_G + omega x (p_tip - p_G).
    assert np.allclose(screw[:3] + np.cross(screw[3:], p_tip - p_G), v_tip)
    assert np.allclose(screw[3:], omega)


def test_shifted_references_are_the_images_of_the_marker_with_the_pen_turned_about_the_tip():
    K = np.array([[850.0, 0, 160], [0, 850.0, 120], [0, 0, 1]])

    def camera(position):
        z = np.array([1.0, 0.0, 0.8]) - position
        z /= np.linalg.norm(z)
        x = np.cross([0, 0, 1.0], z)
        x /= np.linalg.norm(x)
        X = np.eye(4)
        X[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        X[:3, 3] = position
        return X
    X_BC1, X_BC2 = camera(np.array([-0.8, -0.6, 1.6])), camera(np.array([-0.8, 0.6, 1.6]))
    cameras, triangulator = StereoCameras(K, K, X_BC1, X_BC2), StereoTriangulator(K, X_BC1, K, X_BC2)
    w_G = marker_offset_while_pressing(np.eye(3), 0.005)
    R0 = R_WG_drawing()
    p_tip = np.array([1.0, 0.0, 0.8])
    nominal_marker = p_tip + R0 @ w_G
    y1, y2 = cameras.project(nominal_marker[None, :])
    R = rotation([0.0, -np.radians(10.0), 0.0]) @ R0
    s1, s2 = shift_image_references(cameras, triangulator, y1, y2, marker_shift_B(R, R0, w_G))
    t1, t2 = cameras.project((p_tip + R @ w_G)[None, :])
    assert np.abs(s1 - t1).max() < 1e-6 and np.abs(s2 - t2).max() < 1e-6, (s1, t1, s2, t2)
    assert np.linalg.norm(s1 - y1) > 1.0, "a 10 deg turn moves the marker 11 mm: ~2 px at 2.5 m"
    # Non-finite rows pass through.
    n1, n2 = shift_image_references(cameras, triangulator, [[np.nan, 1.0]], [[1.0, 2.0]], [0.01, 0, 0])
    assert np.isnan(n1[0, 0]) and np.allclose(n2, [[1.0, 2.0]])
    assert np.linalg.norm(marker_shift_B(R0, R0, w_G)) == 0.0


def test_the_weight_change_since_the_tare_is_what_a_turned_tool_adds_to_the_tared_reading():
    m, g = 1.4, np.array([0.0, 0.0, -9.81])
    R0 = R_WG_drawing()
    assert np.allclose(tool_weight_change_S(R0, R0, m, g), 0.0)
    R = rotation([0.0, -np.radians(10.0), 0.0]) @ R0
    # The sensor reads F_env + R^T m g - R0^T m g after a tare at R0.
    F_env_S = R.T @ np.array([0.0, 0.0, 2.0])
    reading = F_env_S + R.T @ (m * g) - R0.T @ (m * g)
    assert np.allclose(reading - tool_weight_change_S(R, R0, m, g), F_env_S)
    # Along the turned pen (10 deg): m g (1 - cos 10 deg) = 0.21 N for 1.4 kg.
    axis_S = R.T @ pen_axis_B(R, [1.0, 0.0, 0.0])
    assert abs(tool_weight_change_S(R, R0, m, g) @ axis_S) == pytest.approx(m * 9.81 * (1 - np.cos(np.radians(10))),
                                                                             rel=1e-6)
