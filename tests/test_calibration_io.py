"""Tests of corners.npz, calibration.yaml, poses.txt and the image-folder loader (io.py)."""
import copy
from pathlib import Path

import numpy as np
import pytest
import cv2
import yaml

from vfdrake.calibration.corners import render_chessboard_image
from vfdrake.calibration.io import (CalibrationFileError, check_calibration_for_cameras, export_camera_files,
                                    load_calibration, load_corners_npz, load_image_folder, read_calibration_yaml,
                                    read_camera_intrinsics, read_poses_txt, save_corners_npz, write_calibration_yaml)
from vfdrake.calibration.observations import CalibrationError, NotEnoughViewsError, ObservationFormatError
from vfdrake.calibration.pipeline import calibrate, make_synthetic_dataset, synthetic_target_poses
from vfdrake.camera import project_points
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


def test_calibration_yaml_keeps_all_five_distortion_coefficients(tmp_path):
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=1)
    lenses = [[-0.21, 0.08, 1e-3, -2e-3, 0.05], [0.05]]  # a full model and a k1-only prefix
    estimate = truth.copy()
    estimate.dist = [np.array(d) for d in lenses]
    path = write_calibration_yaml(tmp_path / "calibration.yaml", estimate, image_size=(320, 240))
    data = read_calibration_yaml(path)
    written = data["document"]["cameras"]
    assert written[0]["dist"] == lenses[0], f"calibration.yaml dist {written[0]['dist']} lost p1, p2, k3"
    assert written[1]["dist"] == [0.05, 0.0, 0.0, 0.0, 0.0], f"a k1-only lens became {written[1]['dist']}"
    assert data["estimate"].dist[0].tolist() == lenses[0]
    calibration = load_calibration(path)                     # what the servo gets (issue 17 item 3)
    assert calibration["dist1"].tolist() == lenses[0] and calibration["dist2"].tolist() == [0.05, 0.0, 0.0, 0.0, 0.0]
    result = calibrate(observations, distortion="opencv5", skew=False)
    document = read_calibration_yaml(write_calibration_yaml(tmp_path / "c5.yaml", result))["document"]
    assert len(document["cameras"][0]["dist"]) == 5
    assert set(document["std"]["cam1"]) >= {"k1", "k2", "p1", "p2", "k3"}, document["std"]["cam1"]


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


