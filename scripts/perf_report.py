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
import math
import os
import platform
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from autopilot.bench import (  # noqa: E402
    DEADLINE_US,
    TARGETS,
    CompareCase,
    bench_one,
    bench_settings,
    compare,
    compare_one,
    default_cases,
    nmpc_available,
    tick_stats,
    with_ratios,
)
from autopilot.control.factory import Kind, mpc_settings  # noqa: E402
from autopilot.control.mpc import Backend, LpvMpc  # noqa: E402
from autopilot.model.lpv import RemusLpv  # noqa: E402
from autopilot.model.state import TRACKED  # noqa: E402
from autopilot.model.vehicle import Vehicle  # noqa: E402
from autopilot.replay import WINDOW_NAMES, Window, closed_loop, load_scenario, replay_windows, scenario_controller  # noqa: E402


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
        for k in range(100):
            mpc.step(states[k, :9], refs[k])
        gc.collect()
        tracemalloc.start()
        try:
            before, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            for k in range(100, 1100):
                mpc.step(states[k, :9], refs[k])
            after, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        rows.append({"backend": b.value, "net_bytes_per_tick": (after - before) / 1000, "peak_bytes": peak - before})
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
# Report


def _label(r: dict[str, Any]) -> str:
    return r["controller"] if r["backend"] is None else f"{r['controller']}/{r['backend']}"


