"""A camera's track jumps from the pen's marker to the pen tip while drawing (slow regression).

Sweep seed 4265 at commit c95737b: toward dot 3 the marker's image crossed that dot's masked
image in camera 2; the track coasted and came back on the pen tip's blob, ~11 px away. The two
cameras' features were then no image of one point, the plane-constrained servo settled 5.8 mm
from the dot on a 1.7 px residual and the segment ran into the 40 s timeout (safety_stop). The
stereo check of :class:`vfdrake.control.ibvs.IbvsController` (``stereo_gate_px``) was added for
it: the IBVS drops the camera whose feature is far from its kinematic prediction, and servoes
on the other camera and the plane.

Whether the coasting track comes back on the tip was a timing knife-edge, and on later code it
no longer does: on the data file (that trial's scenario with board dot 0, the third drawn, 1 mm
along the board's x; tests/data/README.md) and with board dot 0 moved by -4 to +1 mm in 1 mm
steps, camera 2's track coasts for 6 samples from t = 23.4 s and comes back on the marker
(largest stereo residual of the drawing 1.0-1.3 px, nothing dropped). At the re-acquisition
the tip's image is 14.5 px behind the coasting prediction, outside the 15 px search window and
the Kalman gate (9.3 px at most), so moving the dot by millimetres does not bring the switch
back, and a test waiting for it would skip. So the test makes the switch happen: at camera
2's first coasting step (:data:`vfdrake.vision.kalman.TRACK_GATED` or ``TRACK_MISSED``) it moves
that track's prediction by the tip's image offset from the marker's, ``TIP_FROM_MARKER_CAM2_PX``,
as the old drift did; from then on the tracker follows the tip's blob in the rendered images by
itself. Measured on this scenario (commit 0d40e9a): the switch at t = 23.4 s in segment 2,
camera 2's feature then 0.4-1 px from the tip's predicted image and 11-13 px from the marker's,
stereo residual 7.2 px (7.3 px at c95737b), camera 2's feature dropped on 31 samples, camera 1's
never; done, dots within 0.64 mm, line deviation 0.79 mm. The same run with the check off
(``stereo_gate_px`` inf) reproduces the sweep's failure: safety_stop, "the servo settled at |e|
1.73 px", dot 3 missed by 5.9 mm, line deviation 6.2 mm.

The controller's calibration is the trial's (the truth with the sweep's sampled error for seed
4265). The check alone, without a simulation: tests/test_control_ibvs.py (stereo consistency
check), and tests/test_systems_ibvs.py for the system's ports.
"""
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data" / "sweep4265_dot3_shifted.yaml"
#: vfdrake.runs.sweep.sample_trial(4265, default scenario)'s calibration error.
CALIBRATION_ERROR = {"focal_rel": 0.004277433325587278, "translation_m": 0.0014539086425828481,
                     "rotation_deg": 0.09499125935866203, "seed": [4265, 1]}
#: The pen tip's image from the marker's in camera 2 where the track first coasts (t = 23.4 s),
#: px: the tip and marker model points through the forward kinematics and the calibration.
TIP_FROM_MARKER_CAM2_PX = np.array([7.2, 9.6])
RESEARCH = ("the test needs a scenario where camera 2's marker track coasts while the plane servo draws: "
            "move board dot 0 in tests/data/sweep4265_dot3_shifted.yaml by +-1 mm along the board's x "
            "(tests/data/README.md) until `PYTHONPATH=. python -m pytest -q "
            "tests/test_regression_track_switch.py` passes, and update the figures of its docstring")


@pytest.mark.slow
def test_a_track_switched_to_the_pen_tip_is_dropped_and_the_dot_is_reached(monkeypatch):
    from vfdrake.camera import project_points
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.runs.sweep import apply_calibration_error
    from vfdrake.runs.task import run_draw
    from vfdrake.scenario import load_scenario
    from vfdrake.station import build_station
    from vfdrake.systems import feature_tracker as feature_tracker_systems
    from vfdrake.systems import ibvs as ibvs_systems
    from vfdrake.tool_geometry import tip_in_tool_frame
    from vfdrake.vision.kalman import TRACK_GATED, TRACK_MISSED, TRACK_REASONS

    scenario = load_scenario(DATA)
    calibration, _ = apply_calibration_error(calibration_from_station(build_station(scenario, cameras=False)),
                                             CALIBRATION_ERROR)
    coasting = [TRACK_REASONS.index(TRACK_GATED), TRACK_REASONS.index(TRACK_MISSED)]
    switched = []                     # camera 2's moved prediction (u, v), px: at most one switch
    tracker_step = feature_tracker_systems.tracker_step

    def switching_step(x, cov, misses, status, *args):
        step = tracker_step(x, cov, misses, status, *args)
        row = step.x.shape[0] // 2    # camera 2's first feature (camera-major rows), the marker
        if switched or step.status[row] not in coasting:
            return step
        x_next = step.x.copy()
        x_next[row, :, 0] += TIP_FROM_MARKER_CAM2_PX
        switched.append(x_next[row, :, 0].copy())
        return step._replace(x=x_next)

    samples = []                      # (t, camera 2's feature from the tip's / the marker's prediction px, result)
    solve = ibvs_systems.IbvsControllerSystem._result

    def recording(self, context):
        result = solve(self, context)
        if result.status != "hold":
            y = self.GetInputPort("feature_positions").Eval(context).reshape(2, -1, 2)
            X_BG, _, _, predicted = self._geometry(context, predicted=True)
            controller = self._controllers["plane"]
            p_BTip = X_BG[:3, :3] @ tip_in_tool_frame() + X_BG[:3, 3]
            tip = project_points(controller.K2, controller.X_BC2, p_BTip[None, :])[0]
            samples.append((context.get_time(), float(np.linalg.norm(y[1, 0] - tip)),
                            float(np.linalg.norm(y[1, 0] - np.asarray(predicted[1]).reshape(-1, 2)[0])), result))
        return result

    monkeypatch.setattr(feature_tracker_systems, "tracker_step", switching_step)
    monkeypatch.setattr(ibvs_systems.IbvsControllerSystem, "_result", recording)
    metrics = run_draw(scenario, calibration, sim_seconds=60.0).metrics
    assert switched, f"camera 2's marker track never coasted: {RESEARCH}"
    rejected = [s for s in samples if s[3].rejected is not None and s[3].rejected.any()]
    on_tip = [s for s in samples if s[1] < 3.0 and s[2] > 8.0]
    assert len(on_tip) >= 10, (f"after the switch camera 2's track should follow the tip's blob: {len(on_tip)} "
                               f"samples within 3 px of the tip's predicted image (TIP_FROM_MARKER_CAM2_PX is "
                               f"{TIP_FROM_MARKER_CAM2_PX.tolist()} px; if the coast is elsewhere now, {RESEARCH})")
    assert len(rejected) >= 10, (f"the stereo check dropped a feature on {len(rejected)} samples only (31 measured); "
                                 f"the drawing: {metrics['draw_phase']}, {metrics['draw_log'][-1]}")
    assert all(s[3].rejected[1, 0] and not s[3].rejected[0, 0] for s in rejected), \
        "camera 2's feature, never camera 1's"
    residual = min(float(np.nanmax(s[3].stereo_residual)) for s in rejected)
    assert residual > 5.0, f"dropped pairs' stereo residual {residual:.1f} px (7.2 px measured)"
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    assert metrics["dot_error_max_mm"] < 1.5 and metrics["line_deviation_max_mm"] < 2.0, metrics
