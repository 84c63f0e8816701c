"""The run log: preallocated arrays written once per tick, saved as CSV (one row per tick).

``inputs`` are the controller's commands at t; ``actual`` are the actuator positions the plant held over
[t, t + dt] (the actuator model's output: slew-limited fins, lagged thrust). Travel and effort are measured on
``actual``; the command-side figures (increment limits, saturation of the command) on ``inputs``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from autopilot.control.base import Tick
from autopilot.model.state import INPUT_NAMES, NX, STATE_NAMES

Array = NDArray[np.float64]

ACTUAL_NAMES = tuple(f"actual_{name}" for name in INPUT_NAMES)

COLUMNS = (
    "t_s",
    *STATE_NAMES,
    "ref_u",
    "ref_q",
    "ref_r",
    *INPUT_NAMES,
    *ACTUAL_NAMES,
    "mode",
    "status",
    "fallback",
    "iterations",
    "cost",
    "active_constraints",
    "build_us",
    "solve_us",
    "tick_us",
)


@dataclass
class RunLog:
    n: int
    dt_s: float
    u_initial: Array = field(default_factory=lambda: np.zeros(3))
    """The command in force before the first tick (the reference of the first commanded increment)."""
    actual_initial: Array | None = None
    """The actuator positions before the first tick (None: ``u_initial``), the reference of the first travel."""
    k: int = 0

    def __post_init__(self) -> None:
        n = self.n
        self.t = np.zeros(n)
        self.states = np.zeros((n, NX))
        self.refs = np.zeros((n, 3))
        self.inputs = np.zeros((n, 3))
        self.actual = np.zeros((n, 3))
        self.mode = np.zeros(n, dtype=np.int8)
        self.status = np.zeros(n, dtype=np.int8)
        self.fallback = np.zeros(n, dtype=bool)
        self.iterations = np.zeros(n, dtype=np.int32)
        self.cost = np.zeros(n)
        self.active = np.zeros(n, dtype=np.int32)
        self.build_us = np.zeros(n)
        self.solve_us = np.zeros(n)
        self.tick_us = np.zeros(n)

    def record(self, t: float, x: Array, ref: Array, tick: Tick, tick_us: float, actual: Array) -> None:
        """Tick k: the true state at t, the references, the controller's tick and the positions held over the step."""
        k = self.k
        self.t[k] = t
        self.states[k] = x
        self.refs[k] = ref
        self.inputs[k] = tick.u
        self.actual[k] = actual
        self.mode[k] = tick.mode
        self.status[k] = tick.status
        self.fallback[k] = tick.fallback
        self.iterations[k] = tick.iterations
        self.cost[k] = tick.cost
        self.active[k] = tick.active_constraints
        self.build_us[k] = tick.build_us
        self.solve_us[k] = tick.solve_us
        self.tick_us[k] = tick_us
        self.k = k + 1

    def write_csv(self, path: Path) -> None:
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for k in range(self.k):
                w.writerow(
                    [f"{self.t[k]:.4f}"]
                    + [f"{v:.9g}" for v in self.states[k]]
                    + [f"{v:.9g}" for v in self.refs[k]]
                    + [f"{v:.9g}" for v in self.inputs[k]]
                    + [f"{v:.9g}" for v in self.actual[k]]
                    + [int(self.mode[k]), int(self.status[k]), int(self.fallback[k]), int(self.iterations[k])]
                    + [f"{self.cost[k]:.6g}", int(self.active[k])]
                    + [f"{self.build_us[k]:.1f}", f"{self.solve_us[k]:.1f}", f"{self.tick_us[k]:.1f}"]
                )


def read_csv(path: Path) -> dict[str, Array]:
    """Columns of a log.csv as float arrays (for plotting and tests)."""
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], np.array(rows[1:], dtype=float)
    return {name: body[:, i] for i, name in enumerate(head)}
