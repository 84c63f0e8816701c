"""Bad inputs that need a link to open (ports in use, refused connections) give one line on stderr and exit
status 2, naming the argument: the real process, since the shells block SIGTERM before opening links."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Iterator

import pytest

from tests.support import free_port


@pytest.fixture
def busy_udp() -> Iterator[int]:
    """A loopback UDP port bound by this test (in use for anyone else)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        yield int(s.getsockname()[1])
    finally:
        s.close()


@pytest.fixture
def busy_tcp() -> Iterator[int]:
    """A loopback TCP port listened on by this test."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        yield int(s.getsockname()[1])
    finally:
        s.close()


def process_error_line(argv: list[str]) -> str:
    """Run a console entry point as a process; assert exit 2 and one stderr line, and return it."""
    proc = subprocess.run([sys.executable, "-c", _ENTRY, *argv], capture_output=True, text=True, timeout=60)
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    return lines[0]


_ENTRY = (
    "import sys\n"
    "from autopilot.cli import main\n"
    "from sitl.cli import main as sitl\n"
    "argv = sys.argv[1:]\n"
    "sys.exit(sitl(argv[1:]) if argv[0] == 'sitl' else main(argv[1:]))\n"
)


def test_autopilot_gcs_port_in_use(busy_udp: int) -> None:
    line = process_error_line(["autopilot", "--mavlink", f"udpin:127.0.0.1:{busy_udp}"])
    assert "--mavlink" in line and "in use" in line


def test_autopilot_vehicle_port_in_use(busy_udp: int) -> None:
    line = process_error_line(["autopilot", "--mavlink", "udp:1", "--vehicle", f"udpin:127.0.0.1:{busy_udp}"])
    assert "--vehicle" in line and "in use" in line


def test_autopilot_tcp_to_a_closed_port() -> None:
    line = process_error_line(["autopilot", "--mavlink", f"tcp:127.0.0.1:{free_port(socket.SOCK_STREAM)}"])
    assert "--mavlink" in line and "refused" in line


def test_sitl_vehicle_port_in_use(busy_udp: int) -> None:
    line = process_error_line(["sitl", "vehicle", "--link", f"udpin:127.0.0.1:{busy_udp}"])
    assert "--link" in line and "in use" in line


def test_sitl_vehicle_zenoh_port_in_use(busy_tcp: int) -> None:
    line = process_error_line(["sitl", "vehicle", "--link", f"zenoh:tcp/127.0.0.1:{busy_tcp}"])
    assert "--link" in line
