"""Tests of vfdrake.vision.lens: lens distortion applied to a pinhole render with a remap table."""
import cv2
import numpy as np
import pytest

from vfdrake.camera import distort_pixels, make_K, undistort_pixels
from vfdrake.vision.detection import detect_blobs
from vfdrake.vision.lens import apply_lens, lens_remap, render_intrinsics, render_margin_px

K = make_K(816.0, 854.0, 159.5, 119.5)
SIZE = (320, 240)
DIST = (-0.25, 0.1, 5e-4, -5e-4)
#: Ideal (pinhole) dot centres across the image, corners included, px.
CENTRES = np.array([[160.3, 120.6], [20.2, 15.7], [300.6, 18.4], [14.9, 224.3], [305.1, 226.8], [80.4, 170.2]])


def dots_image(centres, size, background=200, dark=20, radius_px=4.0):
    """Anti-aliased dark disks on a light background (cv2, 1/16 px fixed point)."""
    image = np.full((size[1], size[0]), background, np.uint8)
    for u, v in np.atleast_2d(centres):
        cv2.circle(image, (int(round(u * 16)), int(round(v * 16))), int(round(radius_px * 16)), dark, -1,
                   lineType=cv2.LINE_AA, shift=4)
    return image


def nearest(found, expected):
    """For each expected position the nearest found one, (n, 2)."""
    return np.array([found[np.argmin(np.linalg.norm(found - e, axis=1))] for e in expected])


def spots_image(centres, size, background=200.0, depth=150.0, sigma_px=1.5):
    """Dark Gaussian spots (float32): their intensity centroids are their centres to ~1e-4 px."""
    v, u = np.indices((size[1], size[0]), dtype=float)
    image = np.full(u.shape, background)
    for cu, cv in np.atleast_2d(centres):
        image -= depth * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * sigma_px ** 2))
    return image.astype(np.float32)


def spot_centroids(image, guesses, background=200.0, half_px=7):
    """Darkness-weighted centroids in a (2 half + 1)^2 window around each guess, px."""
    found = []
    for gu, gv in guesses:
        u0, v0 = int(round(gu)) - half_px, int(round(gv)) - half_px
        window = background - image[max(v0, 0):v0 + 2 * half_px + 1, max(u0, 0):u0 + 2 * half_px + 1]
        v, u = np.indices(window.shape, dtype=float)
        found.append([(u * window).sum() / window.sum() + max(u0, 0), (v * window).sum() / window.sum() + max(v0, 0)])
    return np.array(found)


#: Spot centres at least 8 px inside the image (the centroid window must stay inside).
SPOTS = np.array([[160.3, 120.6], [10.2, 9.7], [309.6, 10.4], [9.9, 229.3], [309.1, 230.8], [80.4, 170.2]])


@pytest.mark.parametrize("margin", [(0, 0), (3, 2)])
def test_a_dot_moves_where_opencv_projects_it(margin):
    # The render: the ideal spots, with the margin (principal point shifted by it).
    render_size = (SIZE[0] + 2 * margin[0], SIZE[1] + 2 * margin[1])
    ideal = spots_image(SPOTS + margin, render_size)
    raw = apply_lens(ideal, lens_remap(K, DIST, SIZE, margin))
    assert raw.shape == (SIZE[1], SIZE[0])
    rays = np.column_stack([(SPOTS - K[:2, 2]) / np.diag(K)[:2], np.ones(len(SPOTS))])
    expected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, np.array(DIST + (0.0,)))
    expected = expected.reshape(-1, 2)
    found = spot_centroids(raw, expected)
    error = np.linalg.norm(found - expected, axis=1)
    moved = np.linalg.norm(expected - SPOTS, axis=1)
    assert moved.max() > 2.0, f"the corners' spots move by more than 2 px, got {moved.round(2)}"
    assert error.max() < 0.1, f"spot centroids {error.round(3)} px from cv2.projectPoints"
    # A rendered-like dot (anti-aliased disk, 8-bit) moves there too, within its own centroid accuracy.
    disks = apply_lens(dots_image(CENTRES + margin, render_size).astype(np.float32), lens_remap(K, DIST, SIZE, margin))
    found = nearest(detect_blobs(np.clip(np.rint(disks), 0, 255).astype(np.uint8), threshold=110).uv, CENTRES)
    assert np.linalg.norm(found - distort_pixels(K, DIST, CENTRES), axis=1).max() < 0.15


def test_the_remap_is_the_identity_without_distortion_and_replicates_the_border():
    image = dots_image(CENTRES, SIZE)
    remap = lens_remap(K, None, SIZE)
    assert remap.inside
    np.testing.assert_array_equal(apply_lens(image, remap), image)
    # Barrel distortion samples beyond the render's edge near the corners: replicated, never black.
    barrel = lens_remap(K, DIST, SIZE)
    assert not barrel.inside
    out = apply_lens(np.full((SIZE[1], SIZE[0]), 180, np.uint8), barrel)
    assert out.min() == 180 and out.max() == 180, "no black border"


def test_the_render_margin_is_the_smallest_that_keeps_every_sample_inside():
    margin = render_margin_px(K, DIST, SIZE)
    assert margin == (3, 2), margin
    assert lens_remap(K, DIST, SIZE, margin).inside
    assert not lens_remap(K, DIST, SIZE, (margin[0] - 1, margin[1])).inside
    assert render_margin_px(K, None, SIZE) == (0, 0)
    K_render = render_intrinsics(K, margin)
    assert K_render[0, 2] == K[0, 2] + 3 and K_render[1, 2] == K[1, 2] + 2 and K_render[0, 0] == K[0, 0]


def test_the_map_samples_the_render_at_the_undistorted_pixel():
    remap = lens_remap(K, DIST, SIZE, (3, 2))
    uv = np.array([[0.0, 0.0], [319.0, 239.0], [100.0, 50.0]])
    sampled = np.column_stack([remap.map_x[uv[:, 1].astype(int), uv[:, 0].astype(int)] - 3,
                               remap.map_y[uv[:, 1].astype(int), uv[:, 0].astype(int)] - 2])
    np.testing.assert_allclose(sampled, undistort_pixels(K, DIST, uv), atol=1e-4)
    np.testing.assert_allclose(distort_pixels(K, DIST, sampled), uv, atol=1e-3)
