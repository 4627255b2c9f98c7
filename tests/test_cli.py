"""The console command on bad input (vfdrake/cli.py): exit code 2, one line on stderr naming the
file, field or option, no traceback, and metrics.json with the error and what was measured."""
import json
import subprocess
import sys
import textwrap

import cv2
import numpy as np
import pytest
import yaml

from vfdrake.calibration.corners import render_chessboard_image
from vfdrake.calibration.io import write_calibration_yaml
from vfdrake.calibration.pipeline import calibrate, make_synthetic_dataset, synthetic_target_poses
from vfdrake.cli import EXIT_BAD_INPUT, main
from vfdrake.geometry import invert_pose


def write_scenario(tmp_path, text, name="bad.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def run_cli(argv, capsys):
    """main(argv) in-process: (exit code, stderr lines that are not progress lines)."""
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return code, [line for line in err.splitlines() if not line.startswith("[vfdrake]")]


def metrics_of(out):
    return json.loads((out / "metrics.json").read_text())


def assert_one_error_line(lines, command, *fragments):
    assert len(lines) == 1, f"expected one error line, got {lines}"
    assert lines[0].startswith(f"vfdrake {command}: error: "), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], f"{fragment!r} missing from {lines[0]!r}"


@pytest.fixture(scope="module")
def stereo_calibration_file(tmp_path_factory):
    """A real eye-to-hand stereo calibration.yaml (synthetic 320x240 rig, 8 views)."""
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=3)
    path = tmp_path_factory.mktemp("cal") / "calibration.yaml"
    write_calibration_yaml(path, calibrate(observations))
    return path


def edited_calibration(source, target, edit):
    document = yaml.safe_load(source.read_text())
    edit(document)
    target.write_text(yaml.safe_dump(document, sort_keys=False))
    return target


