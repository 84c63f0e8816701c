"""Status text to the ground station, and rejections announced at most once per REJECT_TEXT_PERIOD_S."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from messages import mav
from messages.mav import Message

REJECT_TEXT_PERIOD_S = 1.0
"""Rejections (signing, bad input, foreign GCS) are announced by STATUSTEXT at most once per this wall time."""


def statustext(severity: int, text: str) -> Message:
    return mav.message("STATUSTEXT", severity=severity, text=text[:50], id=0, chunk_seq=0)


class StatusReporter:
    """The core's Reporter on the GCS link: `say` sends at once (and keeps the last texts in `history`);
    `reject` sends at most one per REJECT_TEXT_PERIOD_S of wall time (`clock`), the rest summed by
    `report_rejections`."""

    def __init__(
        self, send: Callable[[Message], None], clock: Callable[[], float], history: deque[str] | None = None
    ) -> None:
        self._send, self._clock = send, clock
        self.history: deque[str] = deque(maxlen=100) if history is None else history
        self._reject_wall = -math.inf
        self._pending = 0
        self._signing_seen = 0

    def say(self, severity: int, text: str) -> None:
        self.history.append(text)
        self._send(statustext(severity, text))

    def reject(self, text: str) -> None:
        wall = self._clock()
        if wall - self._reject_wall >= REJECT_TEXT_PERIOD_S:
            self._reject_wall = wall
            self.say(mav.MAV_SEVERITY_WARNING, text)
        else:
            self._pending += 1

    def allow_next(self) -> None:
        """The next rejection is announced whenever it comes (tests; a new ground station)."""
        self._reject_wall = -math.inf

    def report_rejections(self, wall: float, signing_rejections: int) -> None:
        """Once a period: how many frames signing dropped since the last report, else how many rejections
        were not announced."""
        if wall - self._reject_wall < REJECT_TEXT_PERIOD_S:
            return
        if signing_rejections > self._signing_seen:
            self._reject_wall = wall
            self.say(mav.MAV_SEVERITY_WARNING, f"signing: {signing_rejections - self._signing_seen} frames rejected")
            self._signing_seen = signing_rejections
        elif self._pending:
            self._reject_wall = wall
            self.say(mav.MAV_SEVERITY_WARNING, f"{self._pending} more inputs rejected")
            self._pending = 0