def test_a_truncated_jpeg_is_named_not_reported_as_board_not_found(tmp_path, image_folder):
    """cv2.imread decodes a cut JPEG (gray rows, a libjpeg warning), which read as "chessboard not
    found"; the loader checks the end-of-image marker and names the view corrupt/truncated."""
    from vfdrake.calibration.io import image_file_damage

    folder, _, _ = image_folder
    (tmp_path / "cam1").mkdir()
    for i in range(4):
        image = cv2.imread(str(folder / "cam1" / f"view_{i:02d}.png"), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(tmp_path / "cam1" / f"view_{i:02d}.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    intact = tmp_path / "cam1" / "view_01.jpg"
    assert image_file_damage(intact) is None and image_file_damage(folder / "cam1" / "view_00.png") is None
    data = intact.read_bytes()
    intact.write_bytes(data[: len(data) // 2])
    assert cv2.imread(str(intact), cv2.IMREAD_GRAYSCALE) is not None, "OpenCV decodes the cut file (the trap)"
    observations, report = load_image_folder(tmp_path, (8, 6), 0.015, setup="camera-only")
    reasons = dict(report.skipped)
    assert list(reasons) == ["cam1/view_01.jpg"], report.skipped
    assert reasons["cam1/view_01.jpg"].startswith("corrupt/truncated image (the JPEG ends without its end-of-image "
                                                  "marker"), reasons
    assert observations.num_views == 3
    png = tmp_path / "cut.png"
    png.write_bytes((folder / "cam1" / "view_00.png").read_bytes()[:-40])
    assert image_file_damage(png).startswith("corrupt/truncated image (the PNG ends without its IEND chunk")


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
    # focal lengths in metres (816 px at 5 um pixels = 4.08 mm) or in mm, or absurdly long
    (lambda d: [row.__setitem__(i, row[i] * 5e-6) for i, row in enumerate(d["cameras"][1]["K"][:2])],
     r"cameras\[1\]\.K: focal lengths K\[0\]\[0\] = 0\.00\d+, .* implausible: expected 32-32000 px for a 320x240 "
     r"image \(a focal length in metres or millimetres\?"),
    (lambda d: d["cameras"][0]["K"][1].__setitem__(1, 4.08),
     r"cameras\[0\]\.K: focal lengths .*K\[1\]\[1\] = 4\.08 px"),
    (lambda d: d["cameras"][0]["K"][0].__setitem__(0, 5e5),
     r"cameras\[0\]\.K: focal lengths K\[0\]\[0\] = 500000, .* px are implausible: expected 32-32000 px for a "
     r"320x240 image$"),
    # camera positions in mm
    (lambda d: [row.__setitem__(3, 1000 * row[3]) for row in d["X_BC1"][:3]],
     r"X_BC1: translation .* m long, implausible .*within 10 m.*did you give millimetres"),
    (lambda d: [row.__setitem__(3, 1000 * row[3]) for row in d["cameras"][1]["X_BC"][:3]],
     r"cameras\[1\]\.X_BC: translation .*did you give millimetres"),
    (lambda d: [row.__setitem__(3, 1000 * row[3]) for row in d["X_C1C2"][:3]],
     r"X_C1C2: translation .*did you give millimetres"),
    # duplicate poses that disagree
    (lambda d: d["X_C1C2"][0].__setitem__(3, d["X_C1C2"][0][3] + 0.05),
     r"cameras\[1\]\.X_C1C and X_C1C2 disagree by 50 mm and 0 deg: both are camera 2's pose in camera 1"),
    (lambda d: d["cameras"][1]["X_BC"][2].__setitem__(3, d["cameras"][1]["X_BC"][2][3] - 0.01),
     r"cameras\[1\]\.X_BC \(written for reading only\) and X_BC1 cameras\[1\]\.X_C1C disagree by 10 mm.*"
     r"correct cameras\[1\]\.X_BC or delete it"),
    (lambda d: d["cameras"][0]["X_BC"][0].__setitem__(3, d["cameras"][0]["X_BC"][0][3] + 0.002),
     r"cameras\[0\]\.X_BC \(written for reading only\) and X_BC1 disagree by 2 mm"),
])
def test_bad_calibration_yaml_names_file_and_field(tmp_path, calibration_document, edit, pattern):
    path = write_edited(tmp_path, calibration_document, edit)
    with pytest.raises(CalibrationFileError, match=pattern) as error:
        read_calibration_yaml(path)
    assert str(path) in str(error.value) and isinstance(error.value, BadInputError)


def test_duplicate_poses_and_translations_that_are_fine(tmp_path, calibration_document):
    """A read-only X_BC copied by hand to 0.1 mm and 1e-6 passes; one pose of the X_C1C2 pair
    suffices; a file in a board unit (``length_unit``) takes translations beyond 10."""
    def rounded(d):
        X = np.array(d["cameras"][1]["X_BC"])
        X[:3, :3] = np.round(X[:3, :3], 6)
        X[:3, 3] = np.round(X[:3, 3], 4)
        d["cameras"][1]["X_BC"] = X.tolist()
    read_calibration_yaml(write_edited(tmp_path, calibration_document, rounded))
    path = write_edited(tmp_path, calibration_document, lambda d: d["cameras"][1].pop("X_C1C"))
    assert np.allclose(read_calibration_yaml(path)["estimate"].X_C1C[1], calibration_document["X_C1C2"])

    def board_units(d):
        d.update(setup="camera-only", length_unit="units of one square (not metres)")
        for key in ("X_BC1", "X_GT"):
            d.pop(key)
        for camera in d["cameras"]:
            camera.pop("X_BC")
        for row in d["X_C1C2"][:3]:
            row[3] *= 100.0
        d["cameras"][1]["X_C1C"] = d["X_C1C2"]
    path = write_edited(tmp_path, calibration_document, board_units)
    assert np.linalg.norm(read_calibration_yaml(path)["estimate"].X_C1C[1][:3, 3]) > 10.0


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
    (tmp_path / "junk.npz").write_bytes(b"\x00\x01binary")
    with pytest.raises(CalibrationFileError, match=r"junk\.npz: not an \.npz file \(not a zip archive\)"):
        load_corners_npz(tmp_path / "junk.npz")


def test_corners_that_are_no_npz_archive_get_a_clear_message_not_numpys(tmp_path):
    """A text file or a single .npy array given to --corners: said so, not numpy's pickle message."""
    (tmp_path / "corners.txt").write_text("# corners\n1 2 3\n")
    with pytest.raises(CalibrationFileError, match=r"corners\.txt: not an \.npz file \(a text file\): expected the "
                                                   r"NumPy \.npz archive") as error:
        load_corners_npz(tmp_path / "corners.txt")
    assert "pickle" not in str(error.value)
    np.save(tmp_path / "one.npy", np.zeros(3))
    with pytest.raises(CalibrationFileError, match=r"one\.npy: a single NumPy array \(\.npy\), not an \.npz"):
        load_corners_npz(tmp_path / "one.npy")
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(CalibrationFileError, match=r"empty\.npz: not an \.npz file \(an empty file\)"):
        load_corners_npz(tmp_path / "empty.npz")


def test_corners_npz_with_robot_poses_in_millimetres_is_named_at_load(tmp_path):
    """Poses in mm calibrated to "RMS 4.25e+12 px"; now the loader names the pose and the unit."""
    observations, _, _ = make_synthetic_dataset(5, 0.1, seed=0)
    observations.X_BG[:, :3, 3] *= 1000.0
    path = save_corners_npz(tmp_path / "corners.npz", observations)
    with pytest.raises(CalibrationFileError, match=r"corners\.npz: X_BG\[\d\] \(.*\): a gripper [\d.]+ m from the "
                                                   r"robot base is implausible .*did you give millimetres") as error:
        load_corners_npz(path)
    assert isinstance(error.value, BadInputError)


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


# ------------------------------------------------------------------------------ OpenCV / ROS camera files
DIST_5 = [[-0.21, 0.08, 1.5e-3, -2e-3, 0.02], [-0.18, 0.05, -1e-3, 5e-4, -0.01]]


def _exact_for_opencv(document):
    """No skew and all five coefficients: a model OpenCV represents exactly."""
    for k, camera in enumerate(document["cameras"]):
        camera["K"][0][1] = 0.0
        camera["dist"] = DIST_5[k]


def _points_in_camera1(seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.1, 0.1, 50), rng.uniform(-0.08, 0.08, 50), rng.uniform(0.9, 1.3, 50)])


