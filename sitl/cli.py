"""`sitl`: the software-in-the-loop side of the REMUS 100 autopilot (simulator, validation, experiments)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from autopilot import cliargs
from autopilot.model.vehicle import VehicleFileError, load_vehicle
from autopilot.shutdown import exit_code
from sitl.scenario import ScenarioError


def _cmd_validate(args: argparse.Namespace) -> int:
    from sitl.validate import format_table, run_cases

    vehicle = load_vehicle(args.vehicle)
    results = run_cases(vehicle)
    if args.json:
        print(json.dumps([r.to_json() for r in results], indent=2))
    else:
        print(f"REMUS 100 plant validation ({vehicle.source})")
        print(format_table(results))
        failed = [r.name for r in results if not r.passed]
        print(f"\n{len(results) - len(failed)} passed, {len(failed)} failed")
    return 0 if all(r.passed for r in results) else 1


def _out_dir(path: str | None, scenario: str, force: bool) -> Path:
    out = Path(path) if path else Path("runs") / f"{scenario}-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.is_dir() and any(out.iterdir()) and not force:
        raise FileExistsError(f"output directory {out} exists and is not empty (use --force to overwrite)")
    return cliargs.output_dir(out)


def _cmd_run(args: argparse.Namespace) -> int:
    from autopilot.control.factory import Kind
    from sitl.metrics import compute_metrics
    from sitl.plots import write_figures
    from sitl.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    plant = load_vehicle(args.plant_file) if args.plant_file is not None else None  # bad file: one-line error
    kinds = [Kind.LPV_MPC, Kind.PID] if args.controller == "both" else [Kind(args.controller)]
    if Kind.NMPC in kinds and not args.in_process:
        print("sitl run: error: --controller nmpc is a benchmark peer and runs --in-process only", file=sys.stderr)
        return 2
    out = _out_dir(args.out, scenario.name, args.force)
    logs = {}
    table = []
    how = "in-process" if args.in_process else f"processes, {args.vehicle_link} vehicle link, "
    how += "" if args.in_process else ("real time" if args.realtime else "lockstep")
    how += f", plant {args.plant_file}" if args.plant_file is not None else ""
    noise = "no noise" if args.in_process else f"sensor noise x{args.noise_scale:g}, EKF"
    run_kind = f"{'in-process' if args.in_process else 'processes'}, {noise}"
    run_kind += f", plant {Path(args.plant_file).name}" if args.plant_file is not None else ""
    for kind in kinds:
        sub = out / kind.value if len(kinds) > 1 else out
        sub.mkdir(parents=True, exist_ok=True)
        if args.in_process:
            from sitl.runner import run_in_process

            result = run_in_process(scenario, kind, progress=not args.quiet, plant_vehicle=plant)
        else:
            from sitl.procrun import run_processes

            if not args.quiet:
                print(f"{kind.value}: starting sitl and autopilot processes ({how}) ...", file=sys.stderr)
            result = run_processes(
                scenario,
                kind,
                sub,
                vehicle_link=args.vehicle_link,
                realtime=args.realtime,
                noise_scale=args.noise_scale,
                busy_poll=False if args.no_busy_poll else None,
                plant_file=args.plant_file,
            )
            if not args.quiet and result.sitl_stats.get("speedup"):
                sim_s = result.log.k * result.log.dt_s
                print(
                    f"{kind.value}: {sim_s:.0f} s simulated, closed loop {result.sitl_stats['speedup']:.1f}x real "
                    f"time (first to last step), {sim_s / result.wall_s:.1f}x from arming to the SITL's exit",
                    file=sys.stderr,
                )
            if any("timed setpoint arrived late" in t for t in result.statustexts):
                print(
                    f"{kind.value}: warning: timed setpoints arrived late (this machine too busy for the 2 s lead): "
                    "this run is not repeatable byte for byte",
                    file=sys.stderr,
                )
        result.log.write_csv(sub / "log.csv")
        metrics = compute_metrics(result.log, result.limits, kind.value, scenario.name)
        (sub / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        fin_rate = math.radians(result.vehicle.limits.fin_rate_max_deg_s)
        write_figures({kind.value: result.log}, sub, run_kind, result.limits, fin_rate)
        logs[kind.value] = result.log
        table_limits = result.limits
        table.append(metrics)
    if len(kinds) > 1:
        write_figures(logs, out, run_kind, table_limits, fin_rate)
        (out / "comparison.json").write_text(json.dumps(table, indent=2) + "\n")
    print(f"scenario {scenario.name} ({how}): {scenario.description}")
    print(format_metrics_table(table))
    print(f"\noutputs in {out}/")
    return 0


def format_metrics_table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'controller':<10} {'rmse u m/s':>10} {'rmse q deg/s':>12} {'rmse r deg/s':>12} "
        f"{'sum|du| ds,dr deg':>18} {'sum|dX| N':>9} {'viol':>4} {'fail':>4} {'p50 us':>7} {'p99 us':>7}"
    )
    lines = [head, "-" * len(head)]
    for m in rows:
        ch, ef, so = m["channels"], m["effort"], m["solver"]
        du = ef["sum_abs_du"]
        lines.append(
            f"{m['controller']:<10} {ch['u']['rmse']:>10.4f} {math.degrees(ch['q']['rmse']):>12.4f} "
            f"{math.degrees(ch['r']['rmse']):>12.4f} {math.degrees(du[0]):>8.1f},{math.degrees(du[1]):>8.1f} "
            f"{du[2]:>10.1f} {m['constraints']['violations']:>4d} {so['failures']:>4d} {so['p50_us']:>7.0f} "
            f"{so['p99_us']:>7.0f}"
        )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = cliargs.OneLineParser(prog="sitl", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    v = sub.add_parser(
        "validate",
        help="run the published validation cases of the plant model",
        description="Simulate the published REMUS 100 validation cases (Prestero 2001) and print a table of "
        "published value, simulated value, tolerance and pass/fail. Exit status 1 if any case fails.",
    )
    v.add_argument("--json", action="store_true", help="print a JSON list instead of the table")
    v.add_argument("--vehicle", metavar="FILE", help="vehicle description TOML (default: built-in REMUS 100)")
    v.set_defaults(func=_cmd_validate)

    r = sub.add_parser(
        "run",
        help="run a closed-loop experiment (default: the paper scenario, LPV-MPC and PID, through processes)",
        description="Run a closed-loop experiment and write DIR/log.csv, DIR/metrics.json and the paper's "
        "Figs. 2-6 as PNG. By default the SITL and the autopilot run as two processes: the SITL simulates the "
        "vehicle with sensor noise, the autopilot estimates with its EKF and controls, and this command acts as "
        "the ground station, sending the scenario's references as MAVLink setpoints (DIR/telemetry.tlog holds "
        "that link). With --controller both (the default) each controller gets DIR/<controller>/ and the "
        "comparison figures and comparison.json go to DIR. An existing non-empty DIR is never overwritten "
        "unless --force is given.",
    )
    r.add_argument(
        "--in-process", action="store_true", help="plant and controller in this process, true state, no noise"
    )
    r.add_argument(
        "--vehicle-link", choices=["mavlink", "zenoh"], default="mavlink", help="SITL-autopilot link (processes)"
    )
    r.add_argument("--realtime", action="store_true", help="pace the SITL by the wall clock instead of lockstep")
    r.add_argument(
        "--no-busy-poll",
        action="store_true",
        help="lockstep: let the SITL and the autopilot sleep between steps instead of pinning them to two CPUs "
        "and busy-polling their link (the default with >= 2 CPUs: faster, but two cores at 100%% for the run)",
    )
    r.add_argument(
        "--noise-scale",
        type=cliargs.number_type(0.0, 100.0),
        default=1.0,
        help="sensor noise multiplier for process runs (default 1)",
    )
    r.add_argument(
        "--scenario", default="paper", metavar="NAME|FILE", help="built-in name or TOML file (default: paper)"
    )
    r.add_argument(
        "--controller",
        default="both",
        choices=["lpv-mpc", "pid", "nmpc", "both"],
        help="controller(s) to run (default: both)",
    )
    r.add_argument(
        "--plant-file",
        metavar="FILE",
        help="the simulated vehicle (SITL or in-process plant) flies this vehicle file while the autopilot keeps "
        "the scenario's (model mismatch; e.g. sitl/plants/remus100_coeff20.toml, +-20 %% coefficient errors)",
    )
    r.add_argument("--out", metavar="DIR", help="output directory (default: runs/<scenario>-<timestamp>)")
    r.add_argument("--force", action="store_true", help="allow writing into an existing non-empty DIR")
    r.add_argument("--quiet", action="store_true", help="no progress bar or per-run progress and speed lines")
    r.set_defaults(func=_cmd_run)

    sub.add_parser(
        "vehicle",
        help="run the SITL vehicle process alone (plant, sensors, actuators, vehicle link)",
        add_help=False,
        description="See `sitl vehicle --help`.",
    )

    sub.add_parser(
        "gcs",
        help="scriptable ground station: arm, send setpoints or a scenario's references, print telemetry",
        add_help=False,
        description="See `sitl gcs --help`.",
    )
    sub.add_parser(
        "evaluate",
        help="LPV-MPC against PID over the evaluation set, in-process and through the processes, as one table",
        add_help=False,
        description="See `sitl evaluate --help`.",
    )
    sub.add_parser(
        "campaign",
        help="Monte Carlo robustness campaign: scenarios x perturbations x controllers, local pool or Ray",
        add_help=False,
        description="See `sitl campaign --help`.",
    )

    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # `sitl vehicle` and `sitl gcs` own their whole command line (including --help).
    if argv[:1] == ["vehicle"]:
        from sitl.vehicle_sim import main_vehicle

        return main_vehicle(argv[1:])
    if argv[:1] == ["gcs"]:
        from sitl.gcs import main_gcs

        return main_gcs(argv[1:])
    if argv[:1] == ["evaluate"]:
        from sitl.evaluate import main_evaluate

        return main_evaluate(argv[1:])
    if argv[:1] == ["campaign"]:
        from sitl.campaign import main_campaign

        return main_campaign(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        rc: int = args.func(args)
    except (VehicleFileError, ScenarioError, FileExistsError, cliargs.InputError) as exc:
        print(f"sitl: error: {cliargs.one_line(exc)}", file=sys.stderr)
        return 2
    return rc


def run() -> int:
    """The console script's entry point: main() for a process of its own."""
    return exit_code(main())


if __name__ == "__main__":
    sys.exit(run())
