"""Waiting for something to happen, with a timeout (never asserting how long it took)."""

from __future__ import annotations

import time
from collections.abc import Callable

from autopilot.links.transport import Channel, Transport


def wait_until(cond: Callable[[], bool], timeout_s: float) -> bool:
    """True once `cond()` holds, False if it still does not after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def collect(t: Transport, n: int, timeout_s: float = 5.0) -> list[tuple[Channel, bytes]]:
    """Receive from `t` until `n` frames arrived or `timeout_s` passed."""
    frames: list[tuple[Channel, bytes]] = []
    deadline = time.monotonic() + timeout_s
    while len(frames) < n and time.monotonic() < deadline:
        frames += t.recv(0.05)
    return frames
