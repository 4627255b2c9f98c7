"""Tests of full-frame detection and model-point matching (tracking initialisation)."""
import cv2
import numpy as np
import pytest

from vfdrake.camera import make_K, project_points
from vfdrake.geometry import invert_pose, make_pose, rotation_from_rotvec
from vfdrake.vision import bench
from vfdrake.vision.detection import (MATCH_AMBIGUOUS, MATCH_NO_BLOB_IN_GATE, MATCH_NO_PREDICTION,
                                      MATCH_OK, detect_blobs, match_to_predictions,
                                      order_planar_pattern)
from vfdrake.vision.grasp_spec import planar_orientation

CENTRES = np.array([[100.3, 100.7], [140.2, 101.1], [100.9, 141.4], [141.5, 139.8]])
K = make_K(850.0, 850.0, 159.5, 119.5)


def cluttered_image():
    image = bench.render_dots(CENTRES, 4.0)
    cv2.line(image, (200, 30), (300, 40), 30, 2)              # elongated
    cv2.rectangle(image, (220, 150), (280, 200), 30, -1)       # too large
    image[20, 20:22] = 10                                      # too small
    cv2.circle(image, (40, 200), 8, 30, 2)                     # ring: low ellipse fill
    return image


def project_pattern(model_xy, X_CO):
    return project_points(K, invert_pose(X_CO), np.column_stack([model_xy, np.zeros(len(model_xy))]))


def test_detect_blobs_keeps_dots_and_rejects_clutter():
    blobs = detect_blobs(cluttered_image())
    assert len(blobs.uv) == 4, f"expected the 4 dots only, got {blobs.uv.tolist()}, areas {blobs.area}"
    distance = np.linalg.norm(blobs.uv[:, None] - CENTRES[None], axis=-1).min(axis=0)
    assert distance.max() < 0.2, f"blob centroids off by {distance}"
    assert np.all(blobs.elongation < 1.2) and np.all(np.abs(blobs.ellipse_fill - 1) < 0.1)


@pytest.mark.parametrize("image", [None, np.zeros((0, 0), np.uint8), np.zeros((5, 5, 3), np.uint8),
                                   np.full((240, 320), 255, np.uint8)])
def test_detect_blobs_bad_or_empty_image_gives_no_blobs(image):
    assert len(detect_blobs(image).uv) == 0


def test_match_with_coarse_offset_and_shuffled_blobs():
    rng = np.random.default_rng(5)
    blobs = detect_blobs(cluttered_image()).uv
    blobs = blobs[rng.permutation(len(blobs))]
    predicted = CENTRES + np.array([14.0, 9.0]) + rng.normal(0, 0.7, CENTRES.shape)
    match = match_to_predictions(blobs, predicted)
    assert match.reasons == [MATCH_OK] * 4, match.reasons
    assert np.allclose(match.uv, CENTRES, atol=0.2), f"wrong assignment: {match.uv}"
    assert np.allclose(match.offset_px, [-14.0, -9.0], atol=1.0)


def test_hidden_dot_is_reported_missing_never_misassigned():
    rng = np.random.default_rng(6)
    # Dot 1 is hidden behind the arm; the prediction error (22 px along u) is larger than half
    # the dot spacing, so nearest-neighbour matching would give dot 1 the blob of dot 0.
    visible = np.delete(CENTRES, 1, axis=0)
    predicted = CENTRES + np.array([-22.0, 3.0]) + rng.normal(0, 0.5, CENTRES.shape)
    nearest_to_hidden = np.argmin(np.linalg.norm(visible - predicted[1], axis=1))
    assert np.linalg.norm(visible[nearest_to_hidden] - CENTRES[0]) < 1e-9, "scenario check"
    match = match_to_predictions(visible[::-1], predicted)
    assert match.reasons[1] == MATCH_NO_BLOB_IN_GATE, match.reasons
    assert match.blob_index[1] == -1 and np.isnan(match.uv[1]).all()
    for i in (0, 2, 3):
        assert match.reasons[i] == MATCH_OK and np.allclose(match.uv[i], CENTRES[i], atol=1e-9), match


def test_clutter_near_a_hidden_dot_outside_the_gate_is_not_taken():
    visible = np.vstack([np.delete(CENTRES, 2, axis=0), CENTRES[2] + [9.0, 0.0]])  # clutter 9 px off
    match = match_to_predictions(visible, CENTRES + [5.0, 5.0])
    assert match.reasons == [MATCH_OK, MATCH_OK, MATCH_NO_BLOB_IN_GATE, MATCH_OK], match.reasons


def test_ambiguous_and_nan_predictions():
    blobs = np.array([[100.0, 100.0], [103.0, 100.0], [200.0, 50.0]])
    match = match_to_predictions(blobs, [[101.5, 100.0], [np.nan, 0.0], [200.3, 50.0]], estimate_offset=False)
    assert match.reasons == [MATCH_AMBIGUOUS, MATCH_NO_PREDICTION, MATCH_OK], match.reasons
    assert match.blob_index.tolist() == [-1, -1, 2]
    empty = match_to_predictions(np.zeros((0, 2)), CENTRES)
    assert empty.reasons == [MATCH_NO_BLOB_IN_GATE] * 4


KITE = np.array([[0.0, 0.0], [0.06, 0.0], [0.05, 0.04], [0.0, 0.03]])


