"""A camera's track jumps from the pen's marker to another blob while drawing (slow regression).

Sweep seed 4265 at commit c95737b: toward dot 3 the marker's image crossed that dot's masked
image in camera 2; the track coasted and came back on the pen tip's blob, ~11 px away. The two
cameras' features were then no image of one point, the plane-constrained servo settled 5.8 mm
from the dot on a 1.7 px residual and the segment ran into the 40 s timeout (safety_stop). On
later code the same seed re-acquires the marker (a one-sample timing difference), so the data
file is that trial's scenario with the third drawn dot (board dot 0) moved 1 mm along the board's
x: there, on commit 6b80c47 without the stereo check, camera 2's track switches to the tip at
t = 19.2 s and the drawing ends in safety_stop with dot 3 missed by 6.0 mm (line deviation
6.5 mm). With the check (:class:`vfdrake.control.ibvs.IbvsController`, ``stereo_gate_px``) the
IBVS drops camera 2's feature and the servo reaches the dot on camera 1 and the plane: done,
dot 3 within 0.8 mm. The controller's calibration is the trial's (the truth with the sweep's
sampled error for seed 4265). The jump is a knife-edge (one sample decides whether the tip's blob
is inside the coasting track's window): when the pipeline's timing moves and it no longer
happens here, the test still requires the drawing to succeed and skips the mechanism's check.
The exact mechanism without a simulation: tests/test_control_ibvs.py (stereo consistency check).
"""
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data" / "sweep4265_dot3_shifted.yaml"
#: vfdrake.runs.sweep.sample_trial(4265, default scenario)'s calibration error.
CALIBRATION_ERROR = {"focal_rel": 0.004277433325587278, "translation_m": 0.0014539086425828481,
                     "rotation_deg": 0.09499125935866203, "seed": [4265, 1]}


@pytest.mark.slow
def test_a_track_switched_to_the_pen_tip_is_dropped_and_the_dot_is_reached(monkeypatch):
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.runs.sweep import apply_calibration_error
    from vfdrake.runs.task import run_draw
    from vfdrake.scenario import load_scenario
    from vfdrake.station import build_station
    from vfdrake.systems import ibvs as ibvs_systems
    scenario = load_scenario(DATA)
    calibration, _ = apply_calibration_error(calibration_from_station(build_station(scenario, cameras=False)),
                                             CALIBRATION_ERROR)
    rejected = []
    solve = ibvs_systems.IbvsControllerSystem._result

    def recording(self, context):
        result = solve(self, context)
        if getattr(result, "rejected", None) is not None and result.rejected.any():
            rejected.append((context.get_time(), result.rejected.copy()))
        return result

    monkeypatch.setattr(ibvs_systems.IbvsControllerSystem, "_result", recording)
    metrics = run_draw(scenario, calibration, sim_seconds=60.0).metrics
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    assert metrics["dot_error_max_mm"] < 1.5 and metrics["line_deviation_max_mm"] < 2.0, metrics
    if not rejected:
        # Whether the track jumps depends on one sample (the tip 7 px from the coasting window's
        # centre when the marker comes back): a change anywhere in the vision pipeline can move
        # it. The drawing still had to succeed; the mechanism needs another data file then.
        pytest.skip("camera 2's track no longer jumps to the pen tip on this scenario (a timing knife-edge): "
                    "move board dot 0 by another +-1 mm to find a scenario where it does")
    assert all(r[1][1, 0] and not r[1][0, 0] for r in rejected), "camera 2's feature, never camera 1's"
