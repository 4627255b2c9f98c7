"""One Drake LeafSystem per thesis block, each a thin wrapper over the core maths.

=============================  ==========================================================
thesis block                   system (module)
=============================  ==========================================================
cameras, F/T sensor (1.2)      CameraCapture, ProjectedFeatureCapture, ForceTorqueSensor
                               (:mod:`.station_sensors`)
windowed rendering (2.3)       RenderWindowRequests (:mod:`.render_windows`)
full-frame detection (2.3)     PenDetector, BoardDotDetector (:mod:`.detectors`)
grasp end point (2.32-2.33)    GraspReference (:mod:`.grasp_reference`)
dot extraction + Kalman (2.3)  FeatureTracker (:mod:`.feature_tracker`), StaticDotMask,
                               StaticFeatureMask (:mod:`.image_mask`)
IBVS (2.16-2.25)               IbvsControllerSystem (:mod:`.ibvs`)
screw -> joints (2.26-2.31)    ScrewToJointTrajectory (:mod:`.ibvs`)
force sensing (2.4)            ForcePipeline, BoardNormalInSensorFrame (:mod:`.force_sensing`)
force law (2.47-2.49)          ForceLaw (:mod:`.force_law`), swappable
impedance law (5.2, ref. [10]) ImpedanceForceLaw (:mod:`.impedance_force_law`), for the slot
plane RLS (2.50-2.51)          PlaneEstimator (:mod:`.plane_estimator`), swappable
drawing plan (3.3)             DrawingPlanner (:mod:`.drawing_planner`)
supervisors (3.2, 3.3)         GraspSupervisor, DrawSupervisor, TaskSequencer
evaluation only                TruthBodyPoses (:mod:`.truth`)
camera views (logging)         CameraViewLogger (:mod:`.camera_view_logger`)
=============================  ==========================================================
"""
from .camera_view_logger import CameraViewLogger
from .detectors import BoardDotDetector, PenDetector
from .draw_supervisor import DRAW_PHASES, DrawSupervisor
from .drawing_planner import DrawingPlanner
from .feature_tracker import FeatureTracker
from .force_law import FORCE_LAW_INPUTS, FORCE_LAW_OUTPUTS, ForceLaw, ForceLaw_
from .force_sensing import BoardNormalInSensorFrame, ForcePipeline, ForcePipeline_
from .grasp_reference import GraspReference
from .impedance_force_law import ImpedanceForceLaw, ImpedanceForceLaw_
from .grasp_supervisor import GRASP_PHASES, GraspSupervisor
from .ibvs import IbvsControllerSystem, ScrewToJointTrajectory
from .station_sensors import CameraCapture, ProjectedFeatureCapture
from .image_mask import StaticDotMask, StaticFeatureMask
from .plane_estimator import PlaneEstimator
from .render_windows import RenderWindowRequests
from .task_sequencer import TASK_PHASES, TaskSequencer
from .truth import TruthBodyPoses

__all__ = ["BoardDotDetector", "PenDetector", "DRAW_PHASES", "DrawSupervisor", "DrawingPlanner", "FeatureTracker",
           "FORCE_LAW_INPUTS", "FORCE_LAW_OUTPUTS", "ForceLaw", "ForceLaw_", "ImpedanceForceLaw", "ImpedanceForceLaw_", "BoardNormalInSensorFrame",
           "ForcePipeline", "ForcePipeline_", "GraspReference", "GRASP_PHASES", "GraspSupervisor",
           "IbvsControllerSystem", "ScrewToJointTrajectory", "StaticDotMask", "StaticFeatureMask",
           "PlaneEstimator", "RenderWindowRequests", "TASK_PHASES", "TaskSequencer", "TruthBodyPoses",
           "CameraCapture", "ProjectedFeatureCapture", "CameraViewLogger"]
