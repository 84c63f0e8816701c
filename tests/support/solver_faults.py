"""QP solvers that fail on purpose, and the autopilot launcher that flies with them (the fault tests start
`python -m tests.support.solver_faults [--solver-failure-every N] [--deadline-overrun-every N] AUTOPILOT-ARGS`).

Test doubles: they exercise the MPC's fallbacks (a FAILED solve, a deadline overrun) in a real process, through
the autopilot's one debug hook (AppConfig.configure_controller), so none of them lives in the product."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from autopilot.cli import main as autopilot_main
from autopilot.control.base import Supervisor
from autopilot.control.factory import MpcController
from autopilot.control.qp import QpResult, SolveStatus
from autopilot.shutdown import exit_code


class FailingSolver:
    """A QP solver (condensed or stage-wise: the arguments pass through) whose every `every`-th solve reports
    FAILED (fault injection; the MPC must fall back)."""

    def __init__(self, inner: Any, every: int) -> None:
        self.inner, self.every, self.calls, self.failed = inner, every, 0, 0

    @property
    def rescues(self) -> int:
        return int(getattr(self.inner, "rescues", 0))

    def solve(self, *args: Any) -> QpResult:
        self.calls += 1
        if self.calls % self.every == 0:
            self.failed += 1
            return QpResult(np.full(1, np.nan), SolveStatus.FAILED, 0, math.nan, 0)
        result: QpResult = self.inner.solve(*args)
        return result


INJECTED_DEADLINE_US = 2000.0
"""The MPC solve budget (µs) set by --deadline-overrun-every when the settings have none."""


class SlowSolver:
    """A QP solver (condensed or stage-wise) whose every `every`-th solve takes longer than `deadline_us`
    (fault injection: the MPC must see a deadline overrun and fall back). The solution itself is the inner
    solver's."""

    def __init__(self, inner: Any, every: int, deadline_us: float) -> None:
        self.inner, self.every, self.deadline_us, self.calls, self.slowed = inner, every, deadline_us, 0, 0

    @property
    def rescues(self) -> int:
        return int(getattr(self.inner, "rescues", 0))

    def solve(self, *args: Any) -> QpResult:
        self.calls += 1
        result: QpResult = self.inner.solve(*args)
        if self.calls % self.every == 0:
            self.slowed += 1
            time.sleep(1.5e-6 * self.deadline_us)  # 1.5 x the budget
        return result


def inject(ctrl: Supervisor, failure_every: int, overrun_every: int) -> None:
    """Wrap the MPC's QP solver of `ctrl` (a PID has none): every `failure_every`-th solve FAILED, every
    `overrun_every`-th slower than the deadline (INJECTED_DEADLINE_US if the settings have none); 0: never."""
    if not isinstance(ctrl.main, MpcController):
        return
    mpc = ctrl.main.mpc

    # The solver the tick runs: a RICCATI controller keeps its stage-wise solve (wrap_solver would condense).
    def wrap(make: Callable[[Any], Any]) -> None:
        if not mpc.wrap_stagewise(make):
            mpc.wrap_solver(make)

    if failure_every > 0:
        wrap(lambda inner: FailingSolver(inner, failure_every))
    if overrun_every > 0:
        if mpc.settings.deadline_us is None:
            mpc.settings = replace(mpc.settings, deadline_us=INJECTED_DEADLINE_US)
        budget = mpc.settings.deadline_us
        assert budget is not None
        wrap(lambda inner: SlowSolver(inner, overrun_every, budget))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="solver_faults", description="the autopilot with QP faults injected")
    p.add_argument("--solver-failure-every", type=int, default=0, metavar="N")
    p.add_argument("--deadline-overrun-every", type=int, default=0, metavar="N")
    args, rest = p.parse_known_args(sys.argv[1:] if argv is None else argv)
    every, slow = args.solver_failure_every, args.deadline_overrun_every
    return autopilot_main(rest, configure_controller=lambda ctrl: inject(ctrl, every, slow))


if __name__ == "__main__":
    sys.exit(exit_code(main()))
