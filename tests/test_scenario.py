"""Scenario loading: defaults, the variant, and bad input that names the problem."""
import math
import textwrap

import numpy as np
import pytest

from vfdrake.scenario import ScenarioError, camera_pose, load_scenario, models_dir, plane_pose, save_scenario


def write(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_default_scenario_is_the_thesis_setup():
    s = load_scenario()
    assert s.whiteboard.p1 == pytest.approx(-0.0478) and s.whiteboard.p2 == pytest.approx(0.0155)
    assert [c.name for c in s.cameras] == ["camera1", "camera2"]
    assert (s.cameras[0].width, s.cameras[0].height) == (320, 240)
    baseline = np.linalg.norm(np.subtract(s.cameras[0].position, s.cameras[1].position))
    assert baseline == pytest.approx(0.7, abs=0.01), "thesis 3.3: b ~ 0.7 m"
    assert s.cameras[0].capture_offset_s != s.cameras[1].capture_offset_s, "cameras are unsynchronized"
    assert s.pen.tip_stiffness_N_per_m == pytest.approx(400.0)


def test_default_cameras_toe_in_about_12_degrees_and_about_2_m_away():
    s = load_scenario()
    X1 = camera_pose(s.cameras[0].position, s.cameras[0].look_at, s.cameras[0].up)
    X2 = camera_pose(s.cameras[1].position, s.cameras[1].look_at, s.cameras[1].up)
    R12 = X1[:3, :3].T @ X2[:3, :3]
    angle = math.degrees(math.acos((np.trace(R12) - 1) / 2))
    assert 18 < angle < 26, f"relative rotation {angle:.1f} deg (thesis Table 3.4: 23.7)"
    workspace = np.array([1.03, 0.0, 0.78])
    for X in (X1, X2):
        assert 1.7 < np.linalg.norm(X[:3, 3] - workspace) < 2.1
        elevation = math.degrees(math.asin(-X[2, 2]))
        assert elevation > 45, f"camera looks down only {elevation:.0f} deg: grazing view of the table"


def test_variant_scenario_differs_in_tilt_pen_and_dots():
    d = load_scenario()
    v = load_scenario(models_dir() / "scenarios" / "tilted.yaml")
    assert (v.whiteboard.p1, v.whiteboard.p2) != (d.whiteboard.p1, d.whiteboard.p2)
    assert (v.pen.x, v.pen.y, v.pen.yaw_deg) != (d.pen.x, d.pen.y, d.pen.yaw_deg)
    assert [(p.x, p.y) for p in v.whiteboard.dots] != [(p.x, p.y) for p in d.whiteboard.dots]


def test_unknown_key_is_named_with_a_suggestion(tmp_path):
    path = write(tmp_path, """
        scenario:
          pen:
            yaw_degrees: 10
        """)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert "scenario.pen.yaw_degrees" in message and "yaw_deg" in message and str(path) in message


def test_mistyped_value_is_named(tmp_path):
    path = write(tmp_path, """
        scenario:
          whiteboard:
            p1: steep
        """)
    with pytest.raises(ScenarioError, match=r"scenario\.whiteboard\.p1: expected a number"):
        load_scenario(path)


def test_millimetres_instead_of_metres_is_caught(tmp_path):
    path = write(tmp_path, """
        scenario:
          whiteboard:
            p4: 800
        """)
    with pytest.raises(ScenarioError, match=r"whiteboard\.p4.*millimetres"):
        load_scenario(path)


def test_missing_model_file_is_named(tmp_path):
    path = write(tmp_path, """
        scenario:
          pen:
            model: pen/no_such_pen.sdf
        """)
    with pytest.raises(ScenarioError, match=r"pen\.model: model file not found: .*no_such_pen\.sdf"):
        load_scenario(path)


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(tmp_path / "nope.yaml")


def test_dot_off_the_board_is_named(tmp_path):
    path = write(tmp_path, """
        scenario:
          whiteboard:
            dots:
              - {x: 0.0, y: 0.0}
              - {x: 0.4, y: 0.0}
        """)
    with pytest.raises(ScenarioError, match=r"whiteboard\.dots\[1\].*off the"):
        load_scenario(path)


def test_round_trip_of_the_resolved_scenario(tmp_path):
    s = load_scenario()
    save_scenario(s, tmp_path / "resolved.yaml")
    again = load_scenario(tmp_path / "resolved.yaml")
    assert again == s


def test_plane_pose_lies_on_the_plane():
    p1, p2, p4 = -0.0478, 0.0155, 0.8
    X = plane_pose(p1, p2, p4, [1.0, -0.1], yaw_deg=20.0)
    for xy in ([0.1, 0.0], [0.0, 0.1], [-0.2, 0.15]):
        p = X[:3, :3] @ [xy[0], xy[1], 0.0] + X[:3, 3]
        assert p[2] == pytest.approx(p1 * p[0] + p2 * p[1] + p4, abs=1e-12)
    n = X[:3, 2]
    assert np.allclose(n, np.array([-p1, -p2, 1]) / np.linalg.norm([-p1, -p2, 1]))
