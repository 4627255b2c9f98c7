"""Shared pieces of the task diagrams: calibration input, cheat recorder, replay."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem


__all__ = ["calibration_from_station", "calibration_from_file", "TruthRecorder", "servo_loggers", "camera_images",
           "finish_run"]


def camera_images(station, context):
    """The station's current grayscale frames (uint8 (H, W) copies), camera 1 then 2."""
    sc = station.diagram.GetMyContextFromRoot(context)
    return [np.asarray(station.diagram.GetOutputPort(f"camera{i + 1}_image").Eval(sc).data)[:, :, 0].copy()
            for i in range(len(station.captures))]


def finish_run(metrics, context, wall_seconds, visualizer, supervisor_log, key):
    """Close a task run: publish the replay and add time, real-time factor and the phase log."""
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    metrics["sim_seconds"] = float(context.get_time())
    metrics["wall_seconds_sim"] = wall_seconds
    metrics["realtime_factor"] = float(context.get_time()) / wall_seconds
    metrics[key] = [f"{t:.2f} s {phase}: {message}" for t, phase, message in supervisor_log]
    return metrics


def servo_loggers(builder, station, tracker, supervisor, trajectory, period):
    """Controller-rate loggers shared by the task diagrams: features, validity, references,
    phase, commanded screw and measured joints (a dict of VectorLogSink)."""
    from pydrake.systems.primitives import LogVectorOutput
    return {
        "features": LogVectorOutput(tracker.GetOutputPort("feature_positions"), builder, period),
        "valid": LogVectorOutput(tracker.GetOutputPort("feature_valid"), builder, period),
        "reference": LogVectorOutput(supervisor.GetOutputPort("feature_reference"), builder, period),
        "phase": LogVectorOutput(supervisor.GetOutputPort("phase"), builder, period),
        "screw": LogVectorOutput(trajectory.GetOutputPort("commanded_screw"), builder, period),
        "q": LogVectorOutput(station.diagram.GetOutputPort("joint_position_measured"), builder, period),
    }


def calibration_from_station(station):
    """The TRUE camera parameters of the station (ground truth; only for ``--ideal`` runs)."""
    return {"K1": station.camera_K[0], "K2": station.camera_K[1],
            "X_BC1": station.camera_poses[0], "X_BC2": station.camera_poses[1], "source": "ground truth (ideal)"}


def calibration_from_file(path):
    """K1, K2, X_BC1, X_BC2 from a ``calibration.yaml`` written by ``vfdrake calibrate``."""
    from ..calibration.io import read_calibration_yaml
    from ..calibration.observations import CalibrationError
    data = read_calibration_yaml(path)
    estimate = data["estimate"]
    if data["setup"] != "eye-to-hand" or estimate.X_RC1 is None or estimate.num_cameras < 2:
        raise CalibrationError(f"{path}: the servo needs an eye-to-hand stereo calibration with X_BC "
                               f"(got setup '{data['setup']}' with {estimate.num_cameras} camera(s))")
    X_BC1 = np.asarray(estimate.X_RC1, float)
    return {"K1": np.asarray(estimate.K[0], float), "K2": np.asarray(estimate.K[1], float), "X_BC1": X_BC1,
            "X_BC2": X_BC1 @ np.asarray(estimate.X_C1C[1], float), "source": str(path)}


class TruthRecorder(LeafSystem):
    """Ground-truth ("cheat") recorder for evaluation: body poses at the controller rate.

    Reads the station's ``truth_body_poses`` and keeps, per sample, the poses of the named
    bodies (4x4) in ``self.samples`` (list of (t, {name: X_WB})). Never connected to a
    controller input.
    """

    def __init__(self, plant, bodies, period, model_value):
        super().__init__()
        self._indices = {name: int(body.index()) for name, body in bodies.items()}
        self.DeclareAbstractInputPort("truth_body_poses", model_value)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._record)
        self.samples = []

    def _record(self, context):
        poses = self.get_input_port(0).Eval(context)
        self.samples.append((context.get_time(),
                             {name: poses[i].GetAsMatrix4() for name, i in self._indices.items()}))

    def at(self, t):
        """The sample nearest time t."""
        times = np.array([s[0] for s in self.samples])
        return self.samples[int(np.argmin(np.abs(times - t)))][1]
