"""vision/board_dots.py: where the grasp holds the pen, from the triangulated marker."""
import numpy as np

from vfdrake.geometry import make_pose
from vfdrake.vision.board_dots import HELD_PEN_GATE_M, held_pen_in_tool_frame

R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])      # the drawing orientation
X_BG = make_pose(R, [1.0, 0.1, 1.0])
TIP_G, MARKER_G = np.array([0.135, 0.0, 0.004]), np.array([0.07, 0.0, 0.0162])


def seen(shift_G):
    """[tip, marker] in B as triangulated, the pen shifted by ``shift_G`` in the grasp."""
    return np.vstack([X_BG[:3, :3] @ (p + shift_G) + X_BG[:3, 3] for p in (TIP_G, MARKER_G)])


def test_a_grasp_offset_larger_than_the_marker_error_shifts_tip_and_marker():
    shift = np.array([0.002, -0.001, 0.0025])
    tip, marker, applied = held_pen_in_tool_frame(X_BG, seen(shift), TIP_G, MARKER_G)
    np.testing.assert_allclose(applied, shift, atol=1e-12)
    np.testing.assert_allclose(tip, TIP_G + shift, atol=1e-12)
    np.testing.assert_allclose(marker - tip, MARKER_G - TIP_G, atol=1e-12), "a translation: the offset is kept"


def test_within_the_gate_and_unseen_the_nominal_grasp_is_kept():
    small = np.array([0.0, 0.0, 0.9 * HELD_PEN_GATE_M])
    tip, marker, applied = held_pen_in_tool_frame(X_BG, seen(small), TIP_G, MARKER_G)
    assert np.array_equal(tip, TIP_G) and np.array_equal(marker, MARKER_G) and not applied.any()
    tip, _, applied = held_pen_in_tool_frame(X_BG, np.full((2, 3), np.nan), TIP_G, MARKER_G)
    assert np.array_equal(tip, TIP_G) and not applied.any()
