"""The grasp diagram in closed loop (slow): ``Simulator(grasp.diagram).AdvanceTo(T)`` from the default
context grasps the pen (``vfdrake.runs.task.run_grasp``). The supervisor's state machine is tested in
tests/test_systems_grasp_supervisor.py, the IBVS block in tests/test_systems_ibvs.py."""
import dataclasses as dc

import pytest

from vfdrake.scenario import load_scenario


@pytest.mark.slow
def test_ideal_grasp_converges_and_lifts_the_pen():
    """Noise-free images and the true calibration (``vfdrake grasp --ideal``)."""
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.runs.task import run_grasp
    from vfdrake.station import build_station
    s = load_scenario()
    s = dc.replace(s, image=dc.replace(s.image, noise_sigma_gray=0.0, blur_sigma_px=0.0))
    metrics = run_grasp(s, calibration_from_station(build_station(s, cameras=False)), sim_seconds=30.0).metrics
    assert metrics["grasp_success"], (metrics["grasp_phase"], metrics["grasp_log"], metrics.get("pen_lift_m"),
                                      metrics.get("pen_slip_in_gripper_mm"))
    assert metrics["grasp_detection_problems"] == "" and not metrics["grasp_view_retry"], metrics
    assert metrics["grasp_image_error_px"] < 0.2, metrics["grasp_image_error_px"]
    for axis in "xyz":
        assert metrics[f"grasp_position_error_{axis}_mm"] < 0.6, (axis, metrics[f"grasp_position_error_{axis}_mm"])
    assert metrics["grasp_rotation_error_deg"] < 0.3


def test_the_grasp_with_projected_features_grasps_the_pen():
    """``vfdrake grasp --features projected`` on the default scenario (lenses, image noise as the
    measured centroid noise, capture jitter) with the true calibration: no rendering, the same
    detector, tracker, IBVS and supervisor; figures near the rendered run's (0.10 px, 0.14 / 0.01 /
    0.47 mm, 0.13 deg in the task)."""
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.runs.task import run_grasp
    from vfdrake.scenario import with_features
    from vfdrake.station import build_station
    s = with_features(load_scenario(), "projected")
    run = run_grasp(s, calibration_from_station(build_station(s, cameras=False)), sim_seconds=20.0)
    metrics = run.metrics
    assert metrics["rendering"] is False
    assert not any(run.built.station.diagram.get_output_port(i).get_name().startswith("truth_camera")
                   for i in range(run.built.station.diagram.num_output_ports())), "a projected station renders"
    assert metrics["grasp_success"], (metrics["grasp_phase"], metrics["grasp_log"])
    assert metrics["grasp_detection_problems"] == "", metrics["grasp_detection_problems"]
    assert metrics["grasp_image_error_px"] < 0.2, metrics["grasp_image_error_px"]
    for axis in "xyz":
        assert metrics[f"grasp_position_error_{axis}_mm"] < 0.8, (axis, metrics[f"grasp_position_error_{axis}_mm"])
    assert metrics["grasp_rotation_error_deg"] < 0.3, metrics["grasp_rotation_error_deg"]
