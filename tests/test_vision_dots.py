"""Tests of the windowed dot extractor (thesis section 2.3, feature extraction)."""

import cv2
import numpy as np
import pytest

from vfdrake.vision import bench
from vfdrake.vision.dots import (DEFAULT_WEIGHTING, DEFAULT_WINDOW, REASON_BAD_IMAGE,
                                 REASON_BAD_PREDICTION, REASON_NO_DARK_PIXEL, REASON_OK,
                                 REASON_TOUCHES_BORDER, REASON_WINDOW_OUTSIDE, REASON_WRONG_SIZE,
                                 REASON_ZERO_WEIGHT, DOT_REASONS, extract_dot, extract_dots,
                                 extract_dots_per_window)


def cv2_dot_image(rng, n_dots=4, shape=(240, 320)):
    """Centroid source drawing anti-aliased disks with cv2.circle (1/16 px fixed point)."""
    image = np.full(shape, 200, np.uint8)
    centres = []
    while len(centres) < n_dots:
        c = rng.uniform([15, 15], [shape[1] - 15, shape[0] - 15])
        if all(np.linalg.norm(c - o) > 25 for o in centres):
            centres.append(c)
    centres = np.round(np.array(centres) * 16) / 16
    for c in centres:
        radius = rng.uniform(3.0, 6.0)
        cv2.circle(image, (int(c[0] * 16), int(c[1] * 16)), int(round(radius * 16)), 20, -1,
                   lineType=cv2.LINE_AA, shift=4)
    return image, centres


def rms(errors):
    return float(np.sqrt(np.mean(np.sum(np.asarray(errors) ** 2, axis=1))))


def test_default_weighting_is_darkness():
    assert DEFAULT_WEIGHTING == "darkness"


@pytest.mark.parametrize("source", [bench.synthetic_dot_image, cv2_dot_image], ids=["supersampled", "cv2_aa"])
def test_centroid_accuracy_noise_free_and_noisy(source):
    errors, invalid = bench.centroid_errors_px(source, n_images=40, noise_sigma=0.0, seed=1)
    assert invalid == 0, f"{invalid} dots not extracted on clean images"
    assert rms(errors) <= 0.2, f"noise-free centroid RMS {rms(errors):.3f} px > 0.2 px"
    errors, invalid = bench.centroid_errors_px(source, n_images=40, noise_sigma=2.0, seed=2)
    assert invalid == 0
    assert rms(errors) <= 0.3, f"centroid RMS with sigma=2 noise {rms(errors):.3f} px > 0.3 px"


def test_thesis_intensity_weighting_is_biased_compared_with_darkness():
    # Anti-aliased dots on a brightness gradient: intensity weights favour the light rim.
    def source(rng):
        return bench.synthetic_dot_image(rng, gradient_max=0.5)

    results = {}
    for weighting in ("intensity", "darkness", "background"):
        errors, invalid = bench.centroid_errors_px(source, n_images=40, seed=3, weighting=weighting)
        assert invalid == 0
        results[weighting] = rms(errors)
    assert results["intensity"] >= 2.0 * results["darkness"], (
        f"expected the thesis weighting to be >= 2x worse: {results}")
    assert results["background"] < results["darkness"], f"background weighting not better: {results}"


def test_intensity_weighting_pulls_towards_the_lighter_side():
    # Strong horizontal gradient: the right side of the dot's rim is lighter.
    image = bench.render_dots([[160.3, 120.0]], 5.0, gradient=(2.0, 0.0), background=150.0)
    thesis = extract_dot(image, (160, 120), weighting="intensity")
    ours = extract_dot(image, (160, 120), weighting="darkness")
    assert thesis.valid and ours.valid
    assert thesis.uv[0] - 160.3 > 0.2, f"intensity weighting bias {thesis.uv[0] - 160.3:.3f} px not towards +u"
    assert abs(ours.uv[0] - 160.3) < abs(thesis.uv[0] - 160.3) / 3


