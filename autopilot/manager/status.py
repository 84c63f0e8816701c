"""The vehicle's failsafe flags and counters, and the sink the core reports status texts to."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

STATUS_HISTORY = 100


class Reporter(Protocol):
    """Where the core's announcements go (the ground-station protocol sends them as STATUSTEXT)."""

    def say(self, severity: int, text: str) -> None:
        """Announce `text` (MAV_SEVERITY_*) now."""

    def reject(self, text: str) -> None:
        """Announce a rejected input, rate-limited (the rest are counted and summed later)."""


@dataclass
class Failsafes:
    setpoint: bool = False
    sensors: bool = False
    estimator: bool = False
    link: bool = False

    @property
    def any(self) -> bool:
        return self.setpoint or self.sensors or self.estimator or self.link

    @property
    def bits(self) -> int:
        """1 setpoint, 2 sensors, 4 estimator, 8 link (the run log's `failsafes` column)."""
        return int(self.setpoint) | int(self.sensors) << 1 | int(self.estimator) << 2 | int(self.link) << 3


@dataclass
class Counters:
    steps: int = 0
    duplicates: int = 0
    gaps: int = 0
    restarts: int = 0
    fallbacks: int = 0
    rejected_setpoints: int = 0
    late_setpoints: int = 0
    """REMUS_TIMED_SETPOINTs that arrived, while armed, after their vehicle time had come (applied at once)."""
    rejected_commands: int = 0
    rejected_params: int = 0
    foreign: int = 0
    """Control messages from a GCS other than the one that armed the vehicle."""
    invalid_frames: int = 0
    invalid_sensors: int = 0
    """Sensor frames with a non-finite value (dropped before the EKF)."""
    handler_errors: int = 0
    """Inbound messages whose handling raised (dropped; a bug, but never a crash)."""
    actuator_guard: int = 0
    """REMUS_ACTUATOR commands clipped to the limits or with a non-finite value replaced by neutral."""
    twin_heartbeats: int = 0
    """Vehicle HEARTBEATs with our system id heard on the GCS link (another autopilot with our id)."""
    stalls: int = 0
    """Times the shell's loop was stopped (real time): the estimate was dropped and made again."""
    rebuilds: int = 0
    """Controller rebuilds after parameter changes (armed: at most one per REBUILD_MIN_INTERVAL_S)."""
    status: deque[str] = field(default_factory=lambda: deque(maxlen=STATUS_HISTORY))
    """The last STATUSTEXTs sent (bounded: a long run must not grow memory)."""

    @property
    def rejected_inputs(self) -> int:
        return self.rejected_setpoints + self.rejected_commands + self.rejected_params + self.foreign
