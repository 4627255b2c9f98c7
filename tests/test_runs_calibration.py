"""Tests of vfdrake/runs/calibration.py: the controller's calibration, and end to end
``vfdrake calibrate --simulate`` (issue 3).

The end-to-end test: the station renders both cameras while the arm carries the chessboard
through 6 poses; the corners come from the rendered images. About 15 s on one core.
"""
import dataclasses as dc
import json
from pathlib import Path

import numpy as np
import pytest

from vfdrake.calibration.io import write_calibration_yaml
from vfdrake.calibration.pipeline import calibrate, make_synthetic_dataset
from vfdrake.errors import BadInputError
from vfdrake.runs.calibration import calibration_for_scenario, obtain_calibration
from vfdrake.camera import distortion_coefficients
from vfdrake.scenario import camera_intrinsics_and_pose, load_scenario

IDEAL = Path(__file__).resolve().parents[1] / "models" / "scenarios" / "ideal.yaml"


@pytest.fixture(scope="module")
def stereo_calibration_file(tmp_path_factory):
    """A real eye-to-hand stereo calibration.yaml (synthetic 320x240 rig, 8 views)."""
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=3)
    path = tmp_path_factory.mktemp("cal") / "calibration.yaml"
    write_calibration_yaml(path, calibrate(observations))
    return path


def test_calibration_for_scenario_checks_the_file_against_the_cameras(tmp_path, stereo_calibration_file):
    scenario = load_scenario()
    calibration = calibration_for_scenario(stereo_calibration_file, scenario)
    assert set(calibration) == {"K1", "K2", "dist1", "dist2", "X_BC1", "X_BC2", "source"}
    assert calibration["source"] == f"file: {stereo_calibration_file}"
    with pytest.raises(BadInputError, match=r"--calibration .*none\.yaml: calibration file not found"):
        calibration_for_scenario(tmp_path / "none.yaml", scenario)
    with pytest.raises(BadInputError, match=r"^--grasp-calibration "):
        calibration_for_scenario(tmp_path / "none.yaml", scenario, option="--grasp-calibration")
    larger = dc.replace(scenario, cameras=[dc.replace(c, width=640, height=480) for c in scenario.cameras])
    with pytest.raises(BadInputError, match="calibrated for 320x240 images but camera 1 .* 640x480"):
        calibration_for_scenario(stereo_calibration_file, larger)


def test_obtain_calibration_ideal_and_from_a_file(tmp_path, stereo_calibration_file):
    scenario = load_scenario()
    ideal = obtain_calibration(scenario, tmp_path, ideal=True)
    assert ideal["source"] == "ground truth (ideal)"
    for k, camera in enumerate(scenario.cameras, start=1):
        K, X_WC = camera_intrinsics_and_pose(camera)
        assert np.allclose(ideal[f"K{k}"], K) and np.allclose(ideal[f"X_BC{k}"], X_WC), f"camera {k}"
        assert np.allclose(ideal[f"dist{k}"], distortion_coefficients(camera.distortion)), "the true lens"
    lens = dc.replace(scenario, cameras=[dc.replace(c, distortion=[-0.25, 0.1, 5e-4]) for c in scenario.cameras])
    true = obtain_calibration(lens, tmp_path, ideal=True)
    assert true["dist1"].tolist() == true["dist2"].tolist() == [-0.25, 0.1, 5e-4, 0.0, 0.0], "the true lens"
    from_file = obtain_calibration(scenario, tmp_path, calibration_path=stereo_calibration_file)
    assert from_file["source"] == f"file: {stereo_calibration_file}"
    assert not (tmp_path / "calibrate").exists(), "a calibration was given: none must be made"


