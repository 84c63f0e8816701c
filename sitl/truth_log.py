"""The SITL's truth log: a CSV streamed one row per step (true state at t, the command received for the step,
armed, the inputs the actuator model applied over [t, t + dt]) and flushed at least once per wall second, also
while waiting, so a kill -9 loses at most the last second. Vehicle-time quantities only: two lockstep runs with
the same seed and commands write the same bytes."""

from __future__ import annotations

import time
from pathlib import Path
from typing import IO

from autopilot.control.base import Array

FLUSH_S = 1.0
STATE_COLUMNS = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "x", "y", "z")
CMD_COLUMNS = ("cmd_stern_rad", "cmd_rudder_rad", "cmd_thrust_n")
APPLIED_COLUMNS = ("stern_rad", "rudder_rad", "thrust_n")
LOG_COLUMNS = ("t_s", *STATE_COLUMNS, *CMD_COLUMNS, "armed", *APPLIED_COLUMNS)


class TruthLog:
    """CSV of the truth, streamed; flushed when FLUSH_S of wall time has passed (and on close)."""

    def __init__(self, path: Path | None) -> None:
        self._fh: IO[str] | None = path.open("w") if path is not None else None
        self._flushed = time.monotonic()
        if self._fh is not None:
            self._fh.write(",".join(LOG_COLUMNS) + "\n")

    def row(self, t_s: float, x: Array, cmd: Array, armed: bool, applied: Array) -> None:
        if self._fh is None:
            return
        vals = [f"{t_s:.4f}", *(f"{v:.9g}" for v in x), *(f"{v:.9g}" for v in cmd), str(int(armed))]
        vals += [f"{v:.9g}" for v in applied]
        self._fh.write(",".join(vals) + "\n")
        self.tick()

    def tick(self) -> None:
        """Flush if FLUSH_S of wall time has passed since the last flush (call it while waiting, too)."""
        now = time.monotonic()
        if self._fh is not None and now - self._flushed >= FLUSH_S:
            self._fh.flush()
            self._flushed = now

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


LogRow = tuple[float, Array, Array, bool, Array]
"""TruthLog.row's arguments: t (s), true state, command received, armed, inputs applied."""
