"""Tests of vfdrake/systems/image_mask.py: the board-dot mask of a projected camera's points."""
import numpy as np

from vfdrake.systems.image_mask import StaticFeatureMask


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
