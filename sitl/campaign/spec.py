"""The campaign spec: scenarios, controllers, runs, perturbation ranges and the stability criteria, parsed
from TOML with every field checked."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.control.factory import Kind
from autopilot.model.vehicle import Hydrodynamics
from autopilot.textfile import read_utf8
from sitl import tomlcheck
from sitl.scenario import (
    INITIAL_FIELDS,
    MAX_CURRENT_M_S,
    MAX_DURATION_S,
    MIN_DURATION_S,
    Scenario,
    ScenarioError,
    initial_limit,
    load_scenario,
)

HYDRO_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Hydrodynamics))


_INITIAL = {k: i for k, i in INITIAL_FIELDS.items() if k != "depth_m"}
"""Initial-state offsets a campaign may draw: the scenario's [initial] fields but depth."""


class CampaignSpecError(tomlcheck.FieldError):
    """A campaign spec error (see tomlcheck.FieldError)."""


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


def _within(path: str, where: str, v: object, lo: float, hi: float) -> float:
    """A finite number in [lo, hi]: the bounds the scenario files have, so a draw stays a valid scenario."""
    x = _num(path, where, v, lo)
    if x > hi:
        raise CampaignSpecError(path, where, f"must be within [{lo:g}, {hi:g}], got {x:g}")
    return x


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
    initial = tuple(
        (k, _within(path, f"perturb.initial.{k}", init_t[k], 0.0, initial_limit(k)[0])) for k in _INITIAL if k in init_t
    )
    return Perturbations(
        hydro=tuple(hydro),
        mass=rel["mass"],
        inertia=rel["inertia"],
        zg=rel["zg"],
        current_max_m_s=_within(path, "perturb.current.max_m_s", cur_t.get("max_m_s", 0.0), 0.0, MAX_CURRENT_M_S),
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
    duration = None
    if "duration_s" in top:
        duration = _within(path, "duration_s", top["duration_s"], MIN_DURATION_S, MAX_DURATION_S)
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
    if not stability.steady_window_s > 0.0:
        raise CampaignSpecError(path, "stability.steady_window_s", "must be > 0")
    if stability.steady_window_s > stability.steady_settle_s:
        where = "stability.steady_window_s" if "steady_window_s" in stab_t else "stability.steady_settle_s"
        raise CampaignSpecError(path, where, "the steady window must not be longer than steady_settle_s")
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
    return parse_spec(read_utf8(path, CampaignSpecError), str(Path(path)))