@pytest.mark.parametrize("text, fragments", [
    ("scenario:\n  pen:\n    x: 1200\n", ["scenario.pen.x", "did you give millimetres"]),
    ("scenario:\n  whiteboard:\n    p4: 800\n", ["scenario.whiteboard.p4", "millimetres"]),
    ("scenario:\n  pen:\n    yaw_degrees: 10\n", ["scenario.pen.yaw_degrees", "yaw_deg"]),
    ("scenario:\n  pen: {x: [1\n", ["bad.yaml:", "YAML syntax error"]),
])
def test_bad_scenario_exits_2_with_one_line_and_metrics(tmp_path, capsys, text, fragments):
    out = tmp_path / "out"
    path = write_scenario(tmp_path, text)
    code, lines = run_cli(["scene", "--scenario", path, "--out", out, "--no-replay"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "scene", str(path), *fragments)
    metrics = metrics_of(out)
    assert metrics["command"] == "scene" and metrics["error"].startswith("ScenarioError: ")
    assert all(f in metrics["error"] for f in fragments)


def test_missing_scenario_file(tmp_path, capsys):
    code, lines = run_cli(["draw", "--scenario", tmp_path / "nope.yaml", "--out", tmp_path / "o"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "draw", "scenario file not found", "nope.yaml")


def test_out_that_is_a_file_or_under_a_file_is_named(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    code, lines = run_cli(["scene", "--out", blocker], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "scene", "--out", "file.txt", "not a folder")
    code, lines = run_cli(["grasp", "--ideal", "--out", blocker / "sub"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "grasp", "--out", "cannot create the output folder")


def test_missing_calibration_file_is_named(tmp_path, capsys):
    out = tmp_path / "out"
    code, lines = run_cli(["grasp", "--calibration", tmp_path / "none.yaml", "--out", out, "--no-replay"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "grasp", "--calibration", "none.yaml", "calibration file not found")
    assert "calibration file not found" in metrics_of(out)["error"]


@pytest.mark.parametrize("edit, fragments", [
    (lambda d: d["X_BC1"][0].__setitem__(0, 1.3), ["X_BC1", "non-rigid"]),
    (lambda d: d["cameras"][1]["K"][1].__setitem__(1, -854.0), ["cameras[1].K", "focal lengths", "positive"]),
    (lambda d: d.__setitem__("image_size", [640, 480]), ["image_size", "640x480", "320x240"]),
    (lambda d: d.pop("cameras"), ["missing field 'cameras'"]),
    # issue 18: failed 16-17 s into the run (a ValueError; "gripper dots not all found")
    (lambda d: [row.__setitem__(i, row[i] * 5e-6) for camera in d["cameras"] for i, row in enumerate(camera["K"][:2])],
     ["cameras[0].K", "focal lengths", "implausible", "metres or millimetres"]),
    (lambda d: [row.__setitem__(3, 1000 * row[3]) for X in [d["X_BC1"]] + [c["X_BC"] for c in d["cameras"]]
                for row in X[:3]], ["cameras[0].X_BC", "did you give millimetres"]),
    (lambda d: d["X_C1C2"][1].__setitem__(3, d["X_C1C2"][1][3] + 0.05),
     ["cameras[1].X_C1C and X_C1C2 disagree by 50 mm"]),
])
def test_bad_calibration_file_for_the_servo(tmp_path, capsys, stereo_calibration_file, edit, fragments):
    path = edited_calibration(stereo_calibration_file, tmp_path / "calibration.yaml", edit)
    out = tmp_path / "out"
    code, lines = run_cli(["draw", "--calibration", path, "--out", out, "--no-replay"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "draw", str(path), *fragments)
    metrics = metrics_of(out)
    assert metrics["error"].startswith("CalibrationFileError: ") and all(f in metrics["error"] for f in fragments)


@pytest.mark.parametrize("argv, command, fragments", [
    (["calibrate", "--corners", "{tmp}/missing.npz"], "calibrate", ["missing.npz", "file not found"]),
    (["calibrate", "--images", "{tmp}"], "calibrate", ["--images needs --pattern"]),
    (["calibrate", "--images", "{tmp}", "--pattern", "8x6", "--square", "16.5", "--setup", "eye-to-hand"],
     "calibrate", ["--square", "robot poses are in metres", "did you give millimetres"]),
    (["calibrate", "--images", "{tmp}", "--pattern", "8x6", "--square", "nan"], "calibrate",
     ["--square", "finite", "nan"]),
    (["calibrate", "--images", "{tmp}", "--pattern", "8x6", "--square", "0"], "calibrate", ["--square", "> 0"]),
    (["calibrate", "--montecarlo", "--compare-opencv"], "calibrate", ["--compare-opencv", "--images or --corners"]),
    (["calibrate", "--images", "{tmp}", "--pattern", "8by6", "--square", "0.0165"], "calibrate", ["--pattern"]),
    (["calibrate", "--montecarlo", "--sigmas", "0.1,-1"], "calibrate", ["--sigmas", "> 0"]),
    (["calibrate", "--simulate", "--poses", "2"], "calibrate", ["--poses", "at least 3"]),
    (["calibrate", "--corners", "{tmp}/in.npz", "--std-check", "10"], "calibrate", ["--std-check", "--montecarlo"]),
    (["calibrate", "--montecarlo", "--std-check", "2"], "calibrate", ["--std-check", "at least 3"]),
    (["calibrate", "--montecarlo", "--std-check", "5", "--export", "ros"], "calibrate", ["--export", "--std-check"]),
    (["grasp", "--ideal", "--sim-seconds", "0"], "grasp", ["--sim-seconds", "> 0"]),
    (["draw", "--ideal", "--seed", "-1"], "draw", ["--seed", "at least 0"]),
    (["grasp", "--ideal", "--features", "projected", "--sim-seconds", "0"], "grasp", ["--sim-seconds", "> 0"]),
    (["bench", "vision", "--poses", "1"], "bench vision", ["--poses", "at least 2"]),
])
def test_bad_options_exit_2_and_record_the_error(tmp_path, capsys, argv, command, fragments):
    out = tmp_path / "out"
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv] + ["--out", str(out)]
    code, lines = run_cli(argv, capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, command, *fragments)
    assert all(f in metrics_of(out)["error"] for f in fragments)


@pytest.fixture(scope="module")
def rig_folder(tmp_path_factory):
    """Rendered stereo chessboard images of 5 views, poses.txt in metres."""
    observations, truth, rig = make_synthetic_dataset(5, 0.0, seed=0)
    folder = tmp_path_factory.mktemp("rig")
    for k in range(2):
        (folder / f"cam{k + 1}").mkdir()
        for i, X_BT in enumerate(synthetic_target_poses(rig, 5)):
            image = render_chessboard_image(truth.K[k], invert_pose(rig.X_BC[k]) @ X_BT, rig.pattern, rig.square,
                                            rig.image_size, noise_std=0.01, rng=np.random.default_rng(i))
            cv2.imwrite(str(folder / f"cam{k + 1}" / f"view_{i:02d}.png"), image)
    return folder, observations, rig


def write_poses(folder, X_BG):
    (folder / "poses.txt").write_text("\n".join(" ".join(f"{v:.9f}" for v in X.ravel()) for X in X_BG) + "\n")


def copy_rig(rig_folder, target):
    folder, _, _ = rig_folder
    for k in (1, 2):
        (target / f"cam{k}").mkdir(parents=True)
        for path in sorted((folder / f"cam{k}").iterdir()):
            (target / f"cam{k}" / path.name).write_bytes(path.read_bytes())
    return target


def test_calibration_with_too_few_usable_views_records_what_it_read(tmp_path, capsys, rig_folder):
    """Camera 1: two good views, one blank, one empty file, one of the wrong size -> bad input
    (one error line, exit 2) whose metrics.json lists each image and why it was skipped."""
    _, observations, rig = rig_folder
    folder = copy_rig(rig_folder, tmp_path / "rig")
    cv2.imwrite(str(folder / "cam1" / "view_02.png"), np.full((240, 320), 200, np.uint8))
    (folder / "cam1" / "view_03.png").write_bytes(b"")
    cv2.imwrite(str(folder / "cam1" / "view_04.png"), np.full((480, 640), 200, np.uint8))
    write_poses(folder, observations.X_BG)
    out = tmp_path / "out"
    code, lines = run_cli(["calibrate", "--images", folder, "--pattern", "8x6", "--square", rig.square,
                           "--out", out], capsys)
    assert code == EXIT_BAD_INPUT, "too few usable views is bad input: the user's images"
    assert_one_error_line(lines, "calibrate", "cam1: 2 usable views, at least 3 are needed",
                          "view_03.png (empty image file (0 bytes))")
    metrics = metrics_of(out)
    assert "NotEnoughViewsError" in metrics["error"] and "2 usable views" in metrics["error"]
    skipped = "\n".join(metrics["skipped_images"])
    assert "cam1/view_02.png: chessboard 8x6 not found" in skipped
    assert "cam1/view_03.png: empty image file (0 bytes)" in skipped
    assert "cam1/view_04.png: image size 640x480 differs from 320x240" in skipped
    assert metrics["cam1_views_with_board"] == 2 and metrics["cam2_views_with_board"] == 5
    assert metrics["image_size"] == [320, 240]


def test_calibration_failing_after_detection_keeps_the_detection_metrics(tmp_path, rig_folder):
    """Good images, but poses.txt without rotations (AX = XB rank deficient): the run fails after
    detecting every board and metrics.json still says what was detected."""
    _, observations, rig = rig_folder
    folder = copy_rig(rig_folder, tmp_path / "rig")
    translations_only = np.repeat(np.eye(4)[None], len(observations.X_BG), axis=0)
    translations_only[:, :3, 3] = observations.X_BG[:, :3, 3]
    write_poses(folder, translations_only)
    out = tmp_path / "out"
    code = main(["calibrate", "--images", str(folder), "--pattern", "8x6", "--square", str(rig.square),
                 "--out", str(out)])
    assert code == EXIT_BAD_INPUT, "an expected failure of the data is reported like bad input"
    metrics = metrics_of(out)
    assert "RankDeficientPosesError" in metrics["error"] and "error_log" not in metrics
    assert metrics["cam1_views_with_board"] == 5 and metrics["cam2_views_with_board"] == 5
    assert len(metrics["usable_views"]) == 5 and metrics["skipped_images"] == []


def test_corners_that_are_a_text_file_or_in_millimetres_are_bad_input(tmp_path, capsys, rig_folder):
    _, observations, _ = rig_folder
    text = tmp_path / "corners.txt"
    text.write_text("1 2 3\n")
    code, lines = run_cli(["calibrate", "--corners", text, "--out", tmp_path / "a"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "calibrate", "corners.txt: not an .npz file (a text file)")
    assert "pickle" not in lines[0]
    from vfdrake.calibration.io import save_corners_npz
    in_mm = observations.subset(range(observations.num_views))
    in_mm.X_BG = in_mm.X_BG.copy()
    in_mm.X_BG[:, :3, 3] *= 1000.0
    path = save_corners_npz(tmp_path / "mm.npz", in_mm)
    code, lines = run_cli(["calibrate", "--corners", path, "--out", tmp_path / "b"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "calibrate", "mm.npz: X_BG[", "did you give millimetres")
    assert "did you give millimetres" in metrics_of(tmp_path / "b")["error"]


def test_poses_in_millimetres_read_as_metres_is_bad_input(tmp_path, capsys, rig_folder):
    _, observations, rig = rig_folder
    folder = copy_rig(rig_folder, tmp_path / "rig")
    in_mm = observations.X_BG.copy()
    in_mm[:, :3, 3] *= 1000.0
    write_poses(folder, in_mm)
    code, lines = run_cli(["calibrate", "--images", folder, "--pattern", "8x6", "--square", rig.square,
                           "--out", tmp_path / "out"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "calibrate", "poses.txt", "--pose-units mm")


def test_console_command_prints_no_traceback(tmp_path):
    path = write_scenario(tmp_path, "scenario:\n  cameras:\n    - {name: camera1, width: -320}\n")
    done = subprocess.run([sys.executable, "-m", "vfdrake.cli", "scene", "--scenario", str(path),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert done.returncode == EXIT_BAD_INPUT, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.strip().startswith("vfdrake scene: error: ") and "cameras[0]" in done.stderr
    assert "width and height must be 16-4096 pixels" in done.stderr
    assert "cameras[0]" in metrics_of(tmp_path / "out")["error"]


# ------------------------------------------------------------------ signals and unexpected failures
def _start(argv, out):
    """The console command in a child process, its stderr in a file we can poll."""
    log = open(out.parent / f"{out.name}.log", "w+")
    child = subprocess.Popen([sys.executable, "-m", "vfdrake.cli"] + [str(a) for a in argv] + ["--out", str(out)],
                             stdout=subprocess.DEVNULL, stderr=log, text=True)
    return child, log


def _wait_for(log, fragment, child, seconds=240):
    import time
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        log.seek(0)
        text = log.read()
        if fragment in text:
            return text
        assert child.poll() is None, f"the run ended before {fragment!r}:\n{text}"
        time.sleep(0.2)
    raise AssertionError(f"no {fragment!r} within {seconds} s")


@pytest.mark.slow
def test_sigint_during_a_simulation_keeps_what_was_measured(tmp_path):
    """Ctrl-C while the drawing simulates: the simulation ends orderly, metrics.json holds the
    drawing's figures so far and ``interrupted: true``, the plots are written, one line, exit 130."""
    import signal
    out = tmp_path / "draw"
    child, log = _start(["draw", "--ideal", "--no-replay", "--features", "projected"], out)
    _wait_for(log, "phase transport", child)
    child.send_signal(signal.SIGINT)
    code = child.wait(timeout=120)
    log.seek(0)
    err = log.read()
    assert code == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == f"vfdrake draw: interrupted by SIGINT; what was measured is in " \
                                           f"{out / 'metrics.json'}"
    metrics = metrics_of(out)
    assert metrics["interrupted"] is True and metrics["interrupted_by"] == "SIGINT"
    assert 0.5 < metrics["sim_seconds"] < 60 and metrics["draw_phase"] in ("transport", "approach", "draw")
    assert "error" not in metrics, metrics.get("error")
    assert (out / "force.png").is_file() and (out / "plane.png").is_file(), "the plots of what ran"


def test_sigterm_between_simulations_keeps_the_metrics(tmp_path):
    """SIGTERM while the simulated calibration renders its views: metrics.json with
    ``interrupted_by: SIGTERM``, exit 143, one line."""
    import signal
    out = tmp_path / "cal"
    child, log = _start(["calibrate", "--simulate"], out)
    _wait_for(log, "(1/8) held", child)
    child.send_signal(signal.SIGTERM)
    code = child.wait(timeout=120)
    log.seek(0)
    err = log.read()
    assert code == 143, err
    assert "Traceback" not in err and "vfdrake calibrate: interrupted by SIGTERM" in err
    metrics = metrics_of(out)
    assert metrics["interrupted"] is True and metrics["interrupted_by"] == "SIGTERM"


def test_an_unexpected_failure_is_one_line_and_a_log_file(tmp_path, capsys, monkeypatch):
    """A bug (not bad input) gives one line with the log file of the traceback, exit 1, and
    metrics.json with the error; the traceback is not in metrics.json."""
    from vfdrake.runs import stereo_error

    def broken(*args, **kwargs):
        raise ZeroDivisionError("simulated bug")
    monkeypatch.setattr(stereo_error, "run_stereo_error", broken)
    code, lines = run_cli(["stereo-error", "--trials", "2", "--out", tmp_path / "o"], capsys)
    assert code == 1
    assert len(lines) == 1 and lines[0].startswith("vfdrake stereo-error: error: unexpected ZeroDivisionError: "
                                                   "simulated bug (traceback in "), lines
    log = tmp_path / "o" / "error.log"
    assert str(log) in lines[0] and "Traceback" in log.read_text() and "simulated bug" in log.read_text()
    metrics = metrics_of(tmp_path / "o")
    assert metrics["error"] == "ZeroDivisionError: simulated bug" and metrics["error_log"] == "error.log"
    assert "traceback" not in metrics


def test_a_large_square_of_a_robot_setup_gets_no_millimetre_hint_below_2_mm(tmp_path, capsys, rig_folder):
    folder, _, _ = rig_folder
    code, lines = run_cli(["calibrate", "--images", folder, "--pattern", "8x6", "--square", "0.6", "--setup",
                           "eye-to-hand", "--out", tmp_path / "out"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "calibrate", "--square", "0.6 m is implausible", "eye-to-hand")
    assert "millimetres" not in lines[0], f"0.6 mm is no plausible square: {lines[0]}"


def test_calibration_with_a_sub_grid_pattern_names_the_board(tmp_path, capsys):
    from pathlib import Path

    real = Path(__file__).resolve().parent / "data" / "opencv_stereo"
    out = tmp_path / "out"
    code, lines = run_cli(["calibrate", "--images", real, "--pattern", "8x6", "--square", "1", "--out", out], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "calibrate", "--pattern 8x6", "holds a 9x6 chessboard", "pass --pattern 9x6")
    metrics = metrics_of(out)
    assert "9x6" in metrics["error"] and metrics["cam1_views_with_board"] == 12, metrics


def test_a_one_camera_scenario_is_named_by_the_stereo_commands(tmp_path, capsys):
    path = write_scenario(tmp_path, """
        scenario:
          cameras:
            - {name: camera1, position: [2.6, 0.3, 1.55], look_at: [1.05, 0.0, 0.75]}
        """)
    code, lines = run_cli(["grasp", "--scenario", path, "--ideal", "--no-replay", "--out", tmp_path / "out"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "grasp", "scenario.cameras: this command needs 2 cameras", "has 1")
    assert "needs 2 cameras" in metrics_of(tmp_path / "out")["error"]


def test_an_endless_simulation_is_refused(tmp_path, capsys):
    code, lines = run_cli(["scene", "--sim-seconds", "1e9", "--no-replay", "--out", tmp_path / "out"], capsys)
    assert code == EXIT_BAD_INPUT
    assert_one_error_line(lines, "scene", "--sim-seconds: 1e+09 s is more than the 3600 s")


def _parsers(parser, name="vfdrake"):
    """(name, parser) of the command and every sub-command, recursively."""
    import argparse
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub_parser in action.choices.items():
                yield from _parsers(sub_parser, f"{name} {sub_name}")


def test_every_option_has_plain_help_and_every_command_has_examples():
    """--help: every option of every command has help text; no help text shows reST backquotes or
    an internal reference ("issue N"); every command shows examples that parse."""
    import argparse
    import re
    import shlex

    from vfdrake.cli import build_parser

    parser = build_parser()
    problems = []
    for name, sub in _parsers(parser):
        texts = [("description", sub.description or ""), ("epilog", sub.epilog or "")]
        for action in sub._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            option = "/".join(action.option_strings) or action.dest
            if not (action.help or "").strip():
                problems.append(f"{name} {option}: no help text")
            texts.append((option, action.help or ""))
        for where, text in texts:
            if "`" in text:
                problems.append(f"{name} {where}: backquotes in {text[:80]!r}")
            if re.search(r"\bissues?[- ]\d", text, re.IGNORECASE):
                problems.append(f"{name} {where}: an internal reference in {text[:80]!r}")
        if name != "vfdrake" and "examples:" not in (sub.epilog or ""):
            problems.append(f"{name}: no examples")
        for line in (sub.epilog or "").splitlines():
            if line.strip().startswith("vfdrake ") and "COMMAND" not in line:
                try:
                    parser.parse_args(shlex.split(line.strip())[1:])
                except SystemExit:
                    problems.append(f"{name}: example does not parse: {line.strip()}")
    assert not problems, "\n".join(problems)


def test_help_keeps_the_examples_on_their_own_lines(capsys):
    with pytest.raises(SystemExit):
        main(["draw", "--help"])
    out = capsys.readouterr().out
    assert "examples:\n  vfdrake draw --out out/draw\n" in out, out[-400:]
