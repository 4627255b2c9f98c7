"""Tests of vfdrake/runs/jobs.py: how ``vfdrake demo``, ``grasp`` and ``draw`` obtain their calibration
(issue 17 item 7). The simulations are replaced by a stop right after the calibration, so these run in
a fraction of a second; the runs themselves are tested in tests/test_diagrams_*.py. And the replay
server listens on this machine only (issue 18 item 2)."""
import json
import socket

import pytest

from vfdrake.runs import jobs


class StopAfterCalibration(Exception):
    """Raised where the job would start its simulation."""


@pytest.fixture
def calls(monkeypatch):
    """Record every obtain_calibration call; the simulations stop at once."""
    recorded = []

    def obtain(scenario, out_dir, **kwargs):
        recorded.append(kwargs)
        (out_dir / "calibrate").mkdir(exist_ok=True)
        (out_dir / "calibrate" / "metrics.json").write_text("{}")
        return {"source": f"calibrated: rendered images, 8 views ({out_dir / 'calibrate' / 'calibration.yaml'})"}

    def stop(*args, **kwargs):
        raise StopAfterCalibration("the simulation would start here")

    monkeypatch.setattr(jobs, "obtain_calibration", obtain)
    for name in ("run_grasp", "run_draw", "run_task"):
        monkeypatch.setattr(jobs, name, stop)
    return recorded


@pytest.mark.parametrize("job", [jobs.run_grasp_job, jobs.run_draw_job])
def test_grasp_and_draw_calibrate_first_alike_and_say_where_the_calibration_came_from(tmp_path, capsys, calls, job):
    out = tmp_path / job.__name__
    with pytest.raises(StopAfterCalibration):
        job(None, out, replay=False)
    assert calls == [{"ideal": False, "calibration_path": None, "scenario_path": None, "replay": False}], \
        "without --calibration or --ideal the job must calibrate the rig itself (obtain_calibration)"
    source = f"calibrated: rendered images, 8 views ({out / 'calibrate' / 'calibration.yaml'})"
    assert json.loads((out / "metrics.json").read_text())["calibration_source"] == source
    assert f"calibration from {source}" in capsys.readouterr().err, "the source must be printed"


@pytest.mark.parametrize("job", [jobs.run_grasp_job, jobs.run_draw_job])
def test_a_given_calibration_file_is_passed_on(tmp_path, calls, job):
    with pytest.raises(StopAfterCalibration):
        job(None, tmp_path / "out", calibration_path=tmp_path / "calibration.yaml", replay=False)
    assert calls == [{"ideal": False, "calibration_path": tmp_path / "calibration.yaml", "scenario_path": None,
                      "replay": False}]


def test_the_demo_records_its_calibration_source(tmp_path, capsys, calls):
    with pytest.raises(StopAfterCalibration):
        jobs.run_demo(None, tmp_path / "demo", replay=False)
    metrics = json.loads((tmp_path / "demo" / "metrics.json").read_text())
    assert metrics["calibration_source"].startswith("calibrated: rendered images, 8 views")
    assert "demo: calibration from calibrated: rendered images" in capsys.readouterr().err



