"""Regenerate docs/performance.md and docs/perf_*.png: LPV-MPC against the NMPC, scaling, throughput, GC pauses.

    .venv/bin/python scripts/perf_report.py            # the whole report (~5-10 min on 2 cores), into docs/
    .venv/bin/python scripts/perf_report.py --quick    # a smoke run in seconds, into runs/perf-quick/

Everything is measured in this one process and run (wall-clock figures on a shared machine are noisy: compare
within a report, not across reports). Nothing here is asserted; tests/test_bench.py checks the properties.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import gc
import os
import platform
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PROCESS_COST_DOC = ROOT / "docs" / "process_cost.md"
"""The process-cost section (scripts/process_cost.py, measured on its own: real-time processes), kept verbatim."""
sys.path.insert(0, str(ROOT))

import perf_sections as sections  # noqa: E402  (scripts/ is on sys.path: this file's own folder)

from autopilot.bench import (  # noqa: E402
    DEADLINE_US,
    CompareCase,
    bench_one,
    bench_settings,
    compare,
    compare_one,
    default_cases,
    nmpc_available,
    tick_allocations,
    tick_stats,
    with_ratios,
)
from autopilot.control.factory import Kind, mpc_settings  # noqa: E402
from autopilot.control.mpc import Backend, LpvMpc  # noqa: E402
from autopilot.model.lpv import RemusLpv  # noqa: E402
from autopilot.model.state import TRACKED  # noqa: E402
from autopilot.model.vehicle import Vehicle  # noqa: E402
from autopilot.replay import Window, closed_loop, load_scenario, replay_windows, scenario_controller  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Plan:
    """What one report runs."""

    compare_s: float | None  # None: the whole 80 s paper scenario
    horizons: tuple[int, ...]
    replay_repeats: int  # replays of each window per horizon up to N = 30; one above
    replay_ticks: int | None  # timed ticks of each window (None: the whole window)
    trajectory_ticks: int  # closed-loop ticks (from 10 s on) for the NMPC, fleet and memory measurements
    nmpc_horizons: tuple[int, ...]
    nmpc_ticks: int
    fleet: tuple[int, ...]
    fleet_ticks: int
    run_lengths_s: tuple[float, ...]
    proc_lengths_s: tuple[float, ...]
    gc_s: float | None


FULL = Plan(
    compare_s=None,
    horizons=(5, 10, 20, 30, 50, 75, 100),
    replay_repeats=3,
    replay_ticks=None,
    trajectory_ticks=2600,
    nmpc_horizons=(5, 10, 20, 50),
    nmpc_ticks=400,
    fleet=(1, 4, 16),
    fleet_ticks=2000,
    run_lengths_s=(20, 40, 80, 160),
    proc_lengths_s=(10, 20),
    gc_s=None,
)
QUICK = Plan(
    compare_s=2.0,
    horizons=(5, 10, 20),
    replay_repeats=1,
    replay_ticks=100,
    trajectory_ticks=1100,
    nmpc_horizons=(5, 10),
    nmpc_ticks=50,
    fleet=(1, 4),
    fleet_ticks=200,
    run_lengths_s=(2, 4),
    proc_lengths_s=(2,),
    gc_s=4.0,
)


def _stats(us: Sequence[float] | np.ndarray) -> dict[str, float]:
    return tick_stats(np.asarray(us, dtype=np.float64))


# ----------------------------------------------------------------------------------------------------------
# Measurements


def trajectory(plan: Plan) -> tuple[Vehicle, np.ndarray, np.ndarray, list[Window]]:
    """The paper scenario's LPV-MPC closed loop (autopilot.replay): states and references from 10 s on, and the
    bench's replay windows of the same run."""
    data = load_scenario()
    run = closed_loop(data, scenario_controller(data, Kind.LPV_MPC))
    start = round(10.0 / data.dt_s)
    sel = slice(start, start + plan.trajectory_ticks)
    return data.vehicle, run.states[sel], run.refs[sel], replay_windows(data, run)


def horizon_scaling(plan: Plan, vehicle: Vehicle, windows: list[Window]) -> list[dict[str, Any]]:
    """LPV-MPC tick (`autopilot bench`'s replay windows) against N, each backend; condensed formulation only."""
    data = load_scenario()
    rows = []
    for w in windows:
        for n in plan.horizons:
            repeats = plan.replay_repeats if n <= 30 else 1
            for b in Backend:
                row = bench_one(vehicle, w, bench_settings(data, b, n), repeats, plan.replay_ticks)
                rows.append(row)
                print(f"  {w.name:<11} N={n:3d} {row['backend']:<8} p50 {row['p50_us']:9.1f} µs", file=sys.stderr)
    return rows


