"""Input floods against a running autopilot: the attacks of scripts/floods.py (figures) and of
tests/processes/test_floods.py (behaviour), sent through a `RawGcs` that has armed the vehicle.

- fuzz: fuzzed GCS frames at 2 000/s (tests.support.fuzz.Fuzzer, the owner's ids spoofed);
- params: valid PARAM_SETs of MPC_N cycling 1, 2, 10, 37, 50 at 2 000/s, with the owner's ids;
- setpoints: in-envelope SET_ATTITUDE_TARGETs at 10 kHz (the sender's best effort);
- none: no attack.
During every attack the owner keeps sending its nominal setpoint at 10 Hz, as a ground station does.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from messages import mav
from messages.mav import Message
from sitl.setpoints import GCS_COMPID, GCS_SYSID, setpoint
from tests.support.fuzz import GCS_FOCUS, Fuzzer
from tests.support.gcs import RawGcs

ATTACKS = ("none", "fuzz", "params", "setpoints")
HORIZONS = (1.0, 2.0, 10.0, 37.0, 50.0)
SITL_DEBUG = re.compile(r"(\d+) hellos, (\d+) steps without a fresh command")
SITL_SUMMARY = re.compile(r"sitl: (\d+) steps.* (\d+) actuator timeouts")


def _param(value: float) -> Message:
    return mav.message(
        "PARAM_SET", target_system=1, target_component=1, param_id="MPC_N", param_value=value, param_type=9
    )


def attack_frames(kind: str, seed: int) -> tuple[float, Callable[[int], bytes]]:
    """(rate in frames/s, frame number -> bytes) of one attack."""
    codec = mav.Codec(GCS_SYSID, GCS_COMPID)  # the owner's ids (the GCS that armed): an unsigned link cannot tell
    if kind == "none":
        return 1.0, lambda _i: b""
    if kind == "fuzz":
        fz = Fuzzer(seed, GCS_FOCUS)
        return 2000.0, lambda _i: fz.frame()
    if kind == "params":
        return 2000.0, lambda i: codec.encode(_param(HORIZONS[i % len(HORIZONS)]))
    if kind == "setpoints":
        sp = [codec.encode(setpoint(math.radians(a), math.radians(-a))) for a in (-2.0, -1.0, 0.0, 1.0, 2.0)]
        return 10_000.0, lambda i: sp[i % len(sp)]
    raise ValueError(f"unknown attack {kind!r} (one of {', '.join(ATTACKS)})")


@dataclass(frozen=True)
class Flood:
    """What one attack sent."""

    kind: str
    frames_sent: int
    seconds: float
    """Wall time the attack ran (s)."""
    sender_cpu_s: float
    """CPU time the sending thread spent meanwhile (s): it shares the machine with the pair."""

    @property
    def rate_hz(self) -> float:
        return self.frames_sent / self.seconds if self.seconds > 0 else 0.0


def fly_nominal(gcs: RawGcs, seconds: float) -> None:
    """The owner's nominal setpoint at 10 Hz for `seconds` (wall), the answers read and dropped."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        gcs.send(setpoint(0.0, 0.0))
        gcs.poll(0.1)


def flood(gcs: RawGcs, kind: str, seconds: float, seed: int = 1) -> Flood:
    """Send attack `kind` for `seconds` of wall time at its rate (in bursts of 50), with the owner's 10 Hz
    setpoint in between; the autopilot's answers are read (STATUSTEXTs land in gcs.texts)."""
    rate, frame = attack_frames(kind, seed)
    sent, next_sp = 0, 0.0
    cpu0, start = time.thread_time(), time.monotonic()
    while (now := time.monotonic()) - start < seconds:
        for _ in range(50 if kind != "none" else 0):
            gcs.send_raw(frame(sent))
            sent += 1
        if now >= next_sp:
            next_sp = now + 0.1
            gcs.send(setpoint(0.0, 0.0))
            gcs.poll(0.0)
        lag = start + sent / rate - time.monotonic() if kind != "none" else 0.01
        if lag > 0:
            time.sleep(lag)
    return Flood(kind, sent, time.monotonic() - start, time.thread_time() - cpu0)


@dataclass(frozen=True)
class SitlCounts:
    """The real-time SITL's exit summary (`--debug-events`)."""

    steps: int
    missed: int
    """Steps without a fresh command (none answering that step arrived before the step's end)."""
    actuator_timeouts: int

    @property
    def fresh_fraction(self) -> float:
        return 1.0 - self.missed / self.steps if self.steps else 0.0


def sitl_counts(stderr: str) -> SitlCounts | None:
    """The counts of a real-time SITL's stderr (run with --debug-events), None if it printed no summary."""
    debug, summary = SITL_DEBUG.search(stderr), SITL_SUMMARY.search(stderr)
    if debug is None or summary is None:
        return None
    return SitlCounts(int(summary.group(1)), int(debug.group(2)), int(summary.group(2)))


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a live process so far (s; Linux /proc), 0.0 if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