def _listening_addresses(port):
    """Local addresses of the TCP sockets listening on ``port`` (/proc/net/tcp and tcp6)."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, port_hex = local.split(":")
            if state == "0A" and int(port_hex, 16) == port:      # 0A: LISTEN
                found.append(address)
    return found


def test_meshcat_listens_on_localhost_only(capsys):
    meshcat = jobs.start_meshcat()
    url = meshcat.web_url()
    port = meshcat.port()
    assert url.startswith(("http://localhost:", "http://127.0.0.1:")), url
    assert f"meshcat: live view at {url} (this machine only)" in capsys.readouterr().err
    addresses = _listening_addresses(port)
    assert addresses, f"nothing listens on port {port}"
    # 0100007F is 127.0.0.1 in /proc's byte order; 00000000 would be every interface.
    assert set(addresses) <= {"0100007F", "00000000000000000000000001000000"}, addresses
    # And a connection to the machine's other address is refused.
    other = socket.gethostbyname(socket.gethostname())
    if not other.startswith("127."):
        with socket.socket() as probe:
            probe.settimeout(2.0)
            assert probe.connect_ex((other, port)) != 0, f"meshcat answers on {other}:{port}"


@pytest.mark.slow
def test_the_demo_ends_with_its_page_whose_every_link_resolves(tmp_path, capsys):
    """``vfdrake demo`` (projected features, no replay: the page's part, ~1-3 min) writes
    index.html; every link and image on it resolves in the run folder, nothing is fetched from the
    network, the closing note names each figure with its thesis figure, and the last line printed
    is the page's path. Every stage's metrics.json has ``command``."""
    from html.parser import HTMLParser
    from urllib.parse import unquote

    class Links(HTMLParser):
        def __init__(self):
            super().__init__()
            self.links = []

        def handle_starttag(self, tag, attrs):
            self.links += [(tag, value) for name, value in attrs if name in ("href", "src") and value]

    out = tmp_path / "demo"
    assert jobs.run_demo(None, out, replay=False, features="projected") == 0, "the task failed"
    captured = capsys.readouterr()
    page = out / "index.html"
    assert captured.out.strip().splitlines()[-1].startswith(f"demo: open {page}"), captured.out[-300:]
    parser = Links()
    parser.feed(page.read_text())
    targets = [value for _, value in parser.links if not value.startswith("#")]
    assert not [v for v in targets if "://" in v], "the page must open offline"
    missing = [v for v in targets if not (out / unquote(v)).is_file()]
    assert not missing, f"links of index.html that do not resolve: {missing}"
    images = {unquote(v) for tag, v in parser.links if tag == "img"}
    for name in ("grasp/image_trajectories.png", "grasp/features.png", "grasp/joints.png", "grasp/cartesian.png",
                 "draw/pen_image_trajectories.png", "draw/pen_cartesian.png", "draw/velocity_screw.png",
                 "draw/force.png", "draw/plane.png", "calibrate/camera1_pose0_corners.png"):
        assert name in images, f"{name} is not on the page"
    for figure in ("3.6", "3.7", "3.8", "3.9", "3.10-3.11", "3.12", "3.13", "3.14", "3.15"):
        assert f"Fig{'s' if '-' in figure else ''}. {figure})" in captured.err, f"the closing note lacks Fig. {figure}"
    for stage in ("calibrate", "grasp", "draw"):
        assert "command" in json.loads((out / stage / "metrics.json").read_text()), f"{stage}/metrics.json"


def test_the_seeded_compare_runs_each_block_on_three_seeds_and_tabulates_mean_and_spread(tmp_path, monkeypatch):
    """Issue 20 item 4: compensation off/on and P law vs impedance, each on three seeds (the runs
    replaced by stubs that report the settings they were given)."""
    from types import SimpleNamespace

    from vfdrake.scenario import load_scenario
    given = []

    def fake_run_draw(scenario, calibration, **kwargs):
        given.append((scenario.seed, scenario.image.features, scenario.control.force_law,
                      scenario.control.timestamp_compensation))
        rms = 0.1 + 0.01 * scenario.seed + (0.05 if scenario.control.force_law == "impedance" else 0.0)
        return SimpleNamespace(metrics={"draw_phase": "done", "force_rms_error_N": rms, "force_overshoot_N": 0.0,
                                        "line_deviation_max_mm": 1.5, "dot_error_max_mm": 1.0, "contact_lost_s": 0.0,
                                        "plane_slope_error_deg": None})

    monkeypatch.setattr(jobs, "run_draw", fake_run_draw)
    monkeypatch.setattr(jobs, "_draw_outputs", lambda run, sub: None)
    s = load_scenario()
    summaries, lines = jobs.run_seeded_compare(s, {}, tmp_path)
    assert len(given) == 3 * len(jobs.SEEDED_COMPARISONS)
    assert {g[0] for g in given} == {s.seed, s.seed + 1, s.seed + 2} and {g[1] for g in given} == {"projected"}
    assert ("impedance", False) in {g[2:] for g in given} and ("p", True) in {g[2:] for g in given}
    assert ("p", False) in {g[2:] for g in given}, "the baseline is the thesis's method"
    impedance = summaries["impedance force law"]["force_rms_error_N"]
    assert impedance["mean"] == pytest.approx(0.15 + 0.01 * (s.seed + 1)) and impedance["std"] == pytest.approx(0.01)
    assert summaries["impedance force law"]["plane_slope_error_deg"] is None
    table = "\n".join(lines)
    assert "projected" in table and "| impedance force law | 3/3 |" in table and "±" in table
    assert len(list((tmp_path / "seeded").glob("*/metrics.json"))) == 3 * len(jobs.SEEDED_COMPARISONS)
