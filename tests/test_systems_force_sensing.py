"""systems/force_sensing.py: the F/T pipeline's measuring axis along the estimated board normal."""
import numpy as np
import pytest

from vfdrake.systems.force_sensing import BoardNormalInSensorFrame, ForcePipeline


class Rotated:
    """Kinematics test double: the tool frame turned about base y by ``angle`` (pen axis S x)."""

    def __init__(self, angle):
        c, s = np.cos(angle), np.sin(angle)
        self.R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    def fk_tool(self, q):
        X = np.eye(4)
        X[:3, :3] = self.R
        return X


def pipeline_force(wrench_S, axis_S=None, output="raw_contact_force"):
    pipeline = ForcePipeline(1 / 15, pen_axis_S=[1.0, 0.0, 0.0], cutoff_hz=0.0)
    context = pipeline.CreateDefaultContext()
    pipeline.GetInputPort("ft_wrench").FixValue(context, np.concatenate([wrench_S, np.zeros(3)]))
    if axis_S is not None:
        pipeline.GetInputPort("force_axis_S").FixValue(context, axis_S)
    return pipeline.GetOutputPort(output).Eval(context)[0]


def test_force_along_the_board_normal_leaves_out_the_friction():
    # Pen pointing straight down (S x = -z_B); the board tilted 3 deg about y; the board pushes
    # the pen with 2 N along its normal and 0.6 N of friction along the stroke.
    tilt = np.radians(3.0)
    kinematics = Rotated(np.pi / 2)                    # R_BS maps S x to -z_B
    p_hat = [-np.tan(tilt), 0.0, 0.8]
    n_B = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    stroke_B = np.array([np.cos(tilt), 0.0, -np.sin(tilt)])
    force_B = 2.0 * n_B + 0.6 * stroke_B                # the environment's force on the tool
    normal = BoardNormalInSensorFrame(kinematics)
    context = normal.CreateDefaultContext()
    normal.GetInputPort("plane_estimate").FixValue(context, p_hat)
    normal.GetInputPort("joint_position_measured").FixValue(context, np.zeros(6))
    axis_S = normal.GetOutputPort("force_axis_S").Eval(context)
    np.testing.assert_allclose(kinematics.R @ axis_S, -n_B, atol=1e-12, err_msg="the axis points into the board")
    # The sensor reports the environment's wrench on the tool in S; F = -(f_S . a_S) > 0 when pushed back.
    force_S = kinematics.R.T @ force_B
    along_normal = pipeline_force(force_S, axis_S)
    along_pen = pipeline_force(force_S)
    assert along_normal == pytest.approx(2.0, abs=1e-12), f"normal component {along_normal:.4f} N"
    leak = -0.6 * np.sin(tilt)                          # the stroke goes down the slope here
    assert along_pen == pytest.approx(2.0 * np.cos(tilt) + leak, abs=1e-12), \
        f"along the pen axis the friction leaks in: {along_pen:.4f} N"
    assert abs(along_pen - 2.0) > 0.03, "the case must show a leak worth removing"
    assert pipeline_force(force_S, [np.nan, 0.0, 0.0]) == along_pen, "a non-finite axis falls back to the pen axis"
    assert pipeline_force(force_S, axis_S, "contact_force") == pytest.approx(along_normal, abs=1e-12)
    assert pipeline_force(force_S, axis_S, "pen_axis_force") == pytest.approx(along_pen, abs=1e-12), \
        "the spring's force (for the plane estimate's F / k_z) stays along the pen axis"


class Turnable:
    """Kinematics test double whose tool turns about base y by q[0] rad."""

    def fk_tool(self, q):
        return Rotated(q[0]).fk_tool(q)


def test_the_weight_compensation_removes_the_turned_tools_weight_change_since_the_tare():
    from vfdrake.systems.force_sensing import ToolWeightCompensation
    m, g = 1.4, np.array([0.0, 0.0, -9.81])
    block = ToolWeightCompensation(Turnable(), 1 / 15, m, g)
    context = block.CreateDefaultContext()
    R0, R = Rotated(0.0).R, Rotated(np.radians(10.0)).R
    F_env_W = np.array([0.0, 0.0, 2.0])

    def reading(R_now):                     # what a sensor tared at R0 reads
        return np.concatenate([R_now.T @ (F_env_W + m * g) - R0.T @ (m * g), np.zeros(3)])
    block.GetInputPort("ft_wrench").FixValue(context, reading(R))
    block.GetInputPort("joint_position_measured").FixValue(context, [np.radians(10.0), 0, 0, 0, 0, 0])
    out = block.GetOutputPort("ft_wrench_compensated").Eval(context)
    assert np.allclose(out, reading(R)), "before any tare the wrench passes unchanged"
    # The tare at R0 (q = 0), then the tool turned by 10 deg.
    from pydrake.systems.analysis import Simulator
    simulator = Simulator(block, context)
    block.GetInputPort("joint_position_measured").FixValue(context, np.zeros(6))
    block.GetInputPort("tare_request").FixValue(context, [1.0])
    simulator.AdvanceTo(0.1)
    block.GetInputPort("tare_request").FixValue(context, [0.0])
    block.GetInputPort("joint_position_measured").FixValue(context, [np.radians(10.0), 0, 0, 0, 0, 0])
    simulator.AdvanceTo(0.2)
    out = block.GetOutputPort("ft_wrench_compensated").Eval(context)
    assert np.allclose(out[:3], R.T @ F_env_W, atol=1e-9), f"the environment's force alone: {out[:3]}"
    assert np.linalg.norm(reading(R)[:3] - R.T @ F_env_W) > 1.0, "uncompensated, the weight change is > 1 N"
    with pytest.raises(ValueError, match="tool_mass_kg"):
        ToolWeightCompensation(Turnable(), 1 / 15, -1.0)
