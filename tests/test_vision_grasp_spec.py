"""Tests of the grasp end-point specification y_r (thesis eqs. 2.32-2.33)."""
import cv2
import numpy as np
import pytest

from vfdrake.camera import make_K, project_points
from vfdrake.geometry import invert_pose, make_pose, pose_error, rotation_from_rotvec
from vfdrake.vision import bench
from vfdrake.vision.grasp_spec import (apply_homography, fit_homography, fit_homography_batch,
                                       grasp_reference_from_pose, grasp_reference_planar,
                                       homography_rms_px, planar_orientation, pose_from_homography)

K = make_K(850.0, 845.0, 158.0, 121.0)
MODEL = np.array([[0.0, 0.0], [0.06, 0.0], [0.06, 0.04], [0.0, 0.05], [0.03, 0.02]])
GRIPPER_XY = np.array([[0.01, 0.08], [0.05, 0.08], [0.05, 0.12], [0.01, 0.12]])


def camera_view(rotvec=(0.3, -0.2, 0.1), p=(0.05, -0.03, 2.0)):
    X_CO = make_pose(rotation_from_rotvec(rotvec), p)
    return X_CO, invert_pose(X_CO)


def project(X_OC, points):
    points = np.asarray(points, float)
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    return project_points(K, X_OC, points)


def test_dlt_matches_opencv_and_reprojects_exactly():
    X_CO, X_OC = camera_view()
    uv = project(X_OC, MODEL)
    H = fit_homography(MODEL, uv)
    assert homography_rms_px(H, MODEL, uv) < 1e-9
    H_cv, _ = cv2.findHomography(MODEL, uv, 0)
    probe = np.random.default_rng(0).uniform(-0.1, 0.2, (20, 2))
    assert np.allclose(apply_homography(H, probe), apply_homography(H_cv, probe), atol=1e-3), \
        "normalised DLT and cv2.findHomography disagree"


def test_planar_grasp_reference_equals_true_projection():
    for rotvec in [(0.3, -0.2, 0.1), (np.pi - 0.3, 0.2, 1.0), (0.0, 0.0, 0.0)]:
        _, X_OC = camera_view(rotvec)
        y_r = grasp_reference_planar(MODEL, project(X_OC, MODEL), GRIPPER_XY)
        assert np.allclose(y_r, project(X_OC, GRIPPER_XY), atol=1e-8), f"y_r wrong for rotvec {rotvec}"


def test_offset_gripper_plane_needs_the_pose_method():
    X_CO, X_OC = camera_view()
    uv = project(X_OC, MODEL)
    gripper_3d = np.column_stack([GRIPPER_XY, np.full(4, -0.03)])  # 3 cm in front of the object plane
    with pytest.raises(ValueError, match="off the plane"):
        grasp_reference_planar(MODEL, uv, gripper_3d)
    truth = project(X_OC, gripper_3d)
    naive = grasp_reference_planar(MODEL, uv, GRIPPER_XY)
    assert np.abs(naive - truth).max() > 1.0, "the offset should matter (test scenario check)"
    for refine in (False, True):
        y_r, X_CO_est = grasp_reference_from_pose(K, MODEL, uv, gripper_3d, refine=refine)
        assert np.allclose(y_r, truth, atol=1e-6), f"pose method wrong (refine={refine})"
        dt, dR = pose_error(X_CO_est, X_CO)
        assert dt < 1e-9 and dR < 1e-4


def test_pose_method_with_distortion_and_noise():
    rng = np.random.default_rng(1)
    dist = (-0.2, 0.05)
    # A 12 x 10 cm pattern at 1 m (the pose method needs the plane's tilt; see the module docs).
    model = 2.0 * MODEL
    X_CO, X_OC = camera_view((0.2, 0.3, -0.4), (0.03, 0.02, 1.0))
    gripper_3d = np.column_stack([2.0 * np.array([[0.01, 0.01], [0.05, 0.01], [0.05, 0.04], [0.01, 0.04]]),
                                  np.full(4, -0.02)])
    uv = project_points(K, X_OC, np.column_stack([model, np.zeros(5)]), dist=dist)
    truth = project_points(K, X_OC, gripper_3d, dist=dist)
    y_r, _ = grasp_reference_from_pose(K, model, uv, gripper_3d, dist=dist)
    assert np.allclose(y_r, truth, atol=1e-6), "noise-free pose method with distortion not exact"
    worst = {False: [], True: []}
    for _ in range(40):
        noisy = uv + rng.normal(0, 0.1, uv.shape)
        for refine in (False, True):
            y_r, _ = grasp_reference_from_pose(K, model, noisy, gripper_3d, dist=dist, refine=refine)
            worst[refine].append(np.linalg.norm(y_r - truth, axis=1).max())
    assert max(worst[True]) < 1.0, f"refined y_r error up to {max(worst[True]):.2f} px with 0.1 px noise"
    assert np.median(worst[True]) < 0.5 * np.median(worst[False]), "refinement should help"


def test_pose_from_homography_and_orientation_sign():
    for rotvec, expected in [((0.3, -0.2, 0.1), 1), ((np.pi + 0.3, 0.1, 0.0), -1)]:
        X_CO, X_OC = camera_view(rotvec)
        H = fit_homography(MODEL, project(X_OC, MODEL))
        dt, dR = pose_error(pose_from_homography(K, H), X_CO)
        assert dt < 1e-9 and dR < 1e-4
        assert planar_orientation(X_CO) == expected == int(np.sign(np.linalg.det(H)))


@pytest.mark.parametrize("model, image, match", [
    (MODEL[:3], np.zeros((3, 2)), "at least 4"),
    (np.array([[0, 0], [1, 0], [2, 0], [3, 0.0]]), np.array([[0, 0], [10, 1], [20, 2], [30, 3.0]]),
     "degenerate"),
    (np.array([[0, 0], [1, 0], [2, 0], [1, 1.0]]), np.array([[0, 0], [10, 0], [20, 0], [10, 10.0]]),
     "degenerate"),
    (MODEL, np.full((5, 2), np.nan), "finite"),
    (MODEL, np.zeros((4, 2)), "shape"),
    (np.column_stack([MODEL, np.ones(5)]), np.zeros((5, 2)), "off the plane"),
])
def test_bad_point_sets_raise_clear_errors(model, image, match):
    with pytest.raises(ValueError, match=match):
        fit_homography(model, image)


def test_batch_flags_degenerate_candidates():
    _, X_OC = camera_view()
    uv = project(X_OC, MODEL[:4])
    bad = uv.copy()
    bad[2] = 0.5 * (bad[0] + bad[1])  # three collinear image points
    _, degenerate = fit_homography_batch(MODEL[:4], np.stack([uv, bad]))
    assert degenerate.tolist() == [False, True]


def test_grasp_reference_on_rendered_synthetic_dots():
    # Image-based figures: dots rendered through the true homography, extracted, y_r computed.
    noise_free = bench.grasp_reference_errors_px(n_scenes=10, seed=2, weighting="background")
    assert noise_free.max() <= 0.5, f"noise-free y_r error {noise_free.max():.2f} px > 0.5 px"
    default = bench.grasp_reference_errors_px(n_scenes=10, seed=2)
    assert np.sqrt(np.mean(default ** 2)) <= 0.5, "default (darkness) weighting RMS y_r error > 0.5 px"
    noisy = bench.grasp_reference_errors_px(n_scenes=10, noise_sigma=2.0, blur_sigma_px=0.7, seed=3)
    assert noisy.max() <= 2.0, f"noisy y_r error {noisy.max():.2f} px > 2 px"
