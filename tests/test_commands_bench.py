"""Tests of ``vfdrake bench`` (vfdrake/commands/bench.py): options, and each bench wired to its run."""
import json

import pytest

from vfdrake.cli import main


def test_sub_bench_options_go_after_the_sub_bench_name(tmp_path, capsys):
    assert main(["bench", "--out", str(tmp_path), "calibration"]) == 2
    assert "vfdrake bench calibration: error: give --out after the sub-bench name" in capsys.readouterr().err


def test_calibration_bench_writes_its_metrics(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["bench", "calibration", "--repeats", "1", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["command"] == "bench calibration" and "error" not in metrics
    assert metrics["joint_optimization_8_stereo_views_median_s"] > 0 and metrics["opencv_reference_chain_s"] > 0
    assert "[vfdrake] bench calibration: joint optimization median" in capsys.readouterr().err


def test_all_blocks_bench_exits_1_when_a_block_failed(tmp_path, monkeypatch):
    import vfdrake.runs.bench

    def run_all_blocks(scenario, out, quick, metrics):
        assert scenario is None and quick and out == tmp_path
        metrics["render_error"] = "RuntimeError: no renderer"
        return {"table": "", "errors": {"render": "RuntimeError: no renderer"}, "timings": [], "realtime": {}}

    monkeypatch.setattr(vfdrake.runs.bench, "run_all_blocks", run_all_blocks)
    assert main(["bench", "--quick", "--out", str(tmp_path)]) == 1
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["command"] == "bench" and metrics["render_error"] == "RuntimeError: no renderer"
