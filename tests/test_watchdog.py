"""sd_notify protocol: a real AF_UNIX datagram socket stands in for systemd."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from autopilot.watchdog import SystemdNotifier


@pytest.fixture
def systemd_socket(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(5.0)
    try:
        yield s, path
    finally:
        s.close()


def _recv_all(s: socket.socket) -> list[str]:
    out = []
    s.settimeout(0.05)
    while True:
        try:
            out.append(s.recv(4096).decode())
        except TimeoutError:
            return out


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_no_socket_is_a_no_op() -> None:
    n = SystemdNotifier(env={})
    assert not n.enabled
    assert not n.ready() and not n.ping() and not n.status("x") and not n.stopping()
    n.close()


def test_messages_reach_the_socket(systemd_socket: tuple[socket.socket, str]) -> None:
    s, path = systemd_socket
    n = SystemdNotifier(env={"NOTIFY_SOCKET": path})
    try:
        assert n.enabled and n.ping_period_s is None
        assert n.ready() and n.status("tracking\nlink up") and n.stopping()
        assert not n.ping()  # no WatchdogSec: nothing to ping
        assert _recv_all(s) == ["READY=1", "STATUS=tracking link up", "STOPPING=1"]
    finally:
        n.close()


def test_ping_rate_limited_to_half_the_watchdog_period(systemd_socket: tuple[socket.socket, str]) -> None:
    s, path = systemd_socket
    clock = FakeClock()
    n = SystemdNotifier(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"}, clock=clock)
    try:
        assert n.ping_period_s == 1.0
        sent = []
        for _ in range(25):  # 2.5 s of 0.1 s loop iterations
            sent.append(n.ping())
            clock.t += 0.1
        assert sum(sent) == 3  # t = 0, 1.0, 2.0 (up to float rounding of the fake clock, never more)
        assert _recv_all(s) == ["WATCHDOG=1"] * 3
    finally:
        n.close()


def test_watchdog_for_another_pid_is_ignored(systemd_socket: tuple[socket.socket, str]) -> None:
    _s, path = systemd_socket
    n = SystemdNotifier(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"})
    assert n.ping_period_s is None


def test_abstract_namespace_socket() -> None:
    name = f"remus-test-{os.getpid()}-{time.monotonic_ns()}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + name)
    n = SystemdNotifier(env={"NOTIFY_SOCKET": "@" + name})
    try:
        assert n.ready()
        s.settimeout(5.0)
        assert s.recv(64) == b"READY=1"
    finally:
        n.close()
        s.close()


def test_vanished_socket_does_not_raise(tmp_path: Path) -> None:
    n = SystemdNotifier(env={"NOTIFY_SOCKET": str(tmp_path / "gone.sock"), "WATCHDOG_USEC": "1000"})
    assert not n.ready() and not n.ping()
    n.close()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.mark.processes
def test_autopilot_process_notifies_ready_pings_and_stops(systemd_socket: tuple[socket.socket, str]) -> None:
    """The real `autopilot` loop under a fake systemd: READY=1, then WATCHDOG=1 while idle, STOPPING=1 on SIGTERM."""
    s, path = systemd_socket
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="400000")
    env.pop("WATCHDOG_PID", None)
    cmd = [
        sys.executable,
        "-m",
        "autopilot.cli",
        "--mavlink",
        f"udp:127.0.0.1:{_free_udp_port()}",
        "--vehicle",
        f"udpout:127.0.0.1:{_free_udp_port()}",
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        s.settimeout(60.0)  # imports + JIT warm-up (numba cache) before READY
        assert s.recv(64) == b"READY=1"
        s.settimeout(5.0)
        pings = [s.recv(64) for _ in range(3)]
        assert pings == [b"WATCHDOG=1"] * 3
        proc.send_signal(signal.SIGTERM)
        rest = []
        while (msg := s.recv(64)) != b"STOPPING=1":
            rest.append(msg)
        assert set(rest) <= {b"WATCHDOG=1"}
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        assert proc.stderr is not None
        proc.stderr.close()


def test_stop_signals_are_taken_even_by_a_process_whose_threads_came_later() -> None:
    """autopilot.shutdown.StopSignals: SIGTERM and SIGINT, blocked in the main thread and so in every thread
    started after it, stay pending until the loop polls them (in a child: blocking them here would stick)."""
    code = (
        "import os, signal, threading, time\n"
        "from autopilot.shutdown import StopSignals\n"
        "stop = StopSignals()\n"
        "threading.Thread(target=time.sleep, args=(2,), daemon=True).start()\n"
        "assert not stop()\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "deadline = time.monotonic() + 5\n"
        "while not stop() and time.monotonic() < deadline: time.sleep(0.001)\n"
        "print(stop.signal)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == str(int(signal.SIGTERM))


def test_health_file_is_touched_by_ping_at_most_once_a_second(tmp_path: Path) -> None:
    health = tmp_path / "alive"
    now = [100.0]
    n = SystemdNotifier(env={"REMUS_HEALTH_FILE": str(health)}, clock=lambda: now[0])
    assert not n.enabled
    n.ping()
    assert health.exists()
    health.unlink()
    now[0] += 0.5
    n.ping()
    assert not health.exists()  # rate-limited
    now[0] += 0.6
    n.ping()
    assert health.exists()
    SystemdNotifier(env={"REMUS_HEALTH_FILE": str(tmp_path / "no" / "dir")}).ping()  # never raises
