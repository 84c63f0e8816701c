"""DAQP called three ways on the QPs `autopilot bench` replays, side by side (issue 17), with GI for scale.

    .venv/bin/python scripts/daqp_calls.py [--horizons 10 30 100] [--rounds 3]

- ``model-update``: a persistent daqp.Model, set up once, then ``update(H=, f=, bupper=, blower=)`` and
  ``solve()`` each tick (hot start: DAQP keeps the last active set): the project's backend before issue 17;
- ``cold``: one ``daqp.solve`` call per tick from an empty active set;
- ``cold+dual_start``: one ``daqp.solve`` call per tick with ``dual_start`` = the previous tick's multipliers
  (autopilot.control.qp.DaqpSolver since issue 17).

The QPs are recorded once per window and N from the GI controller replaying the window (the same ticks as the
bench); each variant then solves the recorded sequence in order, ``--rounds`` times interleaved, and a tick's
time is the least of its rounds (µs, solve call only). Solutions are checked against GI's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import daqp
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from autopilot.bench import bench_settings  # noqa: E402
from autopilot.control.factory import mpc_settings  # noqa: E402
from autopilot.control.gi import GiSolver  # noqa: E402
from autopilot.control.mpc import Backend, LpvMpc  # noqa: E402
from autopilot.control.qp import DaqpSolver, QpResult, QpSolver, cumulative_matrix  # noqa: E402
from autopilot.model.lpv import RemusLpv  # noqa: E402
from autopilot.model.state import TRACKED  # noqa: E402
from autopilot.replay import Window, load_scenario, replay_windows  # noqa: E402

Problem = tuple[np.ndarray, ...]


def record(window: Window, horizon: int) -> list[Problem]:
    """The QPs (H, f, lb_box, ub_box, lb_cum, ub_cum) of the window's timed ticks, GI backend."""
    data = load_scenario()
    s = mpc_settings(data.vehicle, bench_settings(data, Backend.GI, horizon))
    mpc = LpvMpc(RemusLpv(data.vehicle), s, TRACKED, solver=GiSolver(3, horizon))
    problems: list[Problem] = []

    class Recorder:
        def __init__(self, inner: QpSolver) -> None:
            self.inner = inner

        def solve(self, *args: Any) -> QpResult:
            problems.append(tuple(np.array(a) for a in args[:6]))
            return self.inner.solve(*args)

    mpc.wrap_solver(Recorder)
    mpc.reset(window.u_prev)
    for k in range(window.states.shape[0]):
        mpc.step(window.states[k], window.refs[k])
    return problems[window.lead :]


class ModelUpdate:
    def __init__(self, nu: int, horizon: int) -> None:
        n = nu * horizon
        self.T, self.bu, self.bl = cumulative_matrix(nu, horizon), np.zeros(2 * n), np.zeros(2 * n)
        self.model: daqp.Model | None = None

    def solve(self, H: np.ndarray, f: np.ndarray, *b: np.ndarray) -> np.ndarray:
        n = f.size
        self.bl[:n], self.bu[:n], self.bl[n:], self.bu[n:] = b
        if self.model is None:
            self.model = daqp.Model()
            self.model.settings = {"primal_tol": 1e-6, "iter_limit": 1000}
            self.model.setup(H, f, self.T, self.bu, self.bl, np.zeros(2 * n, dtype=np.int32))
        else:
            self.model.update(H=H, f=f, bupper=self.bu, blower=self.bl)
        return np.asarray(self.model.solve()[0])


class Cold:
    def __init__(self, nu: int, horizon: int) -> None:
        n = nu * horizon
        self.T, self.bu, self.bl = cumulative_matrix(nu, horizon), np.zeros(2 * n), np.zeros(2 * n)
        self.sense = np.zeros(2 * n, dtype=np.int32)

    def solve(self, H: np.ndarray, f: np.ndarray, *b: np.ndarray) -> np.ndarray:
        n = f.size
        self.bl[:n], self.bu[:n], self.bl[n:], self.bu[n:] = b
        self.sense[:] = 0
        return np.asarray(daqp.solve(H, f, self.T, self.bu, self.bl, self.sense, primal_tol=1e-6, iter_limit=1000)[0])


class Project:
    def __init__(self, solver: QpSolver) -> None:
        self.solver = solver

    def solve(self, *p: np.ndarray) -> np.ndarray:
        return np.array(self.solver.solve(*p, None).x)


VARIANTS = {
    "model-update": ModelUpdate,
    "cold": Cold,
    "cold+dual_start": lambda nu, n: Project(DaqpSolver(nu, n)),
    "gi": lambda nu, n: Project(GiSolver(nu, n)),
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--horizons", type=int, nargs="+", default=[10, 30, 100])
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args(argv)
    print(f"{'window':<12} {'N':>3} {'variant':<16} {'p50':>9} {'p99':>9} {'max |x - gi|':>13}")
    for w in replay_windows():
        for n in args.horizons:
            problems = record(w, n)
            times = {v: np.full((args.rounds, len(problems)), np.inf) for v in VARIANTS}
            xs: dict[str, list[np.ndarray]] = {v: [] for v in VARIANTS}
            for r in range(args.rounds):
                for name, make in VARIANTS.items():
                    solver = make(3, n)
                    for k, prob in enumerate(problems):
                        t0 = time.perf_counter_ns()
                        x = solver.solve(*prob)
                        times[name][r, k] = (time.perf_counter_ns() - t0) / 1e3
                        if r == 0:
                            xs[name].append(x)
            ref = np.array(xs["gi"])
            for name in VARIANTS:
                t = times[name].min(axis=0)
                err = float(np.max(np.abs(np.array(xs[name]) - ref)))
                print(
                    f"{w.name:<12} {n:>3} {name:<16} {np.percentile(t, 50):>9.1f} {np.percentile(t, 99):>9.1f} "
                    f"{err:>13.1e}"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
