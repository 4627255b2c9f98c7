"""Tests of the grasp end-point specification y_r (thesis eqs. 2.32-2.33)."""
import cv2
import numpy as np
import pytest

from vfdrake.camera import make_K, project_points
from vfdrake.geometry import invert_pose, make_pose, pose_error, rotation_from_rotvec
from vfdrake.vision import bench
from vfdrake.vision.grasp_spec import (apply_homography, fit_homography, fit_homography_batch,
                                       fit_object_pose_stereo, grasp_reference_from_pose,
                                       grasp_reference_planar, grasp_reference_stereo, homography_rms_px,
                                       planar_orientation, planar_pose_candidates, pose_from_homography,
                                       select_pose_by_normal)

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


# --- pen-like strip seen from 2 m by a toed-in stereo pair (the thesis layout, issue 4) ---------
# The pen's four top-face dots span 12.5 x 1.8 cm; the gripper's dots in the aligned grasp pose lie
# 12-14 cm above that plane, so the strip's poorly observed tilt is amplified by a long lever arm.
PEN_XY = np.array([[-0.065, 0.009], [-0.035, -0.009], [0.005, 0.009], [0.06, -0.009]])
PEN_O = np.column_stack([PEN_XY, np.zeros(4)])
GRIPPER_O = np.array([[-0.116, -0.028, 0.121], [-0.116, 0.028, 0.121], [-0.078, 0.028, 0.143],
                      [-0.078, -0.028, 0.143]])
K_STEREO = make_K(816.0, 854.0, 159.5, 119.5)
X_WC_PAIR = [bench.look_at_pose([1.98, y, 2.425], [1.08, 0.0, 0.866], up_W=(-0.866, 0.0, 0.5))
             for y in (-0.35, 0.35)]
UP_W = np.array([0.0, 0.0, 1.0])


def pen_scene(rng):
    """Pen lying flat on a table (z_O = up), random yaw and position; image points and truth."""
    X_WO = make_pose(rotation_from_rotvec([0.0, 0.0, np.radians(rng.uniform(140, 200))]),
                     [1.0 + rng.uniform(-0.04, 0.04), 0.15 + rng.uniform(-0.03, 0.03), 0.724])
    uv = [project_points(K_STEREO, X, PEN_O @ X_WO[:3, :3].T + X_WO[:3, 3]) for X in X_WC_PAIR]
    truth = np.stack([project_points(K_STEREO, X, GRIPPER_O @ X_WO[:3, :3].T + X_WO[:3, 3]) for X in X_WC_PAIR])
    return X_WO, uv, truth


def normal_angle_deg(X_CO, X_CO_true):
    return float(np.degrees(np.arccos(np.clip(X_CO[:3, 2] @ X_CO_true[:3, 2], -1.0, 1.0))))


def test_ippe_gives_the_true_pose_and_its_mirror_tilt():
    X_WO, uv, _ = pen_scene(np.random.default_rng(0))
    X_CO = invert_pose(X_WC_PAIR[0]) @ X_WO
    candidates = planar_pose_candidates(K_STEREO, PEN_XY, uv[0])
    assert len(candidates) == 2
    dt, dR = pose_error(candidates[0].X_CO, X_CO)
    assert dt < 1e-9 and dR < 1e-6 and candidates[0].rms_px < 1e-9, "noise-free: the best candidate is exact"
    assert normal_angle_deg(candidates[1].X_CO, X_CO) > 20.0, "the second solution is the mirror tilt"
    assert candidates[1].rms_px < 1.0, "... and fits the image almost as well (the ambiguity)"
    prior_C = X_WC_PAIR[0][:3, :3].T @ UP_W
    assert select_pose_by_normal(candidates, prior_C) == 0
    assert select_pose_by_normal(candidates[::-1], prior_C) == 1
    with pytest.raises(ValueError, match="normal_prior_C"):
        select_pose_by_normal(candidates, [0.0, 0.0, 0.0])


