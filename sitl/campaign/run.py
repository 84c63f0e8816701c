"""Running a campaign (resuming what results.jsonl already holds) and finalizing it into the table and summary."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sitl.campaign.executors import Executor
from sitl.campaign.report import summarize, write_figures
from sitl.campaign.results import RESULTS_JSONL, RowLog, build_table, read_rows, write_table
from sitl.campaign.runs import jobs_of, run_job
from sitl.campaign.spec import CampaignSpec
from sitl.progress import ProgressBar


@dataclass
class CampaignOutcome:
    done: int
    """Runs finished so far (all invocations)."""
    total: int
    ran_now: int
    """Runs executed by this invocation."""
    complete: bool


def run_campaign(
    spec: CampaignSpec,
    out: Path,
    executor: Executor,
    max_runs: int | None = None,
    progress: bool = False,
) -> CampaignOutcome:
    """Run every job not yet in ``out/results.jsonl`` (at most ``max_runs`` of them), appending each row."""
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "campaign.json"
    meta = {"name": spec.name, "source": spec.source, "digest": spec.digest, "seed": spec.seed}
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        if old.get("digest") != spec.digest:
            raise FileExistsError(
                f"{out} holds campaign {old.get('name')!r} from a different spec ({old.get('source')}); "
                "use another --out to start a new campaign"
            )
    else:
        meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    jobs = jobs_of(spec)
    finished = read_rows(out / RESULTS_JSONL)
    todo = [j for j in jobs if j.key not in finished]
    if max_runs is not None:
        todo = todo[:max_runs]
    bar = ProgressBar("campaign", len(todo), progress, rate_unit="runs", off_tty=True)
    log = RowLog(out / RESULTS_JSONL)
    ran = 0
    try:
        for row in executor.run(run_job, todo):
            log.append(row)
            finished[row["key"]] = row
            ran += 1
            bar.advance()
    finally:
        log.close()
        bar.close()
    done = sum(1 for j in jobs if j.key in finished)
    return CampaignOutcome(done, len(jobs), ran, done == len(jobs))


def finalize(spec: CampaignSpec, out: Path, figures: bool = True) -> dict[str, Any]:
    """Build the table, summary.json and figures from ``results.jsonl`` (the campaign must be complete)."""
    finished = read_rows(out / RESULTS_JSONL)
    rows = [finished[j.key] for j in jobs_of(spec)]  # table order, whatever order the runs finished in
    cols = build_table(rows)
    write_table(cols, out)
    summary = summarize(spec, cols)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if figures:
        write_figures(spec, cols, summary, out)
    return summary
