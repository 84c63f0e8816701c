"""`autopilot bench`: cost of one LPV-MPC controller tick (schedule + condense + QP), per backend and horizon.

The states and references come from the paper scenario's LPV-MPC closed loop (autopilot.replay: the stored
scenario flown on the autopilot's own plant model, N = 10, the scenario's controller settings). Two windows of
it are replayed (autopilot.replay.choose_windows): "free", where no constraint row is active, and
"constrained", the stretch with the most ticks with active rows (the thrust at its 0 N limit in the paper
scenario). Every backend/horizon pair replays the same ticks, with the scenario's weights, so the figures are
comparable within one run; each row also gives the fraction of its ticks with an active row and the
percentiles over those ticks alone. Each window is replayed a few times and a tick's time is the least of its
replays (they solve the same problems). Wall-clock figures on a shared machine are noisy: compare ratios from
one run, not across runs.

`autopilot bench --compare` instead runs the paper scenario closed loop (in-process, noise-free, the scenario's
controller overrides) once per controller: LPV-MPC on each QP backend, the nonlinear MPC peer (CasADi + IPOPT,
optional extra `bench`) and the PID, and prints tick-time percentiles, 10 ms deadline misses, tracking RMSE and
the ratios against the NMPC, over the whole run and over the same two windows.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import json
import math
import sys
import time
import tracemalloc
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autopilot.control.base import Array, Supervisor
from autopilot.control.factory import Kind, lpv_model, mpc_settings
from autopilot.control.mpc import Backend, LpvMpc
from autopilot.model.state import TRACKED, TRACKED_NAMES
from autopilot.model.vehicle import Vehicle
from autopilot.replay import (
    BENCH_MPC,
    WINDOW_NAMES,
    ClosedLoop,
    ScenarioData,
    Window,
    closed_loop,
    load_scenario,
    replay_windows,
    scenario_controller,
)

DEADLINE_US = 10_000.0
"""The controller period (10 ms): a tick longer than this is a deadline miss."""


def _percentile(values: Array, q: float) -> float | None:
    return float(np.percentile(values, q)) if values.size else None


def tick_allocations(tick: Callable[[int], object], warm: range, measured: range) -> tuple[float, int]:
    """(net bytes left per tick, transient peak bytes) of `tick(k)` over the ticks `measured`, traced by
    tracemalloc after the ticks `warm` (compilation, solver workspaces) and a full collection."""
    for k in warm:
        tick(k)
    gc.collect()
    tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for k in measured:
            tick(k)
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return (after - before) / len(measured), peak - before


def window_stats(tick_us: Array, active: NDArray[np.bool_]) -> dict[str, Any]:
    """ticks, active_fraction (ticks with ≥ 1 active row ÷ ticks), p50/p99/max over all ticks (µs) and
    p50/p99 over the active ticks alone (None when there are none)."""
    on = tick_us[active]
    return {
        "ticks": int(tick_us.size),
        "active_fraction": float(np.mean(active)) if active.size else 0.0,
        "p50_us": float(np.percentile(tick_us, 50)),
        "p99_us": float(np.percentile(tick_us, 99)),
        "max_us": float(np.max(tick_us)),
        "p50_active_us": _percentile(on, 50),
        "p99_active_us": _percentile(on, 99),
    }


def bench_settings(data: ScenarioData, backend: Backend, horizon: int) -> dict[str, Any]:
    """The scenario's MPC overrides with this backend and horizon (what the closed loop flew, at N = 10)."""
    return {**data.controller.get("mpc", {}), "backend": backend, "horizon": horizon}