@pytest.mark.parametrize("rotvec", [[0.3, -0.2, 0.4], [-0.4, 0.3, 2.5], [np.pi + 0.2, 0.1, -1.0]])
def test_order_asymmetric_four_point_pattern(rotvec):
    rng = np.random.default_rng(7)
    X_CO = make_pose(rotation_from_rotvec(rotvec), [0.02, -0.01, 2.0])
    uv = project_pattern(KITE, X_CO) + rng.normal(0, 0.1, (4, 2))
    clutter = np.array([[30.0, 200.0], [290.0, 20.0]])
    blobs = np.vstack([uv, clutter])
    order = rng.permutation(len(blobs))
    result = order_planar_pattern(blobs[order], KITE, orientation=planar_orientation(X_CO))
    assert result.valid, result.reason
    assert np.allclose(blobs[order][result.blob_index], uv), f"wrong order {result.blob_index}"
    assert np.sign(np.linalg.det(result.homography)) == planar_orientation(X_CO)


def test_order_five_point_pattern_by_homography_residual():
    rng = np.random.default_rng(8)
    pattern = np.array([[0.0, 0.0], [0.05, 0.0], [0.05, 0.05], [0.0, 0.05], [0.025, 0.025]])
    X_CO = make_pose(rotation_from_rotvec([0.5, 0.3, 0.2]), [0.0, 0.0, 1.5])
    uv = project_pattern(pattern, X_CO)
    # A square with its centre is 4-fold symmetric: every rotation fits; a 5th off-centre point breaks it.
    symmetric = order_planar_pattern(uv[rng.permutation(5)], pattern, orientation=planar_orientation(X_CO))
    assert not symmetric.valid and "ambiguous" in symmetric.reason and len(symmetric.candidates) == 4
    pattern[4] = [0.012, 0.02]  # on no symmetry axis of the square
    uv = project_pattern(pattern, X_CO)
    order = rng.permutation(5)
    result = order_planar_pattern(uv[order], pattern)
    assert result.valid, result.reason
    assert np.allclose(uv[order][result.blob_index], uv) and result.rms_px < 1e-6


def test_square_pattern_is_ambiguous_not_guessed():
    square = np.array([[0.0, 0.0], [0.05, 0.0], [0.05, 0.05], [0.0, 0.05]])
    uv = project_pattern(square, make_pose(rotation_from_rotvec([0.2, 0.1, 0.3]), [0, 0, 2.0]))
    result = order_planar_pattern(uv, square, orientation=1)
    assert not result.valid and result.blob_index.tolist() == [-1] * 4
    assert len(result.candidates) == 4, "four rotations of a square with known orientation"
    assert len(order_planar_pattern(uv, square).candidates) == 8, "plus four mirror images"


def test_order_pattern_failures_have_reasons():
    assert "at least 4" in order_planar_pattern(np.zeros((5, 2)), KITE[:3]).reason
    assert "finite blobs" in order_planar_pattern(np.full((4, 2), np.nan), KITE).reason
    many = np.random.default_rng(9).uniform(0, 300, (30, 2))
    assert "max_candidates" in order_planar_pattern(many, KITE).reason
    collinear = np.column_stack([np.arange(4) * 10.0, np.zeros(4)])
    assert not order_planar_pattern(collinear, KITE).valid


def test_undistorted_blobs_are_at_the_ideal_pixels_of_dots_drawn_through_a_lens():
    from vfdrake.camera import distort_pixels
    from vfdrake.vision.detection import undistorted_blobs
    K = make_K(816.0, 854.0, 159.5, 119.5)
    dist = [-1.0, 0.1, 1e-3, -1e-3]
    ideal = np.array([[25.3, 20.7], [290.4, 30.2], [160.1, 120.8], [40.6, 210.3], [280.2, 215.9]])
    image = np.full((240, 320), 200, np.uint8)
    for u, v in distort_pixels(K, dist, ideal):
        cv2.circle(image, (int(round(u * 16)), int(round(v * 16))), 64, 20, -1, lineType=cv2.LINE_AA, shift=4)
    raw = detect_blobs(image)
    blobs = undistorted_blobs(raw, K, dist)
    found = np.array([blobs.uv[np.argmin(np.linalg.norm(blobs.uv - p, axis=1))] for p in ideal])
    assert np.linalg.norm(found - ideal, axis=1).max() < 0.15
    assert np.linalg.norm(raw.uv[np.argsort(raw.uv[:, 0])] - blobs.uv[np.argsort(blobs.uv[:, 0])], axis=1).max() > 5
    assert np.array_equal(blobs.area, raw.area), "areas stay the raw image's"
    assert undistorted_blobs(raw, K, None) is raw and undistorted_blobs(raw, K, np.zeros(5)) is raw


def test_undistorted_blob_centroids_are_opencvs_undistorted_points_for_all_five_coefficients():
    """Issue 17 item 3: the detections undistort with the whole [k1, k2, p1, p2, k3] vector."""
    from vfdrake.vision.detection import Blobs, undistorted_blobs
    K = make_K(816.0, 854.0, 159.5, 119.5)
    dist5 = np.array([-0.25, 0.1, 2e-3, -1.5e-3, 0.05])
    raw_uv = np.random.default_rng(8).uniform([5.0, 5.0], [315.0, 235.0], (40, 2))
    count = len(raw_uv)
    raw = Blobs(raw_uv, np.full(count, 30), np.zeros((count, 4), int), np.ones(count), np.ones(count))
    expected = cv2.undistortPoints(raw_uv.reshape(-1, 1, 2), K, dist5, P=K,
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15))
    error = np.abs(undistorted_blobs(raw, K, dist5).uv - expected.reshape(-1, 2)).max()
    assert error < 1e-6, f"undistorted centroids {error:.2e} px from cv2.undistortPoints"
    radial_only = np.abs(undistorted_blobs(raw, K, dist5[:2]).uv - expected.reshape(-1, 2)).max()
    assert radial_only > 0.1, f"p1, p2, k3 should matter here ({radial_only:.2f} px)"
