"""Scenario loading: defaults, the variant, and bad input that names the problem."""
import math
import textwrap

import numpy as np
import pytest

from vfdrake.geometry import invert_pose, transform_points
from vfdrake.scenario import (CameraConfig, ScenarioError, camera_intrinsics_and_pose, camera_pose, load_scenario,
                              models_dir, plane_pose, save_scenario)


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
    assert s.control.pen_stiffness_N_per_m == pytest.approx(400.0), "the controller assumes the thesis's k_z"
    assert s.pen.tip_stiffness_N_per_m == pytest.approx(450.0), "the plant's pen is 11 % stiffer"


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


def test_numbers_in_any_yaml_float_form_are_numbers(tmp_path):
    """YAML 1.1 (PyYAML) reads ``1e-3`` as a string; it is the number users mean."""
    path = write(tmp_path, """
        scenario:
          time_step: 1e-3
          pen:
            x: +1.0E0
        """)
    scenario = load_scenario(path)
    assert scenario.time_step == 0.001 and scenario.pen.x == 1.0


@pytest.mark.parametrize("model, problem", [
    ("/etc/passwd", "is not a model file"),
    ("../../../../etc/hosts.sdf", "outside the model folders"),
    ("/tmp/elsewhere/pen.sdf", "outside the model folders"),
])
def test_a_model_path_stays_in_the_model_folders(tmp_path, model, problem):
    path = write(tmp_path, f"""
        scenario:
          robot:
            model: {model}
        """)
    with pytest.raises(ScenarioError, match=rf"robot\.model: .*{problem}"):
        load_scenario(path)


def test_a_model_folder_the_user_names_is_accepted(tmp_path, monkeypatch):
    from vfdrake.scenario import models_dir
    mine = tmp_path / "my_models"
    mine.mkdir()
    (mine / "pen.sdf").write_text((models_dir() / "pen" / "pen.sdf").read_text())
    path = write(tmp_path, f"""
        scenario:
          pen:
            model: {mine / 'pen.sdf'}
        """)
    with pytest.raises(ScenarioError, match="outside the model folders"):
        load_scenario(path)
    monkeypatch.setenv("VFDRAKE_MODEL_DIRS", str(mine))
    assert load_scenario(path).pen.model == str(mine / "pen.sdf")


def test_too_many_dots_for_the_matcher_are_named(tmp_path):
    dots = "\n".join(f"              - {{x: {-0.15 + 0.04 * i:.2f}, y: 0.0}}" for i in range(8))
    path = write(tmp_path, "scenario:\n  whiteboard:\n    dots:\n" + dots.replace("              ", "      ") + "\n")
    with pytest.raises(ScenarioError, match=r"whiteboard\.dots: 8 dots: the stereo matcher pairs at most 7"):
        load_scenario(path)


@pytest.mark.parametrize("x, y, problem", [
    (1.00, 0.70, "is not on the table top"),
    (1.53, 0.0, "is not on the table top"),
])
def test_the_pen_must_lie_on_the_table(tmp_path, x, y, problem):
    path = write(tmp_path, f"""
        scenario:
          pen:
            x: {x}
            y: {y}
        """)
    with pytest.raises(ScenarioError, match=rf"pen\.x/pen\.y: .*{problem}"):
        load_scenario(path)


def test_the_pen_must_be_within_reach(tmp_path):
    """On a table moved out to 2.1 m the pen lies on it, but the arm (1.56 m to the wrist) cannot
    reach above it."""
    path = write(tmp_path, """
        scenario:
          table:
            center_xy: [2.1, 0.0]
          pen:
            x: 2.1
            y: 0.0
        """)
    with pytest.raises(ScenarioError, match=r"pen\.x/pen\.y: the arm cannot reach the pen at \(2\.1, 0\) m"):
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


def test_scenario_error_is_bad_input():
    from vfdrake.errors import BadInputError
    assert issubclass(ScenarioError, BadInputError) and issubclass(ScenarioError, ValueError)


def test_yaml_syntax_error_gives_file_and_line(tmp_path):
    path = write(tmp_path, """
        scenario:
          pen:
            x: 1.0
           y: 0.2
        """)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert message.startswith(f"{path}:5:") and "YAML syntax error" in message, message
    assert "\n" not in message, "one line"