def test_normal_prior_removes_mirror_flips_and_the_constraint_removes_the_tilt_error():
    rng = np.random.default_rng(1)
    worst = {"best_fit_normal_deg": 0.0, "prior_normal_deg": 0.0, "no_prior_px": 0.0, "prior_px": 0.0,
             "constrained_px": 0.0}
    for _ in range(30):
        X_WO, uv, truth = pen_scene(rng)
        for c in range(2):
            X_CO = invert_pose(X_WC_PAIR[c]) @ X_WO
            prior_C = X_WC_PAIR[c][:3, :3].T @ UP_W
            noisy = uv[c] + rng.normal(0.0, 0.1, uv[c].shape)
            candidates = planar_pose_candidates(K_STEREO, PEN_XY, noisy)
            worst["best_fit_normal_deg"] = max(worst["best_fit_normal_deg"],
                                               normal_angle_deg(candidates[0].X_CO, X_CO))
            y, X_prior = grasp_reference_from_pose(K_STEREO, PEN_XY, noisy, GRIPPER_O, normal_prior_C=prior_C)
            worst["prior_normal_deg"] = max(worst["prior_normal_deg"], normal_angle_deg(X_prior, X_CO))
            worst["prior_px"] = max(worst["prior_px"], np.linalg.norm(y - truth[c], axis=1).max())
            y, _ = grasp_reference_from_pose(K_STEREO, PEN_XY, noisy, GRIPPER_O)
            worst["no_prior_px"] = max(worst["no_prior_px"], np.linalg.norm(y - truth[c], axis=1).max())
            y, X_con = grasp_reference_from_pose(K_STEREO, PEN_XY, noisy, GRIPPER_O, normal_prior_C=prior_C,
                                                 constrain_normal=True)
            assert np.allclose(X_con[:3, 2], prior_C / np.linalg.norm(prior_C)), "normal not held"
            worst["constrained_px"] = max(worst["constrained_px"], np.linalg.norm(y - truth[c], axis=1).max())
    assert worst["best_fit_normal_deg"] > 20.0, f"expected some mirror flips with 0.1 px noise: {worst}"
    assert worst["no_prior_px"] > 10.0, f"expected the homography pose to flip: {worst}"
    assert worst["prior_normal_deg"] < 20.0, f"the prior should always pick the true branch: {worst}"
    assert worst["constrained_px"] < 0.5, f"normal-constrained y_r error too large: {worst}"
    assert worst["constrained_px"] < 0.25 * worst["prior_px"], worst
    with pytest.raises(ValueError, match="normal_prior_C"):
        grasp_reference_from_pose(K_STEREO, PEN_XY, uv[0], GRIPPER_O, constrain_normal=True)


def test_stereo_pose_is_exact_and_the_normal_constraint_helps_with_noise():
    rng = np.random.default_rng(2)
    X_WO, uv, truth = pen_scene(rng)
    for prior in (None, UP_W):
        y_r, X_est = grasp_reference_stereo([K_STEREO] * 2, X_WC_PAIR, PEN_O, uv, GRIPPER_O, normal_prior_W=prior)
        assert y_r.shape == (2, 4, 2) and np.allclose(y_r, truth, atol=1e-6)
        dt, dR = pose_error(X_est, X_WO)
        assert dt < 1e-9 and dR < 1e-6
    free, constrained = [], []
    for _ in range(30):
        X_WO, uv, truth = pen_scene(rng)
        noisy = [u + rng.normal(0.0, 0.1, u.shape) for u in uv]
        y_r, _ = grasp_reference_stereo([K_STEREO] * 2, X_WC_PAIR, PEN_O, noisy, GRIPPER_O)
        free.append(np.linalg.norm(y_r - truth, axis=2).max())
        y_r, X_est = grasp_reference_stereo([K_STEREO] * 2, X_WC_PAIR, PEN_O, noisy, GRIPPER_O, normal_prior_W=UP_W)
        assert np.allclose(X_est[:3, 2], UP_W)
        constrained.append(np.linalg.norm(y_r - truth, axis=2).max())
    assert max(constrained) < 0.5, f"stereo normal-constrained y_r error up to {max(constrained):.2f} px"
    assert np.median(constrained) < 0.5 * np.median(free), (np.median(constrained), np.median(free))
    # A point missing in one image: the other three still triangulate.
    missing = [uv[0].copy(), uv[1]]
    missing[0][2] = np.nan
    y_r, _ = grasp_reference_stereo([K_STEREO] * 2, X_WC_PAIR, PEN_O, missing, GRIPPER_O, normal_prior_W=UP_W)
    assert np.allclose(y_r, truth, atol=1e-6)


