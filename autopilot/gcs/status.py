"""Status text to the ground station, and rejections announced at most once per reason per REJECT_TEXT_PERIOD_S."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from messages import mav
from messages.mav import Message

REJECT_TEXT_PERIOD_S = 1.0
"""Each reason of rejection (signing, bad input, foreign GCS) is announced by STATUSTEXT at most once per this
wall time; the repeats in between are counted and announced with the reason once the period is over."""
MAX_REASONS = 32
"""Reasons tracked at once (a flood of distinct texts must not grow memory): beyond, the oldest is reported."""


def statustext(severity: int, text: str) -> Message:
    return mav.message("STATUSTEXT", severity=severity, text=text[:50], id=0, chunk_seq=0)


class StatusReporter:
    """The core's Reporter on the GCS link: `say` sends at once (and keeps the last texts in `history`);
    `reject` sends each reason at most once per REJECT_TEXT_PERIOD_S of wall time (`clock`); the repeats are
    counted per reason and announced, with the reason, by `report_rejections`."""

    def __init__(
        self, send: Callable[[Message], None], clock: Callable[[], float], history: deque[str] | None = None
    ) -> None:
        self._send, self._clock = send, clock
        self.history: deque[str] = deque(maxlen=100) if history is None else history
        self._said: dict[str, float] = {}
        """Reason -> wall time it was last announced."""
        self._repeats: dict[str, int] = {}
        """Reason -> rejections not announced since."""
        self._signing_wall = -math.inf
        self._signing_seen = 0

    def say(self, severity: int, text: str) -> None:
        self.history.append(text)
        self._send(statustext(severity, text))

    def reject(self, text: str) -> None:
        wall = self._clock()
        if wall - self._said.get(text, -math.inf) >= REJECT_TEXT_PERIOD_S:
            self._announce(text, wall)
        else:
            self._repeats[text] = self._repeats.get(text, 0) + 1

    def _announce(self, text: str, wall: float, repeats: int = 0) -> None:
        self._said.pop(text, None)
        self._said[text] = wall  # insertion order = age: the oldest reason is the first key
        while len(self._said) > MAX_REASONS:
            old = next(iter(self._said))
            del self._said[old]
            n = self._repeats.pop(old, 0)
            if n:
                self.say(mav.MAV_SEVERITY_WARNING, f"{old} (x{n})")
        self.say(mav.MAV_SEVERITY_WARNING, f"{text} (x{repeats})" if repeats else text)

    def allow_next(self) -> None:
        """The next rejection is announced whenever it comes, whatever its reason (tests; a new ground station)."""
        self._said.clear()

    def report_rejections(self, wall: float, signing_rejections: int) -> None:
        """Once a period per reason: the repeats of each reason since it was announced, and how many frames
        signing dropped since the last report."""
        if signing_rejections > self._signing_seen and wall - self._signing_wall >= REJECT_TEXT_PERIOD_S:
            self._signing_wall = wall
            self.say(mav.MAV_SEVERITY_WARNING, f"signing: {signing_rejections - self._signing_seen} frames rejected")
            self._signing_seen = signing_rejections
        due = [t for t, n in self._repeats.items() if n and wall - self._said.get(t, -math.inf) >= REJECT_TEXT_PERIOD_S]
        for text in due:
            self._announce(text, wall, self._repeats.pop(text))