@pytest.mark.parametrize("body, field, expected", [
    # NaN / inf anywhere a number is read
    ("whiteboard: {p2: .nan}", r"whiteboard\.p2", "finite number"),
    ("cameras: [{name: camera1, fx: .inf}]", r"cameras\[0\]\.fx", "finite number"),
    ("robot: {q_initial_deg: [0, 15, .nan, 0, 65, 0]}", r"robot\.q_initial_deg\[2\]", "finite number"),
    # millimetres where metres are expected
    ("pen: {x: 1200}", r"pen\.x", "1200 mm is 1.2 m"),
    ("table: {height: 700}", r"table\.height", "700 mm is 0.7 m"),
    ("whiteboard: {dot_radius: 8}", r"whiteboard\.dot_radius", "8 mm is 0.008 m"),
    ("robot: {draw_ready_tip_xyz: [1050, 80, 820]}", r"robot\.draw_ready_tip_xyz", "1050 mm is 1.05 m"),
    ("whiteboard: {dots: [{x: -90, y: 60}, {x: 90, y: 60}]}", r"whiteboard\.dots\[0\]", "millimetres"),
    ("calibration_target: {xyz_GT: [-99, -29, 23]}", r"calibration_target\.xyz_GT", "millimetres"),
    # degrees where a slope is expected, metres where pixels are expected
    ("whiteboard: {p1: -2.7}", r"whiteboard\.p1", r"tilt in degrees, the slope is -0\.0472"),
    ("cameras: [{name: camera1, fx: 0.008}]", r"cameras\[0\] \(camera1\)\.fx", "focal lengths in pixels"),
    # ranges, sizes and shapes
    ("cameras: [{name: camera1, width: 0}]", r"cameras\[0\] \(camera1\)\.width/height", "16-4096 pixels"),
    ("cameras: [{name: camera1, height: -240}]", r"cameras\[0\] \(camera1\)\.width/height", "320x-240"),
    ("cameras: [{name: camera1, principal_point: [400, 120]}]", r"principal_point", "outside the 320x240"),
    ("robot: {q_initial_deg: [0, 150, 10, 0, 65, 0]}", r"robot\.q_initial_deg\[1\]", r"limits \[-90, 110\] deg"),
    ("robot: {q_initial_deg: [0, 15, 10]}", r"robot\.q_initial_deg", "needs 6 values"),
    ("robot: {q_initial_deg: [0, 0.26, 0.17, 0, 1.13, 0]}", r"robot\.q_initial_deg", r"radians.*64\.7"),
    ("whiteboard: {center_xy: [1.0]}", r"whiteboard\.center_xy", "needs 2 values"),
    ("whiteboard: {tilt_stiffness_Nm_per_rad: 2}", r"whiteboard\.tilt_stiffness_Nm_per_rad", "tips over"),
    ("image: {features: projectd}", r"image\.features", "must be one of rendered, projected, got 'projectd'"),
    ("image: {projected_centroid_sigma_px: -0.1}", r"image\.projected_centroid_sigma_px", "must be >= 0"),
    ("image: {projected_max_view_angle_deg: 95.0}", r"image\.projected_max_view_angle_deg", ""),
    ("whiteboard: {support_xy: [0.4, 0.0]}", r"whiteboard\.support_xy", "off the board"),
    ("whiteboard: {dots: [{x: 0.0, y: 0.0}, {x: 0.001, y: 0.0}]}", r"whiteboard\.dots\[1\]", "two radii"),
    ("force_sensor: {noise_std_N: -1}", r"force_sensor\.noise_std_N", r"\[0, 100\] N"),
    ("image: {noise_sigma_gray: 300}", r"image\.noise_sigma_gray", "gray levels"),
    ("seed: -3", r"scenario\.seed", "numpy seed"),
    ("control: {T_rob_s: 0}", r"control\.T_rob_s", r"\[0.001, 1\] s"),
])
def test_implausible_field_is_named_with_what_was_expected(tmp_path, body, field, expected):
    path = write(tmp_path, f"scenario:\n  {body}\n")
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert str(path) in message
    import re
    assert re.search(field, message), f"field {field!r} not named in {message!r}"
    assert re.search(expected, message), f"{expected!r} not in {message!r}"


def test_shipped_scenarios_are_plausible():
    paths = sorted((models_dir() / "scenarios").glob("*.yaml"))
    assert len(paths) >= 2, "default.yaml and tilted.yaml expected"
    names = [load_scenario(path).name for path in paths]  # raises on any implausible field
    assert "default" in names