def bench_one(
    vehicle: Vehicle, window: Window, settings: dict[str, Any], repeats: int = 3, ticks: int | None = None
) -> dict[str, Any]:
    """Replay ``window`` ``repeats`` times through one fresh controller (reset to the logged command, the lead
    ticks untimed each time), collector off during the timed ticks. ``ticks``: time only the first so many.

    The replays solve the same problems (to rounding: DAQP and GI hot-start from the active set the previous
    replay ended with), so a tick's time is the least of its ``repeats`` timings, the one least disturbed by
    other jobs on the machine, and its active flag is the first replay's; the percentiles are over the
    window's ticks. Failures count the timed ticks of every replay.
    """
    s = mpc_settings(vehicle, settings)
    mpc = LpvMpc(lpv_model(vehicle, s), s, TRACKED)
    n = window.ticks if ticks is None else min(ticks, window.ticks)
    states, refs = window.model_states(mpc.nx)[: window.lead + n], window.refs[: window.lead + n]
    for k in range(min(20, n)):  # compile / warm caches
        mpc.step(states[k], refs[k])
    total, build, solve = np.zeros((repeats, n)), np.zeros((repeats, n)), np.zeros((repeats, n))
    active = np.zeros((repeats, n), dtype=bool)
    iterations = np.zeros(n, dtype=np.int64)  # the first replay's (the later ones solve the same problems)
    failures = 0
    rescues = mpc.stagewise_rescues
    gc_was = gc.isenabled()
    gc.disable()  # measured separately by the hot-loop discipline work; keep the tick figures about the tick
    try:
        for rep in range(repeats):
            mpc.reset(window.u_prev)
            for k in range(window.lead):
                mpc.step(states[k], refs[k])
            failures -= mpc.failures
            for k in range(n):
                x, r = states[window.lead + k], refs[window.lead + k]
                t0 = time.perf_counter_ns()
                out = mpc.step(x, r)
                total[rep, k] = (time.perf_counter_ns() - t0) / 1e3
                build[rep, k], solve[rep, k] = out.build_us, out.solve_us
                active[rep, k] = out.active_constraints > 0
                if rep == 0:
                    iterations[k] = out.iterations
            failures += mpc.failures
    finally:
        if gc_was:
            gc.enable()
    solve_min = solve.min(axis=0)
    return {
        "window": window.name,
        "t0_s": window.t0_s,
        "backend": s.backend.value,
        "N": s.horizon,
        "repeats": repeats,
        **window_stats(total.min(axis=0), active[0]),
        "build_p50_us": float(np.percentile(build.min(axis=0), 50)),
        "solve_p50_us": float(np.percentile(solve_min, 50)),
        "solve_p99_active_us": _percentile(solve_min[active[0]], 99),
        "failures": failures,
        "iterations": iteration_histogram(iterations),
        "rescues": mpc.stagewise_rescues - rescues,
    }


def iteration_histogram(iterations: NDArray[np.int64]) -> dict[str, int]:
    """{"k": ticks whose solve took k QP iterations} (riccati: factorisations), ascending k (JSON keys)."""
    values, counts = np.unique(iterations, return_counts=True)
    return {str(int(v)): int(c) for v, c in zip(values, counts, strict=True)}


def bench(
    backends: Sequence[Backend], horizons: Sequence[int], repeats: int = 3, ticks: int | None = None
) -> list[dict[str, Any]]:
    """Every window × backend × horizon row, in one process and one run."""
    data = load_scenario()
    vehicle = data.vehicle
    rows = []
    for w in replay_windows(data):
        for b in backends:
            for n in horizons:
                rows.append(bench_one(vehicle, w, bench_settings(data, b, n), repeats, ticks))
    return rows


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


