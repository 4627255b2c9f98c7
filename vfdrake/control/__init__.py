"""Control core (thesis 2.3-2.4): image Jacobians, IBVS law, screw -> joint trajectory, force law,
plane RLS and the stereo error analysis. Plain numpy/scipy, no Drake import.

Velocity screws are ``[T (m/s); Omega (rad/s)]`` in the robot base frame, referenced at a point
``p_BR`` given per call (normally the tool origin; None = base origin, the thesis's form); see
:mod:`vfdrake.control.image_jacobian`.
"""
from .error_analysis import (
    PositionErrorRms, exact_position_error, first_order_position_error,
    monte_carlo_position_error, predicted_rms_position_error, project_simplified_rig,
    worst_case_position_error,
)
from .drawing_plan import DrawingPlan, first_target_outside_images, plan_drawing, reorient_waypoints, tip_targets
from .force_law import FORCE_MODES, ForceLawParameters, combined_force_vision_velocity, force_law_screw, force_rate
from .impedance import (
    ImpedanceParameters, impedance_reference, impedance_screw, impedance_steady_state_force, impedance_time_constant,
    impedance_update,
)
from .ibvs import IBVS_MODES, IbvsController, IbvsResult, saturate_screw
from .image_jacobian import (
    DOF_COLUMNS, PinvResult, StereoCameras, StereoJacobian, camera_jacobian, damped_pinv, depths_from_points,
    expand_screw, plane_constrained_jacobian, point_jacobian, point_jacobian_pixels,
    screw_transform, select_dof, stack_jacobian_rows, stack_stereo_features, stereo_jacobian,
)
from .plane_rls import (
    PlaneRls, contact_point_height, convergence_time, plane_normal, plane_offset_error_m,
    plane_slope_error_deg,
)
from .screw_trajectory import (
    JointTrajectoryStep, ScrewTrajectoryGenerator, ToolKinematics, integrate_screw,
    screw_step_transform,
)

__all__ = [
    # image_jacobian
    "DOF_COLUMNS", "PinvResult", "StereoCameras", "StereoJacobian", "camera_jacobian", "damped_pinv",
    "depths_from_points", "expand_screw", "plane_constrained_jacobian", "point_jacobian",
    "point_jacobian_pixels", "screw_transform", "select_dof", "stack_jacobian_rows", "stack_stereo_features",
    "stereo_jacobian",
    # ibvs
    "IBVS_MODES", "IbvsController", "IbvsResult", "saturate_screw",
    # screw_trajectory
    "JointTrajectoryStep", "ScrewTrajectoryGenerator", "ToolKinematics", "integrate_screw",
    "screw_step_transform",
    # force_law
    "FORCE_MODES", "ForceLawParameters", "combined_force_vision_velocity", "force_law_screw", "force_rate",
    # impedance
    "ImpedanceParameters", "impedance_reference", "impedance_screw", "impedance_steady_state_force",
    "impedance_time_constant", "impedance_update",
    # drawing_plan
    "DrawingPlan", "first_target_outside_images", "plan_drawing", "reorient_waypoints", "tip_targets",
    # plane_rls
    "PlaneRls", "contact_point_height", "convergence_time", "plane_normal",
    "plane_offset_error_m", "plane_slope_error_deg",
    # error_analysis
    "PositionErrorRms", "exact_position_error", "first_order_position_error",
    "monte_carlo_position_error", "predicted_rms_position_error", "project_simplified_rig",
    "worst_case_position_error",
]
