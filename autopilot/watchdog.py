"""systemd readiness and watchdog notifications (the sd_notify protocol), without libsystemd.

systemd passes ``$NOTIFY_SOCKET`` (an AF_UNIX datagram socket: a path, or ``@name`` in the abstract namespace) to a
``Type=notify`` service, and ``$WATCHDOG_USEC`` when ``WatchdogSec=`` is set. The service sends newline-separated
``KEY=VALUE`` datagrams: ``READY=1`` once it serves, ``WATCHDOG=1`` at least every ``WATCHDOG_USEC`` (systemd
recommends every half of it), ``STATUS=...`` free text shown by ``systemctl status``, ``STOPPING=1`` on shutdown.
A service that stops pinging is killed with SIGABRT and, with ``Restart=on-failure``, restarted: a hung control
loop becomes a restart instead of a silent vehicle.

Without ``$NOTIFY_SOCKET`` (not under systemd, tests, the SITL) every call is a no-op. Sending never raises: the
autopilot must not stop because the service manager's socket went away.

Containers have no sd_notify: with ``$REMUS_HEALTH_FILE`` set, `ping` also touches that file (at most once per
HEALTH_TOUCH_S), and the image's HEALTHCHECK calls the container unhealthy when the file is older than 10 s: the
same liveness the systemd watchdog checks.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Callable, Mapping
from pathlib import Path

HEALTH_TOUCH_S = 1.0
"""Shortest interval between two touches of the health file (s)."""


def _address(spec: str) -> str | None:
    """The socket address for ``$NOTIFY_SOCKET``: a filesystem path, or '@name' -> abstract '\\0name'."""
    if spec.startswith("@"):
        return "\0" + spec[1:]
    if spec.startswith("/"):
        return spec
    return None  # e.g. vsock: addresses, which an autopilot never sees


def _watchdog_interval_s(env: Mapping[str, str]) -> float | None:
    """``$WATCHDOG_USEC`` in seconds, or None if unset, invalid, or meant for another process (WATCHDOG_PID)."""
    pid = env.get("WATCHDOG_PID")
    if pid is not None and pid.strip() != str(os.getpid()):
        return None
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    return usec / 1e6 if usec > 0 else None


class SystemdNotifier:
    """Readiness, watchdog and status notifications to systemd; a no-op when ``$NOTIFY_SOCKET`` is unset.

    ``env`` defaults to ``os.environ``; ``clock`` (monotonic seconds) is injectable for tests.
    """

    def __init__(self, env: Mapping[str, str] | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        env = os.environ if env is None else env
        self._addr = _address(env.get("NOTIFY_SOCKET", ""))
        interval = _watchdog_interval_s(env) if self._addr is not None else None
        # Ping at half the watchdog period (sd_watchdog_enabled(3)): one late loop iteration is not a restart.
        self.ping_period_s: float | None = interval / 2.0 if interval is not None else None
        self._clock = clock
        self._last_ping: float | None = None
        self._sock: socket.socket | None = None
        health = env.get("REMUS_HEALTH_FILE", "")
        self._health_file = Path(health) if health else None
        self._last_touch: float | None = None

    @property
    def enabled(self) -> bool:
        """True when running under a service manager that listens for notifications."""
        return self._addr is not None

    def notify(self, message: str) -> bool:
        """Send one datagram (``KEY=VALUE`` lines); True if it was sent."""
        if self._addr is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(message.encode("utf-8"), self._addr)
        except OSError:
            return False
        return True

    def ready(self) -> bool:
        return self.notify("READY=1")

    def ping(self) -> bool:
        """WATCHDOG=1, at most once per half watchdog period; call it every loop iteration. True if sent.
        Also touches the health file, if there is one (never raises)."""
        now = self._clock()
        self._touch_health(now)
        if self.ping_period_s is None:
            return False
        if self._last_ping is not None and now - self._last_ping < self.ping_period_s:
            return False
        self._last_ping = now
        return self.notify("WATCHDOG=1")

    def _touch_health(self, now: float) -> None:
        if self._health_file is None or (self._last_touch is not None and now - self._last_touch < HEALTH_TOUCH_S):
            return
        self._last_touch = now
        with contextlib.suppress(OSError):  # a full or read-only disk must not stop the autopilot
            self._health_file.touch()

    def status(self, text: str) -> bool:
        """Free-form one-line status (``systemctl status`` shows it)."""
        return self.notify("STATUS=" + " ".join(text.splitlines()))

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


STALL_WALL_S = 0.25
"""A loop pass this long (wall clock) after the previous one: the loop was stopped (SIGSTOP, a starved CPU, a
debugger). The SITL's actuator timeout is the same 0.25 s (messages/README.md): past it the vehicle has gone
neutral without our knowing, so the estimate's applied inputs and the queued sensor frames are wrong."""


class StallDetector:
    """Notices, by the wall clock, that the loop calling `observe` once per pass did not run for a while. The
    stalls acted on are counted by whoever acts (the core's Counters.stalls, real time only), not here."""

    def __init__(self, threshold_s: float = STALL_WALL_S) -> None:
        self.threshold_s = threshold_s
        self._last: float | None = None

    def observe(self, wall_s: float) -> float | None:
        """Called at the top of every pass with the wall time (time.monotonic, s): the length of the pause
        (s) when the loop was stopped for longer than the threshold, else None."""
        last, self._last = self._last, wall_s
        if last is None or wall_s - last <= self.threshold_s:
            return None
        return wall_s - last