def cpu_stats(tick_cpu_us: Array) -> dict[str, float]:
    """p50, p99 and max of the ticks' thread CPU time (µs). On a loaded machine the wall-clock percentiles are
    set by preemption (a tick that loses its core for a time slice); the CPU time is the tick's own cost."""
    return {
        "p50_us": float(np.percentile(tick_cpu_us, 50)),
        "p99_us": float(np.percentile(tick_cpu_us, 99)),
        "max_us": float(np.max(tick_cpu_us)),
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
    case: CompareCase,
    duration_s: float | None = None,
    gc_mode: str = "default",
    controller: Supervisor | None = None,
    data: ScenarioData | None = None,
) -> dict[str, Any]:
    """Closed-loop paper scenario with one controller: tick statistics and RMSE on u, q, r.

    ``gc_mode``: "default" (the interpreter's), "freeze" (gc.freeze() after the warm-up: the objects built so
    far are never scanned again) or "off" (collector disabled for the measured run). ``controller``: use this
    one instead of building ``case`` from the scenario's overrides (e.g. an NMPC with other IPOPT options).
    The row keeps the run under "run" (not in the JSON schema) for the window figures and plots.
    """
    data = data if data is not None else load_scenario()
    mpc = {"backend": case.backend} if case.backend is not None else None
    ctrl = controller if controller is not None else scenario_controller(data, case.kind, mpc)
    # Warm-up on the same controller: compiled kernels loaded, solver workspaces touched (the run resets it).
    closed_loop(data, ctrl, round(0.5 / data.dt_s))
    ticks = None if duration_s is None else round(duration_s / data.dt_s)
    gc_was = gc.isenabled()
    if gc_mode == "freeze":
        gc.collect()
        gc.freeze()
    elif gc_mode == "off":
        gc.disable()
    try:
        with GcPauses() as pauses:
            run = closed_loop(data, ctrl, ticks)
    finally:
        if gc_mode == "freeze":
            gc.unfreeze()
        if gc_was:
            gc.enable()
    err = run.refs - run.states[:, list(TRACKED)]
    rmse = np.sqrt(np.mean(err**2, axis=0))
    n = run.tick_us.size
    return {
        "controller": case.kind.value,
        "backend": None if case.backend is None else case.backend.value,
        "N": _horizon(data, case) if case.kind is not Kind.PID else 0,
        **tick_stats(run.tick_us),
        "cpu": cpu_stats(run.tick_cpu_us),
        "rmse": {name: float(rmse[i]) for i, name in enumerate(TRACKED_NAMES)},
        "duration_s": float(n * run.dt_s),
        "ticks": int(n),
        "gc": pauses.summary(),
        "tick_us": run.tick_us.copy(),  # not in the JSON schema: for plots
        "run": run,  # not in the JSON schema
    }


def _horizon(data: ScenarioData, case: CompareCase) -> int:
    """The horizon the case's MPC flies: BENCH_MPC under the scenario's overrides (as scenario_controller builds it)."""
    backend = {"backend": case.backend} if case.backend is not None else {}
    mpc = {**BENCH_MPC, **data.controller.get("mpc", {}), **backend}
    return mpc_settings(data.vehicle, mpc).horizon


def with_windows(rows: list[dict[str, Any]], windows: Sequence[Window], dt_s: float) -> list[dict[str, Any]]:
    """Add "windows": {name: window_stats over that window's ticks of the row's run} for each window inside
    the run (the controller's own active rows; the PID reports none)."""
    out = []
    for r in rows:
        run: ClosedLoop = r["run"]
        stats = {}
        for w in windows:
            s = round(w.t0_s / dt_s)
            if s + w.ticks <= run.tick_us.size:
                sel = slice(s, s + w.ticks)
                stats[w.name] = {"t0_s": w.t0_s, **window_stats(run.tick_us[sel], run.active[sel] > 0)}
        out.append({**r, "windows": stats})
    return out


def nmpc_available() -> bool:
    return importlib.util.find_spec("casadi") is not None