def nmpc_scaling(plan: Plan, vehicle: Vehicle, states: np.ndarray, refs: np.ndarray) -> list[dict[str, Any]]:
    """NMPC solve time against N on the same replayed states (warm-started tick to tick)."""
    if not nmpc_available():
        return []
    from autopilot.control.nmpc import Nmpc

    rows = []
    for n in plan.nmpc_horizons:
        nmpc = Nmpc(vehicle, mpc_settings(vehicle, {"horizon": n}))
        nmpc.reset(np.array([0.0, 0.0, 3.0]))
        for k in range(5):
            nmpc.step(states[k], refs[k])
        nmpc.reset(np.array([0.0, 0.0, 3.0]))
        total = np.zeros(plan.nmpc_ticks)
        for k in range(plan.nmpc_ticks):
            t0 = time.perf_counter_ns()
            nmpc.step(states[k], refs[k])
            total[k] = (time.perf_counter_ns() - t0) / 1e3
        rows.append({"N": n, **_stats(total), "failures": nmpc.failures})
        print(f"  nmpc N={n:3d} p50 {rows[-1]['p50_us']:9.1f} µs", file=sys.stderr)
    return rows


def fleet_scaling(plan: Plan, vehicle: Vehicle, states: np.ndarray, refs: np.ndarray) -> list[dict[str, Any]]:
    """K LpvMpc instances (GI, N = 10) ticked in one loop, each on its own stretch of the replayed states."""
    rows = []
    n = plan.fleet_ticks
    for count in plan.fleet:
        settings = mpc_settings(vehicle, {"backend": Backend.GI})
        fleet = [LpvMpc(RemusLpv(vehicle), settings, TRACKED) for _ in range(count)]
        offsets = [(37 * j) % max(len(states) - n, 1) for j in range(count)]
        for mpc in fleet:
            mpc.reset(np.array([0.0, 0.0, 3.0]))
            mpc.step(states[0, :9], refs[0])
        loop = np.zeros(n)
        for k in range(n):
            t0 = time.perf_counter_ns()
            for mpc, off in zip(fleet, offsets, strict=True):
                mpc.step(states[off + k, :9], refs[off + k])
            loop[k] = (time.perf_counter_ns() - t0) / 1e3
        rows.append({"vehicles": count, **_stats(loop), "per_vehicle_p50_us": float(np.percentile(loop, 50)) / count})
        print(f"  fleet {count:2d}: loop p50 {rows[-1]['p50_us']:9.1f} µs", file=sys.stderr)
    return rows


def throughput_in_process(plan: Plan) -> list[dict[str, Any]]:
    """Simulated seconds per wall second of run_in_process (LPV-MPC) against the run length."""
    from sitl.runner import run_in_process
    from sitl.scenario import load_scenario

    scenario = load_scenario("paper")
    run_in_process(dataclasses.replace(scenario, duration_s=0.5), Kind.LPV_MPC, progress=False)  # warm-up
    rows = []
    for length in plan.run_lengths_s:
        t0 = time.perf_counter()
        run_in_process(dataclasses.replace(scenario, duration_s=length), Kind.LPV_MPC, progress=False)
        wall = time.perf_counter() - t0
        rows.append({"sim_s": length, "wall_s": wall, "sim_per_wall": length / wall})
        print(f"  in-process {length:5.0f} s: {wall:6.2f} s wall", file=sys.stderr)
    return rows


def throughput_processes(plan: Plan) -> list[dict[str, Any]]:
    """The lockstep SITL + autopilot process pair: simulated s per wall s of the run and of the whole call."""
    from sitl.procrun import run_processes
    from sitl.scenario import load_scenario

    scenario = load_scenario("paper")
    rows = []
    for length in plan.proc_lengths_s:
        with tempfile.TemporaryDirectory(prefix="perf-proc-") as tmp:
            t0 = time.perf_counter()
            res = run_processes(scenario, Kind.LPV_MPC, Path(tmp), duration_s=length)
            total = time.perf_counter() - t0
        rows.append(
            {
                "sim_s": length,
                "run_wall_s": res.wall_s,
                "total_wall_s": total,
                "sim_per_wall": length / res.wall_s,
                "sim_per_total_wall": length / total,
                "ok": all(rc == 0 for rc in res.returncodes.values()),
            }
        )
        print(f"  processes {length:5.0f} s: {res.wall_s:6.2f} s run, {total:6.2f} s total", file=sys.stderr)
    return rows


