"""Experiment scenarios: reference profiles for u, q, r, initial state, duration, current, seed, overrides.

A scenario is a TOML file (format in docs/running.md "Scenarios"); built-in ones live in ``sitl/scenarios/``. Every
field is checked: an unknown, missing or mistyped field raises :class:`ScenarioError` naming the file and the
field path (``reference.q_deg_s.doublets[0].width_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autopilot.model.state import NX, PHI, PSI, THETA, P, Q, R, U, V, W, Z
from autopilot.model.vehicle import VehicleFileError, load_vehicle
from autopilot.textfile import read_utf8
from sitl import tomlcheck

Array = NDArray[np.float64]

# Semantic bounds: a scenario outside them is refused at load time, so that no run ends in NaN metrics or a
# gigabyte allocation (the in-process and process runners preallocate one log row per 10 ms step).
MAX_DURATION_S = 3600.0
MIN_DURATION_S = 0.1
MAX_SPEED_M_S = 3.0
"""|u|, |v|, |w| and the speed reference's envelope (the REMUS 100 does 2.6 m/s flat out)."""
MAX_RATE_DEG_S = 60.0
"""Envelope of the q and r references."""
MAX_INITIAL_RATE_DEG_S = 180.0
MAX_CURRENT_M_S = 3.0
MAX_DEPTH_M = 1000.0
MAX_BALLAST_N = 100.0
MAX_HORIZON = 200
"""[controller.mpc] horizon, steps (a process run is further limited by the MPC_N parameter)."""


class ScenarioError(tomlcheck.FieldError):
    """A scenario file error (see tomlcheck.FieldError)."""


@dataclass(frozen=True)
class Profile:
    """One reference channel as a sum of primitives, in the channel's unit (m/s or rad/s after loading)."""

    offset: float = 0.0
    steps: tuple[tuple[float, float], ...] = ()  # (t_s, amplitude)
    ramps: tuple[tuple[float, float, float], ...] = ()  # (t0_s, t1_s, amplitude): 0 -> amplitude over [t0, t1]
    sines: tuple[tuple[float, float, float, float], ...] = ()  # (t0_s, t1_s, amplitude, period_s)
    doublets: tuple[tuple[float, float, float], ...] = ()  # (t_s, width_s, amplitude): +a then -a
    table: tuple[tuple[float, float], ...] = ()  # (t_s, value) linear interpolation, held at the ends

    def evaluate(self, t: Array) -> Array:
        y = np.full_like(t, self.offset)
        for ts, a in self.steps:
            y += np.where(t >= ts, a, 0.0)
        for t0, t1, a in self.ramps:
            y += a * np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
        for t0, t1, a, period in self.sines:
            y += np.where((t >= t0) & (t < t1), a * np.sin(2.0 * math.pi * (t - t0) / period), 0.0)
        for ts, width, a in self.doublets:
            y += np.where((t >= ts) & (t < ts + width), a, 0.0) - np.where(
                (t >= ts + width) & (t < ts + 2 * width), a, 0.0
            )
        if self.table:
            tt, vv = zip(*self.table, strict=True)
            y += np.interp(t, np.array(tt), np.array(vv))
        return y

    def scaled(self, k: float) -> Profile:
        return Profile(
            self.offset * k,
            tuple((t, a * k) for t, a in self.steps),
            tuple((t0, t1, a * k) for t0, t1, a in self.ramps),
            tuple((t0, t1, a * k, p) for t0, t1, a, p in self.sines),
            tuple((t, w, a * k) for t, w, a in self.doublets),
            tuple((t, v * k) for t, v in self.table),
        )


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    seed: int
    u_ref: Profile  # m/s
    q_ref: Profile  # rad/s
    r_ref: Profile  # rad/s
    x0: tuple[float, ...]  # 12-state initial condition (SI, rad)
    current_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ballast_n: float | None = None  # W - B override; None keeps the vehicle file's
    vehicle_file: str | None = None
    controller: dict[str, Any] = field(default_factory=dict)  # MPC/PID settings overrides
    source: str = "<built-in>"

    def references(self, t: Array) -> Array:
        """(n, 3) references [u m/s, q rad/s, r rad/s] at times t."""
        return np.stack([self.u_ref.evaluate(t), self.q_ref.evaluate(t), self.r_ref.evaluate(t)], axis=1)


