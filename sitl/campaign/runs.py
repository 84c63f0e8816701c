"""One job (scenario, draw, controller): simulate it in-process, judge its stability, flatten it into a row."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot.control.factory import Kind
from autopilot.model.state import PHI, THETA, Q, R
from autopilot.model.vehicle import load_vehicle
from sitl.campaign.draws import Draw, draw, perturbed_plant, perturbed_scenario
from sitl.campaign.spec import CampaignSpec, Stability
from sitl.scenario import Scenario


@dataclass(frozen=True)
class Job:
    """Everything one run needs (picklable; sent to a worker)."""

    scenario_index: int
    scenario: Scenario
    controller: str
    draw: Draw
    noise_sigma: tuple[float, float, float]
    stability: Stability

    @property
    def key(self) -> str:
        return run_key(self.scenario_index, self.draw.index, self.controller)


def run_key(scenario_index: int, run_index: int, controller: str) -> str:
    return f"{scenario_index}/{run_index}/{controller}"


def jobs_of(spec: CampaignSpec) -> list[Job]:
    """All runs in table order: scenario, run index, controller."""
    draws = [draw(spec.perturb, spec.seed, i) for i in range(spec.runs)]
    return [
        Job(j, sc, c, d, spec.perturb.noise_sigma, spec.stability)
        for j, sc in enumerate(spec.scenarios)
        for d in draws
        for c in spec.controllers
    ]


def simulate(job: Job) -> Any:
    """Re-simulate a job and return its ``RunResult`` (for the figures, or to reproduce a failure)."""
    from sitl.runner import run_in_process

    nominal = load_vehicle(job.scenario.vehicle_file)
    sigma = tuple(s * job.draw.noise_level for s in job.noise_sigma)
    noise = (sigma[0], sigma[1], sigma[2]) if any(sigma) else None
    return run_in_process(
        perturbed_scenario(job.scenario, job.draw),
        Kind(job.controller),
        vehicle=nominal,
        progress=False,
        feedback_noise=noise,
        plant_vehicle=perturbed_plant(nominal, job.draw),
    )


def _flatten(prefix: str, v: Any, out: dict[str, Any]) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flatten(f"{prefix}.{k}", x, out)
    elif isinstance(v, list):
        for i, x in enumerate(v):
            _flatten(f"{prefix}.{i}", x, out)
    elif isinstance(v, str):
        return  # controller and scenario names are columns of their own
    else:
        out[prefix] = v


def steady_rate_error(refs: np.ndarray, states: np.ndarray, dt_s: float, s: Stability) -> float:
    """Largest |mean q or r error| (rad/s) over steady_window_s, at ticks where every reference (u, q, r) has
    been constant for steady_settle_s (0 when no tick is steady)."""
    n = len(refs)
    settle, win = round(s.steady_settle_s / dt_s), max(1, round(min(s.steady_window_s, s.steady_settle_s) / dt_s))
    changed = np.flatnonzero(np.any(np.abs(np.diff(refs, axis=0)) > 1e-12, axis=1)) + 1  # a reference moved
    last_change = np.zeros(n, dtype=np.int64)
    last_change[changed] = changed
    last_change = np.maximum.accumulate(last_change)
    k = np.arange(n)
    steady = k[(k - last_change >= settle) & (k >= max(settle, win) - 1)]
    if steady.size == 0:
        return 0.0
    worst = 0.0
    for ri, si in ((1, Q), (2, R)):
        c = np.concatenate([[0.0], np.cumsum(refs[:, ri] - states[:, si])])
        mean = (c[steady + 1] - c[steady + 1 - win]) / win
        worst = max(worst, float(np.max(np.abs(mean))))
    return worst


def verdict(
    states: np.ndarray, metrics: dict[str, Any], s: Stability, refs: np.ndarray | None = None, dt_s: float = 0.01
) -> dict[str, Any]:
    """``s.*`` columns: finite, largest |theta| and |phi| (deg), the steady rate error (deg/s, with ``refs``),
    stable, and the first reason if not."""
    finite = bool(np.all(np.isfinite(states)))
    theta = float(np.degrees(np.max(np.abs(states[:, THETA])))) if finite else math.inf
    phi = float(np.degrees(np.max(np.abs(states[:, PHI])))) if finite else math.inf
    steady = math.degrees(steady_rate_error(refs, states, dt_s, s)) if finite and refs is not None else 0.0
    steady = steady if finite else math.inf
    ch = metrics["channels"]
    checks = [
        (finite, "non-finite state"),
        (theta < s.max_abs_theta_deg, "|theta| bound"),
        (phi < s.max_abs_phi_deg, "|phi| bound"),
        (ch["u"]["rmse"] < s.rmse_u_max_m_s, "rmse u bound"),
        (math.degrees(ch["q"]["rmse"]) < s.rmse_q_max_deg_s, "rmse q bound"),
        (math.degrees(ch["r"]["rmse"]) < s.rmse_r_max_deg_s, "rmse r bound"),
        (steady < s.steady_rate_max_deg_s, "steady rate offset"),
    ]
    reason = next((why for ok, why in checks if not ok), "")
    return {
        "s.finite": finite,
        "s.max_abs_theta_deg": theta,
        "s.max_abs_phi_deg": phi,
        "s.steady_rate_error_deg_s": steady,
        "s.stable": not reason,
        "s.reason": reason,
    }


def run_job(job: Job) -> dict[str, Any]:
    """Run one job and return its row (never raises: an exception is a failed run with its message)."""
    from sitl.metrics import compute_metrics

    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "key": job.key,
        "scenario": job.scenario.name,
        "scenario_index": job.scenario_index,
        "run_index": job.draw.index,
        "controller": job.controller,
        **job.draw.params(),
    }
    try:
        with np.errstate(all="ignore"):  # a diverging plant overflows; the verdict reports it
            result = simulate(job)
            metrics = compute_metrics(result.log, result.limits, job.controller, job.scenario.name)
        flat: dict[str, Any] = {}
        _flatten("m", metrics, flat)
        row.update(flat)
        log = result.log
        row.update(verdict(log.states, metrics, job.stability, log.refs, log.dt_s))
        row["error"] = ""
    except Exception as exc:  # one run failing must not stop the campaign
        row.update({"s.finite": False, "s.stable": False, "s.reason": "exception", "error": repr(exc)})
    row["wall_s"] = time.perf_counter() - t0
    return row