def hot_loop_memory(vehicle: Vehicle, states: np.ndarray, refs: np.ndarray) -> list[dict[str, Any]]:
    """tracemalloc over 1000 LpvMpc.step ticks (N = 10) per backend: net bytes left per tick, transient peak."""
    rows = []
    for b in Backend:
        mpc = LpvMpc(RemusLpv(vehicle), mpc_settings(vehicle, {"backend": b}), TRACKED)
        mpc.reset(np.array([0.0, 0.0, 3.0]))
        net, peak = tick_allocations(lambda k, m=mpc: m.step(states[k, :9], refs[k]), range(100), range(100, 1100))
        rows.append({"backend": b.value, "net_bytes_per_tick": net, "peak_bytes": peak})
    return rows


def nmpc_tolerance(plan: Plan) -> list[dict[str, Any]]:
    """The closed-loop NMPC with a tighter IPOPT tolerance (1e-8, 100 iterations) than the comparison's 1e-6."""
    if not nmpc_available():
        return []
    from autopilot.control.factory import build_controller
    from autopilot.control.nmpc import Nmpc, NmpcController, NmpcOptions
    from sitl.runner import scenario_vehicle
    from sitl.scenario import load_scenario

    scenario = load_scenario("paper")
    vehicle = scenario_vehicle(scenario)
    sup = build_controller(Kind.NMPC, vehicle, scenario.controller)
    settings = mpc_settings(vehicle, scenario.controller.get("mpc"))
    sup.main = NmpcController(Nmpc(vehicle, settings, NmpcOptions(tol=1e-8, max_iter=100)))
    row = compare_one(CompareCase(Kind.NMPC), plan.compare_s, controller=sup)
    print(f"  nmpc tol 1e-8: p50 {row['p50_us']:.0f} µs", file=sys.stderr)
    return [{"tol": 1e-8, "max_iter": 100, **row}]


def gc_study(plan: Plan) -> list[dict[str, Any]]:
    """The LPV-MPC (GI) paper run with the collector as is, frozen after warm-up, and off."""
    rows = []
    for mode in ("default", "freeze", "off"):
        r = compare_one(CompareCase(Kind.LPV_MPC, Backend.GI), plan.gc_s, mode)
        rows.append({"gc_mode": mode, **{k: r[k] for k in ("p50_us", "p99_us", "p999_us", "max_us")}, "gc": r["gc"]})
        print(f"  gc {mode}: {r['gc']['count']} collections, max {r['gc']['max_us']:.0f} µs", file=sys.stderr)
    return rows


# ----------------------------------------------------------------------------------------------------------
# Figures