def test_fault_section_loads_with_typed_fields(tmp_path):
    path = write(tmp_path, """
        scenario:
          faults:
            frame_drop_probability: [0.1, 0.2]
            blinded_camera: camera2
            blind_start_s: 3.0
            blind_duration_s: 1.0
            ft_drift_N_per_s: 0.2
            ft_spike_rate_per_s: 2.0
            ft_spike_magnitude_N: 50.0
            pen_slip_force_N: 52.0
            pen_slip_time_s: 8.0
            camera_delay_s: 0.0667
        """)
    f = load_scenario(path).faults
    assert f.frame_drop_probability == [0.1, 0.2] and f.blinded_camera == "camera2"
    assert f.camera_delay_s == pytest.approx(0.0667) and f.delayed_camera == "camera2"
    assert f.ft_fault_axis_S == [0.0, 0.0, 1.0], "drift and spikes default to the sensor z"


@pytest.mark.parametrize("faults, message", [
    ("blind_duration_s: -1.0\n            blinded_camera: camera2", r"faults\.blind_duration_s: must be >= 0"),
    ("blinded_camera: camera3\n            blind_duration_s: 1.0", r"faults\.blinded_camera: no camera named 'camera3'"),
    ("blind_duration_s: 1.0", r"faults\.blinded_camera: blind_duration_s > 0 needs the name"),
    ("frame_drop_probability: [0.1]", r"faults\.frame_drop_probability: needs one probability per camera"),
    ("frame_drop_probability: [0.1, 1.0]", r"faults\.frame_drop_probability\[1\]: must be in \[0, 1\)"),
    ("ft_spike_rate_per_s: -2.0", r"faults\.ft_spike_rate_per_s: must be >= 0"),
    ("ft_spike_duration_s: 0.0", r"faults\.ft_spike_duration_s"),
    ("ft_fault_axis_S: [0.0, 0.0, 0.0]", r"faults\.ft_fault_axis_S: needs a nonzero"),
    ("pen_slip_duration_s: -0.02", r"faults\.pen_slip_duration_s"),
    ("camera_delay_s: 0.05\n            delayed_camera: cam2", r"faults\.delayed_camera: no camera named 'cam2'"),
    ("camera_delay_s: -0.01", r"faults\.camera_delay_s: must be >= 0"),
    ("blind_gray_level: 300", r"faults\.blind_gray_level"),
])
def test_bad_fault_values_are_named(tmp_path, faults, message):
    path = write(tmp_path, f"""
        scenario:
          faults:
            {faults}
        """)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


def test_the_cameras_render_by_default_and_projected_features_are_a_scenario_field(tmp_path):
    from vfdrake.scenario import save_scenario, with_features
    s = load_scenario()
    assert s.image.features == "rendered" and s.image.projected_centroid_sigma_px == pytest.approx(0.10)
    projected = with_features(s, "projected")
    save_scenario(projected, tmp_path / "resolved.yaml")
    assert load_scenario(tmp_path / "resolved.yaml").image.features == "projected", \
        "the resolved scenario must say that the features were projected"
    assert with_features(s, None) is s
    with pytest.raises(ScenarioError, match="image.features"):
        with_features(s, "drawn")


def test_camera_intrinsics_and_pose_in_the_opencv_convention():
    camera = CameraConfig(width=320, height=240, fx=816.0, fy=854.0)
    K, X_WC = camera_intrinsics_and_pose(camera)
    assert K.shape == (3, 3) and X_WC.shape == (4, 4)
    assert np.array_equal(K, [[816.0, 0.0, 159.5], [0.0, 854.0, 119.5], [0.0, 0.0, 1.0]]), \
        "default principal point: the image centre ((w - 1) / 2, (h - 1) / 2), pixel centres at integers"
    assert np.array_equal(X_WC, camera_pose(camera.position, camera.look_at, camera.up))
    # The look-at point is on the optical axis, in front of the camera: it projects to (u0, v0).
    p_C = transform_points(invert_pose(X_WC), camera.look_at)[0]
    assert p_C[2] > 0 and np.allclose((K @ p_C)[:2] / p_C[2], [159.5, 119.5])
    given, _ = camera_intrinsics_and_pose(CameraConfig(principal_point=[150, 110]))
    assert given.dtype == float and (given[0, 2], given[1, 2]) == (150.0, 110.0)