def test_nearest_dark_pixel_selects_the_nearer_dot():
    image = bench.render_dots([[100.0, 100.0], [109.0, 100.0]], 3.0)
    result = extract_dot(image, (103.0, 100.0))
    assert result.valid and np.allclose(result.uv, [100.0, 100.0], atol=0.2), result
    result = extract_dot(image, (106.0, 100.0))
    assert np.allclose(result.uv, [109.0, 100.0], atol=0.2), result


def test_region_touching_window_border_is_reported_but_valid():
    image = bench.render_dots([[100.0, 100.0]], 9.0)
    result = extract_dot(image, (100.0, 100.0), window=15)
    assert result.valid and result.reason == REASON_TOUCHES_BORDER
    assert result.n_pixels <= 15 * 15
    small = extract_dot(bench.render_dots([[100.0, 100.0]], 4.0), (101.0, 99.0))
    assert small.reason == REASON_OK and 40 < small.n_pixels < 60


def test_border_retry_window_gives_the_whole_blob():
    image = bench.render_dots([[100.0, 112.0]], 4.0)
    # Predicted 6 px above the dot: the 15x15 window (rows 99..113) cuts off its lower part.
    cut = extract_dot(image, (100.0, 106.0))
    assert cut.reason == REASON_TOUCHES_BORDER and cut.uv[1] < 111.5, cut
    whole = extract_dot(image, (100.0, 106.0), border_retry_window=31)
    assert whole.reason == REASON_OK and np.allclose(whole.uv, [100.0, 112.0], atol=0.2), whole
    near_edge = bench.render_dots([[10.0, 100.0]], 9.0)
    kept = extract_dot(near_edge, (10.0, 100.0), border_retry_window=31)
    assert kept.reason == REASON_TOUCHES_BORDER, "retry leaving the image keeps the first result"
    with pytest.raises(ValueError, match="exceed"):
        extract_dot(image, (100, 100), border_retry_window=15)


@pytest.mark.parametrize("gray, prediction, reason", [
    (np.zeros((0, 0), np.uint8), (5, 5), REASON_BAD_IMAGE),
    (None, (5, 5), REASON_BAD_IMAGE),
    (np.zeros((240, 320, 4), np.uint8), (50, 50), REASON_BAD_IMAGE),
    (np.zeros((240, 320), np.int64), (50, 50), REASON_BAD_IMAGE),
    (np.zeros((240, 320), np.uint8), (np.nan, 50), REASON_BAD_PREDICTION),
    (np.zeros((240, 320), np.uint8), (np.inf, 50), REASON_BAD_PREDICTION),
    (np.zeros((240, 320), np.uint8), "not a point", REASON_BAD_PREDICTION),
    (np.zeros((240, 320), np.uint8), (3.0, 50), REASON_WINDOW_OUTSIDE),
    (np.zeros((240, 320), np.uint8), (316.6, 50), REASON_WINDOW_OUTSIDE),
    (np.zeros((240, 320), np.uint8), (1e9, -1e9), REASON_WINDOW_OUTSIDE),
    (np.full((240, 320), 255, np.uint8), (50, 50), REASON_NO_DARK_PIXEL),
])
def test_bad_input_gives_invalid_with_reason(gray, prediction, reason):
    result = extract_dot(gray, prediction)
    assert not result.valid
    assert result.reason == reason
    assert np.isnan(result.uv).all() and result.n_pixels == 0


def test_wrong_image_size_and_clipped_window():
    image = bench.render_dots([[5.0, 50.0]], 3.0)
    assert extract_dot(image, (5, 50), expected_shape=(480, 640)).reason == REASON_WRONG_SIZE
    assert extract_dot(image, (5, 50)).reason == REASON_WINDOW_OUTSIDE
    clipped = extract_dot(image, (5, 50), clip_window=True)
    assert clipped.valid and np.allclose(clipped.uv, [5.0, 50.0], atol=0.2), clipped
    assert extract_dot(image, (-20, 50), clip_window=True).reason == REASON_WINDOW_OUTSIDE


