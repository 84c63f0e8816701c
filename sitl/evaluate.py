"""`sitl evaluate`: both controllers over the evaluation set, in-process and through the processes, as one table.

The evaluation set is the paper scenario plus scenarios never used for tuning (currents from several
directions, ballast from -5 to +5 N, speeds 0.8-2.2 m/s, doublets, steps, tables); the tuning scenarios
(``TUNING``, what scripts/tune.py chooses gains and weights on) are kept apart, and no evaluation scenario
carries controller overrides. Each row compares LPV-MPC with PID on one scenario and one run kind against the
issue-12 targets: RMSE ratio (LPV-MPC / PID) <= 0.7 on q and r, <= 1.0 on u, and no more ACTUAL fin travel.
``--plant-file`` flies another vehicle file (in the SITL and the in-process plant) while the controllers keep
their model: the same table under model mismatch.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import tomllib
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from autopilot.control.factory import Kind
from autopilot.model.vehicle import Vehicle, VehicleFileError, load_vehicle
from sitl.metrics import compute_metrics
from sitl.scenario import Scenario, ScenarioError, load_scenario

EVALUATION = ("paper", "eval_cross_current", "eval_slow_buoyant", "eval_fast_light", "eval_tables")
"""Built-in scenarios the controllers are judged on (never tuned on)."""
TUNING = ("tuning", "tuning_current")
"""Built-in scenarios the tuning procedure may use (never judged on)."""
REPRODUCTION = ("paper_table1",)
"""The paper's experiment with Table 1's weights exactly: a reproduction, neither tuning nor evaluation."""

TARGET_RATIO_QR = 0.7
"""LPV-MPC RMSE on q and r at most this times the PID's."""
TARGET_RATIO_U = 1.0
"""LPV-MPC RMSE on u at most this times the PID's."""
TARGET_TRAVEL = 1.0
"""LPV-MPC actual fin travel (stern + rudder) at most this times the PID's."""

HOWS = ("in-process", "processes")


@dataclass(frozen=True)
class Row:
    """One scenario, one run kind: both controllers' figures and the ratios LPV-MPC / PID."""

    scenario: str
    how: str
    plant: str
    rmse_u_m_s: tuple[float, float]
    """(LPV-MPC, PID)"""
    rmse_q_deg_s: tuple[float, float]
    rmse_r_deg_s: tuple[float, float]
    fin_travel_deg: tuple[float, float]
    """Actual stern-plane plus rudder travel, sum |d delta| (deg)."""
    fallbacks: tuple[int, int]
    failures: tuple[int, int]
    tick_p50_us: tuple[float, float] = (math.nan, math.nan)
    """Controller step wall time, p50 (µs): in-process the runner's timing, through the processes the solve_us
    the autopilot logs."""
    tick_p99_us: tuple[float, float] = (math.nan, math.nan)

    def ratio(self, pair: tuple[float, float]) -> float:
        return pair[0] / pair[1] if pair[1] > 0 else math.inf

    def met(self) -> dict[str, bool]:
        """Which targets this row meets."""
        return {
            "q": self.ratio(self.rmse_q_deg_s) <= TARGET_RATIO_QR,
            "r": self.ratio(self.rmse_r_deg_s) <= TARGET_RATIO_QR,
            "u": self.ratio(self.rmse_u_m_s) <= TARGET_RATIO_U,
            "travel": self.ratio(self.fin_travel_deg) <= TARGET_TRAVEL,
        }

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["ratios"] = {
            "u": self.ratio(self.rmse_u_m_s),
            "q": self.ratio(self.rmse_q_deg_s),
            "r": self.ratio(self.rmse_r_deg_s),
            "fin_travel": self.ratio(self.fin_travel_deg),
        }
        d["met"] = self.met()
        return d


def _figures(m: dict[str, Any]) -> tuple[float, float, float, float, int, int, float, float]:
    ch, travel = m["channels"], m["effort"]["sum_abs_du"]
    return (
        ch["u"]["rmse"],
        math.degrees(ch["q"]["rmse"]),
        math.degrees(ch["r"]["rmse"]),
        math.degrees(travel[0] + travel[1]),
        m["solver"]["fallbacks"],
        m["solver"]["failures"],
        m["solver"]["p50_us"],
        m["solver"]["p99_us"],
    )


def pair_row(name: str, how: str, plant: str | None, m: Sequence[Any], pid: Sequence[Any]) -> Row:
    """One table row from LPV-MPC's and the PID's figures (``_figures``), paired field by field."""
    return Row(
        name,
        how,
        Path(plant).name if plant is not None else "nominal",
        (m[0], pid[0]),
        (m[1], pid[1]),
        (m[2], pid[2]),
        (m[3], pid[3]),
        (int(m[4]), int(pid[4])),
        (int(m[5]), int(pid[5])),
        (m[6], pid[6]),
        (m[7], pid[7]),
    )


def with_mpc(scenario: Scenario, mpc: dict[str, Any]) -> Scenario:
    """The scenario with LPV-MPC settings on top of its own (``--mpc``: a measurement of another horizon or
    without preview; the evaluation scenarios carry none of their own)."""
    if not mpc:
        return scenario
    ctrl = dict(scenario.controller)
    ctrl["mpc"] = {**ctrl.get("mpc", {}), **mpc}
    return dataclasses.replace(scenario, controller=ctrl)


