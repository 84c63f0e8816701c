"""Run i's draw: a pure function of (campaign seed, run index), and the perturbed plant and scenario it makes."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from autopilot.model.vehicle import Vehicle
from sitl.campaign.spec import _INITIAL, Perturbations
from sitl.scenario import Scenario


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