def test_configuration_errors_raise():
    image = np.zeros((240, 320), np.uint8)
    with pytest.raises(ValueError, match="odd"):
        extract_dot(image, (50, 50), window=14)
    with pytest.raises(ValueError, match="weighting"):
        extract_dot(image, (50, 50), weighting="mass")


def test_float_image_matches_uint8():
    image = bench.render_dots([[80.4, 60.7]], 4.0)
    a = extract_dot(image, (81, 60))
    b = extract_dot(image.astype(np.float32), (81, 60))
    assert np.allclose(a.uv, b.uv, atol=1e-9)


def test_extract_dots_mixed_rows():
    centres = np.array([[50.2, 60.1], [150.7, 90.3], [250.0, 200.0]])
    image = bench.render_dots(centres, 4.0)
    result = extract_dots(image, [[51, 59], [np.nan, 1], [2, 2], [250.5, 199.2]])
    assert result.valid.tolist() == [True, False, False, True]
    assert result.reasons[1] == REASON_BAD_PREDICTION and result.reasons[2] == REASON_WINDOW_OUTSIDE
    assert np.allclose(result.uv[[0, 3]], centres[[0, 2]], atol=0.2)
    bad = extract_dots(np.zeros((0, 0)), np.zeros((2, 2)))
    assert bad.reasons == [REASON_BAD_IMAGE] * 2 and not bad.valid.any()


def assert_same_results(batched, reference, context):
    """The batched extract_dots gives the per-window reference's results (centroids to rounding)."""
    assert batched.reasons == reference.reasons, f"{context}: reasons differ"
    assert np.array_equal(batched.valid, reference.valid), f"{context}: validity differs"
    assert np.array_equal(batched.n_pixels, reference.n_pixels), f"{context}: region sizes differ"
    assert np.array_equal(np.isnan(batched.uv), np.isnan(reference.uv)), f"{context}: NaN rows differ"
    worst = np.nanmax(np.abs(batched.uv - reference.uv), initial=0.0)
    assert worst <= 1e-9, f"{context}: centroids differ by {worst:.3g} px"


@pytest.mark.parametrize("weighting", ["darkness", "intensity", "background"])
def test_batched_extraction_equals_the_per_window_reference(weighting):
    # Rendered-like images (anti-aliased disks, gradients, noise, black and grey dots) with dots
    # anywhere, also cut by the image border; predictions near the dots (windows cutting them),
    # far from any dot (missing dots), outside the image, NaN and infinite.
    rng = np.random.default_rng(16)
    seen = set()
    for trial in range(40):
        shape = (240, 320) if trial % 2 == 0 else (60, 80)
        height, width = shape
        n_dots = int(rng.integers(0, 10))
        centres = rng.uniform([-5.0, -5.0], [width + 5.0, height + 5.0], (n_dots, 2))
        image = bench.render_dots(centres, rng.uniform(0.4, 10.0, n_dots), shape,
                                  background=rng.uniform(120.0, 230.0), dot_level=[0.0, 20.0, 60.0][trial % 3],
                                  gradient=tuple(rng.uniform(-0.5, 0.5, 2)))
        if trial % 5 == 0:
            image = np.clip(image + rng.normal(0.0, 8.0, shape), 0, 255).astype(np.uint8)
        if trial % 7 == 0:
            image = image.astype(np.float32)
        if trial % 11 == 0:
            image = image[:, ::-1]                                   # a non-contiguous view
        predictions = np.concatenate([centres + rng.uniform(-8.0, 8.0, centres.shape),
                                      rng.uniform(-10.0, width + 10.0, (4, 2))])
        predictions[rng.random(len(predictions)) < 0.1] = np.nan
        predictions[-1, 1] = np.inf
        for window, clip, retry in ((15, False, None), (15, False, 31), (15, True, 31), (5, True, None)):
            batched = extract_dots(image, predictions, window, 100.0, weighting, clip_window=clip,
                                   border_retry_window=retry)
            reference = extract_dots_per_window(image, predictions, window, 100.0, weighting, clip_window=clip,
                                                border_retry_window=retry)
            assert_same_results(batched, reference, f"trial {trial}, window {window}, clip {clip}, retry {retry}")
            seen.update(reference.reasons)
    expected = set(DOT_REASONS) - {REASON_BAD_IMAGE, REASON_WRONG_SIZE}
    if weighting != "intensity":
        expected.discard(REASON_ZERO_WEIGHT)          # only intensity weights vanish (on black dots)
    assert expected <= seen, f"cases not exercised: {expected - seen}"


