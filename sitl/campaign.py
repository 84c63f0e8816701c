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
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from autopilot import cliargs
from autopilot.control.factory import Kind
from autopilot.model.state import PHI, PSI, THETA, P, Q, R, U, V, W
from autopilot.model.vehicle import Hydrodynamics, Vehicle, load_vehicle
from sitl import tomlcheck
from sitl.scenario import Scenario, ScenarioError, load_scenario

HYDRO_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Hydrodynamics))
_INITIAL: dict[str, int] = {
    "u_m_s": U,
    "v_m_s": V,
    "w_m_s": W,
    "p_deg_s": P,
    "q_deg_s": Q,
    "r_deg_s": R,
    "phi_deg": PHI,
    "theta_deg": THETA,
    "psi_deg": PSI,
}
TIMING_SUFFIXES = ("_us", "wall_s")  # columns that measure the machine, not the closed loop
RESULTS_JSONL = "results.jsonl"


class CampaignSpecError(tomlcheck.FieldError):
    """A campaign spec error (see tomlcheck.FieldError)."""


# ------------------------------------------------------------------------------------------------------ spec
@dataclass(frozen=True)
class Stability:
    """A run is stable if every state stays finite and these bounds hold."""

    max_abs_theta_deg: float = 60.0
    """Largest |pitch angle| over the run (deg)."""
    max_abs_phi_deg: float = 60.0
    """Largest |roll angle| over the run (deg)."""
    rmse_u_max_m_s: float = 0.3
    """Largest speed-tracking RMSE (m/s)."""
    rmse_q_max_deg_s: float = 3.0
    """Largest pitch-rate RMSE (deg/s)."""
    rmse_r_max_deg_s: float = 3.0
    """Largest yaw-rate RMSE (deg/s)."""
    steady_rate_max_deg_s: float = 1.0
    """Largest steady pitch- or yaw-rate error (deg/s): the error averaged over the last steady_window_s, at
    every tick where the references have held still for steady_settle_s (catches a run that holds a rate offset
    while its RMSE stays under the bounds above)."""
    steady_settle_s: float = 4.0
    """How long every reference (u, q, r) must have been constant before a tick counts as steady (s)."""
    steady_window_s: float = 1.0
    """Averaging window of the steady error (s), at most steady_settle_s."""


