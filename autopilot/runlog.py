"""The autopilot run log: one CSV row per fresh vehicle step, flushed at least once per second of wall time."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

EST_COLUMNS = tuple(f"est_{c}" for c in ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "x", "y", "z"))
RUN_LOG_COLUMNS = (
    "t_s",
    *EST_COLUMNS,
    "ref_u",
    "ref_q",
    "ref_r",
    "cmd_stern_rad",
    "cmd_rudder_rad",
    "cmd_thrust_n",
    "armed",
    "mode",
    "solver_status",
    "fallback",
    "failsafes",
    "res_q",
    "res_r",
    "solve_us",
)
"""The autopilot run log: vehicle time, EKF estimate, references, command sent, mode (REMUS_CONTROLLER),
solver status (REMUS_SOLVER_STATUS), fallback (0/1), failsafes (bits: 1 setpoint, 2 sensors, 4 estimator, 8 link),
res_q/res_r: the fin monitor's filtered gyro residuals (measured minus EKF-predicted pitch/yaw rate, rad/s),
solve_us: the controller's solve time of the tick (us; 0 when it did not run)."""
FLUSH_S = 1.0


class RunLogWriter:
    """Appends one CSV row per fresh vehicle step (header only into an empty file); flushed when FLUSH_S of wall
    time has passed, from the step or from `tick()` while waiting, so a kill -9 loses at most the last second."""

    def __init__(self, path: Path) -> None:
        self._fh = path.open("a", encoding="ascii", newline="")
        if self._fh.tell() == 0:
            self._fh.write(",".join(RUN_LOG_COLUMNS) + "\n")
        self._flushed = time.monotonic()
        self._dirty = False

    def row(self, values: list[str]) -> None:
        self._fh.write(",".join(values) + "\n")
        self._dirty = True
        self.tick()

    def tick(self) -> None:
        now = time.monotonic()
        if self._dirty and now - self._flushed >= FLUSH_S:
            self._fh.flush()
            self._flushed, self._dirty = now, False

    def close(self) -> None:
        self._fh.close()


def read_run_log(path: Path) -> dict[str, Array]:
    """The run log as columns; a partial last line (a process killed mid-write) is dropped."""
    text = path.read_text(encoding="ascii", errors="replace")
    lines = text.split("\n")
    header = lines[0].split(",")
    rows = []
    for line in lines[1:-1]:  # the last piece is "" or a line cut mid-write (even mid-number): never used
        parts = line.split(",")
        if len(parts) != len(header):
            continue  # the cut last line (or an empty one)
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            continue
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}