def plot_ticks(rows: list[dict[str, Any]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in rows:
        us = np.sort(r["tick_us"])
        label = r["controller"] if r["backend"] is None else f"{r['controller']}/{r['backend']}"
        ax.plot(us, 1.0 - np.arange(us.size) / us.size, label=label)
    ax.axvline(DEADLINE_US, color="k", ls="--", lw=0.8, label="10 ms deadline")
    ax.set(xscale="log", yscale="log", xlabel="tick time (µs)", ylabel="fraction of ticks ≥ t")
    ax.set_title("Closed-loop paper scenario: tick-time exceedance")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_horizon(rows: list[dict[str, Any]], nmpc_rows: list[dict[str, Any]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    for b in Backend:
        free = [r for r in rows if r["backend"] == b.value and r["window"] == "free"]
        con = [r for r in rows if r["backend"] == b.value and r["window"] == "constrained"]
        line = ax.plot([r["N"] for r in free], [r["p50_us"] for r in free], "o-", label=f"{b.value} free p50")[0]
        act = [(r["N"], r["p99_active_us"]) for r in con if r["p99_active_us"] is not None]
        if act:
            n, us = zip(*act, strict=True)
            ax.plot(n, us, "x:", color=line.get_color(), label=f"{b.value} constrained p99 act")
    if nmpc_rows:
        n = [r["N"] for r in nmpc_rows]
        ax.plot(n, [r["p50_us"] for r in nmpc_rows], "s-", color="k", label="nmpc p50")
        ax.plot(n, [r["p99_us"] for r in nmpc_rows], "+:", color="k", label="nmpc p99")
    ax.axhline(DEADLINE_US, color="r", ls="--", lw=0.8, label="10 ms deadline")
    ax.set(xscale="log", yscale="log", xlabel="horizon N (steps of 10 ms)", ylabel="tick time (µs)")
    ax.set_title("Tick cost against horizon: free window p50, constrained window p99 over active ticks")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fleet_and_throughput(fleet: list[dict[str, Any]], inproc: list[dict[str, Any]], path: Path) -> None:
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    k = [r["vehicles"] for r in fleet]
    a1.plot(k, [r["p50_us"] for r in fleet], "o-", label="loop p50")
    a1.plot(k, [r["p99_us"] for r in fleet], "x:", label="loop p99")
    a1.axhline(DEADLINE_US, color="r", ls="--", lw=0.8, label="10 ms deadline")
    a1.set(xscale="log", yscale="log", xlabel="LpvMpc instances in one loop", ylabel="loop time per tick (µs)")
    a1.set_title("Vehicles per process (GI, N = 10)")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    s = [r["sim_s"] for r in inproc]
    a2.plot(s, [r["wall_s"] for r in inproc], "o-", label="measured")
    slope = sum(r["wall_s"] for r in inproc) / sum(s)
    a2.plot(s, [slope * v for v in s], "k:", label="proportional fit")
    a2.set(xlabel="simulated time (s)", ylabel="wall time (s)")
    a2.set_title("In-process runner (LPV-MPC)")
    a2.grid(True, alpha=0.3)
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------------------
# Report (the sections are scripts/perf_sections.py)


def write_report(out_dir: Path, data: dict[str, Any], plan: Plan, elapsed_s: float) -> None:
    duration = "the whole 80 s (8000 ticks)" if plan.compare_s is None else f"the first {plan.compare_s:g} s only"
    gc_duration = "80 s" if plan.gc_s is None else f"{plan.gc_s:g} s"
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Performance: LPV-MPC against nonlinear MPC, scaling, throughput",
        "",
        f"<!-- Generated by scripts/perf_report.py{' --quick' if plan is QUICK else ''}; do not edit by hand. -->",
        "",
        f"Generated {now} on {platform.machine()} with {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"in {elapsed_s / 60:.1f} min. The machine is shared with other jobs: compare figures within this report, "
        "not across reports. Regenerate with `.venv/bin/python scripts/perf_report.py` (`--quick` for a smoke "
        "run). The NMPC (`autopilot/control/nmpc.py`, CasADi + IPOPT, optional extra `bench`) solves the same "
        "problem as "
        "the LPV-MPC without the quasi-LPV step: the plant's 9-state dynamics symbolically, forward Euler at "
        "10 ms, eq. 21 cost, |Δu| ≤ Δu_max and absolute limits, multiple shooting, warm-started from the "
        "shifted previous solution (primal and dual), IPOPT with MUMPS, tol 1e-6, at most 50 iterations.",
        "",
        "![tick-time exceedance](perf_ticks.png)",
        "",
        *sections.compare_section(data["compare"], duration),
        *sections.compare_windows_section(data["compare"]),
        *sections.tolerance_section(data["nmpc_tol"], data["compare"]),
        *sections.horizon_section(data["horizon"], data["nmpc_horizon"]),
        *sections.fleet_section(data["fleet"], plan.fleet_ticks),
        *sections.throughput_section(data["inproc"], data["procs"]),
        *sections.gc_section(data["gc"], data["compare"], data["memory"], f"{duration}; GI study over {gc_duration}"),
        *(["", *PROCESS_COST_DOC.read_text().splitlines()] if PROCESS_COST_DOC.exists() else []),
    ]
    (out_dir / "performance.md").write_text("\n".join(lines))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="a fast smoke run (seconds), written to runs/perf-quick/")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: docs/, --quick: runs/perf-quick)")
    p.add_argument("--no-processes", action="store_true", help="skip the process-pair throughput")
    args = p.parse_args(argv)
    plan = QUICK if args.quick else FULL
    out_dir = args.out if args.out is not None else ROOT / ("runs/perf-quick" if args.quick else "docs")
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    print("comparison (closed loop) ...", file=sys.stderr)
    rows = compare(plan.compare_s, default_cases(with_nmpc=nmpc_available()))
    data: dict[str, Any] = {"compare": with_ratios(rows)}
    print("replay trajectory ...", file=sys.stderr)
    vehicle, states, refs, windows = trajectory(plan)
    data["horizon"] = horizon_scaling(plan, vehicle, windows)
    data["nmpc_horizon"] = nmpc_scaling(plan, vehicle, states, refs)
    data["fleet"] = fleet_scaling(plan, vehicle, states, refs)
    data["inproc"] = throughput_in_process(plan)
    data["procs"] = [] if args.no_processes else throughput_processes(plan)
    data["nmpc_tol"] = nmpc_tolerance(plan)
    data["memory"] = hot_loop_memory(vehicle, states, refs)
    data["gc"] = gc_study(plan)
    gc.collect()
    plot_ticks(data["compare"], out_dir / "perf_ticks.png")
    plot_horizon(data["horizon"], data["nmpc_horizon"], out_dir / "perf_horizon.png")
    plot_fleet_and_throughput(data["fleet"], data["inproc"], out_dir / "perf_fleet_throughput.png")
    write_report(out_dir, data, plan, time.perf_counter() - t0)
    print(f"wrote {out_dir / 'performance.md'} and perf_*.png in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
