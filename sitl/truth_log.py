"""The SITL's truth log: a CSV streamed one row per step (true state at t, the command received for the step,
armed, the inputs the actuator model applied over [t, t + dt]) and flushed at least once per wall second, also
while waiting, so a kill -9 loses at most the last second. Vehicle-time quantities only: two lockstep runs with
the same seed and commands write the same bytes."""

from __future__ import annotations

from pathlib import Path

from autopilot.control.base import Array
from autopilot.runlog import CsvLog

STATE_COLUMNS = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "x", "y", "z")
CMD_COLUMNS = ("cmd_stern_rad", "cmd_rudder_rad", "cmd_thrust_n")
APPLIED_COLUMNS = ("stern_rad", "rudder_rad", "thrust_n")
LOG_COLUMNS = ("t_s", *STATE_COLUMNS, *CMD_COLUMNS, "armed", *APPLIED_COLUMNS)


class TruthLog:
    """CSV of the truth, streamed (autopilot.runlog.CsvLog: flushed at least once per wall second, and on close)."""

    def __init__(self, path: Path | None) -> None:
        self._csv = CsvLog(path, LOG_COLUMNS, append=False) if path is not None else None

    def row(self, t_s: float, x: Array, cmd: Array, armed: bool, applied: Array) -> None:
        if self._csv is None:
            return
        vals = [f"{t_s:.4f}", *(f"{v:.9g}" for v in x), *(f"{v:.9g}" for v in cmd), str(int(armed))]
        vals += [f"{v:.9g}" for v in applied]
        self._csv.row(vals)

    def tick(self) -> None:
        """Flush if a second of wall time has passed since the last flush (call it while waiting, too)."""
        if self._csv is not None:
            self._csv.tick()

    def close(self) -> None:
        if self._csv is not None:
            self._csv.close()
            self._csv = None


LogRow = tuple[float, Array, Array, bool, Array]
"""TruthLog.row's arguments: t (s), true state, command received, armed, inputs applied."""