def _compare_section(rows: list[dict[str, Any]], duration: str) -> list[str]:
    out = [
        "## LPV-MPC against the nonlinear MPC (`autopilot bench --compare`)",
        "",
        f"Paper scenario, closed loop, in-process, noise-free, {duration}, the scenario's `[controller.mpc]` "
        "overrides for both MPCs (N = 10, T_s = 10 ms, eq. 21 weights, same limits). Tick = the controller step "
        "as timed by the runner (µs), start-up supervisor included, garbage collector as the interpreter has it. "
        "× = NMPC time / this time; ratio = this RMSE / NMPC RMSE.",
        "",
        "| controller | p50 | p99 | p99.9 | max | misses > 10 ms | RMSE u (m/s) | RMSE q (°/s) | RMSE r (°/s) "
        "| p50 × | p99 × | u ratio | q ratio | r ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rm = r["rmse"]
        cells = [
            _label(r),
            f"{r['p50_us']:.0f}",
            f"{r['p99_us']:.0f}",
            f"{r['p999_us']:.0f}",
            f"{r['max_us']:.0f}",
            str(r["deadline_misses"]),
            f"{rm['u']:.4f}",
            f"{math.degrees(rm['q']):.3f}",
            f"{math.degrees(rm['r']):.3f}",
        ]
        v = r.get("vs_nmpc")
        cells += (
            [f"{v['p50_speedup']:.1f}", f"{v['p99_speedup']:.1f}", *(f"{v['rmse_ratio'][c]:.2f}" for c in "uqr")]
            if v
            else ["", "", "", "", ""]
        )
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    if not any("vs_nmpc" in r for r in rows):
        return [*out, "CasADi is not installed (`pip install '.[bench]'`): no NMPC row, no ratios.", ""]
    out += [
        f"Targets (issue 6): p50 × ≥ {TARGETS['p50_speedup']:.0f}, p99 × ≥ {TARGETS['p99_speedup']:.0f}, "
        f"every RMSE ratio ≤ {TARGETS['rmse_ratio_max']}.",
        "",
    ]
    for r in rows:
        if r["controller"] != Kind.LPV_MPC.value:
            continue
        v = r["vs_nmpc"]
        checks = [
            f"p50 {v['p50_speedup']:.1f}× ({'met' if v['p50_speedup'] >= TARGETS['p50_speedup'] else '**missed**'})",
            f"p99 {v['p99_speedup']:.1f}× ({'met' if v['p99_speedup'] >= TARGETS['p99_speedup'] else '**missed**'})",
        ]
        for c in "uqr":
            ok = v["rmse_ratio"][c] <= TARGETS["rmse_ratio_max"]
            checks.append(f"RMSE {c} {v['rmse_ratio'][c]:.2f} ({'met' if ok else '**missed**'})")
        out.append(f"- `{_label(r)}`: " + ", ".join(checks))
    return [*out, ""]


def _compare_windows_section(rows: list[dict[str, Any]]) -> list[str]:
    names = [w for w in WINDOW_NAMES if any(w in r["windows"] for r in rows)]
    if not names:
        return ["The replay windows lie beyond this run: no per-window figures.", ""]
    t0 = {w: next(r["windows"][w]["t0_s"] for r in rows if w in r["windows"]) for w in names}
    out = [
        "The same runs over the replay windows of `autopilot bench` ("
        + ", ".join(f"*{w}* {t0[w]:.1f}–{t0[w] + 5.0:.1f} s" for w in names)
        + "); act = fraction of the controller's ticks with an active row (the PID reports none), p99 act = "
        "p99 over those ticks (µs):",
        "",
        "| controller | " + " | ".join(f"{w} act | {w} p50 | {w} p99 | {w} p99 act" for w in names) + " |",
        "|---|" + "---|---|---|---|" * len(names),
    ]
    for r in rows:
        cells = [_label(r)]
        for w in names:
            s = r["windows"].get(w)
            cells.append(
                "– | – | – | –"
                if s is None
                else f"{s['active_fraction']:.2f} | {s['p50_us']:.0f} | {s['p99_us']:.0f} | {_act(s['p99_active_us'])}"
            )
        out.append("| " + " | ".join(cells) + " |")
    return [*out, ""]


def _tolerance_section(tol_rows: list[dict[str, Any]], compare_rows: list[dict[str, Any]]) -> list[str]:
    ref = next((r for r in compare_rows if r["controller"] == Kind.NMPC.value), None)
    if not tol_rows or ref is None:
        return []
    out = [
        "### How much the NMPC's figures depend on IPOPT's tolerance",
        "",
        "The same closed-loop run with the NMPC solved tighter (tol 1e-8, at most 100 iterations) against the "
        "comparison's tol 1e-6, 50 iterations. The output-error terms of eq. 21 are small over a 0.1 s horizon "
        "(½ Q_r e_r² with e_r ~ 0.1 °/s is ~3e-7 per stage), comparable to IPOPT's stopping tolerance, so where "
        "IPOPT stops can move the weakly weighted channels (a reading of the numbers below, not a proof):",
        "",
        "| NMPC | p50 | p99 | misses > 10 ms | RMSE u (m/s) | RMSE q (°/s) | RMSE r (°/s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, r in (("tol 1e-6 (comparison)", ref), *((f"tol {t['tol']:g}", t) for t in tol_rows)):
        rm = r["rmse"]
        out.append(
            f"| {label} | {r['p50_us']:.0f} | {r['p99_us']:.0f} | {r['deadline_misses']} | {rm['u']:.4f} | "
            f"{math.degrees(rm['q']):.3f} | {math.degrees(rm['r']):.3f} |"
        )
    return [*out, ""]


def _act(v: float | None) -> str:
    return "–" if v is None else f"{v:.0f}"


def _horizon_section(rows: list[dict[str, Any]], nmpc_rows: list[dict[str, Any]]) -> list[str]:
    t0 = {r["window"]: r["t0_s"] for r in rows}
    out = [
        "## Tick cost against the horizon (`autopilot bench`)",
        "",
        "![tick cost against N](perf_horizon.png)",
        "",
        "`autopilot bench`'s replay: two 5 s windows of the paper scenario's LPV-MPC closed loop (N = 10, the "
        "scenario's weights), chosen by the fraction of ticks with an active constraint row: *free* "
        f"({t0.get('free', math.nan):.1f} s on: the fewest, here none, with the most reference motion) and "
        f"*constrained* ({t0.get('constrained', math.nan):.1f} s on: the most; the thrust at its 0 N limit). "
        "Each backend and N replays the window's states through a fresh controller with the scenario's weights "
        "(3 times up to N = 30, once above; 0.5 s untimed lead from the logged command each time; a tick's time is "
        "the least of its replays, which solve the same problems), collector disabled during the timed ticks "
        "(its pauses are measured separately below); µs. *act* = fraction of "
        "the ticks with at least one active row, *p99 act* = p99 over those ticks alone. Condensed formulation "
        "(dense QP in the N·3 increments) for every backend but `riccati`, which solves the stage-wise problem in "
        "O(N) by a Riccati-recursion interior point (`autopilot/control/riccati.py`; figures and the QP solver "
        "peers in [benchmarks.md](benchmarks.md#long-horizons-the-riccati-backend-and-the-qp-solver-peers)). OSQP "
        "on the stage-wise problem (`scripts/sparse_probe.py`: 288 / 2514 / 14483 µs at N = 10 / 50 / 100) lost to "
        "the condensed GI tick at every N.",
        "",
    ]
    nm = {r["N"]: r for r in nmpc_rows}
    for w in WINDOW_NAMES:
        sel_w = [r for r in rows if r["window"] == w]
        if not sel_w:
            continue
        if w == "free":
            out += [
                f"Window *free* ({t0[w]:.1f} s on); the NMPC on the closed loop's states from 10 s on:",
                "",
                "| N | ticks | "
                + " | ".join(f"{b.value} p50 | {b.value} p99" for b in Backend)
                + " | NMPC p50 | NMPC p99 |",
                "|---|---|" + "---|---|" * len(Backend) + "---|---|",
            ]
        else:
            out += [
                f"Window *constrained* ({t0[w]:.1f} s on):",
                "",
                "| N | ticks | act | " + " | ".join(f"{b.value} p50 | {b.value} p99 act" for b in Backend) + " |",
                "|---|---|---|" + "---|---|" * len(Backend),
            ]
        for n in sorted({r["N"] for r in sel_w}):
            sel = {r["backend"]: r for r in sel_w if r["N"] == n}
            gi = sel[Backend.GI.value]
            if w == "free":
                cells = [str(n), str(gi["ticks"])]
                cells += [f"{sel[b.value]['p50_us']:.0f} | {sel[b.value]['p99_us']:.0f}" for b in Backend]
                cells.append(f"{nm[n]['p50_us']:.0f} | {nm[n]['p99_us']:.0f}" if n in nm else "– | –")
            else:
                cells = [str(n), str(gi["ticks"]), f"{gi['active_fraction']:.2f}"]
                cells += [f"{sel[b.value]['p50_us']:.0f} | {_act(sel[b.value]['p99_active_us'])}" for b in Backend]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    growth = [r for r in rows if r["backend"] == Backend.GI.value and r["window"] == "free"]
    if len(growth) >= 2:
        a, b = growth[0], growth[-1]
        expo = math.log(b["p50_us"] / a["p50_us"]) / math.log(b["N"] / a["N"])
        out += [f"GI p50 (free window) grows like N^{expo:.2f} between N = {a['N']} and N = {b['N']}."]
    over = [r for r in rows if r["p50_us"] > DEADLINE_US]
    if over:
        first = min(r["N"] for r in over)
        out.append(f"From N = {first} some backend's median tick exceeds the 10 ms period.")
    return [*out, ""]


def _fleet_section(rows: list[dict[str, Any]], ticks: int) -> list[str]:
    out = [
        "## Vehicles controlled in one process",
        "",
        f"K LpvMpc instances (GI, N = 10), each on its own stretch of the replayed states, ticked one after the "
        f"other in one Python loop, {ticks} loop iterations; loop time per tick (µs), collector as is.",
        "",
        "| vehicles | loop p50 | loop p99 | loop p99.9 | loop max | per vehicle p50 | misses > 10 ms |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['vehicles']} | {r['p50_us']:.0f} | {r['p99_us']:.0f} | {r['p999_us']:.0f} | {r['max_us']:.0f} | "
            f"{r['per_vehicle_p50_us']:.0f} | {r['deadline_misses']} |"
        )
    return [*out, ""]


def _throughput_section(inproc: list[dict[str, Any]], procs: list[dict[str, Any]]) -> list[str]:
    out = [
        "## Offline throughput",
        "",
        "![fleet and throughput](perf_fleet_throughput.png)",
        "",
        "In-process runner (`sitl.runner.run_in_process`, LPV-MPC, paper scenario; beyond 80 s the references "
        "hold their final values):",
        "",
        "| simulated (s) | wall (s) | simulated s per wall s |",
        "|---|---|---|",
    ]
    out += [f"| {r['sim_s']:.0f} | {r['wall_s']:.2f} | {r['sim_per_wall']:.1f} |" for r in inproc]
    rates = [r["sim_per_wall"] for r in inproc]
    spread = (max(rates) - min(rates)) / float(np.mean(rates))
    verdict = "grows linearly" if spread <= 0.15 else "does **not** grow linearly"
    out += [
        "",
        f"Wall time {verdict} with the run length: the rate varies by {100 * spread:.0f} % across lengths "
        "(±15 % counted as linear on this shared machine).",
        "",
    ]
    if procs:
        out += [
            "Lockstep process pair (`sitl.procrun.run_processes(scenario, Kind.LPV_MPC, out_dir, duration_s=…)`: "
            "SITL with sensor noise, autopilot with EKF, MAVLink on loopback). *run* is the lockstep play; *total* "
            "includes starting both interpreters and their imports and stopping them.",
            "",
            "| simulated (s) | run wall (s) | total wall (s) | sim s / run s | sim s / total s | exit codes 0 |",
            "|---|---|---|---|---|---|",
        ]
        out += [
            f"| {r['sim_s']:.0f} | {r['run_wall_s']:.2f} | {r['total_wall_s']:.2f} | {r['sim_per_wall']:.1f} | "
            f"{r['sim_per_total_wall']:.1f} | {'yes' if r['ok'] else 'no'} |"
            for r in procs
        ]
        out.append("")
    return out


def _gc_section(
    gc_rows: list[dict[str, Any]], compare_rows: list[dict[str, Any]], memory: list[dict[str, Any]], duration: str
) -> list[str]:
    out = [
        "## Hot-loop discipline and garbage-collector pauses",
        "",
        "`tests/test_bench.py` checks, for every backend, that 1000 `LpvMpc.step` ticks leave less than 2 KiB "
        "per tick allocated (tracemalloc) and that the number of Python lines one tick executes is the same for "
        "N = 5, 10 and 40: every loop over the horizon runs in compiled code (numba kernels, the QP library). "
        "Measured here (N = 10, 1000 replayed ticks):",
        "",
        "| backend | net bytes per tick | transient peak (bytes) |",
        "|---|---|---|",
        *(f"| {m['backend']} | {m['net_bytes_per_tick']:.1f} | {m['peak_bytes']} |" for m in memory),
        "",
        "The per-tick output objects (MpcOutput, Tick, the command arrays) are freed at once, so the container "
        "count the collector watches barely grows and collections are rare.",
        "",
        f"Collector pauses (gc.callbacks start→stop) during the closed-loop runs above ({duration}):",
        "",
        "| controller | collections | gen 0 | gen 1 | gen 2 | total (µs) | longest (µs) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in compare_rows:
        g = r["gc"]
        out.append(
            f"| {_label(r)} | {g['count']} | {g['gen0']['count']} | {g['gen1']['count']} | {g['gen2']['count']} | "
            f"{g['total_us']:.0f} | {g['max_us']:.0f} |"
        )
    out += [
        "",
        "The LPV-MPC (GI) run with the collector as is, frozen after the warm-up (`gc.freeze()`) and disabled "
        "(`autopilot bench --compare --gc freeze|off`):",
        "",
        "| collector | collections | longest pause (µs) | tick p50 | tick p99 | tick p99.9 | tick max |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in gc_rows:
        out.append(
            f"| {r['gc_mode']} | {r['gc']['count']} | {r['gc']['max_us']:.0f} | {r['p50_us']:.0f} | "
            f"{r['p99_us']:.0f} | {r['p999_us']:.0f} | {r['max_us']:.0f} |"
        )
    worst = max(r["gc"]["max_us"] for r in compare_rows)
    out += [
        "",
        f"Longest collector pause in any run: {worst:.0f} µs, "
        + (
            "small against the 10 ms period: the collector does not matter for the deadline here."
            if worst < 0.1 * DEADLINE_US
            else "a sizeable share of the 10 ms period: freeze the heap after start-up (`gc.freeze()`)."
        ),
        "",
    ]
    return out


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
        *_compare_section(data["compare"], duration),
        *_compare_windows_section(data["compare"]),
        *_tolerance_section(data["nmpc_tol"], data["compare"]),
        *_horizon_section(data["horizon"], data["nmpc_horizon"]),
        *_fleet_section(data["fleet"], plan.fleet_ticks),
        *_throughput_section(data["inproc"], data["procs"]),
        *_gc_section(data["gc"], data["compare"], data["memory"], f"{duration}; GI study over {gc_duration}"),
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
