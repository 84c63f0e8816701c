"""`autopilot bench`: cost of one LPV-MPC controller tick (schedule + condense + QP), per backend and horizon.

The states and references come from a closed-loop LPV-MPC run of the paper scenario (in-process, nominal
settings); every backend/horizon pair then replays the same ticks, so the figures are comparable within one
run. Wall-clock figures on a shared machine are noisy: compare ratios from one run, not across runs.

`autopilot bench --compare` instead runs the paper scenario closed loop (in-process, noise-free, the scenario's
controller overrides) once per controller: LPV-MPC on each QP backend, the nonlinear MPC peer (CasADi + IPOPT,
optional extra `bench`) and the PID, and prints tick-time percentiles, 10 ms deadline misses, tracking RMSE and
the ratios against the NMPC.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import importlib.util
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot.control.base import Array, Supervisor
from autopilot.control.factory import Kind, build_controller, mpc_settings
from autopilot.control.mpc import Backend, LpvMpc
from autopilot.model.lpv import RemusLpv
from autopilot.model.state import TRACKED, TRACKED_NAMES
from autopilot.model.vehicle import Vehicle


def _trajectory(ticks: int) -> tuple[Vehicle, Array, Array]:
    # Imported here: the trajectory is produced by the simulator, which the autopilot does not need at run time.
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


DEADLINE_US = 10_000.0
"""The controller period (10 ms): a tick longer than this is a deadline miss."""


class GcPauses:
    """Wall time of every garbage-collector run while installed (gc.callbacks start/stop pairs), per generation."""

    def __init__(self) -> None:
        self.pauses_us: list[float] = []
        self.generations: list[int] = []
        self._t0 = 0

    def _callback(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter_ns()
        else:
            self.pauses_us.append((time.perf_counter_ns() - self._t0) / 1e3)
            self.generations.append(int(info["generation"]))

    def __enter__(self) -> GcPauses:
        gc.callbacks.append(self._callback)
        return self

    def __exit__(self, *exc: object) -> None:
        gc.callbacks.remove(self._callback)

    def summary(self) -> dict[str, Any]:
        """Count, total and max pause (µs), overall and per generation."""
        p, g = np.array(self.pauses_us), np.array(self.generations, dtype=np.int64)
        out: dict[str, Any] = {"count": int(p.size), "total_us": float(p.sum()), "max_us": float(p.max(initial=0.0))}
        for gen in range(3):
            sel = p[g == gen]
            out[f"gen{gen}"] = {"count": int(sel.size), "max_us": float(sel.max(initial=0.0))}
        return out


def tick_stats(tick_us: Array) -> dict[str, Any]:
    """p50, p99, p99.9 and max of the tick times (µs) and the ticks over the 10 ms deadline."""
    return {
        "p50_us": float(np.percentile(tick_us, 50)),
        "p99_us": float(np.percentile(tick_us, 99)),
        "p999_us": float(np.percentile(tick_us, 99.9)),
        "max_us": float(np.max(tick_us)),
        "deadline_misses": int(np.sum(tick_us > DEADLINE_US)),
    }


@dataclass(frozen=True)
class CompareCase:
    """One controller of the comparison: its kind and, for the LPV-MPC, the QP backend."""

    kind: Kind
    backend: Backend | None = None

    @property
    def label(self) -> str:
        return self.kind.value if self.backend is None else f"{self.kind.value}/{self.backend.value}"


def default_cases(with_nmpc: bool = True) -> list[CompareCase]:
    order = (Backend.GI, Backend.DAQP, Backend.OSQP, Backend.ANALYTIC)
    cases = [CompareCase(Kind.LPV_MPC, b) for b in order]
    return [*cases, *([CompareCase(Kind.NMPC)] if with_nmpc else []), CompareCase(Kind.PID)]


def compare_one(
    case: CompareCase, duration_s: float | None = None, gc_mode: str = "default", controller: Supervisor | None = None
) -> dict[str, Any]:
    """Closed-loop paper scenario with one controller: tick statistics (runner-measured) and RMSE on u, q, r.

    ``gc_mode``: "default" (the interpreter's), "freeze" (gc.freeze() after the warm-up: the objects built so
    far are never scanned again) or "off" (collector disabled for the measured run). ``controller``: use this
    one instead of building ``case`` from the scenario's overrides (e.g. an NMPC with other IPOPT options).
    """
    from sitl.runner import run_in_process, scenario_vehicle
    from sitl.scenario import load_scenario

    scenario = load_scenario("paper")
    vehicle = scenario_vehicle(scenario)
    overrides = {k: dict(v) if isinstance(v, dict) else v for k, v in scenario.controller.items()}
    if case.backend is not None:
        overrides["mpc"] = {**overrides.get("mpc", {}), "backend": case.backend}
    ctrl = controller if controller is not None else build_controller(case.kind, vehicle, overrides)
    # Warm-up on the same controller: compiled kernels loaded, solver workspaces touched (the run resets it).
    run_in_process(dataclasses.replace(scenario, duration_s=0.5), case.kind, controller=ctrl, progress=False)
    run = scenario if duration_s is None else dataclasses.replace(scenario, duration_s=duration_s)
    gc_was = gc.isenabled()
    if gc_mode == "freeze":
        gc.collect()
        gc.freeze()
    elif gc_mode == "off":
        gc.disable()
    try:
        with GcPauses() as pauses:
            res = run_in_process(run, case.kind, controller=ctrl, progress=False)
    finally:
        if gc_mode == "freeze":
            gc.unfreeze()
        if gc_was:
            gc.enable()
    log = res.log
    err = log.refs - log.states[:, list(TRACKED)]
    rmse = np.sqrt(np.mean(err**2, axis=0))
    mpc = overrides.get("mpc", {})
    return {
        "controller": case.kind.value,
        "backend": None if case.backend is None else case.backend.value,
        "N": int(mpc.get("horizon", 10)) if case.kind is not Kind.PID else 0,
        **tick_stats(log.tick_us),
        "rmse": {name: float(rmse[i]) for i, name in enumerate(TRACKED_NAMES)},
        "duration_s": float(log.n * log.dt_s),
        "ticks": int(log.n),
        "gc": pauses.summary(),
        "tick_us": log.tick_us.copy(),  # not in the JSON schema: for plots
    }


def nmpc_available() -> bool:
    return importlib.util.find_spec("casadi") is not None


def compare(
    duration_s: float | None = None, cases: Sequence[CompareCase] | None = None, gc_mode: str = "default"
) -> list[dict[str, Any]]:
    """All comparison rows, in one process and one run (compare ratios within the run)."""
    return [compare_one(c, duration_s, gc_mode) for c in (cases if cases is not None else default_cases())]


TARGETS = {"p50_speedup": 90.0, "p99_speedup": 50.0, "rmse_ratio_max": 1.1}
"""Issue 6: LPV-MPC p50 ≥ 90× and p99 ≥ 50× faster than the NMPC, RMSE within 1.1× of the NMPC's."""


