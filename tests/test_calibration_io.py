"""Tests of corners.npz, calibration.yaml, poses.txt and the image-folder loader (io.py)."""
import copy

import numpy as np
import pytest
import cv2
import yaml

from vfdrake.calibration.corners import render_chessboard_image
from vfdrake.calibration.io import (CalibrationFileError, check_calibration_for_cameras, load_calibration,
                                    load_corners_npz, load_image_folder, read_calibration_yaml, read_poses_txt,
                                    save_corners_npz, write_calibration_yaml)
from vfdrake.calibration.observations import CalibrationError, NotEnoughViewsError, ObservationFormatError
from vfdrake.calibration.pipeline import calibrate, make_synthetic_dataset, synthetic_target_poses
from vfdrake.errors import BadInputError
from vfdrake.geometry import invert_pose, pose_error


def test_corners_npz_round_trip_keeps_nan_and_poses(tmp_path):
    observations, _, _ = make_synthetic_dataset(5, 0.1, seed=0)
    observations.image_points[1, 2] = np.nan
    path = save_corners_npz(tmp_path / "corners.npz", observations)
    loaded = load_corners_npz(path)
    assert np.array_equal(np.isnan(loaded.image_points), np.isnan(observations.image_points))
    assert np.allclose(np.nan_to_num(loaded.image_points), np.nan_to_num(observations.image_points))
    assert np.allclose(loaded.X_BG, observations.X_BG) and loaded.setup == "eye-to-hand"
    assert loaded.image_size == (320, 240)


def test_corners_npz_errors_name_file_and_field(tmp_path):
    path = tmp_path / "bad.npz"
    np.savez(path, object_points=np.zeros((4, 3)), image_size=[320, 240])
    with pytest.raises(ObservationFormatError, match="bad.npz.*image_points"):
        load_corners_npz(path)
    np.savez(path, object_points=np.zeros((4, 3)), image_points=np.zeros((1, 3, 5, 2)), image_size=[320, 240])
    with pytest.raises(ObservationFormatError, match="bad.npz.*corners per view"):
        load_corners_npz(path)


def test_calibration_yaml_round_trip(tmp_path):
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=1)
    result = calibrate(observations)
    path = write_calibration_yaml(tmp_path / "calibration.yaml", result)
    data = read_calibration_yaml(path)
    estimate = data["estimate"]
    assert np.allclose(estimate.K[1], result.final.K[1])
    assert pose_error(estimate.X_BC1, result.final.X_BC1)[0] < 1e-12
    assert pose_error(estimate.X_C1C2, result.final.X_C1C2)[0] < 1e-12
    assert pose_error(estimate.X_GT, result.final.X_GT)[0] < 1e-12
    cameras = data["document"]["cameras"]
    assert np.allclose(cameras[1]["X_BC"], result.final.X_BC1 @ result.final.X_C1C2)
    assert data["rms_px"] == pytest.approx(result.rms_px)
    assert data["std"]["cam1"]["alpha_px"] == pytest.approx(result.std["cam1_alpha"])
    (tmp_path / "broken.yaml").write_text("cameras:\n  - name: cam1\n    K: [[1, 0], [0, 1]]\n")
    with pytest.raises(ObservationFormatError, match=r"cameras\[0\]\.K.*shape"):
        read_calibration_yaml(tmp_path / "broken.yaml")


