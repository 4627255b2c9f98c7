"""Run outputs (vfdrake/runio.py): metrics.json whatever happens -- an error, an interrupt, a
checkpoint during a long run."""
import json

import pytest

from vfdrake.errors import BadInputError, RunInterrupted, clear_pending_interrupt, note_interrupt, pending_interrupt
from vfdrake.runio import RunRecorder


def metrics_of(out):
    return json.loads((out / "metrics.json").read_text())


def test_an_interrupt_is_recorded_without_a_traceback(tmp_path):
    with pytest.raises(RunInterrupted):
        with RunRecorder(tmp_path, "draw") as rec:
            rec.metrics["sim_seconds"] = 3.5
            raise RunInterrupted("SIGTERM")
    metrics = metrics_of(tmp_path)
    assert metrics["interrupted"] is True and metrics["interrupted_by"] == "SIGTERM"
    assert metrics["sim_seconds"] == 3.5 and "error" not in metrics
    assert not (tmp_path / "error.log").exists()


def test_a_simulation_stopped_orderly_is_re_raised_after_the_outputs(tmp_path):
    """An interrupt noted by a simulation (simulate_until ended normally): the run writes its
    outputs, then the recorder raises it so that the command exits 130."""
    try:
        with pytest.raises(RunInterrupted) as stopped:
            with RunRecorder(tmp_path, "draw") as rec:
                note_interrupt(KeyboardInterrupt())
                rec.metrics["force_rms_error_N"] = 0.07        # evaluated after the stop
        assert stopped.value.exit_code == 130
        metrics = metrics_of(tmp_path)
        assert metrics["interrupted"] is True and metrics["force_rms_error_N"] == 0.07
    finally:
        clear_pending_interrupt()
    assert pending_interrupt() is None


def test_an_unexpected_error_writes_its_traceback_beside_the_metrics(tmp_path):
    with pytest.raises(ZeroDivisionError):
        with RunRecorder(tmp_path, "grasp"):
            1 / 0
    metrics = metrics_of(tmp_path)
    assert metrics["error"] == "ZeroDivisionError: division by zero" and metrics["error_log"] == "error.log"
    assert "Traceback" in (tmp_path / "error.log").read_text() and "traceback" not in metrics


def test_bad_input_is_one_line_and_no_log(tmp_path):
    with pytest.raises(BadInputError):
        with RunRecorder(tmp_path, "grasp"):
            raise BadInputError("scenario.yaml: pen.x: expected a number\nsecond line")
    metrics = metrics_of(tmp_path)
    assert metrics["error"] == "BadInputError: scenario.yaml: pen.x: expected a number; second line"
    assert not (tmp_path / "error.log").exists()


def test_a_checkpoint_leaves_the_metrics_so_far(tmp_path):
    rec = RunRecorder(tmp_path, "demo")
    rec.metrics["calibration_rms_px"] = 0.2
    rec.checkpoint("calibrate")
    metrics = metrics_of(tmp_path)
    assert metrics["in_progress"] == "calibrate" and metrics["calibration_rms_px"] == 0.2
    assert "in_progress" not in rec.metrics, "the final metrics do not say in progress"


def test_the_active_run_checkpoints_from_inside_a_simulation(tmp_path):
    from vfdrake.runio import checkpoint_active_run
    checkpoint_active_run("nothing runs: no file")
    assert not (tmp_path / "metrics.json").exists()
    with RunRecorder(tmp_path, "draw"):
        checkpoint_active_run("draw: phase approach at t = 3.9 s")
        assert metrics_of(tmp_path)["in_progress"] == "draw: phase approach at t = 3.9 s"
    assert "in_progress" not in metrics_of(tmp_path)


def test_every_run_ends_with_its_page_even_a_failed_one(tmp_path):
    """index.html is written after metrics.json on success and on error; wall_seconds is the whole run."""
    with RunRecorder(tmp_path / "ok", "scene") as rec:
        rec.metrics["wall_seconds"] = -1.0           # a run's own value is replaced by the whole run's
    metrics = metrics_of(tmp_path / "ok")
    assert metrics["page"] == "index.html" and (tmp_path / "ok" / "index.html").is_file()
    assert metrics["wall_seconds"] >= 0.0, metrics["wall_seconds"]
    with pytest.raises(ValueError):
        with RunRecorder(tmp_path / "failed", "draw"):
            raise ValueError("boom")
    page = (tmp_path / "failed" / "index.html").read_text()
    assert "failed: ValueError: boom" in page, page[:500]


def test_a_page_that_fails_never_loses_the_metrics(tmp_path, monkeypatch, capsys):
    import vfdrake.analysis.run_page as run_page

    def broken(out_dir, title=None):
        raise RuntimeError("no page today")

    monkeypatch.setattr(run_page, "write_run_page", broken)
    with RunRecorder(tmp_path, "grasp") as rec:
        rec.metrics["grasp_success"] = True
    metrics = metrics_of(tmp_path)
    assert metrics["grasp_success"] is True and "page_error" in metrics and "page" not in metrics
    assert "no page today" in capsys.readouterr().err
    assert not (tmp_path / "index.html").exists()