def with_ratios(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Add "vs_nmpc": {p50_speedup, p99_speedup, rmse_ratio {u,q,r}} to every row (NMPC time / row time;
    row RMSE / NMPC RMSE), when an NMPC row is present."""
    ref = next((r for r in rows if r["controller"] == Kind.NMPC.value), None)
    if ref is None:
        return rows
    out = []
    for r in rows:
        ratios = {
            "p50_speedup": ref["p50_us"] / r["p50_us"],
            "p99_speedup": ref["p99_us"] / r["p99_us"],
            "rmse_ratio": {c: r["rmse"][c] / ref["rmse"][c] for c in TRACKED_NAMES},
        }
        out.append({**r, "vs_nmpc": ratios})
    return out


def format_compare(rows: list[dict[str, Any]]) -> str:
    """The comparison as a text table plus the issue's targets, met or missed, for each LPV-MPC backend."""
    r0 = rows[0]
    lines = [
        f"paper scenario, closed loop in-process, noise-free, {r0['duration_s']:.1f} s ({r0['ticks']} ticks at 10 ms)"
        f"; tick = controller step as timed by the runner (µs); deadline {DEADLINE_US / 1e3:.0f} ms",
        f"{'controller':<18} {'N':>3} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>8} {'miss':>5} "
        f"{'rmse u':>8} {'rmse q°/s':>9} {'rmse r°/s':>9} {'p50 ×':>7} {'p99 ×':>7} {'u ratio':>7} {'q ratio':>7} "
        f"{'r ratio':>7}",
    ]
    for r in rows:
        label = r["controller"] if r["backend"] is None else f"{r['controller']}/{r['backend']}"
        rm = r["rmse"]
        line = (
            f"{label:<18} {r['N']:>3} {r['p50_us']:>8.1f} {r['p99_us']:>8.1f} {r['p999_us']:>8.1f} "
            f"{r['max_us']:>8.1f} {r['deadline_misses']:>5} {rm['u']:>8.4f} {math.degrees(rm['q']):>9.4f} "
            f"{math.degrees(rm['r']):>9.4f}"
        )
        if "vs_nmpc" in r:
            v = r["vs_nmpc"]
            line += f" {v['p50_speedup']:>7.1f} {v['p99_speedup']:>7.1f}"
            line += "".join(f" {v['rmse_ratio'][c]:>7.2f}" for c in TRACKED_NAMES)
        lines.append(line)
    if any("vs_nmpc" in r for r in rows):
        lines.append(
            f"ratios: ×  = NMPC tick time / this tick time; ratio = this RMSE / NMPC RMSE. Targets: p50 × ≥ "
            f"{TARGETS['p50_speedup']:.0f}, p99 × ≥ {TARGETS['p99_speedup']:.0f}, every RMSE ratio ≤ "
            f"{TARGETS['rmse_ratio_max']}"
        )
        for r in rows:
            if r["controller"] != Kind.LPV_MPC.value:
                continue
            v = r["vs_nmpc"]
            checks = [
                ("p50", v["p50_speedup"] >= TARGETS["p50_speedup"]),
                ("p99", v["p99_speedup"] >= TARGETS["p99_speedup"]),
                *((f"rmse {c}", v["rmse_ratio"][c] <= TARGETS["rmse_ratio_max"]) for c in TRACKED_NAMES),
            ]
            verdict = ", ".join(f"{name} {'met' if ok else 'MISSED'}" for name, ok in checks)
            lines.append(f"  lpv-mpc/{r['backend']}: {verdict}")
    else:
        lines.append("no NMPC row (CasADi not installed: pip install '.[bench]'): no ratios")
    return "\n".join(lines)


def _schema_row(r: dict[str, Any]) -> dict[str, Any]:
    """The --json object: controller, backend (None but for the LPV-MPC), N (0 for the PID), tick figures, RMSE."""
    keys = ("controller", "backend", "N", "p50_us", "p99_us", "p999_us", "max_us", "deadline_misses", "rmse")
    return {k: r[k] for k in keys}


def main_compare(args: argparse.Namespace) -> int:
    cases = default_cases(with_nmpc=nmpc_available())
    rows = with_ratios(compare(args.duration, cases, args.gc))
    if args.json:
        print(json.dumps([_schema_row(r) for r in rows], indent=2))
        print(format_compare(rows).splitlines()[0], file=sys.stderr)  # what was run; stdout stays pure JSON
        return 0
    print(format_compare(rows))
    if args.gc != "default":
        print(f"garbage collector: {args.gc} during the measured runs")
    return 0


def main_bench(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="autopilot bench", description=__doc__)
    p.add_argument("--json", action="store_true", help="print a JSON list, one object per backend and horizon")
    p.add_argument("--ticks", type=int, default=2000, help="ticks per measurement (>= 2000 recommended)")
    p.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 50])
    p.add_argument("--backends", nargs="+", default=[b.name.lower() for b in Backend])
    p.add_argument(
        "--compare",
        action="store_true",
        help="closed-loop paper scenario: LPV-MPC (each backend) against the NMPC and the PID, tick times and RMSE",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="--compare: run only the first S s")
    p.add_argument(
        "--gc",
        choices=["default", "freeze", "off"],
        default="default",
        help="--compare: garbage collector during the measured runs (default: the interpreter's)",
    )
    args = p.parse_args(argv)
    if args.duration is not None and not args.duration > 0.0:
        p.error("--duration must be positive")
    if args.compare:
        return main_compare(args)
    vehicle, states, refs = _trajectory(args.ticks)
    rows = [bench_one(vehicle, states, refs, Backend[b.upper()], n) for b in args.backends for n in args.horizons]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"LPV-MPC tick over {len(states)} ticks of the paper scenario (all constraints; µs)")
    print(f"{'backend':<9} {'N':>3} {'p50':>8} {'p99':>8} {'max':>8} {'build p50':>10} {'solve p50':>10} {'fail':>5}")
    for r in rows:
        one_call = r["backend"] == Backend.GI.value
        build = f"{'–':>10}" if one_call else f"{r['build_p50_us']:>10.1f}"
        print(
            f"{r['backend']:<9} {r['N']:>3} {r['p50_us']:>8.1f} {r['p99_us']:>8.1f} {r['max_us']:>8.1f} "
            f"{build} {r['solve_p50_us']:>10.1f} {r['failures']:>5}"
        )
    if any(r["backend"] == Backend.GI.value for r in rows):
        print("gi: schedule, condensing and solve run as one compiled call, timed as the solve")
    return 0