def _read_opencv(path):
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert storage.isOpened(), f"cv2.FileStorage cannot open {path}"
    fields = {key: storage.getNode(key) for key in ("image_width", "image_height", "camera_matrix",
                                                    "distortion_coefficients", "R", "T", "skew_dropped_px")}
    values = {key: (None if node.empty() else node.mat() if node.isMap() else node.real())
              for key, node in fields.items()}
    storage.release()
    return values


def test_exported_opencv_files_project_like_vfdrake(tmp_path, calibration_document):
    path = write_edited(tmp_path, calibration_document, _exact_for_opencv)
    exported = export_camera_files(path)
    assert exported["warnings"] == [], "a zero-skew calibration exports without loss"
    assert sorted(p.relative_to(tmp_path).as_posix() for p in exported["files"]) == [
        "opencv/camera1.yml", "opencv/camera2.yml", "ros/camera1.yaml", "ros/camera2.yaml"]
    estimate = read_calibration_yaml(path)["estimate"]
    p_C1Q = _points_in_camera1()
    for k in range(2):
        loaded = _read_opencv(tmp_path / "opencv" / f"camera{k + 1}.yml")
        assert (loaded["image_width"], loaded["image_height"]) == (320, 240)
        K, dist = loaded["camera_matrix"], loaded["distortion_coefficients"]
        assert dist.shape == (5, 1) and np.allclose(dist.ravel(), DIST_5[k], rtol=0, atol=1e-15)
        if k == 0:
            assert loaded["R"] is None and loaded["T"] is None, "stereo R, T belong to camera 2"
            rvec, tvec = np.zeros(3), np.zeros(3)
        else:  # OpenCV's stereoCalibrate convention: x_2 = R x_1 + T
            rvec, tvec = cv2.Rodrigues(loaded["R"])[0], loaded["T"]
        uv_opencv = cv2.projectPoints(p_C1Q, rvec, tvec, K, dist)[0].reshape(-1, 2)
        uv_ours = project_points(estimate.K[k], estimate.X_C1C[k], p_C1Q, dist=estimate.dist[k])
        error = np.abs(uv_opencv - uv_ours).max()
        assert error < 1e-6, f"camera {k + 1}: cv2.projectPoints of the exported file is {error:.2e} px off ours"


