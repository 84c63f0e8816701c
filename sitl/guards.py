"""The vehicle's own protections on its actuator link (messages/README.md, "Actuator timeout" and "One autopilot
per vehicle"): what real servo and ESC nodes do without trusting the autopilot. Pure logic: the caller passes
the times in and applies the answers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

ACTUATOR_TIMEOUT_S = 0.25
"""Real time: with no fresh REMUS_ACTUATOR for this long (vehicle time) the fins go to neutral and the thrust to
zero (as the actuator model allows: slew and lag), until a fresh command arrives. ESC and servo nodes typically
time out in 0.1-0.5 s; 25 steps of 10 ms ride out a lost datagram or a scheduling hiccup, not a dead autopilot."""

SESSION_LIVE_S = 1.0
"""Wall time (s) after the owning autopilot session's last frame during which another session is refused: a
restarted autopilot (a process start takes seconds) takes over, a second one running alongside does not."""


@dataclass
class ActuatorTimeout:
    """Counts steps since the last fresh command; `neutral(k)` says whether step k must be flown neutral."""

    timeout_s: float = ACTUATOR_TIMEOUT_S
    dt_s: float = 0.01
    fresh_k: int | None = None
    """Step at which the newest command arrived (None before the first: the vehicle starts neutral anyway)."""
    timeouts: int = 0
    """How often the timeout fired (transitions into neutral)."""
    neutral_steps: int = 0
    """Steps flown neutral because of it."""
    _active: bool = False

    def fresh(self, k: int) -> None:
        """A fresh command arrived during step k."""
        self.fresh_k, self._active = k, False

    def neutral(self, k: int) -> bool:
        """True when step k has no command younger than the timeout (counted)."""
        if self.fresh_k is None or (k - self.fresh_k) * self.dt_s < self.timeout_s:
            return False
        if not self._active:
            self._active = True
            self.timeouts += 1
        self.neutral_steps += 1
        return True


@dataclass
class SessionGuard:
    """One autopilot per vehicle: the first session heard owns the vehicle; frames of any other session are
    refused (counted) while the owner is alive, and a HELLO from another session takes over once the owner has
    been silent for `live_s` (an autopilot restart)."""

    live_s: float = SESSION_LIVE_S
    owner: int | None = None
    refused_frames: int = 0
    takeovers: int = 0
    refused_sessions: set[int] = field(default_factory=set)
    reports: list[int] = field(default_factory=list)
    _owner_wall: float = -math.inf

    def admit(self, session: int, hello: bool, wall_s: float) -> bool:
        """Whether a frame of `session` (a HELLO or a command) received at `wall_s` may act on the vehicle."""
        if self.owner is None or session == self.owner:
            self.owner, self._owner_wall = session, wall_s
            return True
        if hello and wall_s - self._owner_wall >= self.live_s:
            self.owner, self._owner_wall = session, wall_s
            self.takeovers += 1
            return True
        self.refused_frames += 1
        if session not in self.refused_sessions:
            self.refused_sessions.add(session)
            self.reports.append(session)
        return False

    def take_reports(self) -> list[int]:
        """Sessions refused for the first time since the last call (each reported once)."""
        out, self.reports = self.reports, []
        return out
