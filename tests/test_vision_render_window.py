"""Windowed rendering's geometry: the tracker's window, the union, and the render region."""
import numpy as np
import pytest

from vfdrake.camera import make_K
from vfdrake.vision.lens import lens_remap, render_margin_px
from vfdrake.vision.render_window import (EDGE_PAD_PX, blur_support_px, merge_windows, render_region,
                                          tracking_window)


def test_the_window_covers_every_search_window_plus_one_period_of_motion_and_three_sigma():
    uv = np.array([[100.0, 80.0], [140.0, 95.0], [np.nan, np.nan]])
    window = tracking_window(uv, (320, 240), half_px=16.0, speed_px_per_s=[30.0, 0.0, 0.0], period_s=1 / 15,
                             sigma_px=[0.0, 1.0, 0.0], slack_px=2.0)
    # Feature 1 reaches 16 + 2 + 2 = 20 px, feature 2 16 + 3 + 2 = 21 px; the NaN row is ignored.
    np.testing.assert_allclose(window, [80.0, 60.0, 161.0, 116.0])


def test_the_window_is_clipped_to_the_image_and_none_when_nothing_is_tracked_or_visible():
    np.testing.assert_allclose(tracking_window([[5.0, 230.0]], (320, 240), 16.0), [0.0, 212.0, 23.0, 239.0])
    assert tracking_window(np.full((2, 2), np.nan), (320, 240), 16.0) is None
    assert tracking_window([[-100.0, 50.0]], (320, 240), 16.0) is None
    with pytest.raises(ValueError, match="half_px"):
        tracking_window([[5.0, 5.0]], (320, 240), -1.0)


def test_the_union_is_the_bounding_box_of_the_requests():
    np.testing.assert_allclose(merge_windows([[10, 20, 30, 40], None, [25, 5, 50, 35]]), [10, 5, 50, 40])
    assert merge_windows([None, None]) is None


def test_without_a_lens_the_region_is_the_window_shifted_by_the_margin_padded_and_holding_the_principal_point():
    output_box, render_box = render_region([100.2, 50.0, 130.0, 70.5], (320, 240), (326, 246), (163.0, 123.0),
                                           margin_px=(3, 3), size_quantum_px=1)
    assert output_box == (100, 50, 131, 72)
    x0, y0, x1, y1 = render_box
    assert (x0, y0) == (100 + 3 - EDGE_PAD_PX, 50 + 3 - EDGE_PAD_PX)
    assert x1 == 164 and y1 == 124, "the region grows to hold the principal point (163.0, 123.0) strictly inside"
    assert x0 < 163.0 < x1 and y0 < 123.0 < y1


def test_the_render_box_size_is_rounded_up_to_the_quantum_inside_the_render():
    for window in ([100.2, 50.0, 130.0, 70.5], [101.0, 52.0, 131.0, 75.0], [290.0, 200.0, 319.0, 239.0]):
        _, (x0, y0, x1, y1) = render_region(window, (320, 240), (326, 246), (163.0, 123.0), margin_px=(3, 3))
        _, exact = render_region(window, (320, 240), (326, 246), (163.0, 123.0), margin_px=(3, 3), size_quantum_px=1)
        assert (x1 - x0) % 16 == 0 and (y1 - y0) % 16 == 0, (x0, y0, x1, y1)
        assert x0 <= exact[0] and y0 <= exact[1] and x1 >= exact[2] and y1 >= exact[3], "it holds the exact box"
        assert x1 <= 326 and y1 <= 246 and x0 >= 0 and y0 >= 0


def test_with_a_lens_and_blur_the_region_holds_every_sample_the_window_pixels_need():
    K = make_K(816.0, 854.0, 159.5, 119.5)
    dist = [-0.30, 0.0, 0.0003, -0.0002, 0.0]
    margin = render_margin_px(K, dist, (320, 240))
    remap = lens_remap(K, dist, (320, 240), margin)
    render_size = (320 + 2 * margin[0], 240 + 2 * margin[1])
    window = [2.0, 3.0, 60.0, 50.0]                      # a corner: the strongest distortion
    output_box, (x0, y0, x1, y1) = render_region(window, (320, 240), render_size, (160.0 + margin[0], 120.0 + margin[1]),
                                                 margin, remap, blur_sigma_px=1.0, pad_px=0)
    support = blur_support_px(1.0)
    assert support >= 4
    u0, v0, u1, v1 = output_box
    xs = remap.map_x[max(v0 - support, 0):v1 + support, max(u0 - support, 0):u1 + support]
    ys = remap.map_y[max(v0 - support, 0):v1 + support, max(u0 - support, 0):u1 + support]
    assert x0 <= np.floor(xs.min()) and np.floor(xs.max()) + 1 < x1, "bilinear samples inside the region in x"
    assert y0 <= np.floor(ys.min()) and np.floor(ys.max()) + 1 < y1, "bilinear samples inside the region in y"


def test_a_bad_window_is_refused_by_name():
    with pytest.raises(ValueError, match="u_min, v_min, u_max, v_max"):
        render_region([10.0, 10.0, 5.0, 20.0], (320, 240), (320, 240), (160.0, 120.0))
