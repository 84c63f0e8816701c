"""One progress bar on stderr for long runs: a simulation's steps (`sitl run --in-process`) or a campaign's runs."""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO


class ProgressBar:
    """`label [#####    ] 40%`, redrawn in place on a terminal.

    With `rate_unit` the line also says how many of the total are done, how fast (per minute) and how long is
    left. Off a terminal nothing is drawn unless `off_tty`, which writes one line at every tenth of the way."""

    def __init__(
        self,
        label: str,
        total: int,
        enabled: bool = True,
        rate_unit: str | None = None,
        off_tty: bool = False,
        stream: TextIO | None = None,
    ) -> None:
        self.label, self.total, self.rate_unit = label, total, rate_unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.enabled = enabled and total > 0 and (self.tty or off_tty)
        self.done = 0
        self._t0 = time.monotonic()
        self._last_pct = -1
        self._last_decile = -1

    def advance(self) -> None:
        """One more of the total done."""
        self.update(self.done + 1)

    def update(self, done: int) -> None:
        """`done` of the total done."""
        self.done = done
        if not self.enabled:
            return
        pct = 100 * done // self.total
        if self.tty:
            if pct != self._last_pct or self.rate_unit is not None:
                self._last_pct = pct
                self.stream.write("\r" + self.line())
                self.stream.flush()
        elif (decile := 10 * done // self.total) != self._last_decile:
            self._last_decile = decile
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def line(self) -> str:
        """The bar as it is now."""
        pct = 100 * self.done // self.total if self.total > 0 else 100
        text = f"{self.label:<10} [{'#' * (pct // 4):<25}] {pct:3d}%"
        if self.rate_unit is None:
            return text
        elapsed = time.monotonic() - self._t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        eta = time.strftime("%H:%M:%S", time.gmtime(left)) if math.isfinite(left) else "--:--:--"
        return f"{text} {self.done}/{self.total} {60 * rate:5.1f} {self.rate_unit}/min, {eta} left"

    def close(self) -> None:
        """End the line on a terminal."""
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