_PRIMS: dict[str, tuple[str, ...]] = {
    "steps": ("t_s", "amplitude"),
    "ramps": ("t0_s", "t1_s", "amplitude"),
    "sines": ("t0_s", "t1_s", "amplitude", "period_s"),
    "doublets": ("t_s", "width_s", "amplitude"),
    "table": ("t_s", "value"),
}
INITIAL_FIELDS: dict[str, int] = {
    "u_m_s": U,
    "v_m_s": V,
    "w_m_s": W,
    "p_deg_s": P,
    "q_deg_s": Q,
    "r_deg_s": R,
    "phi_deg": PHI,
    "theta_deg": THETA,
    "psi_deg": PSI,
    "depth_m": Z,
}
"""The [initial] table's fields and the state index each sets (degrees for angles and rates, else SI)."""


def _num(path: str, where: str, v: object) -> float:
    return tomlcheck.number(ScenarioError, path, where, v)


def _table(path: str, where: str, v: object, allowed: set[str] | None) -> dict[str, Any]:
    return tomlcheck.table(ScenarioError, path, where, v, allowed)


def _bounded(path: str, where: str, v: object, limit: float, lo: float | None = None) -> float:
    """A finite number in [lo, limit] (lo defaults to -limit)."""
    x = _num(path, where, v)
    low = -limit if lo is None else lo
    if not low <= x <= limit:
        raise ScenarioError(path, where, f"must be within [{low:g}, {limit:g}], got {x:g}")
    return x


def _envelope(profile: Profile) -> float:
    """An upper bound of |profile(t)| over all t: every primitive at its peak at once."""
    peaks = [abs(profile.offset), max((abs(v) for _, v in profile.table), default=0.0)]
    peaks += [abs(row[1]) for row in profile.steps]
    peaks += [abs(row[2]) for row in (*profile.ramps, *profile.sines, *profile.doublets)]
    return sum(peaks)


def _reference(path: str, ref: dict[str, Any], key: str, limit: float) -> Profile:
    profile = _profile(path, f"reference.{key}", ref.get(key, {}))
    if _envelope(profile) > limit:
        raise ScenarioError(
            path, f"reference.{key}", f"peak |offset| + sum |amplitude| {_envelope(profile):g} exceeds {limit:g}"
        )
    return profile


def initial_limit(key: str) -> tuple[float, float | None]:
    """(limit, lower bound or None for -limit) of one [initial] field."""
    if key.endswith("_m_s"):
        return MAX_SPEED_M_S, None
    if key.endswith("_deg_s"):
        return MAX_INITIAL_RATE_DEG_S, None
    if key == "theta_deg":
        return 89.0, None  # the ZYX Euler kinematics are singular at +-90 deg
    if key == "depth_m":
        return MAX_DEPTH_M, 0.0
    return 360.0, None


def _controller(path: str, v: object) -> dict[str, Any]:
    """The [controller] overrides, checked by building the settings they describe (on the built-in vehicle)."""
    from autopilot.control.factory import mpc_settings, pid_settings
    from autopilot.model.vehicle import load_vehicle

    ctrl = _table(path, "controller", v, {"mpc", "pid", "engage_speed_m_s"})
    if "engage_speed_m_s" in ctrl:
        _bounded(path, "controller.engage_speed_m_s", ctrl["engage_speed_m_s"], MAX_SPEED_M_S, 0.0)
    mpc = _table(path, "controller.mpc", ctrl.get("mpc", {}), None)
    if "horizon" in mpc:
        tomlcheck.integer(ScenarioError, path, "controller.mpc.horizon", mpc["horizon"], 1)
        if mpc["horizon"] > MAX_HORIZON:
            raise ScenarioError(path, "controller.mpc.horizon", f"must be <= {MAX_HORIZON}, got {mpc['horizon']}")
    for name, check in (("mpc", lambda o: mpc_settings(load_vehicle(), o)), ("pid", pid_settings)):
        try:
            check(_table(path, f"controller.{name}", ctrl.get(name, {}), None))
        except (ValueError, TypeError) as exc:
            raise ScenarioError(path, f"controller.{name}", " ".join(str(exc).split())) from exc
    return dict(ctrl)