def test_exported_ros_camera_info_has_the_same_K_D_P(tmp_path, calibration_document):
    path = write_edited(tmp_path, calibration_document, _exact_for_opencv)
    export_camera_files(path, formats=("ros",))
    assert not (tmp_path / "opencv").exists(), "only the asked format is written"
    estimate = read_calibration_yaml(path)["estimate"]
    for k in range(2):
        info = yaml.safe_load((tmp_path / "ros" / f"camera{k + 1}.yaml").read_text())
        assert (info["image_width"], info["image_height"], info["camera_name"]) == (320, 240, f"cam{k + 1}")
        assert info["distortion_model"] == "plumb_bob"
        K = np.reshape(info["camera_matrix"]["data"], (info["camera_matrix"]["rows"], info["camera_matrix"]["cols"]))
        D = info["distortion_coefficients"]
        P = np.reshape(info["projection_matrix"]["data"], (3, 4))
        assert np.array_equal(K, estimate.K[k]) and (D["rows"], D["cols"]) == (1, 5) and D["data"] == DIST_5[k]
        assert np.array_equal(P, np.hstack([estimate.K[k], np.zeros((3, 1))]))
        assert np.array_equal(np.reshape(info["rectification_matrix"]["data"], (3, 3)), np.eye(3))


def test_export_of_a_skewed_K_reports_the_dropped_skew(tmp_path, calibration_document):
    path = write_edited(tmp_path, calibration_document, lambda d: d["cameras"][1]["K"][0].__setitem__(1, 0.7))
    exported = export_camera_files(path)
    gammas = [calibration_document["cameras"][0]["K"][0][1], 0.7]
    assert gammas[0] != 0.0, "the fixture calibrates with skew"
    assert len(exported["warnings"]) == 2 and "dropped gamma = 0.7 px" in exported["warnings"][1]
    for k in range(2):
        loaded = _read_opencv(tmp_path / "opencv" / f"camera{k + 1}.yml")
        info = yaml.safe_load((tmp_path / "ros" / f"camera{k + 1}.yaml").read_text())
        assert loaded["camera_matrix"][0, 1] == 0.0 and info["camera_matrix"]["data"][1] == 0.0
        assert loaded["skew_dropped_px"] == pytest.approx(gammas[k], abs=1e-12)
        assert info["skew_dropped_px"] == pytest.approx(gammas[k], abs=1e-12)


def test_intrinsics_files_round_trip_into_our_loader(tmp_path, calibration_document):
    path = write_edited(tmp_path, calibration_document, _exact_for_opencv)
    export_camera_files(path)
    original = load_calibration(path)
    for source in ("opencv/camera{}.yml", "ros/camera{}.yaml"):
        assert read_camera_intrinsics(tmp_path / source.format(2))["format"] == source.split("/")[0]
        edited = yaml.safe_load(path.read_text())  # the extrinsics stay ours
        for k, camera in enumerate(edited["cameras"]):
            camera.pop("K")
            camera.pop("dist")
            camera["intrinsics_file"] = source.format(k + 1)  # relative to calibration.yaml
        mixed = tmp_path / "mixed.yaml"
        mixed.write_text(yaml.safe_dump(edited, sort_keys=False))
        loaded = load_calibration(mixed)
        for key in ("K1", "K2", "dist1", "dist2", "X_BC1", "X_BC2"):
            assert np.allclose(loaded[key], original[key], rtol=0, atol=1e-12), f"{source}: {key} differs"


