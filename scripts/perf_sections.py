"""The markdown sections of docs/performance.md, one function per section, from the rows scripts/perf_report.py
measured (each returns the section's lines). Kept apart from the measurements so that a section can be read, and
added, without the measuring code.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from autopilot.bench import DEADLINE_US, TARGETS
from autopilot.control.factory import Kind
from autopilot.control.mpc import Backend
from autopilot.replay import WINDOW_NAMES


def label(r: dict[str, Any]) -> str:
    return r["controller"] if r["backend"] is None else f"{r['controller']}/{r['backend']}"


def compare_section(rows: list[dict[str, Any]], duration: str) -> list[str]:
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
            label(r),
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
        out.append(f"- `{label(r)}`: " + ", ".join(checks))
    return [*out, ""]


def compare_windows_section(rows: list[dict[str, Any]]) -> list[str]:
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
        cells = [label(r)]
        for w in names:
            s = r["windows"].get(w)
            cells.append(
                "– | – | – | –"
                if s is None
                else f"{s['active_fraction']:.2f} | {s['p50_us']:.0f} | {s['p99_us']:.0f} | {_act(s['p99_active_us'])}"
            )
        out.append("| " + " | ".join(cells) + " |")
    return [*out, ""]


def tolerance_section(tol_rows: list[dict[str, Any]], compare_rows: list[dict[str, Any]]) -> list[str]:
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


def horizon_section(rows: list[dict[str, Any]], nmpc_rows: list[dict[str, Any]]) -> list[str]:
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
        "O(N) on the Riccati recursion (a warm-started active set, then an interior point where that does not "
        "settle: `autopilot/control/riccati.py`; figures and the QP solver peers in "
        "[benchmarks.md](benchmarks.md#long-horizons-the-riccati-backend-and-the-qp-solver-peers)). OSQP "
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


def fleet_section(rows: list[dict[str, Any]], ticks: int) -> list[str]:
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


def throughput_section(inproc: list[dict[str, Any]], procs: list[dict[str, Any]]) -> list[str]:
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


def gc_section(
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
            f"| {label(r)} | {g['count']} | {g['gen0']['count']} | {g['gen1']['count']} | {g['gen2']['count']} | "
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
