"""The autopilot process notifies systemd (ready, watchdog pings, stopping), and stop signals are taken by a
process whose threads came later."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys

import pytest

from tests.support import free_port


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
        f"udp:127.0.0.1:{free_port()}",
        "--vehicle",
        f"udpout:127.0.0.1:{free_port()}",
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
