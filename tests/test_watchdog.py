"""sd_notify protocol: a real AF_UNIX datagram socket stands in for systemd."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

from autopilot.watchdog import SystemdNotifier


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
