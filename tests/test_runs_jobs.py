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
