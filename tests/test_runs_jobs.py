"""The jobs behind the commands (vfdrake/runs/jobs.py): the replay server listens on this
machine only."""
import socket

from vfdrake.runs.jobs import start_meshcat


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
    meshcat = start_meshcat()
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
