"""systems/drawing.py: the plane estimator's look-ahead timing and reset, and the force measuring axis."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from vfdrake.systems.drawing import BoardNormalInSensorFrame, ForcePipeline, PlaneEstimator

K_Z = 400.0
F = 2.0
TIP = np.array([0.6, 0.1, 0.8 - F / K_Z])     # nominal tip; the compressed spring puts the contact at Z = 0.8 m


class TipAt:
    """Kinematics test double: the tool frame is at q[:3], unrotated (the tip point is its origin)."""

    def fk_tool(self, q):
        X = np.eye(4)
        X[:3, 3] = q[:3]
        return X


def plane_after(seconds, delay, lookahead=(1.0, 0.0, 0.05)):
    builder = DiagramBuilder()
    estimator = builder.AddSystem(PlaneEstimator(1 / 15, TipAt(), np.zeros(3), K_Z, p_hat0=[0.0, 0.0, 0.8],
                                                 lookahead_after_contact_s=delay))
    inputs = {"joint_position_measured": np.concatenate([TIP, np.zeros(3)]), "contact_force": [F],
              "lookahead_velocity": 0.1 * np.asarray(lookahead), "estimator_enable": [2.0], "feature_valid": [1.0, 1.0]}
    for name, value in inputs.items():
        builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(),
                        estimator.GetInputPort(name))
    builder.ExportOutput(estimator.GetOutputPort("plane_estimate"), "plane")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(seconds)
    return diagram.GetOutputPort("plane").Eval(simulator.get_context())


def test_lookahead_rows_wait_for_the_delay_after_the_first_contact():
    before = plane_after(0.9, delay=1.0)
    assert before[0] == pytest.approx(0.0, abs=1e-12), \
        f"before the delay only the contact rows (one point on the prior plane) act: p1 = {before[0]:.4g}"
    after = plane_after(3.0, delay=1.0)
    assert after[0] > 0.02, \
        f"after the delay the look-ahead (slope 0.05 along X) must tilt p1, got {after[0]:.4g}"
    height = after[0] * TIP[0] + after[1] * TIP[1] + after[2]
    assert height == pytest.approx(0.8, abs=5e-4), \
        f"the plane must still pass through the contact point, Z = {height:.4f}"


def test_without_delay_the_lookahead_acts_from_the_first_contact():
    early = plane_after(0.9, delay=0.0)
    assert early[0] > 0.01, f"with no delay the look-ahead tilts p1 at once, got {early[0]:.4g}"


def test_reset_keeps_a_full_prior_covariance_and_caps_at_its_trace():
    from vfdrake.control.plane_rls import plane_prior_at
    estimator = PlaneEstimator(1 / 15, TipAt(), np.zeros(3), K_Z, p_hat0=[0.0, 0.0, 0.8])
    context = estimator.CreateDefaultContext()
    theta, P = plane_prior_at([1.1, -0.1, 0.8])
    assert abs(P[0, 2]) > 1e-3, "a prior stated at the board correlates slope and p4"
    estimator.reset(context, theta, P)
    state = context.get_discrete_state_vector().CopyToVector()
    np.testing.assert_allclose(state[3:12].reshape(3, 3), P, err_msg="reset must keep the off-diagonal terms")
    assert np.isnan(state[12]) and state[13] == pytest.approx(np.trace(P)), state[12:]
    estimator.reset(context, [0.0, 0.0, 0.8], (1e-3, 2e-3, 3e-4))
    state = context.get_discrete_state_vector().CopyToVector()
    np.testing.assert_allclose(state[3:12].reshape(3, 3), np.diag([1e-3, 2e-3, 3e-4]))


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
