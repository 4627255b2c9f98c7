"""Tests of vfdrake/systems/image_mask.py: StaticDotMask (the board's known dots painted out of the
image the pen tracker sees) and StaticFeatureMask (the same for a projected camera's points)."""
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.sensors import ImageGrey8U

from vfdrake.systems.image_mask import StaticDotMask, StaticFeatureMask


def _image(gray):
    image = ImageGrey8U(gray.shape[1], gray.shape[0])
    image.mutable_data[:, :, 0] = gray
    return image


def _scene():
    gray = np.full((60, 80), 210, np.uint8)
    yy, xx = np.mgrid[0:60, 0:80]
    gray[(xx - 20) ** 2 + (yy - 30) ** 2 <= 16] = 20        # a board dot, radius 4 px at (20, 30)
    gray[(xx - 60) ** 2 + (yy - 30) ** 2 <= 9] = 30         # the pen's marker (not masked)
    return gray


def test_a_known_dot_is_painted_with_its_background_and_the_rest_is_untouched():
    mask = StaticDotMask(80, 60, max_dots=4)
    context = mask.CreateDefaultContext()
    gray = _scene()
    mask.GetInputPort("image").FixValue(context, AbstractValue.Make(_image(gray)))
    mask.GetInputPort("dots").FixValue(context, StaticDotMask.dots_vector([[20, 30]], 4.5, max_dots=4))
    out = np.asarray(mask.GetOutputPort("masked_image").Eval(context).data)[:, :, 0]
    assert out[26:35, 16:25].min() == 210, "the dot is painted with the ring's background level"
    np.testing.assert_array_equal(out[:, 40:], gray[:, 40:], err_msg="pixels away from the dot are unchanged")
    # The same context with the dot moved: the cached plan follows the input.
    mask.GetInputPort("dots").FixValue(context, StaticDotMask.dots_vector([[60, 30]], 3.5, max_dots=4))
    out = np.asarray(mask.GetOutputPort("masked_image").Eval(context).data)[:, :, 0]
    assert out[27:34, 57:64].min() == 210 and out[30, 20] == 20, "the new dot is masked, the old one is back"


def test_no_known_dots_pass_the_image_through():
    mask = StaticDotMask(80, 60, max_dots=4)
    context = mask.CreateDefaultContext()
    gray = _scene()
    mask.GetInputPort("image").FixValue(context, AbstractValue.Make(_image(gray)))
    mask.GetInputPort("dots").FixValue(context, np.full(12, np.nan))
    out = np.asarray(mask.GetOutputPort("masked_image").Eval(context).data)[:, :, 0]
    np.testing.assert_array_equal(out, gray)


def test_a_point_inside_a_masked_dot_is_removed_and_the_others_pass():
    mask = StaticFeatureMask(3, max_dots=2)
    context = mask.CreateDefaultContext()
    points = np.array([[100.0, 50.0, 4.0], [102.0, 51.0, 4.0], [200.0, 80.0, 4.0]])
    mask.GetInputPort("features").FixValue(context, points.ravel())
    out = mask.GetOutputPort("masked_features").Eval(context).reshape(-1, 3)
    np.testing.assert_array_equal(out, points, err_msg="without dots to mask the points must pass unchanged")
    mask.GetInputPort("dots").FixValue(context, [100.5, 50.0, 4.5, np.nan, np.nan, np.nan])
    out = mask.GetOutputPort("masked_features").Eval(context).reshape(-1, 3)
    assert np.isnan(out[:2]).all(), "points inside the masked dot's disk must be removed"
    np.testing.assert_array_equal(out[2], points[2])
