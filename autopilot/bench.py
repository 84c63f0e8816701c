"""`autopilot bench`: cost of one LPV-MPC controller tick (schedule + condense + QP), per backend and horizon.

The states and references come from a closed-loop LPV-MPC run of the paper scenario (in-process, nominal
settings); every backend/horizon pair then replays the same ticks, so the figures are comparable within one
run. Wall-clock figures on a shared machine are noisy: compare ratios from one run, not across runs.
"""

from __future__ import annotations

import argparse
import gc
import json
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from autopilot.control import Array
from autopilot.controllers import mpc_settings
from autopilot.lpv import RemusLpv
from autopilot.mpc import Backend, LpvMpc
from autopilot.state import TRACKED
from autopilot.vehicle import Vehicle


def _trajectory(ticks: int) -> tuple[Vehicle, Array, Array]:
    # Imported here: the trajectory is produced by the simulator, which the autopilot does not need at run time.
    from autopilot.controllers import Kind
    from sitl.runner import run_in_process, scenario_vehicle
    from sitl.scenario import load_scenario

    scenario = load_scenario("paper")
    res = run_in_process(scenario, Kind.LPV_MPC, progress=False)
    start = int(10.0 / 0.01)
    return scenario_vehicle(scenario), res.log.states[start : start + ticks], res.log.refs[start : start + ticks]


def bench_one(vehicle: Vehicle, states: Array, refs: Array, backend: Backend, horizon: int) -> dict[str, Any]:
    settings = mpc_settings(vehicle, {"backend": backend, "horizon": horizon})
    mpc = LpvMpc(RemusLpv(vehicle), settings, TRACKED)
    mpc.reset(np.array([0.0, 0.0, 3.0]))
    for k in range(20):  # compile / warm caches
        mpc.step(states[k, :9], refs[k])
    mpc.reset(np.array([0.0, 0.0, 3.0]))
    n = len(states)
    total, build, solve = np.zeros(n), np.zeros(n), np.zeros(n)
    gc_was = gc.isenabled()
    gc.disable()  # measured separately by the hot-loop discipline work; keep the tick figures about the tick
    try:
        for k in range(n):
            t0 = time.perf_counter_ns()
            out = mpc.step(states[k, :9], refs[k])
            total[k] = (time.perf_counter_ns() - t0) / 1e3
            build[k], solve[k] = out.build_us, out.solve_us
    finally:
        if gc_was:
            gc.enable()
    return {
        "backend": backend.name.lower(),
        "N": horizon,
        "ticks": n,
        "p50_us": float(np.percentile(total, 50)),
        "p99_us": float(np.percentile(total, 99)),
        "max_us": float(np.max(total)),
        "build_p50_us": float(np.percentile(build, 50)),
        "solve_p50_us": float(np.percentile(solve, 50)),
        "failures": mpc.failures,
    }


def main_bench(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="autopilot bench", description=__doc__)
    p.add_argument("--json", action="store_true", help="print a JSON list, one object per backend and horizon")
    p.add_argument("--ticks", type=int, default=2000, help="ticks per measurement (>= 2000 recommended)")
    p.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 50])
    p.add_argument("--backends", nargs="+", default=[b.name.lower() for b in Backend])
    args = p.parse_args(argv)
    vehicle, states, refs = _trajectory(args.ticks)
    rows = [bench_one(vehicle, states, refs, Backend[b.upper()], n) for b in args.backends for n in args.horizons]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"LPV-MPC tick over {len(states)} ticks of the paper scenario (all constraints; µs)")
    print(f"{'backend':<9} {'N':>3} {'p50':>8} {'p99':>8} {'max':>8} {'build p50':>10} {'solve p50':>10} {'fail':>5}")
    for r in rows:
        print(
            f"{r['backend']:<9} {r['N']:>3} {r['p50_us']:>8.1f} {r['p99_us']:>8.1f} {r['max_us']:>8.1f} "
            f"{r['build_p50_us']:>10.1f} {r['solve_p50_us']:>10.1f} {r['failures']:>5}"
        )
    return 0