def compare(
    duration_s: float | None = None, cases: Sequence[CompareCase] | None = None, gc_mode: str = "default"
) -> list[dict[str, Any]]:
    """All comparison rows, in one process and one run (compare ratios within the run), with the window
    figures (the windows of the scenario's own LPV-MPC closed loop, as `autopilot bench` replays them)."""
    data = load_scenario()
    rows = [compare_one(c, duration_s, gc_mode, data=data) for c in (cases if cases is not None else default_cases())]
    scenario_run = next(
        (r["run"] for r in rows if r["controller"] == Kind.LPV_MPC.value and r["backend"] == Backend.GI.value), None
    )
    full = scenario_run is not None and scenario_run.tick_us.size == data.refs.shape[0]
    windows = replay_windows(data, scenario_run if full else None)
    return with_windows(rows, windows, data.dt_s)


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
            "cpu_p50_speedup": ref["cpu"]["p50_us"] / r["cpu"]["p50_us"],
            "cpu_p99_speedup": ref["cpu"]["p99_us"] / r["cpu"]["p99_us"],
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
                ("cpu p50", v["cpu_p50_speedup"] >= TARGETS["p50_speedup"]),
                ("cpu p99", v["cpu_p99_speedup"] >= TARGETS["p99_speedup"]),
                *((f"rmse {c}", v["rmse_ratio"][c] <= TARGETS["rmse_ratio_max"]) for c in TRACKED_NAMES),
            ]
            verdict = ", ".join(f"{name} {'met' if ok else 'MISSED'}" for name, ok in checks)
            lines.append(f"  lpv-mpc/{r['backend']}: {verdict}")
    else:
        lines.append("no NMPC row (CasADi not installed: pip install '.[bench]'): no ratios")
    lines.append("thread CPU time per tick (µs; not inflated by other jobs taking the core):")
    for r in rows:
        label = r["controller"] if r["backend"] is None else f"{r['controller']}/{r['backend']}"
        c = r["cpu"]
        line = f"  {label:<18} p50 {c['p50_us']:>9.1f} p99 {c['p99_us']:>9.1f} max {c['max_us']:>9.1f}"
        if "vs_nmpc" in r:
            line += f"   p50 × {r['vs_nmpc']['cpu_p50_speedup']:>7.1f} p99 × {r['vs_nmpc']['cpu_p99_speedup']:>7.1f}"
        lines.append(line)
    return "\n".join(lines)


def format_compare_windows(rows: list[dict[str, Any]]) -> str:
    """The comparison's tick figures over the replay windows (µs): all ticks, and the ticks with active rows."""
    names = [w for w in WINDOW_NAMES if any(w in r["windows"] for r in rows)]
    if not names:
        return "windows: none inside this run (they are chosen on the whole scenario)"
    t0 = {w: next(r["windows"][w]["t0_s"] for r in rows if w in r["windows"]) for w in names}
    lines = [
        "the same run over the replay windows ("
        + ", ".join(f"{w} {t0[w]:.1f} s on" for w in names)
        + "); act = fraction of ticks with an active row; p50/p99 act = over those ticks (µs)",
        f"{'controller':<18}"
        + "".join(f" {w:>12} {'act':>5} {'p50':>7} {'p99':>7} {'p50 act':>8} {'p99 act':>8}" for w in names),
    ]
    for r in rows:
        label = r["controller"] if r["backend"] is None else f"{r['controller']}/{r['backend']}"
        line = f"{label:<18}"
        for w in names:
            s = r["windows"].get(w)
            if s is None:
                line += f" {'':>12} {'–':>5} {'–':>7} {'–':>7} {'–':>8} {'–':>8}"
                continue
            line += (
                f" {'':>12} {s['active_fraction']:>5.2f} {s['p50_us']:>7.1f} {s['p99_us']:>7.1f}"
                f" {_fmt(s['p50_active_us'], 8)} {_fmt(s['p99_active_us'], 8)}"
            )
        lines.append(line)
    return "\n".join(lines)


def _fmt(v: float | None, width: int) -> str:
    return f"{'–':>{width}}" if v is None else f"{v:>{width}.1f}"


def _schema_row(r: dict[str, Any]) -> dict[str, Any]:
    """The --json object: controller, backend (None but for the LPV-MPC), N (0 for the PID), wall-clock tick
    figures, "cpu": the thread CPU time's (cpu_stats), RMSE, and the tick figures over each replay window inside
    the run ("windows": {name: window_stats + t0_s})."""
    keys = (
        *("controller", "backend", "N", "p50_us", "p99_us", "p999_us", "max_us", "deadline_misses"),
        *("cpu", "rmse", "windows"),
    )
    return {k: r[k] for k in keys}


