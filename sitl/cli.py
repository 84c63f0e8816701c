"""`sitl`: the software-in-the-loop side of the REMUS 100 autopilot (simulator, validation, experiments)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from autopilot.vehicle import VehicleFileError, load_vehicle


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl", description=__doc__)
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
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        rc: int = args.func(args)
    except VehicleFileError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
    return rc


if __name__ == "__main__":
    sys.exit(main())