def _profile(path: str, where: str, v: object) -> Profile:
    t = _table(path, where, v, {"offset", *_PRIMS})
    parts: dict[str, Any] = {"offset": _num(path, f"{where}.offset", t.get("offset", 0.0))}
    for kind, keys in _PRIMS.items():
        items = t.get(kind, [])
        if not isinstance(items, list):
            raise ScenarioError(path, f"{where}.{kind}", "must be a list of tables")
        rows = []
        for i, item in enumerate(items):
            w = f"{where}.{kind}[{i}]"
            it = _table(path, w, item, set(keys))
            for k in keys:
                if k not in it:
                    raise ScenarioError(path, f"{w}.{k}", "missing field")
            rows.append(tuple(_num(path, f"{w}.{k}", it[k]) for k in keys))
            if kind in ("ramps", "sines") and rows[-1][1] <= rows[-1][0]:
                raise ScenarioError(path, f"{w}.t1_s", "must be after t0_s")
            if (kind == "sines" and rows[-1][3] <= 0) or (kind == "doublets" and rows[-1][1] <= 0):
                raise ScenarioError(path, f"{w}.{keys[-1] if kind == 'sines' else 'width_s'}", "must be > 0")
        parts[kind] = tuple(rows)
    return Profile(**parts)


def parse_scenario(text: str, path: str = "<string>") -> Scenario:
    allowed = {"name", "description", "duration_s", "seed", "reference", "initial", "current", "vehicle", "controller"}
    top = tomlcheck.document(ScenarioError, text, path, allowed, ("name", "duration_s", "reference"))
    duration = _bounded(path, "duration_s", top["duration_s"], MAX_DURATION_S, MIN_DURATION_S)
    seed = top.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(path, "seed", "must be a non-negative integer")
    ref = _table(path, "reference", top["reference"], {"u_m_s", "q_deg_s", "r_deg_s"})
    u_ref = _reference(path, ref, "u_m_s", MAX_SPEED_M_S)
    q_ref = _reference(path, ref, "q_deg_s", MAX_RATE_DEG_S).scaled(math.pi / 180.0)
    r_ref = _reference(path, ref, "r_deg_s", MAX_RATE_DEG_S).scaled(math.pi / 180.0)
    x0 = np.zeros(NX)
    for key, val in _table(path, "initial", top.get("initial", {}), set(INITIAL_FIELDS)).items():
        x = _bounded(path, f"initial.{key}", val, *initial_limit(key))
        x0[INITIAL_FIELDS[key]] = math.radians(x) if key.endswith("_deg") or key.endswith("_deg_s") else x
    cur = _table(path, "current", top.get("current", {}), {"north_m_s", "east_m_s", "down_m_s"})
    current = tuple(
        _bounded(path, f"current.{k}", cur.get(k, 0.0), MAX_CURRENT_M_S) for k in ("north_m_s", "east_m_s", "down_m_s")
    )
    veh = _table(path, "vehicle", top.get("vehicle", {}), {"file", "ballast_n"})
    ballast = None if "ballast_n" not in veh else _bounded(path, "vehicle.ballast_n", veh["ballast_n"], MAX_BALLAST_N)
    vfile = veh.get("file")
    if vfile is not None and not isinstance(vfile, str):
        raise ScenarioError(path, "vehicle.file", "must be a string path")
    if vfile is not None:
        try:  # checked now: a campaign would otherwise fail every run on it, in its workers
            load_vehicle(vfile)
        except VehicleFileError as exc:
            raise ScenarioError(path, "vehicle.file", str(exc)) from exc
    ctrl = _controller(path, top.get("controller", {}))
    return Scenario(
        name=top["name"],
        description=str(top.get("description", "")),
        duration_s=duration,
        seed=seed,
        u_ref=u_ref,
        q_ref=q_ref,
        r_ref=r_ref,
        x0=tuple(float(v) for v in x0),
        current_ned_m_s=(current[0], current[1], current[2]),
        ballast_n=ballast,
        vehicle_file=vfile,
        controller=dict(ctrl),
        source=path,
    )


def builtin_names() -> list[str]:
    return sorted(
        p.name.removesuffix(".toml")
        for p in resources.files("sitl").joinpath("scenarios").iterdir()
        if p.name.endswith(".toml")
    )


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name (``paper``, ``tuning``, ...) or a TOML file path."""
    if name_or_path in builtin_names():
        text = resources.files("sitl").joinpath(f"scenarios/{name_or_path}.toml").read_text(encoding="utf-8")
        return parse_scenario(text, f"built-in {name_or_path}.toml")
    p = Path(name_or_path)
    if not p.exists():
        raise ScenarioError(
            name_or_path, None, f"no such file or built-in scenario (built-ins: {', '.join(builtin_names())})"
        )
    return parse_scenario(read_utf8(p, ScenarioError), str(p))
