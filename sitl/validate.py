"""Published validation cases for the REMUS 100 plant (Prestero 2001, as collected in shared/reference/remus100.md).

Each case simulates the open-loop plant over the published window and compares one figure with the published
value. The Appendix-B model is open-loop unstable in yaw and heave-pitch, so every case stays inside the window
the thesis itself shows (30 s turns, 3.8 s stern-plane steps).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize

from autopilot.model.dynamics import Array, derivative, saturate
from autopilot.model.integrate import rk4_step
from autopilot.model.state import NX, PHI, THETA, P, R, U
from autopilot.model.vehicle import Vehicle

DT_S = 0.01
THRUST_1500RPM_N = 3.86


@dataclass(frozen=True)
class CaseResult:
    name: str
    expected: float
    measured: float
    tolerance: float  # absolute, in `unit`
    unit: str
    passed: bool
    note: str = ""

    def to_json(self) -> dict[str, object]:
        d = asdict(self)
        d.pop("note")
        return d


def roll_trim_rad(vehicle: Vehicle, thrust_n: float) -> float:
    """Roll angle at which the propeller torque balances the hydrostatic roll moment (rad)."""
    zgw = vehicle.centres.zg_m * vehicle.mass.weight_n - vehicle.centres.zb_m * vehicle.mass.buoyancy_n
    return math.asin(vehicle.propeller.torque_per_thrust_m * thrust_n / zgw)


def simulate(
    vehicle: Vehicle, x0: Array, inputs: Callable[[float], Array], t_end_s: float, dt_s: float = DT_S
) -> tuple[Array, Array]:
    """Open-loop RK4 run; returns times (n,) and states (n, 12) sampled at every step (inputs saturated)."""
    n = round(t_end_s / dt_s) + 1
    t: Array = np.arange(n, dtype=np.float64) * dt_s
    xs: Array = np.empty((n, NX))
    x = np.array(x0, dtype=float)
    for k in range(n):
        xs[k] = x
        Uk = saturate(inputs(float(t[k])), vehicle)

        def f(s: Array, Uk: Array = Uk) -> Array:
            return derivative(s, Uk, vehicle)

        x = rk4_step(f, x, dt_s)
    return t, xs


def _window_mean(t: Array, y: Array, t0: float, t1: float) -> float:
    sel = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    return float(np.mean(y[sel]))


def _at(t: Array, y: Array, time_s: float) -> float:
    return float(y[int(np.argmin(np.abs(t - time_s)))])


def _within(name: str, expected: float, measured: float, tol: float, unit: str, note: str = "") -> CaseResult:
    return CaseResult(name, expected, measured, tol, unit, abs(measured - expected) <= tol, note)


@dataclass(frozen=True)
class StraightTrim:
    """Straight, level, fins-neutral equilibrium of the plant at a given thrust."""

    u_m_s: float
    phi_rad: float
    residual: float  # max |nu_dot| (SI) at the solution, all six axes
    drift_m_s: float  # max |u - u_trim| over a 20 s open-loop hold started at the trim


def straight_trim(vehicle: Vehicle, thrust_n: float) -> StraightTrim:
    """Solve derivative(x, U) = 0 for (u, phi) with v = w = p = q = r = theta = 0, W = B, fins neutral.

    The straight run is an equilibrium of the plant but an unstable one (yaw +0.99 /s, heave-pitch
    +0.44 /s, ref. 4.2-4.3): a long open-loop run from rest is pushed off it by the surge-pitch coupling
    of the low CG and never settles. So the steady speed is found as the root of the plant's own
    derivative and then confirmed by holding it open loop for 20 s.
    """
    v = vehicle.with_ballast(0.0)
    Uin = np.array([0.0, 0.0, thrust_n])

    def residual(z: Array) -> Array:
        x = np.zeros(NX)
        x[U], x[PHI] = z
        d = derivative(x, Uin, v)
        return np.array([d[U], d[P]])

    sol = optimize.root(residual, np.array([1.0, 0.0]), tol=1e-12)
    x = np.zeros(NX)
    x[U], x[PHI] = sol.x
    res = float(np.max(np.abs(derivative(x, Uin, v)[0:6])))
    _, xs = simulate(v, x, lambda _t: Uin, 20.0)
    return StraightTrim(float(sol.x[0]), float(sol.x[1]), res, float(np.max(np.abs(xs[:, U] - sol.x[0]))))


def case_steady_surge(vehicle: Vehicle) -> CaseResult:
    trim = straight_trim(vehicle, THRUST_1500RPM_N)
    steady = trim.residual < 1e-9 and trim.drift_m_s < 1e-3
    r = _within(
        "steady_surge",
        1.54,
        trim.u_m_s,
        0.01 * 1.54,
        "m/s",
        f"equilibrium; 20 s hold drift {trim.drift_m_s:.1e}",
    )
    return CaseResult(r.name, r.expected, r.measured, r.tolerance, r.unit, r.passed and steady, r.note)


def case_roll_equilibrium(vehicle: Vehicle) -> CaseResult:
    trim = straight_trim(vehicle, THRUST_1500RPM_N)
    return _within("roll_equilibrium", -5.3, math.degrees(trim.phi_rad), 0.3, "deg", "straight-run equilibrium")


def _turn(vehicle: Vehicle) -> tuple[Array, Array]:
    v = vehicle.with_ballast(0.0)  # the thesis' turning runs are neutrally ballasted (force plots, ref. 4.2)
    x0 = np.zeros(NX)
    x0[U] = math.sqrt(THRUST_1500RPM_N / -v.hydro.X_uu)
    x0[PHI] = roll_trim_rad(v, THRUST_1500RPM_N)
    d4 = math.radians(4.0)

    def rudder(t: float) -> Array:
        dr = d4 if 10.0 <= t < 40.0 else (-d4 if t >= 40.0 else 0.0)
        return np.array([0.0, dr, THRUST_1500RPM_N])

    return simulate(v, x0, rudder, 70.0)


def case_rudder_turn(vehicle: Vehicle) -> list[CaseResult]:
    t, xs = _turn(vehicle)
    # Prestero's convention: +rudder turns to port, so the yaw rate is negative.
    r_mean = math.degrees(_window_mean(t, xs[:, R], 25.0, 38.0))
    u_mean = _window_mean(t, xs[:, U], 25.0, 38.0)
    return [
        _within("rudder_turn_yaw_rate", -9.0, r_mean, 0.07 * 9.0, "deg/s", "+4 deg rudder: port turn, r < 0"),
        _within("rudder_turn_surge", 1.385, u_mean, 0.015, "m/s", "published 1.37-1.40 m/s"),
    ]


def case_roll_period(vehicle: Vehicle) -> CaseResult:
    v = vehicle.with_ballast(0.0)
    x0 = np.zeros(NX)
    x0[PHI] = math.radians(10.0)
    t, xs = simulate(v, x0, lambda _t: np.zeros(3), 6.0, dt_s=0.002)
    phi = xs[:, PHI]
    # Downward zero crossings, linearly interpolated.
    idx = np.nonzero((phi[:-1] > 0.0) & (phi[1:] <= 0.0))[0]
    tc = t[idx] + (t[idx + 1] - t[idx]) * phi[idx] / (phi[idx] - phi[idx + 1])
    period = float(np.mean(np.diff(tc)))
    return _within("roll_period", 1.28, period, 0.05 * 1.28, "s", "free decay from 10 deg at rest")


# The stern-plane runs of thesis Figs. 8-6..8-15: step at 2 s, per-run ballast inferred from the force plots.
# No published coefficient set reproduces these figures within 20 % (ref. 4.3); Appendix B gives a weaker
# pitch response. The tolerance is therefore 30 % of the published value, and the gap is reported.
STERN_TOLERANCE = 0.30


def _stern_step(vehicle: Vehicle, name: str, ds_deg: float, w_minus_b_n: float, published_deg: float) -> CaseResult:
    v = vehicle.with_ballast(w_minus_b_n)
    x0 = np.zeros(NX)
    x0[U] = math.sqrt(THRUST_1500RPM_N / -v.hydro.X_uu)
    ds = math.radians(ds_deg)
    t, xs = simulate(v, x0, lambda tt: np.array([ds if tt >= 2.0 else 0.0, 0.0, THRUST_1500RPM_N]), 3.8)
    theta = math.degrees(_at(t, xs[:, THETA], 3.8))
    gap = 100.0 * (theta - published_deg) / abs(published_deg)
    return _within(
        name, published_deg, theta, STERN_TOLERANCE * abs(published_deg), "deg", f"gap to thesis {gap:+.0f} %"
    )


def run_cases(vehicle: Vehicle) -> list[CaseResult]:
    return [
        case_steady_surge(vehicle),
        *case_rudder_turn(vehicle),
        case_roll_equilibrium(vehicle),
        case_roll_period(vehicle),
        _stern_step(vehicle, "stern_plane_step_up", -4.0, 2.26, 24.5),
        _stern_step(vehicle, "stern_plane_step_down", 8.0, -6.63, -36.5),
    ]


def format_table(results: list[CaseResult]) -> str:
    head = f"{'case':<24} {'published':>10} {'simulated':>10} {'tolerance':>10} {'unit':<6} {'result':<6} note"
    rows = [head, "-" * len(head)]
    for r in results:
        rows.append(
            f"{r.name:<24} {r.expected:>10.3f} {r.measured:>10.3f} {r.tolerance:>10.3f} {r.unit:<6} "
            f"{'pass' if r.passed else 'FAIL':<6} {r.note}"
        )
    return "\n".join(rows)