@pytest.mark.slow
def test_simulated_calibration_on_rendered_images(tmp_path):
    from vfdrake.cli import main

    # The matched lab (ideal.yaml): the reported std covers the image noise, which is all the
    # error there is. (On the default lab the arm's kinematic error, which no std covers, puts
    # errors at up to 3.6 std: the demo's calibration.)
    out = tmp_path / "sim"
    assert main(["calibrate", "--simulate", "--poses", "6", "--scenario", str(IDEAL), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert "error" not in m, m.get("error")
    assert m["distortion_model"] == "none", "auto: no lens model for pinhole cameras"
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
    for name in ("calibration.yaml", "corners.npz", "scenario.yaml", "camera1_pose0.png", "camera2_pose0.png",
                 "index.html"):
        assert (out / name).is_file(), f"{name} not written"
    views = sorted(path.name for path in out.glob("camera*_corners.png"))
    assert len(views) == 2 * 6, f"every view's corners, both cameras: {views}"
    assert "solve_wall_seconds" in m and m["wall_seconds"] >= m["solve_wall_seconds"], "wall_seconds: the whole run"


def test_a_five_coefficient_calibration_file_reaches_the_controllers_camera_models_intact(tmp_path,
                                                                                         stereo_calibration_file):
    """Issue 17 item 3: ``--calibration FILE`` with [k1, k2, p1, p2, k3] per camera: the grasp's and
    the drawing's trackers and detectors undistort with exactly the file's five coefficients."""
    import yaml
    from vfdrake.diagrams.draw import build_draw_diagram
    from vfdrake.diagrams.grasp import build_grasp_diagram
    from vfdrake.scenario import with_features
    dist5 = [[-0.21, 0.08, 1.5e-3, -2e-3, 0.02], [-0.18, 0.05, -1e-3, 5e-4, -0.01]]
    document = yaml.safe_load(stereo_calibration_file.read_text())
    for camera, d in zip(document["cameras"], dist5):
        camera["dist"] = d
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    scenario = with_features(load_scenario(), "projected")      # no renderer needed to build the diagrams
    calibration = obtain_calibration(scenario, tmp_path, calibration_path=path)
    assert calibration["source"] == f"file: {path}"
    assert [calibration["dist1"].tolist(), calibration["dist2"].tolist()] == dist5
    grasp = build_grasp_diagram(scenario, calibration)
    draw = build_draw_diagram(scenario, calibration)
    for name, built in (("grasp", grasp), ("draw", draw)):
        lenses = [lens[1].tolist() for lens in built.tracker._lenses]
        assert lenses == dist5, f"{name} tracker's lens models: {lenses}"
        assert [d.tolist() for d in built.detector._dists] == dist5, f"{name} detector's lens models"
        K = [lens[0] for lens in built.tracker._lenses]
        assert np.array_equal(K[0], calibration["K1"]) and np.array_equal(K[1], calibration["K2"])


def test_every_view_gets_its_corner_image_enlarged(tmp_path):
    """Each camera's corners of each view, enlarged 3x (320x240 -> 960x720); a view without the
    board says so on the image; the first view is also written raw."""
    import types

    import cv2

    from vfdrake.calibration.pipeline import chessboard_object_points
    from vfdrake.calibration.target_views import calibration_scenario, target_features
    from vfdrake.runs.calibration import VIEW_IMAGE_SCALE, save_view_images

    scenario = calibration_scenario(load_scenario(None))
    pattern, square = target_features(scenario)
    count = pattern[0] * pattern[1]
    grid = chessboard_object_points(pattern, square)[:, :2] / square * 8.0 + 60.0       # an 8 px grid
    image_points = np.full((2, 2, count, 2), np.nan)
    image_points[:, 0] = grid                                  # pose0 seen by both cameras
    image_points[0, 1] = grid                                  # pose2: camera 1 only
    run = types.SimpleNamespace(
        observations=types.SimpleNamespace(view_names=["pose0", "pose2"], camera_names=["camera1", "camera2"],
                                           image_points=image_points),
        poses=[{"name": "pose0"}, {"name": "pose1"}, {"name": "pose2"}],     # pose1: dropped (no board)
        images=np.full((3, 2, 240, 320), 128, np.uint8), scenario=scenario)
    written = save_view_images(tmp_path, run)
    expected = {"camera1_pose0.png", "camera2_pose0.png"} | {
        f"camera{k}_pose{i}_corners.png" for k in (1, 2) for i in range(3)}
    assert set(written) == expected, sorted(written)
    image = cv2.imread(str(tmp_path / "camera1_pose2_corners.png"))
    assert image.shape[:2] == (240 * VIEW_IMAGE_SCALE, 320 * VIEW_IMAGE_SCALE) == (720, 960), image.shape
    drawn = cv2.imread(str(tmp_path / "camera1_pose0_corners.png"))
    assert (np.abs(drawn.astype(int) - 128).sum(axis=2) > 60).mean() > 0.01, "the corners are drawn"
