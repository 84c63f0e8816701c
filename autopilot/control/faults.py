"""QP solvers that fail on purpose (debug fault injection: --inject-solver-failure-every and
--inject-deadline-overrun-every exercise the MPC's fallbacks)."""

from __future__ import annotations

import math
import time

import numpy as np

from autopilot.control.base import Array
from autopilot.control.qp import QpResult, QpSolver, SolveStatus


class FailingSolver:
    """A QpSolver whose every `every`-th solve reports FAILED (fault injection; the MPC must fall back)."""

    def __init__(self, inner: QpSolver, every: int) -> None:
        self.inner, self.every, self.calls, self.failed = inner, every, 0, 0

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        self.calls += 1
        if self.calls % self.every == 0:
            self.failed += 1
            return QpResult(np.full_like(f, np.nan), SolveStatus.FAILED, 0, math.nan, 0)
        return self.inner.solve(H, f, lb_box, ub_box, lb_cum, ub_cum, warm)


INJECTED_DEADLINE_US = 2000.0
"""The MPC solve budget (µs) set by --inject-deadline-overrun-every when the settings have none."""


class SlowSolver:
    """A QpSolver whose every `every`-th solve takes longer than `deadline_us` (fault injection: the MPC must
    see a deadline overrun and fall back). The solution itself is the inner solver's."""

    def __init__(self, inner: QpSolver, every: int, deadline_us: float) -> None:
        self.inner, self.every, self.deadline_us, self.calls, self.slowed = inner, every, deadline_us, 0, 0

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        self.calls += 1
        result = self.inner.solve(H, f, lb_box, ub_box, lb_cum, ub_cum, warm)
        if self.calls % self.every == 0:
            self.slowed += 1
            time.sleep(1.5e-6 * self.deadline_us)  # 1.5 x the budget
        return result