def main_compare(args: argparse.Namespace) -> int:
    cases = default_cases(with_nmpc=nmpc_available())
    rows = with_ratios(compare(args.duration, cases, args.gc))
    if args.json:
        print(json.dumps([_schema_row(r) for r in rows], indent=2))
        print(format_compare(rows).splitlines()[0], file=sys.stderr)  # what was run; stdout stays pure JSON
        return 0
    print(format_compare(rows))
    print(format_compare_windows(rows))
    if args.gc != "default":
        print(f"garbage collector: {args.gc} during the measured runs")
    return 0


def format_bench(rows: list[dict[str, Any]]) -> str:
    """The replay rows as a text table, one block per window."""
    lines = []
    for w in dict.fromkeys(r["window"] for r in rows):
        sel = [r for r in rows if r["window"] == w]
        lines.append(
            f"window {w} ({sel[0]['t0_s']:.1f} s on, {sel[0]['ticks']} ticks, each timed as the least of "
            f"{sel[0]['repeats']} replays): LPV-MPC tick (µs), all constraints; act = fraction of ticks with an "
            "active row, p50/p99 act over those ticks"
        )
        lines.append(
            f"{'backend':<9} {'N':>3} {'act':>5} {'p50':>8} {'p99':>8} {'max':>8} {'p50 act':>8} {'p99 act':>8} "
            f"{'build p50':>10} {'solve p50':>10} {'fail':>5}"
        )
        for r in sel:
            build = f"{'–':>10}" if r["backend"] == Backend.GI.value else f"{r['build_p50_us']:>10.1f}"
            lines.append(
                f"{r['backend']:<9} {r['N']:>3} {r['active_fraction']:>5.2f} {r['p50_us']:>8.1f} {r['p99_us']:>8.1f} "
                f"{r['max_us']:>8.1f} {_fmt(r['p50_active_us'], 8)} {_fmt(r['p99_active_us'], 8)} "
                f"{build} {r['solve_p50_us']:>10.1f} {r['failures']:>5}"
            )
    lines.append("QP iterations per tick (riccati: factorisations), iterations:ticks, first replay:")
    for r in rows:
        hist = " ".join(f"{k}:{v}" for k, v in r["iterations"].items())
        lines.append(f"  {r['window']:<11} {r['backend']:<9} N {r['N']:>3}  {hist}  (rescues {r['rescues']})")
    if any(r["backend"] == Backend.GI.value for r in rows):
        lines.append("gi: schedule, condensing and solve run as one compiled call, timed as the solve")
    return "\n".join(lines)


def main_bench(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="autopilot bench", description=__doc__)
    p.add_argument("--json", action="store_true", help="print a JSON list, one object per window, backend and horizon")
    p.add_argument("--repeats", type=int, default=3, help="replays of each window per measurement (default 3)")
    p.add_argument("--ticks", type=int, default=None, help="time only the first TICKS ticks of each window")
    p.add_argument("--horizons", type=int, nargs="+", default=None, help="default 10 30 50 (--peers: 10 30 100)")
    p.add_argument("--backends", nargs="+", default=[b.value for b in Backend], choices=[b.value for b in Backend])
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
    p.add_argument(
        "--peers",
        action="store_true",
        help="the replayed QPs solved by the project's backends and each installed QP solver peer (extra `peers`)",
    )
    args = p.parse_args(argv)
    if args.duration is not None and not args.duration > 0.0:
        p.error("--duration must be positive")
    if args.repeats < 1 or (args.ticks is not None and args.ticks < 1):
        p.error("--repeats and --ticks must be positive")
    if args.compare:
        return main_compare(args)
    if args.peers:
        from autopilot.bench_peers import PEER_HORIZONS, bench_peers, format_peers

        peer_rows = bench_peers(args.horizons or PEER_HORIZONS, args.ticks)
        print(json.dumps(peer_rows, indent=2) if args.json else format_peers(peer_rows))
        return 0
    rows = bench([Backend(b) for b in args.backends], args.horizons or [10, 30, 50], args.repeats, args.ticks)
    print(json.dumps(rows, indent=2) if args.json else format_bench(rows))
    return 0
