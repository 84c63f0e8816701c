"""Scenario texts (and the model-error vehicle draw) shared by tests and scripts."""

import dataclasses

import numpy as np

from autopilot.model.vehicle import Vehicle, load_vehicle

FROM_REST = """
name = "rest"
duration_s = 25.0
[vehicle]
ballast_n = 0.0
[reference.u_m_s]
offset = 1.2
[reference.r_deg_s]
steps = [{ t_s = 15.0, amplitude = 3.0 }]
"""
"""25 s from rest at neutral ballast: speed 1.2 m/s, a 3 deg/s yaw-rate step at 15 s."""

MODEL_ERROR_MANOEUVRES = """
name = "ekf-model-error"
duration_s = 20.0
[initial]
u_m_s = 1.6
[reference.u_m_s]
offset = 1.6
[reference.q_deg_s]
sines = [{ t0_s = 2.0, t1_s = 8.0, amplitude = 2.0, period_s = 6.0 }]
[reference.r_deg_s]
table = [{ t_s = 10.0, value = 0.0 }, { t_s = 12.0, value = 4.0 }]
"""
"""20 s at 1.6 m/s with a pitch-rate sine and a yaw-rate ramp: the estimator's model-error loop
(tests/test_estimator.py, scripts/estimator_floor.py)."""


def cruise(name: str, duration_s: float, yaw_rate: str, u_m_s: float = 1.5) -> str:
    """A short scenario already cruising at ``u_m_s`` (initial state and speed reference alike) with one yaw-rate
    profile, ``yaw_rate`` being the body of its [reference.r_deg_s] table (one TOML line)."""
    return f"""
name = "{name}"
duration_s = {duration_s}
[initial]
u_m_s = {u_m_s}
[reference.u_m_s]
offset = {u_m_s}
[reference.r_deg_s]
{yaw_rate}
"""


def mismatched_vehicle(seed: int, buoyancy_error: float) -> Vehicle:
    """The neutral vehicle with every hydrodynamic coefficient scaled in [0.8, 1.2] (drawn with ``seed``) and B
    scaled by 1 + buoyancy_error."""
    nominal = load_vehicle().with_ballast(0.0)
    rng = np.random.default_rng(seed)
    v = nominal.scaled({f.name: float(rng.uniform(0.8, 1.2)) for f in dataclasses.fields(nominal.hydro)})
    return dataclasses.replace(v, mass=dataclasses.replace(v.mass, buoyancy_n=v.mass.buoyancy_n * (1 + buoyancy_error)))
