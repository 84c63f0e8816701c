"""`sitl campaign`: the command line."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from autopilot import cliargs
from sitl.campaign.executors import make_executor
from sitl.campaign.report import format_summary
from sitl.campaign.results import RESULTS_JSONL
from sitl.campaign.run import finalize, run_campaign
from sitl.campaign.spec import CampaignSpecError, load_spec


def build_parser() -> argparse.ArgumentParser:
    p = cliargs.OneLineParser(
        prog="sitl campaign",
        description="Monte Carlo robustness campaign: the scenarios of SPEC flown by each controller against "
        "plants perturbed as SPEC says, the controllers keeping the nominal model. Rows are appended to "
        "DIR/results.jsonl as runs finish; re-running the same command resumes an interrupted campaign. When "
        "complete: DIR/results.npz and results.csv (one row per run), summary.json, the printed summary, and "
        "figures. Exit status 0 complete, 3 incomplete (--max-runs), 130 interrupted, 2 bad spec.",
    )
    p.add_argument("spec", metavar="SPEC.toml", help="campaign spec (example: sitl/campaigns/mismatch20.toml)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: runs/campaign-<name>)")
    p.add_argument(
        "--workers",
        type=cliargs.int_type(0, 4096),
        default=None,
        help="local worker processes (default: all cores; 0: serial)",
    )
    p.add_argument("--ray", metavar="ADDRESS", default=None, help="run on Ray: 'local' or a cluster address")
    p.add_argument(
        "--runs", type=cliargs.int_type(1, 10_000_000), default=None, help="override the spec's number of draws"
    )
    p.add_argument(
        "--max-runs",
        type=cliargs.int_type(0, 10_000_000),
        default=None,
        help="stop after this many runs (resume later)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    return p


def main_campaign(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        spec = load_spec(args.spec)
    except CampaignSpecError as exc:
        print(f"sitl campaign: error: {exc}", file=sys.stderr)
        return 2
    if args.runs is not None:
        spec = dataclasses.replace(spec, runs=args.runs, digest=f"{spec.digest}+runs={args.runs}")
    out = Path(args.out) if args.out else Path("runs") / f"campaign-{spec.name}"
    # One BLAS thread per worker (inherited by spawned workers; numpy reads it at import): the workers already
    # use every core, and the MPC's small matrices gain nothing from threads.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        executor = make_executor(args.workers, args.ray)
    except ImportError:
        print("sitl campaign: error: --ray needs the optional extra: pip install '.[campaign]'", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        outcome = run_campaign(spec, out, executor, args.max_runs, progress=not args.quiet)
    except FileExistsError as exc:
        print(f"sitl campaign: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\nsitl campaign: interrupted; finished runs are kept in {out / RESULTS_JSONL}", file=sys.stderr)
        return 130
    finally:
        executor.close()
    elapsed = time.monotonic() - t0
    rate = f"{60 * outcome.ran_now / elapsed:.1f} runs/min" if elapsed > 0 and outcome.ran_now else "no new runs"
    if not outcome.complete:
        print(f"campaign {spec.name}: {outcome.done}/{outcome.total} runs done ({rate}); re-run to resume")
        return 3
    summary = finalize(spec, out, figures=not args.no_figures)
    if not args.quiet:
        print(f"campaign {spec.name} ({spec.source}): {spec.description}")
        print(f"{outcome.total} runs, {outcome.ran_now} run now ({rate})\n")
        print(format_summary(summary))
        print(f"\noutputs in {out}/")
    return 0
