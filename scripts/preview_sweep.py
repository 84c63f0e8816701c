"""LPV-MPC over the evaluation set for several horizons, with and without reference preview, against one PID run.

What `sitl evaluate --mpc horizon=N --mpc preview=B` prints, for every (N, preview) at once, with the PID flown
once per scenario and run kind (it has no horizon and no preview): the rows are `sitl evaluate`'s, one table per
variant, plus the LPV-MPC tick p50 / p99 of each row (in-process: the runner's step time; through the
processes: the solve_us the autopilot logs). The horizon and preview defaults are chosen by these figures
(docs/evaluation.md).

    .venv/bin/python scripts/preview_sweep.py [--horizons 10 30 50] [--preview both|on|off] [--variants 10:off,30:on]
        [--only in-process|processes] [--plant-file FILE] [--scenarios A,B] [--timeout S] [--json]

(``--variants`` instead of the horizons × preview cross product; ``--timeout``: wall seconds a process run may
take, default sitl's 60 + 3 × duration, too short on a loaded machine.)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from autopilot.control.factory import Kind
from autopilot.model.vehicle import load_vehicle
from sitl.evaluate import EVALUATION, HOWS, Row, _figures, format_table, pair_row, run_one, with_mpc
from sitl.metrics import compute_metrics
from sitl.scenario import Scenario, load_scenario

row = pair_row  # one row from LPV-MPC's and the PID's figures, as sitl evaluate pairs them


def one(sc: Scenario, kind: Kind, how: str, plant: str | None, out: Path, timeout_s: float | None) -> dict[str, Any]:
    """sitl.evaluate.run_one, with a process run's wall-time limit."""
    if how == "in-process" or timeout_s is None:
        return run_one(sc, kind, how, plant, out, 1.0)
    from sitl.procrun import run_processes

    pr = run_processes(sc, kind, out, noise_scale=1.0, plant_file=plant, timeout_s=timeout_s)
    return compute_metrics(pr.log, pr.limits, kind.value, sc.name)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--horizons", type=int, nargs="+", default=[10, 30, 50])
    p.add_argument("--preview", choices=("both", "on", "off"), default="both")
    p.add_argument("--variants", metavar="N:on|off,...", default=None)
    p.add_argument("--timeout", type=float, default=None)
    p.add_argument("--only", choices=HOWS, default=None)
    p.add_argument("--plant-file", metavar="FILE")
    p.add_argument("--scenarios", metavar="A,B")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    if args.plant_file is not None:
        load_vehicle(args.plant_file)
    scenarios = [load_scenario(s) for s in (args.scenarios.split(",") if args.scenarios else EVALUATION)]
    hows = [args.only] if args.only else list(HOWS)
    previews = {"both": (False, True), "on": (True,), "off": (False,)}[args.preview]
    variants = [(n, pv) for n in args.horizons for pv in previews]
    if args.variants:
        variants = [(int(v.split(":")[0]), v.split(":")[1] == "on") for v in args.variants.split(",")]
    rows: dict[tuple[int, bool], list[Row]] = {v: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="preview-sweep-") as tmp:
        out = Path(tmp)
        for sc in scenarios:
            for how in hows:
                print(f"sweep: {sc.name} {how} pid ...", file=sys.stderr, flush=True)
                pid = _figures(one(sc, Kind.PID, how, args.plant_file, out / sc.name / how / "pid", args.timeout))
                for n, pv in variants:
                    print(f"sweep: {sc.name} {how} lpv-mpc N={n} preview={pv} ...", file=sys.stderr, flush=True)
                    flown = with_mpc(sc, {"horizon": n, "preview": pv})
                    sub = out / sc.name / how / f"mpc-{n}-{pv}"
                    m = _figures(one(flown, Kind.LPV_MPC, how, args.plant_file, sub, args.timeout))
                    rows[(n, pv)].append(row(sc.name, how, args.plant_file, m, pid))
    if args.json:
        doc = [{"horizon": n, "preview": pv, "rows": [r.to_json() for r in rows[(n, pv)]]} for n, pv in variants]
        print(json.dumps(doc, indent=2))
        return 0
    for n, pv in variants:
        print(f"\n### LPV-MPC N = {n}, preview {'on' if pv else 'off'}\n")
        print(format_table(rows[(n, pv)]))
        ticks = ", ".join(
            f"{r.scenario} {r.how} {r.tick_p50_us[0]:.0f} / {r.tick_p99_us[0]:.0f}" for r in rows[(n, pv)]
        )
        print(f"\nLPV-MPC tick p50 / p99 (µs): {ticks}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