def test_batched_windows_stay_apart_when_a_blob_crosses_two_windows():
    # A dark bar through two vertically adjacent windows (consecutive in the batch's stack) and two
    # blobs in one window joined only through the next window: each window sees its own regions.
    image = np.full((240, 320), 200, np.uint8)
    image[90:125, 100:103] = 10                           # bar through windows centred at v = 100, 115
    image[150:158, 150] = 10                              # two blobs in the window at (150, 150) ...
    image[150:158, 153] = 10
    image[158:160, 150:154] = 10                          # ... joined below it, inside the next window
    predictions = [[101, 100], [101, 115], [150, 150], [152, 165], [np.nan, 0], [101, 100]]
    for retry in (None, 31):
        batched = extract_dots(image, predictions, border_retry_window=retry)
        assert_same_results(batched, extract_dots_per_window(image, predictions, border_retry_window=retry),
                            f"retry {retry}")
    first = extract_dots(image, predictions)
    assert first.n_pixels[2] == 8 * 1, f"only the seed's blob in its window: {first.n_pixels[2]} px"


def test_extract_dots_validates_like_the_reference():
    image = bench.render_dots([[100.0, 100.0]], 4.0)
    assert extract_dots(np.zeros((1, 1), np.uint8), np.zeros((0, 2))).reasons == []
    with pytest.raises(ValueError, match="exceed"):
        extract_dots(image, np.zeros((0, 2)), border_retry_window=15)
    with pytest.raises(ValueError):
        extract_dots(image, [[1.0, 2.0, 3.0]])
    assert extract_dots(None, [[1, 2]], border_retry_window=15).reasons == [REASON_BAD_IMAGE]


def test_speed_four_dots_against_full_frame():
    # Loose bounds (shared 2-core machine; measured ~0.04 ms batched, ~0.08 ms per window and
    # ~0.3-0.5 ms full frame); the benchmark reports the real medians.
    windowed = bench.extract_4dots_median_ms(repeats=300)
    full = bench.fullframe_cc_median_ms(repeats=100)
    assert windowed < 0.5, f"4-dot windowed extraction median {windowed:.3f} ms"
    assert full > windowed, f"full frame {full:.3f} ms not slower than windows {windowed:.3f} ms"
    speed = bench.extraction_speed(repeats=300, border_retry_window=31)
    assert speed["extract_4dots_n_valid"] == speed["extract_4dots_n_dots"] == 4
    assert speed["extract_4dots_batched_vs_per_window_max_px"] < 1e-9
    assert speed["fullframe_cc_over_extract_4dots_ratio"] > 2.5, \
        f"batched 4-dot extraction only {speed['fullframe_cc_over_extract_4dots_ratio']:.1f}x the full-frame pass"
    assert speed["extract_4dots_per_window_over_batched_ratio"] > 1.2, \
        f"batched not faster than per window: {speed}"


WINDOW_CENTRE = np.array([160.0, 120.0])


def shifted(point, axis, offset):
    """``point`` (2,) moved by ``offset`` px along image axis ``axis`` (0: u, 1: v)."""
    moved = np.array(point, dtype=float)
    moved[axis] += offset
    return moved


def one_pixel_dot(centre):
    """A dark dot of radius 0.45 px centred on a pixel: exactly one dark pixel, centroid ``centre``."""
    image = bench.render_dots([centre], 0.45)
    assert np.count_nonzero(image < 100) == 1
    return image