def test_stereo_bad_input_raises_clear_errors():
    _, uv, _ = pen_scene(np.random.default_rng(3))
    with pytest.raises(ValueError, match="C >= 2"):
        fit_object_pose_stereo([K_STEREO], X_WC_PAIR[:1], PEN_O, uv[:1])
    with pytest.raises(ValueError, match="shape"):
        fit_object_pose_stereo([K_STEREO] * 2, X_WC_PAIR, PEN_O, [uv[0][:3], uv[1][:3]])
    two_missing = [uv[0].copy(), uv[1]]
    two_missing[0][:2] = np.nan
    with pytest.raises(ValueError, match="triangulated"):
        fit_object_pose_stereo([K_STEREO] * 2, X_WC_PAIR, PEN_O, two_missing)
    line = np.array([[0.0, 0, 0], [0.02, 0, 0], [0.05, 0, 0], [0.09, 0, 0]])
    X_WO = make_pose(np.eye(3), [1.0, 0.15, 0.724])
    uv_line = [project_points(K_STEREO, X, line + X_WO[:3, 3]) for X in X_WC_PAIR]
    with pytest.raises(ValueError, match="collinear"):
        fit_object_pose_stereo([K_STEREO] * 2, X_WC_PAIR, line, uv_line)


#: A full OpenCV lens [k1, k2, p1, p2, k3] (issue 17 item 3), its tangential terms large enough to matter.
DIST5 = (-0.25, 0.1, 2e-3, -1.5e-3, 0.05)
#: cv2.undistortPoints run to convergence (its default stops after 5 iterations, ~1e-4 px short here).
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)


def test_the_pose_from_raw_pixels_undistorts_with_all_five_coefficients():
    """The grasp specification's one-camera poses (homography + refinement, and IPPE with a normal
    prior) from raw pixels of a 5-coefficient lens: the ideal pixels of the fitted pose are
    cv2.undistortPoints' undistorted points, and dropping p1, p2, k3 visibly breaks that."""
    K_cv = make_K(850.0, 845.0, 158.0, 121.0)           # no skew: a K OpenCV represents exactly
    X_CO = make_pose(rotation_from_rotvec((0.3, -0.2, 0.1)), (0.55, 0.4, 2.0))   # off axis, r ~ 0.35
    model = np.column_stack([MODEL, np.zeros(len(MODEL))])
    rvec, _ = cv2.Rodrigues(X_CO[:3, :3])
    raw, _ = cv2.projectPoints(model, rvec, X_CO[:3, 3], K_cv, np.array(DIST5))
    raw = raw.reshape(-1, 2)
    ideal = cv2.undistortPoints(raw.reshape(-1, 1, 2), K_cv, np.array(DIST5), P=K_cv,
                                criteria=UNDISTORT_CRITERIA).reshape(-1, 2)
    gripper = np.column_stack([GRIPPER_XY, np.full(4, -0.03)])
    _, X_pose = grasp_reference_from_pose(K_cv, MODEL, raw, gripper, dist=DIST5)
    candidates = planar_pose_candidates(K_cv, MODEL, raw, dist=DIST5)
    for name, X_est in (("homography + solvePnP", X_pose), ("IPPE", candidates[0].X_CO)):
        error = np.abs(project_points(K_cv, invert_pose(X_est), model) - ideal).max()
        assert error < 1e-6, f"{name}: the fitted pose's ideal pixels are {error:.2e} px from cv2.undistortPoints"
        assert np.linalg.norm(X_est[:3, 3] - X_CO[:3, 3]) < 1e-7, f"{name}: the pose is not exact"
    assert candidates[0].rms_px < 1e-6, candidates[0].rms_px
    truncated = planar_pose_candidates(K_cv, MODEL, raw, dist=DIST5[:2])[0].X_CO
    shift_mm = 1e3 * np.linalg.norm(truncated[:3, 3] - X_CO[:3, 3])
    assert shift_mm > 1.0, f"p1, p2, k3 should matter here (the pose moves {shift_mm:.3f} mm without them)"