@pytest.mark.parametrize("edit_file, pattern", [
    (lambda text: text.replace("camera_matrix", "camera_matrx"), r"camera2\.yml: missing field 'camera_matrix'"),
    (lambda text: text.replace("image_width: 320", "image_width: 640"),
     r"cameras\[1\]\.intrinsics_file: .*camera2\.yml: image_width, image_height 640x240 differ from image_size"),
])
def test_bad_opencv_intrinsics_file_names_file_and_field(tmp_path, calibration_document, edit_file, pattern):
    path = write_edited(tmp_path, calibration_document, _exact_for_opencv)
    export_camera_files(path, formats=("opencv",))
    camera2 = tmp_path / "opencv" / "camera2.yml"
    camera2.write_text(edit_file(camera2.read_text()))
    edited = yaml.safe_load(path.read_text())
    for key in ("K", "dist"):
        edited["cameras"][1].pop(key)
    edited["cameras"][1]["intrinsics_file"] = "opencv/camera2.yml"
    path.write_text(yaml.safe_dump(edited, sort_keys=False))
    with pytest.raises(CalibrationFileError, match=pattern):
        read_calibration_yaml(path)


def test_bad_ros_intrinsics_and_double_intrinsics_are_named(tmp_path, calibration_document):
    path = write_edited(tmp_path, calibration_document, _exact_for_opencv)
    export_camera_files(path, formats=("ros",))
    info_path = tmp_path / "ros" / "camera1.yaml"
    info = yaml.safe_load(info_path.read_text())
    info["camera_matrix"]["data"] = info["camera_matrix"]["data"][:8]
    info_path.write_text(yaml.safe_dump(info))
    with pytest.raises(CalibrationFileError, match=r"camera1\.yaml: camera_matrix: rows 3 x cols 3 .* 8 numbers"):
        read_camera_intrinsics(info_path)
    info["camera_matrix"]["data"] += [1.0]
    info["distortion_model"] = "rational_polynomial"
    info_path.write_text(yaml.safe_dump(info))
    with pytest.raises(CalibrationFileError, match=r"camera1\.yaml: distortion_model: only plumb_bob"):
        read_camera_intrinsics(info_path)
    with pytest.raises(CalibrationFileError, match=r"nope\.yml: intrinsics file not found"):
        read_camera_intrinsics(tmp_path / "nope.yml")
    both = write_edited(tmp_path, calibration_document,
                        lambda d: d["cameras"][0].__setitem__("intrinsics_file", "ros/camera1.yaml"))
    with pytest.raises(CalibrationFileError, match=r"cameras\[0\]: give either intrinsics_file or K/dist"):
        read_calibration_yaml(both)


def test_image_folder_with_a_sub_grid_pattern_names_the_board(tmp_path):
    import shutil

    real = Path(__file__).resolve().parent / "data" / "opencv_stereo"
    (tmp_path / "cam1").mkdir()
    for name in ("left02.jpg", "left03.jpg", "left04.jpg"):
        shutil.copy(real / "cam1" / name, tmp_path / "cam1" / name)
    with pytest.raises(CalibrationFileError, match=r"--pattern 8x6: cam1/left02\.jpg holds a 9x6 chessboard.*"
                                                   r"pass --pattern 9x6") as error:
        load_image_folder(tmp_path, (8, 6), 1.0)
    assert error.value.report.boards_found == {"cam1": 3}, "the failed load still reports what it found"
    observations, _ = load_image_folder(tmp_path, (9, 6), 1.0)
    assert observations.num_views == 3


def test_the_export_round_trip_check_reads_the_files_back_and_catches_a_wrong_one(tmp_path, calibration_document):
    """check_exported_files (what `calibrate --export` prints): every file projects like ours,
    and a file whose focal length was edited is reported pixels off."""
    from vfdrake.calibration.io import check_exported_files
    path = write_edited(tmp_path, calibration_document, _exact_for_opencv)
    files = export_camera_files(path)["files"]
    errors = check_exported_files(path, files)
    assert sorted(errors) == ["opencv/camera1.yml", "opencv/camera2.yml", "ros/camera1.yaml", "ros/camera2.yaml"]
    assert max(errors.values()) < 1e-6, errors
    ros = tmp_path / "ros" / "camera2.yaml"
    info = yaml.safe_load(ros.read_text())
    info["camera_matrix"]["data"][0] *= 1.01                       # fx 1 % off
    ros.write_text(yaml.safe_dump(info))
    assert check_exported_files(path, files)["ros/camera2.yaml"] > 0.1, "an edited file must not pass"