def test_default_window_is_the_thesis_15_px():
    assert DEFAULT_WINDOW == 15, "thesis section 2.3: 15 x 15 search window"


@pytest.mark.parametrize("axis", [0, 1], ids=["along_u", "along_v"])
@pytest.mark.parametrize("sign", [1, -1], ids=["plus", "minus"])
@pytest.mark.parametrize("fraction", [0.0, 0.4, -0.4], ids=["on_pixel", "frac+0.4", "frac-0.4"])
def test_15x15_window_finds_a_dot_7_px_away_but_not_8_px(axis, sign, fraction):
    # The window is centred on the pixel nearest to the prediction and reaches 7 px (half of 15)
    # on each side: a dot centred 7 px from that pixel is found, one 8 px away is not.
    prediction = shifted(WINDOW_CENTRE, axis, fraction)
    inside = shifted(WINDOW_CENTRE, axis, 7 * sign)
    image = one_pixel_dot(inside)
    result = extract_dot(image, prediction)
    assert result.valid and result.reason == REASON_TOUCHES_BORDER, result
    assert np.abs(result.uv - inside).max() < 0.05, f"dot at {inside}: centroid {result.uv}"
    tracked = extract_dots(image, [prediction], border_retry_window=31)      # the tracker's settings
    assert tracked.valid[0] and tracked.reasons[0] == REASON_OK, tracked
    assert np.abs(tracked.uv[0] - inside).max() < 0.05, f"dot at {inside}: centroid {tracked.uv[0]}"
    outside = shifted(WINDOW_CENTRE, axis, 8 * sign)
    image = one_pixel_dot(outside)
    for retry in (None, 31):
        missed = extract_dot(image, prediction, border_retry_window=retry)
        assert not missed.valid and missed.reason == REASON_NO_DARK_PIXEL, \
            f"dot 8 px away (at {outside}), prediction {prediction}, retry {retry}: {missed}"
        assert extract_dots(image, [prediction], border_retry_window=retry).reasons == [REASON_NO_DARK_PIXEL]


@pytest.mark.parametrize("axis", [0, 1], ids=["along_u", "along_v"])
def test_window_is_centred_on_the_pixel_nearest_to_the_prediction(axis):
    # Prediction 0.6 px past a pixel centre: the window centre is the next pixel, so a dot 7.4 px
    # ahead of the prediction is inside and one 7.6 px behind it is outside.
    prediction = shifted(WINDOW_CENTRE, axis, 0.6)
    ahead = shifted(WINDOW_CENTRE, axis, 8.0)
    behind = shifted(WINDOW_CENTRE, axis, -7.0)
    found = extract_dot(one_pixel_dot(ahead), prediction)
    assert found.valid and np.abs(found.uv - ahead).max() < 0.05, found
    assert extract_dot(one_pixel_dot(behind), prediction).reason == REASON_NO_DARK_PIXEL


@pytest.mark.parametrize("axis", [0, 1], ids=["along_u", "along_v"])
def test_border_retry_gives_the_whole_dot_cut_by_the_window(axis):
    # Docstring of extract_dot: a region touching the window border is extracted again in a
    # border_retry_window window at the same prediction, so the centroid is the whole blob's.
    for offset in (7.0, 8.0):       # centre on the border ring, and 1 px beyond it (rim inside)
        centre = shifted(WINDOW_CENTRE, axis, offset)
        image = bench.render_dots([centre], 2.5)
        cut = extract_dot(image, WINDOW_CENTRE)
        assert cut.reason == REASON_TOUCHES_BORDER, cut
        assert centre[axis] - cut.uv[axis] > 0.5, f"the cut region's centroid must be biased inwards: {cut.uv}"
        whole = extract_dot(image, WINDOW_CENTRE, border_retry_window=31)
        assert whole.reason == REASON_OK and whole.n_pixels > cut.n_pixels, whole
        assert np.abs(whole.uv - centre).max() < 0.05, f"dot at {centre}: retried centroid {whole.uv}"
