"""Monte Carlo robustness campaigns: many closed-loop runs with a perturbed plant and a nominal controller model.

A campaign spec (TOML, example ``sitl/campaigns/mismatch20.toml``) names scenarios, controllers, a number of runs
and the perturbation ranges. Run ``i`` draws its plant (hydrodynamic coefficients, mass properties), ocean current,
feedback-noise level and seed, and initial-state offsets from ``numpy.random.default_rng([seed, i])``: a pure
function of (campaign seed, run index), so any run, e.g. a failure, is reproduced from those two numbers. Every
controller flies every draw (paired comparison). The controller's internal model stays nominal (model mismatch).

Results (in ``--out DIR``):

- ``results.jsonl``: one JSON line per finished run, appended, flushed and fsynced as each run finishes. It is the
  campaign's durable state: an interrupted campaign re-run with the same command skips every run found there.
- ``results.npz`` + ``results.csv``: the columnar table, one row per run sorted by (scenario, run index,
  controller), built from ``results.jsonl`` when the campaign is complete. Columns: ``p.*`` the drawn parameters,
  ``m.*`` metrics.json flattened, ``s.*`` the stability verdict. Format choice: compressed NumPy ``.npz`` (one array
  per column, ``np.load``) rather than Parquet, because numpy is already a dependency and a campaign is a few
  thousand rows at most, where Parquet's advantages (predicate push-down, huge files) do not matter; the CSV
  twin opens in any spreadsheet or ``pandas.read_csv``.
- ``summary.json`` (and the printed table): RMSE percentiles per controller and channel, stable share, worst cases.
- ``fig_rmse_box.png`` (box plots per controller), ``fig_worst_<controller>.png`` (the worst run re-simulated).

Executors: a local process pool (default, all cores; ``--workers 0`` runs in this process) or Ray (``--ray local``
or ``--ray ADDRESS``, optional extra ``campaign``). Timing columns (``*_us``, ``wall_s``) aside, the table is
bitwise identical whichever executor ran it: a run's result depends only on its job, never on the worker.

The package, in the order a campaign flows: ``spec`` (the TOML, checked), ``draws`` (run i's perturbation),
``runs`` (one job simulated, its stability verdict, its row), ``executors`` (serial, process pool, Ray),
``results`` (results.jsonl and the table), ``report`` (summary and figures), ``run`` (run and resume, finalize)
and ``cli`` (``sitl campaign``).
"""

from __future__ import annotations

from sitl.campaign.cli import build_parser, main_campaign
from sitl.campaign.draws import Draw, draw, perturbed_plant, perturbed_scenario
from sitl.campaign.executors import Executor, PoolExecutor, RayExecutor, SerialExecutor, make_executor
from sitl.campaign.report import format_summary, summarize, write_figures
from sitl.campaign.results import (
    RESULTS_JSONL,
    TIMING_SUFFIXES,
    RowLog,
    build_table,
    is_timing,
    load_table,
    read_rows,
    write_table,
)
from sitl.campaign.run import CampaignOutcome, finalize, run_campaign
from sitl.campaign.runs import Job, jobs_of, run_job, run_key, simulate, steady_rate_error, verdict
from sitl.campaign.spec import (
    HYDRO_NAMES,
    CampaignSpec,
    CampaignSpecError,
    Perturbations,
    Stability,
    load_spec,
    parse_spec,
)

__all__ = [
    "HYDRO_NAMES",
    "RESULTS_JSONL",
    "TIMING_SUFFIXES",
    "CampaignOutcome",
    "CampaignSpec",
    "CampaignSpecError",
    "Draw",
    "Executor",
    "Job",
    "Perturbations",
    "PoolExecutor",
    "RayExecutor",
    "RowLog",
    "SerialExecutor",
    "Stability",
    "build_parser",
    "build_table",
    "draw",
    "finalize",
    "format_summary",
    "is_timing",
    "jobs_of",
    "load_spec",
    "load_table",
    "main_campaign",
    "make_executor",
    "parse_spec",
    "perturbed_plant",
    "perturbed_scenario",
    "read_rows",
    "run_campaign",
    "run_job",
    "run_key",
    "simulate",
    "steady_rate_error",
    "summarize",
    "verdict",
    "write_figures",
    "write_table",
]