def test_poses_txt_units_and_errors(tmp_path):
    path = tmp_path / "poses.txt"
    path.write_text("# X_BG\n1 0 0 100  0 1 0 -50  0 0 1 250  0 0 0 1\n\n1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1\n")
    poses = read_poses_txt(path, "mm")
    assert poses.shape == (2, 4, 4) and np.allclose(poses[0, :3, 3], [0.1, -0.05, 0.25])
    with pytest.raises(ObservationFormatError, match="2 poses but 3 images"):
        read_poses_txt(path, "mm", expected=3)
    path.write_text("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0\n")
    with pytest.raises(ObservationFormatError, match="poses.txt:1: expected 16 numbers"):
        read_poses_txt(path)
    path.write_text("2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(ObservationFormatError, match="not a rotation"):
        read_poses_txt(path)


@pytest.fixture(scope="module")
def image_folder(tmp_path_factory):
    """A rendered eye-to-hand stereo folder: 7 views, poses in mm, one blank and one corrupt image."""
    observations, truth, rig = make_synthetic_dataset(7, 0.0, seed=0)
    X_BT = synthetic_target_poses(rig, 7)
    folder = tmp_path_factory.mktemp("rig")
    for k in range(2):
        (folder / f"cam{k + 1}").mkdir()
        for i, X in enumerate(X_BT):
            image = render_chessboard_image(truth.K[k], invert_pose(rig.X_BC[k]) @ X, rig.pattern, rig.square,
                                            rig.image_size, noise_std=0.01, rng=np.random.default_rng(i))
            if k == 0 and i == 5:
                image[:] = 128  # the board is not found in this view of camera 1
            cv2.imwrite(str(folder / f"cam{k + 1}" / f"view_{i:02d}.png"), image)
    (folder / "cam2" / "view_06.png").write_bytes(b"not a png")
    lines = []
    for X in observations.X_BG:
        Y = X.copy()
        Y[:3, 3] *= 1000.0
        lines.append(" ".join(f"{v:.9f}" for v in Y.ravel()))
    (folder / "poses.txt").write_text("\n".join(lines) + "\n")
    return folder, observations, truth


def test_image_folder_loader_detects_skips_and_calibrates(image_folder):
    folder, reference, truth = image_folder
    observations, report = load_image_folder(folder, (8, 6), 0.015, pose_units="mm")
    skipped = dict(report.skipped)
    assert "cam1/view_05.png" in skipped and "not found" in skipped["cam1/view_05.png"]
    assert "cam2/view_06.png" in skipped and "unreadable" in skipped["cam2/view_06.png"]
    assert observations.num_views == 7 and observations.setup == "eye-to-hand"
    assert np.isnan(observations.image_points[0, 5]).all() and np.isnan(observations.image_points[1, 6]).all()
    both = ~np.isnan(reference.image_points[..., 0]) & ~np.isnan(observations.image_points[..., 0])
    error = np.abs(observations.image_points[both] - reference.image_points[both]).max()
    assert error < 0.5, f"detected corners differ from the projection by up to {error:.2f} px"
    assert np.allclose(observations.X_BG, reference.X_BG, atol=1e-9)
    result = calibrate(observations)
    dt, dr = pose_error(result.final.X_BC1, truth.X_RC1)
    assert dt < 0.02 and dr < 1.0, f"X_BC1 from rendered images off by {1000 * dt:.1f} mm, {dr:.2f} deg"


def test_image_folder_errors(image_folder, tmp_path):
    folder, _, _ = image_folder
    with pytest.raises(ObservationFormatError, match="cam1.*folder not found"):
        load_image_folder(tmp_path, (8, 6), 0.015)
    (tmp_path / "cam1").mkdir()
    (tmp_path / "cam2").mkdir()
    for i in range(3):
        cv2.imwrite(str(tmp_path / "cam1" / f"{i}.png"), np.full((240, 320), 128, np.uint8))
    cv2.imwrite(str(tmp_path / "cam2" / "0.png"), np.full((240, 320), 128, np.uint8))
    with pytest.raises(ObservationFormatError, match="cam1 has 3 images but cam2 has 1"):
        load_image_folder(tmp_path, (8, 6), 0.015)
    for path in (tmp_path / "cam2").iterdir():
        path.unlink()
    with pytest.raises(NotEnoughViewsError, match="0 usable views.*0.png"):
        load_image_folder(tmp_path, (8, 6), 0.015)
    (tmp_path / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(ObservationFormatError, match="1 poses but 3 images"):
        load_image_folder(tmp_path, (8, 6), 0.015)


@pytest.fixture(scope="module")
def calibration_document(tmp_path_factory):
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=2)
    path = write_calibration_yaml(tmp_path_factory.mktemp("cal") / "calibration.yaml", calibrate(observations))
    return yaml.safe_load(path.read_text())


def write_edited(tmp_path, document, edit):
    document = copy.deepcopy(document)
    edit(document)
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def _scale_rotation(d, key):
    d[key] = (np.array(d[key]) @ np.diag([1.02, 1.0, 1.0, 1.0])).tolist()


@pytest.mark.parametrize("edit, pattern", [
    (lambda d: d.pop("cameras"), r"missing field 'cameras'"),
    (lambda d: d["cameras"][1].pop("K"), r"cameras\[1\]: missing field 'K'"),
    (lambda d: _scale_rotation(d, "X_BC1"), r"X_BC1: rotation part is not orthonormal.*non-rigid"),
    (lambda d: _scale_rotation(d["cameras"][1], "X_BC"), r"cameras\[1\]\.X_BC: .*non-rigid"),
    (lambda d: _scale_rotation(d, "X_GT"), r"X_GT: .*non-rigid"),
    (lambda d: d["cameras"][0]["K"][0].__setitem__(0, 0.0), r"cameras\[0\]\.K: focal lengths .* positive"),
    (lambda d: d["cameras"][0]["K"][2].__setitem__(2, 0.0), r"cameras\[0\]\.K: expected \[\[alpha"),
    (lambda d: d["cameras"][0]["K"][0].__setitem__(2, float("nan")), r"cameras\[0\]\.K: contains NaN"),
    (lambda d: d["cameras"][0]["K"][0].__setitem__(2, 900.0), r"principal point .* outside the 320x240"),
    (lambda d: d["cameras"][0].__setitem__("X_C1C", np.eye(3).tolist()), r"X_C1C: expected shape \(4, 4\)"),
    (lambda d: d.__setitem__("image_size", [320, 0]), r"image_size: expected \[width, height\]"),
    (lambda d: d["cameras"][1].__setitem__("dist", [0.1] * 7), r"cameras\[1\]\.dist: expected at most 5"),
    (lambda d: d.__setitem__("setup", "hand-to-eye"), r"setup: unknown setup"),
])
def test_bad_calibration_yaml_names_file_and_field(tmp_path, calibration_document, edit, pattern):
    path = write_edited(tmp_path, calibration_document, edit)
    with pytest.raises(CalibrationFileError, match=pattern) as error:
        read_calibration_yaml(path)
    assert str(path) in str(error.value) and isinstance(error.value, BadInputError)


def test_calibration_yaml_syntax_error_and_missing_file(tmp_path):
    path = tmp_path / "calibration.yaml"
    path.write_text("setup: eye-to-hand\ncameras:\n  - name: cam1\n    K: [[1, 0, 0], [0, 1, 0]\n")
    with pytest.raises(CalibrationFileError, match=r"calibration\.yaml:\d+:\d+: YAML syntax error"):
        read_calibration_yaml(path)
    with pytest.raises(CalibrationFileError, match="calibration file not found"):
        read_calibration_yaml(tmp_path / "nope.yaml")


def test_calibration_checked_against_the_cameras(tmp_path, calibration_document):
    path = write_edited(tmp_path, calibration_document, lambda d: None)
    data = read_calibration_yaml(path)
    assert check_calibration_for_cameras(path, data, [(320, 240), (320, 240)]) is data
    with pytest.raises(CalibrationFileError, match="calibrated for 320x240 images but camera 1 .* 640x480"):
        check_calibration_for_cameras(path, data, [(640, 480), (640, 480)])
    with pytest.raises(CalibrationFileError, match="2 camera\\(s\\) calibrated but the scenario has 3"):
        check_calibration_for_cameras(path, data, [(320, 240)] * 3)


def test_load_calibration_gives_the_servo_its_stereo_rig(tmp_path, calibration_document):
    path = write_edited(tmp_path, calibration_document, lambda d: None)
    calibration = load_calibration(path)
    assert set(calibration) == {"K1", "K2", "dist1", "dist2", "X_BC1", "X_BC2", "source"}
    assert calibration["source"] == str(path)
    cameras = calibration_document["cameras"]
    assert np.allclose(calibration["K1"], cameras[0]["K"]) and np.allclose(calibration["K2"], cameras[1]["K"])
    assert np.allclose(calibration["X_BC1"], cameras[0]["X_BC"])
    assert np.allclose(calibration["X_BC2"], cameras[1]["X_BC"], atol=1e-9), "X_BC2 = X_BC1 X_C1C2"
    mono = write_edited(tmp_path, calibration_document, lambda d: d.__setitem__("cameras", d["cameras"][:1]))
    with pytest.raises(CalibrationError, match="eye-to-hand stereo calibration with X_BC .*1 camera"):
        load_calibration(mono)


def test_poses_txt_unit_mistakes_are_detected(tmp_path):
    path = tmp_path / "poses.txt"
    path.write_text("1 0 0 1050  0 1 0 -120  0 0 1 900  0 0 0 1\n")
    with pytest.raises(CalibrationFileError, match="looks like millimetres: pass --pose-units mm"):
        read_poses_txt(path, "m")
    assert read_poses_txt(path, "mm")[0, 0, 3] == pytest.approx(1.05)
    path.write_text("1 0 0 1.05  0 1 0 -0.12  0 0 1 0.9  0 0 0 1\n")
    with pytest.raises(CalibrationFileError, match="looks like metres"):
        read_poses_txt(path, "mm")
    path.write_text("1 0 0 nan  0 1 0 0  0 0 1 0  0 0 0 1\n")
    with pytest.raises(CalibrationFileError, match="poses.txt:1: pose contains NaN"):
        read_poses_txt(path)
    with pytest.raises(CalibrationFileError, match="poses file not found"):
        read_poses_txt(tmp_path / "missing.txt")


def test_corners_npz_with_non_rigid_pose_is_a_file_error(tmp_path):
    observations, _, _ = make_synthetic_dataset(4, 0.1, seed=0)
    X_BG = observations.X_BG.copy()
    X_BG[2, :3, :3] = X_BG[2, :3, :3].T * 0.5  # scaled
    np.savez(tmp_path / "c.npz", object_points=observations.object_points, image_points=observations.image_points,
             image_size=[320, 240], X_BG=X_BG)
    with pytest.raises(CalibrationFileError, match=r"c\.npz: X_BG\[2\].*non-rigid"):
        load_corners_npz(tmp_path / "c.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(CalibrationFileError, match="junk.npz: not a readable .npz file"):
        load_corners_npz(tmp_path / "junk.npz")


def test_load_calibration_gives_five_distortion_coefficients_zeros_when_the_file_has_none(tmp_path,
                                                                                        calibration_document):
    def set_dist(document):
        document["cameras"][0]["dist"] = [-0.21, 0.08]
        document["cameras"][1].pop("dist", None)
    calibration = load_calibration(write_edited(tmp_path, calibration_document, set_dist))
    assert calibration["dist1"].tolist() == [-0.21, 0.08, 0.0, 0.0, 0.0]
    assert calibration["dist2"].tolist() == [0.0] * 5
    full = load_calibration(write_edited(tmp_path, calibration_document,
                                         lambda d: d["cameras"][1].__setitem__("dist", [-0.2, 0.1, 1e-3, -2e-3, 0.05])))
    assert full["dist2"].tolist() == [-0.2, 0.1, 1e-3, -2e-3, 0.05]