def parse_mpc(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items (VALUE in TOML: 30, false, [0.1, 2.0, 0.2]) as MPC settings, checked by building them
    for the built-in vehicle; ValueError in one line naming the item."""
    from autopilot.control.factory import mpc_settings

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--mpc {item}: expected KEY=VALUE")
        try:
            out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"--mpc {item}: value is not TOML ({exc})") from exc
    mpc_settings(load_vehicle(), out)
    return out


def run_one(
    scenario: Scenario,
    kind: Kind,
    how: str,
    plant: str | None,
    out: Path,
    noise_scale: float,
    busy_poll: bool = False,
) -> dict[str, Any]:
    """One run's metrics.json (logs of process runs land in ``out``)."""
    if how == "in-process":
        from sitl.runner import run_in_process

        vehicle: Vehicle | None = load_vehicle(plant) if plant is not None else None
        result = run_in_process(scenario, kind, progress=False, plant_vehicle=vehicle)
        return compute_metrics(result.log, result.limits, kind.value, scenario.name)
    from sitl.procrun import run_processes

    pr = run_processes(scenario, kind, out, noise_scale=noise_scale, busy_poll=busy_poll, plant_file=plant)
    return compute_metrics(pr.log, pr.limits, kind.value, scenario.name)


def evaluate(
    scenarios: Sequence[str],
    hows: Sequence[str],
    plant: str | None,
    out: Path,
    noise_scale: float = 1.0,
    progress: bool = True,
    busy_poll: bool = False,
    mpc: dict[str, Any] | None = None,
) -> list[Row]:
    """The table: one row per (scenario, run kind), LPV-MPC against PID (``mpc``: LPV-MPC settings on top)."""
    if plant is not None:
        load_vehicle(plant)  # a bad file fails here, before any run
    loaded = [load_scenario(s) for s in scenarios]
    rows = []
    for sc in loaded:
        for how in hows:
            figs = []
            for kind in (Kind.LPV_MPC, Kind.PID):
                if progress:
                    print(f"evaluate: {sc.name} {how} {kind.value} ...", file=sys.stderr, flush=True)
                sub = out / sc.name / how / kind.value
                flown = with_mpc(sc, mpc or {}) if kind is Kind.LPV_MPC else sc
                figs.append(_figures(run_one(flown, kind, how, plant, sub, noise_scale, busy_poll)))
            m, pid = figs
            rows.append(pair_row(sc.name, how, plant, m, pid))
    return rows


def format_table(rows: Sequence[Row]) -> str:
    """Markdown: figures as LPV-MPC / PID, ratios, and the targets met."""
    head = (
        "| scenario | run | plant | RMSE u m/s | RMSE q °/s | RMSE r °/s | fin travel ° | ratio u / q / r / travel "
        "| fallbacks | targets met |"
    )
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        met = r.met()
        ratios = " / ".join(
            f"{x:.2f}" for x in (r.ratio(p) for p in (r.rmse_u_m_s, r.rmse_q_deg_s, r.rmse_r_deg_s, r.fin_travel_deg))
        )
        lines.append(
            f"| {r.scenario} | {r.how} | {r.plant} | {r.rmse_u_m_s[0]:.3f} / {r.rmse_u_m_s[1]:.3f} "
            f"| {r.rmse_q_deg_s[0]:.3f} / {r.rmse_q_deg_s[1]:.3f} | {r.rmse_r_deg_s[0]:.3f} / {r.rmse_r_deg_s[1]:.3f} "
            f"| {r.fin_travel_deg[0]:.0f} / {r.fin_travel_deg[1]:.0f} | {ratios} "
            f"| {r.fallbacks[0]} / {r.fallbacks[1]} | {', '.join(k for k, ok in met.items() if ok) or 'none'} |"
        )
    n = len(rows)
    counts = {k: sum(r.met()[k] for r in rows) for k in ("u", "q", "r", "travel")}
    lines.append("")
    lines.append(
        "figures are LPV-MPC / PID; targets: q, r ratio <= 0.7, u <= 1.0, actual fin travel <= 1.0; rows meeting "
        + ", ".join(f"{k} {v}/{n}" for k, v in counts.items())
        + f"; all four: {sum(all(r.met().values()) for r in rows)}/{n}"
    )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sitl evaluate",
        description="Run LPV-MPC and PID over the evaluation set (" + ", ".join(EVALUATION) + "), in-process and "
        "through the processes, and print one table against the issue-12 targets.",
    )
    p.add_argument("--plant-file", metavar="FILE", help="simulated vehicle file (model mismatch; default: nominal)")
    p.add_argument("--scenarios", metavar="A,B", help="comma-separated scenarios (default: the evaluation set)")
    p.add_argument("--only", choices=HOWS, default=None, help="one run kind only (default: in-process and processes)")
    p.add_argument("--noise-scale", type=float, default=1.0, help="sensor noise multiplier of the process runs")
    p.add_argument("--out", metavar="DIR", type=Path, help="keep the process runs' files here (default: discarded)")
    p.add_argument(
        "--busy-poll",
        action="store_true",
        help="process runs busy-poll their link from a CPU each (faster on an idle machine; default: they sleep)",
    )
    p.add_argument(
        "--mpc",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="an LPV-MPC setting for its runs only, VALUE in TOML (horizon=30, preview=false); repeatable",
    )
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead of the table")
    p.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    return p


def main_evaluate(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    scenarios = args.scenarios.split(",") if args.scenarios else list(EVALUATION)
    hows = [args.only] if args.only else list(HOWS)
    try:
        mpc = parse_mpc(args.mpc)
    except ValueError as exc:
        print(f"sitl evaluate: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    try:
        with tempfile.TemporaryDirectory(prefix="sitl-evaluate-") as tmp:
            out = args.out if args.out is not None else Path(tmp)
            rows = evaluate(
                scenarios, hows, args.plant_file, out, args.noise_scale, not args.quiet, args.busy_poll, mpc
            )
    except (VehicleFileError, ScenarioError) as exc:
        print(f"sitl evaluate: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps([r.to_json() for r in rows], indent=2))
    else:
        print(format_table(rows))
    return 0