@dataclass(frozen=True)
class Perturbations:
    """Perturbation ranges. Half-widths are relative for scale factors (0.2: x U(0.8, 1.2)), absolute otherwise."""

    hydro: tuple[tuple[str, float], ...] = ()
    """(coefficient, relative half-width) for every perturbed hydrodynamic coefficient, in field order."""
    mass: float = 0.0
    """Relative half-width for the rigid-body mass (the weight follows, W - B is kept)."""
    inertia: float = 0.0
    """Relative half-width for each of Ixx, Iyy, Izz."""
    zg: float = 0.0
    """Relative half-width for the CG height below the CB."""
    current_max_m_s: float = 0.0
    """Largest horizontal current speed (m/s); the direction is uniform over 360 deg."""
    noise_sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Feedback-noise sigmas at level 1 for u (m/s), q and r (rad/s)."""
    noise_level: tuple[float, float] = (0.0, 0.0)
    """Range of the noise level multiplier."""
    initial: tuple[tuple[str, float], ...] = ()
    """(initial-state key, absolute half-width in the key's unit) added to the scenario's initial state."""


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    description: str
    seed: int
    runs: int
    controllers: tuple[str, ...]
    scenarios: tuple[Scenario, ...]
    perturb: Perturbations
    stability: Stability
    source: str
    digest: str
    """SHA-256 of the spec text: a resumed campaign must be the same campaign."""


def _num(path: str, where: str, v: object, lo: float = -math.inf) -> float:
    return tomlcheck.number(CampaignSpecError, path, where, v, lo)


def _int(path: str, where: str, v: object, lo: int) -> int:
    return tomlcheck.integer(CampaignSpecError, path, where, v, lo)


def _table(path: str, where: str, v: object, allowed: set[str] | None) -> dict[str, Any]:
    return tomlcheck.table(CampaignSpecError, path, where, v, allowed)


def _perturbations(path: str, doc: dict[str, Any]) -> Perturbations:
    t = _table(path, "perturb", doc, {"hydro", "mass", "current", "noise", "initial"})
    hydro_t = _table(path, "perturb.hydro", t.get("hydro", {}), {"default", *HYDRO_NAMES})
    default = _num(path, "perturb.hydro.default", hydro_t.get("default", 0.0), 0.0)
    if default >= 1.0:
        raise CampaignSpecError(path, "perturb.hydro.default", "must be < 1 (a scale factor must stay > 0)")
    hydro = []
    for name in HYDRO_NAMES:
        h = _num(path, f"perturb.hydro.{name}", hydro_t.get(name, default), 0.0)
        if h >= 1.0:
            raise CampaignSpecError(path, f"perturb.hydro.{name}", "must be < 1 (a scale factor must stay > 0)")
        if h > 0.0:
            hydro.append((name, h))
    mass_t = _table(path, "perturb.mass", t.get("mass", {}), {"mass", "inertia", "zg"})
    rel = {k: _num(path, f"perturb.mass.{k}", mass_t.get(k, 0.0), 0.0) for k in ("mass", "inertia", "zg")}
    for k, h in rel.items():
        if h >= 1.0:
            raise CampaignSpecError(path, f"perturb.mass.{k}", "must be < 1 (a scale factor must stay > 0)")
    cur_t = _table(path, "perturb.current", t.get("current", {}), {"max_m_s"})
    noise_t = _table(path, "perturb.noise", t.get("noise", {}), {"u_m_s", "q_deg_s", "r_deg_s", "level"})
    sig = [_num(path, f"perturb.noise.{k}", noise_t.get(k, 0.0), 0.0) for k in ("u_m_s", "q_deg_s", "r_deg_s")]
    level = noise_t.get("level", [1.0, 1.0] if any(sig) else [0.0, 0.0])
    if not isinstance(level, list) or len(level) != 2:
        raise CampaignSpecError(path, "perturb.noise.level", "must be a [low, high] pair")
    lo, hi = (_num(path, f"perturb.noise.level[{i}]", v, 0.0) for i, v in enumerate(level))
    if hi < lo:
        raise CampaignSpecError(path, "perturb.noise.level", "high must be >= low")
    init_t = _table(path, "perturb.initial", t.get("initial", {}), set(_INITIAL))
    initial = tuple((k, _num(path, f"perturb.initial.{k}", init_t[k], 0.0)) for k in _INITIAL if k in init_t)
    return Perturbations(
        hydro=tuple(hydro),
        mass=rel["mass"],
        inertia=rel["inertia"],
        zg=rel["zg"],
        current_max_m_s=_num(path, "perturb.current.max_m_s", cur_t.get("max_m_s", 0.0), 0.0),
        noise_sigma=(sig[0], math.radians(sig[1]), math.radians(sig[2])),
        noise_level=(lo, hi),
        initial=initial,
    )


def parse_spec(text: str, path: str = "<string>") -> CampaignSpec:
    """Parse and check a campaign spec; errors name the file and the field."""
    allowed = {"name", "description", "seed", "runs", "controllers", "scenarios", "duration_s", "perturb", "stability"}
    top = tomlcheck.document(CampaignSpecError, text, path, allowed, ("name", "seed", "runs"))
    ctrls = top.get("controllers", [Kind.LPV_MPC.value, Kind.PID.value])
    known = [k.value for k in Kind]
    if not isinstance(ctrls, list) or not ctrls:
        raise CampaignSpecError(path, "controllers", "must be a non-empty list")
    for i, c in enumerate(ctrls):
        if c not in known:
            raise CampaignSpecError(path, f"controllers[{i}]", f"unknown controller {c!r} (known: {known})")
    names = top.get("scenarios", ["paper"])
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise CampaignSpecError(path, "scenarios", "must be a non-empty list of names or files")
    duration = None if "duration_s" not in top else _num(path, "duration_s", top["duration_s"], 0.0)
    scenarios = []
    for i, n in enumerate(names):
        rel = Path(path).parent / n
        try:
            sc = load_scenario(str(rel) if not Path(n).is_absolute() and rel.exists() else n)
        except ScenarioError as exc:
            raise CampaignSpecError(path, f"scenarios[{i}]", str(exc)) from exc
        scenarios.append(sc if duration is None else dataclasses.replace(sc, duration_s=min(duration, sc.duration_s)))
    stab_t = _table(path, "stability", top.get("stability", {}), {f.name for f in dataclasses.fields(Stability)})
    stability = Stability(**{k: _num(path, f"stability.{k}", v, 0.0) for k, v in stab_t.items()})
    return CampaignSpec(
        name=top["name"],
        description=str(top.get("description", "")),
        seed=_int(path, "seed", top["seed"], 0),
        runs=_int(path, "runs", top["runs"], 1),
        controllers=tuple(ctrls),
        scenarios=tuple(scenarios),
        perturb=_perturbations(path, _table(path, "perturb", top.get("perturb", {}), None)),
        stability=stability,
        source=path,
        digest=hashlib.sha256(text.encode()).hexdigest(),
    )


def load_spec(path: str | Path) -> CampaignSpec:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CampaignSpecError(str(p), None, f"cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise CampaignSpecError(
            str(p), None, f"not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start})"
        ) from exc
    return parse_spec(text, str(p))


# ----------------------------------------------------------------------------------------------------- draws
@dataclass(frozen=True)
class Draw:
    """One run's perturbation: a pure function of (campaign seed, run index), see :func:`draw`."""

    index: int
    noise_seed: int
    hydro: tuple[tuple[str, float], ...]  # (coefficient, scale factor)
    mass_scale: float
    inertia_scale: tuple[float, float, float]
    zg_scale: float
    current_speed_m_s: float
    current_dir_deg: float  # direction the water flows towards, from north, clockwise
    noise_level: float
    initial: tuple[tuple[str, float], ...]  # (initial-state key, offset in the key's unit)

    def params(self) -> dict[str, float | int]:
        """The drawn parameters as flat columns (``p.*``)."""
        out: dict[str, float | int] = {"p.noise_seed": self.noise_seed}
        out.update({f"p.hydro.{k}": v for k, v in self.hydro})
        out["p.mass_scale"] = self.mass_scale
        out.update({f"p.inertia_scale.{a}": v for a, v in zip("xyz", self.inertia_scale, strict=True)})
        out["p.zg_scale"] = self.zg_scale
        out["p.current_speed_m_s"] = self.current_speed_m_s
        out["p.current_dir_deg"] = self.current_dir_deg
        out["p.noise_level"] = self.noise_level
        out.update({f"p.initial.{k}": v for k, v in self.initial})
        return out


def draw(perturb: Perturbations, seed: int, index: int) -> Draw:
    """Run ``index``'s draw. Always the same numbers in the same order, whatever else the campaign holds."""
    rng = np.random.default_rng([seed, index])

    def scale(h: float) -> float:
        return float(rng.uniform(1.0 - h, 1.0 + h))

    noise_seed = int(rng.integers(0, 2**31 - 1))
    hydro = tuple((name, scale(h)) for name, h in perturb.hydro)
    mass_scale = scale(perturb.mass)
    inertia = (scale(perturb.inertia), scale(perturb.inertia), scale(perturb.inertia))
    zg_scale = scale(perturb.zg)
    speed = float(rng.uniform(0.0, perturb.current_max_m_s))
    direction = float(rng.uniform(0.0, 360.0))
    level = float(rng.uniform(*perturb.noise_level))
    initial = tuple((k, float(rng.uniform(-h, h))) for k, h in perturb.initial)
    return Draw(index, noise_seed, hydro, mass_scale, inertia, zg_scale, speed, direction, level, initial)


def perturbed_plant(nominal: Vehicle, d: Draw) -> Vehicle:
    """The nominal vehicle with the draw's coefficient and mass-property scale factors (W - B unchanged)."""
    v = nominal.scaled(dict(d.hydro))
    m = v.mass
    weight = m.weight_n * d.mass_scale
    mass = dataclasses.replace(
        m,
        mass_kg=m.mass_kg * d.mass_scale,
        weight_n=weight,
        buoyancy_n=weight - (m.weight_n - m.buoyancy_n),
        ixx_kg_m2=m.ixx_kg_m2 * d.inertia_scale[0],
        iyy_kg_m2=m.iyy_kg_m2 * d.inertia_scale[1],
        izz_kg_m2=m.izz_kg_m2 * d.inertia_scale[2],
    )
    centres = dataclasses.replace(v.centres, zg_m=v.centres.zg_m * d.zg_scale)
    return dataclasses.replace(v, mass=mass, centres=centres)


def perturbed_scenario(scenario: Scenario, d: Draw) -> Scenario:
    """The scenario with the draw's current, initial-state offsets and noise seed."""
    x0 = list(scenario.x0)
    for key, off in d.initial:
        x0[_INITIAL[key]] += math.radians(off) if "_deg" in key else off
    a = math.radians(d.current_dir_deg)
    z = scenario.current_ned_m_s[2]
    current = (
        scenario.current_ned_m_s[0] + d.current_speed_m_s * math.cos(a),
        scenario.current_ned_m_s[1] + d.current_speed_m_s * math.sin(a),
        z,
    )
    return dataclasses.replace(scenario, x0=tuple(x0), current_ned_m_s=current, seed=d.noise_seed)


# ------------------------------------------------------------------------------------------------------ jobs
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


# -------------------------------------------------------------------------------------------------- executors
class Executor(Protocol):
    """Runs jobs and yields their rows as they finish (any order)."""

    def run(self, fn: Callable[[Job], dict[str, Any]], jobs: Sequence[Job]) -> Iterator[dict[str, Any]]: ...
    def close(self) -> None: ...


class SerialExecutor:
    """In this process, one job after the other (``--workers 0``: debugging, profiling)."""

    def run(self, fn: Callable[[Job], dict[str, Any]], jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        for job in jobs:
            yield fn(job)

    def close(self) -> None:
        pass


class PoolExecutor:
    """A local process pool. 'spawn', not 'fork': the parent may hold numba/zenoh threads, and spawned workers
    start from a clean interpreter (their numba kernels come from the on-disk cache)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"))

    def run(self, fn: Callable[[Job], dict[str, Any]], jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        # Keep only a few jobs queued per worker, so an interrupt loses little queued work and memory stays flat.
        todo = iter(jobs)
        pending: set[Future[dict[str, Any]]] = set()
        for job in todo:
            pending.add(self._pool.submit(fn, job))
            if len(pending) >= 2 * self.workers:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield f.result()
                nxt = next(todo, None)
                if nxt is not None:
                    pending.add(self._pool.submit(fn, nxt))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """The same jobs on Ray (optional extra ``campaign``). ``address``: 'local' starts a private instance on
    127.0.0.1; anything else is passed to ``ray.init(address=...)`` (every node needs this package installed)."""

    def __init__(self, address: str, workers: int | None) -> None:
        import ray

        self._ray = ray
        env = {"env_vars": {"OPENBLAS_NUM_THREADS": "1"}}
        if address == "local":
            ray.init(
                num_cpus=workers,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env=env,
                _node_ip_address="127.0.0.1",
            )
        else:
            ray.init(address=address, log_to_driver=False, runtime_env=env)

    def run(self, fn: Callable[[Job], dict[str, Any]], jobs: Sequence[Job]) -> Iterator[dict[str, Any]]:
        ray = self._ray
        remote = ray.remote(num_cpus=1)(fn)
        pending = [remote.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)

    def close(self) -> None:
        self._ray.shutdown()


# ---------------------------------------------------------------------------------------------- durable store
def read_rows(path: Path) -> dict[str, dict[str, Any]]:
    """Finished rows by key. A torn last line (killed mid-write) is cut off so appends continue cleanly."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        with path.open("r+b") as f:
            f.truncate(end)
    rows: dict[str, dict[str, Any]] = {}
    for line in data[:end].splitlines():
        if line.strip():
            row = json.loads(line)
            rows[row["key"]] = row
    return rows


class RowLog:
    """Append-only JSON lines, each flushed and fsynced before the next run is recorded."""

    def __init__(self, path: Path) -> None:
        self._f = path.open("a", encoding="utf-8")

    def append(self, row: dict[str, Any]) -> None:
        self._f.write(json.dumps(row, allow_nan=True) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


# ------------------------------------------------------------------------------------------------ the table
def build_table(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Columns from rows (already in table order): float64, bool or str; a missing value is NaN / False / ''."""
    names: list[str] = []
    for r in rows:
        names.extend(k for k in r if k not in names)
    cols: dict[str, np.ndarray] = {}
    for name in names:
        vals = [r.get(name) for r in rows]
        present = [v for v in vals if v is not None]
        if len(present) == len(vals) and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            cols[name] = np.array(vals, dtype=np.int64)
        elif all(isinstance(v, bool) for v in present):
            cols[name] = np.array([bool(v) for v in vals], dtype=bool)
        elif all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
            cols[name] = np.array([math.nan if v is None else float(v) for v in vals], dtype=np.float64)
        else:
            cols[name] = np.array(["" if v is None else str(v) for v in vals], dtype=str)
    return cols


def write_table(cols: dict[str, np.ndarray], out: Path) -> None:
    np.savez_compressed(out / "results.npz", **cols)  # type: ignore[arg-type]
    names = list(cols)
    n = len(next(iter(cols.values()))) if cols else 0
    with (out / "results.csv").open("w", encoding="utf-8") as f:
        f.write(",".join(names) + "\n")
        for i in range(n):
            f.write(",".join(_csv_cell(cols[c][i]) for c in names) + "\n")


def _csv_cell(v: Any) -> str:
    if isinstance(v, np.floating):
        return repr(float(v))
    s = str(v)
    return '"' + s.replace('"', '""') + '"' if ("," in s or '"' in s) else s


def load_table(path: Path) -> dict[str, np.ndarray]:
    """``results.npz`` back as {column: array}."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def is_timing(column: str) -> bool:
    return column.endswith(TIMING_SUFFIXES)


# ---------------------------------------------------------------------------------------------- the summary
_CHANNELS = (("u", "m/s", 1.0), ("q", "deg/s", 180.0 / math.pi), ("r", "deg/s", 180.0 / math.pi))
_PCTS = (5, 25, 50, 75, 95)


def summarize(spec: CampaignSpec, cols: dict[str, np.ndarray], worst_n: int = 3) -> dict[str, Any]:
    out: dict[str, Any] = {"campaign": spec.name, "seed": spec.seed, "runs": spec.runs, "controllers": {}}
    s = spec.stability
    bounds = {"u": s.rmse_u_max_m_s, "q": s.rmse_q_max_deg_s, "r": s.rmse_r_max_deg_s}
    for c in spec.controllers:
        sel = cols["controller"] == c
        stable = cols["s.stable"][sel]
        entry: dict[str, Any] = {
            "n": int(sel.sum()),
            "stable": int(stable.sum()),
            "stable_share": float(stable.mean()) if sel.any() else math.nan,
            "failure_rate": float(1.0 - stable.mean()) if sel.any() else math.nan,
            "rmse": {},
        }
        score = np.zeros(int(sel.sum()))
        for ch, unit, k in _CHANNELS:
            col = f"m.channels.{ch}.rmse"
            v = cols[col][sel] * k if col in cols else np.full(int(sel.sum()), math.nan)
            fin = v[np.isfinite(v)]
            entry["rmse"][f"{ch}_{unit.replace('/', '_')}"] = {
                **{f"p{p}": float(np.percentile(fin, p)) if fin.size else math.nan for p in _PCTS},
                "max": float(fin.max()) if fin.size else math.nan,
            }
            score += np.where(np.isfinite(v), v / bounds[ch], math.inf)
        # Worst: failed runs first, then by the sum of RMSEs relative to their bounds.
        order = np.lexsort((-score, stable))[:worst_n]
        idx = np.flatnonzero(sel)[order]
        entry["worst"] = [
            {
                "run_index": int(cols["run_index"][i]),
                "scenario": str(cols["scenario"][i]),
                "stable": bool(cols["s.stable"][i]),
                "reason": str(cols["s.reason"][i]),
                "score": float(score[j]),
                "rmse_u_m_s": _get(cols, "m.channels.u.rmse", i),
                "rmse_q_deg_s": math.degrees(_get(cols, "m.channels.q.rmse", i)),
                "rmse_r_deg_s": math.degrees(_get(cols, "m.channels.r.rmse", i)),
                "current_speed_m_s": _get(cols, "p.current_speed_m_s", i),
                "reproduce": f"seed {spec.seed}, run index {int(cols['run_index'][i])}",
            }
            for j, i in zip(order, idx, strict=True)
        ]
        out["controllers"][c] = entry
    return out


def _get(cols: dict[str, np.ndarray], name: str, i: int) -> float:
    return float(cols[name][i]) if name in cols else math.nan


def format_summary(summary: dict[str, Any]) -> str:
    head = f"{'controller':<10} {'stable':>9} {'channel':<11} " + " ".join(f"{'p' + str(p):>8}" for p in _PCTS)
    lines = [head + f" {'max':>8}", "-" * (len(head) + 9)]
    for c, e in summary["controllers"].items():
        for i, (ch, vals) in enumerate(e["rmse"].items()):
            share = f"{e['stable']}/{e['n']}" if i == 0 else ""
            pct = " ".join(f"{vals['p' + str(p)]:>8.4f}" for p in _PCTS)
            lines.append(
                f"{c if i == 0 else '':<10} {share:>9} {'rmse ' + ch.split('_')[0]:<11} {pct} {vals['max']:>8.4f}"
            )
    lines.append("")
    lines.append("RMSE units: u m/s, q and r deg/s. Worst runs (failed first):")
    for c, e in summary["controllers"].items():
        for w in e["worst"]:
            lines.append(
                f"  {c:<8} run {w['run_index']:>4} {w['scenario']:<10} {'stable' if w['stable'] else w['reason']:<16}"
                f" rmse u {w['rmse_u_m_s']:.3f} q {w['rmse_q_deg_s']:.2f} r {w['rmse_r_deg_s']:.2f}"
                f" current {w['current_speed_m_s']:.2f} m/s"
            )
    return "\n".join(lines)


def write_figures(spec: CampaignSpec, cols: dict[str, np.ndarray], summary: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 4))
    for ax, (ch, unit, k) in zip(axes, _CHANNELS, strict=True):
        data = []
        for c in spec.controllers:
            v = cols.get(f"m.channels.{ch}.rmse", np.array([]))[cols["controller"] == c] * k
            data.append(v[np.isfinite(v)])
        ax.boxplot(data, tick_labels=list(spec.controllers))
        ax.set_title(f"RMSE {ch} ({unit})")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"campaign {spec.name}: {spec.runs} draws per controller")
    fig.tight_layout()
    fig.savefig(out / "fig_rmse_box.png", dpi=110)
    plt.close(fig)
    by_key = {(j.scenario_index, j.draw.index, j.controller): j for j in jobs_of(spec)}
    for c, e in summary["controllers"].items():
        if not e["worst"]:
            continue
        w = e["worst"][0]
        sc_idx = next(i for i, s in enumerate(spec.scenarios) if s.name == w["scenario"])
        log = simulate(by_key[(sc_idx, w["run_index"], c)]).log  # re-simulated: runs are reproducible
        fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        for ax, (ch, unit, k), col in zip(axes, _CHANNELS, (U, Q, R), strict=True):
            i = "uqr".index(ch)
            ax.plot(log.t, log.refs[:, i] * k, "k--", label="reference")
            ax.plot(log.t, log.states[:, col] * k, label=c)
            ax.set_ylabel(f"{ch} ({unit})")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best")
        axes[-1].set_xlabel("time (s)")
        axes[0].set_title(f"{c}: worst run {w['run_index']} ({w['reason'] or 'stable'})")
        fig.tight_layout()
        fig.savefig(out / f"fig_worst_{c}.png", dpi=110)
        plt.close(fig)


# -------------------------------------------------------------------------------------------------- progress
class ProgressBar:
    """Progress with a time-left estimate on stderr: redrawn in place on a terminal, every ~10 % otherwise."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled = total, enabled and total > 0
        self.tty = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.done = 0
        self._last_decile = -1

    def advance(self, failed: bool) -> None:
        self.done += 1
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        eta = time.strftime("%H:%M:%S", time.gmtime(left)) if math.isfinite(left) else "--:--:--"
        bar = "#" * (25 * self.done // self.total)
        line = f"campaign [{bar:<25}] {self.done}/{self.total} {60 * rate:5.1f} runs/min, {eta} left"
        if self.tty:
            sys.stderr.write("\r" + line + ("\n" if self.done == self.total else ""))
        elif (decile := 10 * self.done // self.total) != self._last_decile:
            self._last_decile = decile
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


# ------------------------------------------------------------------------------------------------------- run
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
    bar = ProgressBar(len(todo), progress)
    log = RowLog(out / RESULTS_JSONL)
    ran = 0
    try:
        for row in executor.run(run_job, todo):
            log.append(row)
            finished[row["key"]] = row
            ran += 1
            bar.advance(not row["s.stable"])
    finally:
        log.close()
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


def make_executor(workers: int | None, ray_address: str | None) -> Executor:
    n = (os.cpu_count() or 1) if workers is None else workers
    if ray_address is not None:
        return RayExecutor(ray_address, None if workers is None else max(workers, 1))
    return SerialExecutor() if n == 0 else PoolExecutor(n)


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
