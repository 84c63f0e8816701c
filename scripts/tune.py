"""Choose the PID gains AND the LPV-MPC weights by one procedure, with the same budget, on the tuning scenarios only.

Method (docs/evaluation.md): for each controller, Nelder-Mead (scipy) over the logarithms of its 8 free parameters,
starting from its current defaults, stopped after the same number of closed-loop evaluations (``--budget``).

- PID: u (kp, ki), q (kp, ki, kd), r (kp, ki, kd); the fin gains are those at the schedule speed (they scale as
  (schedule_speed / u)^2 in flight).
- LPV-MPC: Q_u, Q_r, S_u, S_q, S_r, R_ds, R_dr, R_X; Q_q stays 2.0 (the cost is invariant to a common scale).

One evaluation = the in-process closed loop of every tuning scenario (``sitl.evaluate.TUNING``, never the
evaluation set), the fed-back u, q, r carrying white noise at the level of the EKF's OUTPUT error, which is
what each controller sees in the loop through the processes (``--noise`` u m/s, q deg/s, r deg/s; the
default is the measured EKF error of a process run, docs/evaluation.md), seeded by the scenario so the objective is
deterministic. The objective, the same for both: the paper's eq. 21 running cost with Table 1's weights summed
over every tick, J = sum e^T diag(0.1, 2, 0.2) e + du^T diag(0.1, 0.1, 0.1) du, on the true outputs and the
ACTUAL actuator increments, plus 1e3 per constraint violation and 1e6 for a run that fails or leaves the
mismatch20 angle and RMSE bounds.

    .venv/bin/python scripts/tune.py [--budget 60] [--only pid|lpv-mpc] [--json]

prints the start and best objective per controller and the chosen values; they are written by hand into
PidSettings (autopilot/control/pid.py) and TUNED_MPC (autopilot/control/mpc.py).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import optimize

from autopilot.control.factory import TUNED_MPC, Kind, build_controller
from autopilot.control.pid import PidSettings
from sitl.campaign import Stability, verdict
from sitl.evaluate import TUNING
from sitl.metrics import compute_metrics
from sitl.runner import run_in_process, scenario_vehicle
from sitl.scenario import Scenario, load_scenario

Q_EVAL = np.array([0.1, 2.0, 0.2])
R_EVAL = np.array([0.1, 0.1, 0.1])
EKF_NOISE = (0.0025, 0.10, 0.11)
"""EKF output error, u m/s, q deg/s, r deg/s (measured through the processes, docs/evaluation.md)."""
Q_Q = 2.0
BOUNDS = Stability(steady_rate_max_deg_s=math.inf)
"""mismatch20's bounds on the angles and the RMSE; the steady-offset test is left to the cost itself."""


def pid_overrides(z: np.ndarray) -> dict[str, Any]:
    g = np.exp(z)
    return {
        "pid": {
            "u": {"kp": g[0], "ki": g[1]},
            "q": {"kp": g[2], "ki": g[3], "kd": g[4]},
            "r": {"kp": g[5], "ki": g[6], "kd": g[7]},
        }
    }


def pid_start() -> np.ndarray:
    s = PidSettings()
    return np.log([s.u.kp, s.u.ki, s.q.kp, s.q.ki, s.q.kd, s.r.kp, s.r.ki, s.r.kd])


def mpc_overrides(z: np.ndarray) -> dict[str, Any]:
    w = np.exp(z)
    return {"mpc": {"Q": [w[0], Q_Q, w[1]], "S": [w[2], w[3], w[4]], "R": [w[5], w[6], w[7]]}}


def mpc_start() -> np.ndarray:
    q, s, r = TUNED_MPC["Q"], TUNED_MPC["S"], TUNED_MPC["R"]
    return np.log([q[0] * Q_Q / q[1], q[2] * Q_Q / q[1], *(v * Q_Q / q[1] for v in (*s, *r))])


def run_cost(scenario: Scenario, kind: Kind, overrides: dict[str, Any], noise: tuple[float, float, float]) -> float:
    """J of one closed-loop run (see the module docstring)."""
    vehicle = scenario_vehicle(scenario)
    ctrl = build_controller(kind, vehicle, overrides)
    sigma = (noise[0], math.radians(noise[1]), math.radians(noise[2]))
    try:
        with np.errstate(all="ignore"):
            res = run_in_process(scenario, kind, controller=ctrl, progress=False, feedback_noise=sigma)
    except (ValueError, ArithmeticError):
        return 1e6
    log = res.log
    e = log.refs - log.states[:, [0, 4, 5]]
    start = log.u_initial if log.actual_initial is None else log.actual_initial
    du = np.diff(np.vstack([start[None, :], log.actual]), axis=0)
    m = compute_metrics(log, res.limits, kind.value, scenario.name)
    j = float(np.sum(e**2 @ Q_EVAL) + np.sum(du**2 @ R_EVAL)) + 1e3 * m["constraints"]["violations"]
    if not verdict(log.states, m, BOUNDS)["s.stable"]:
        j += 1e6
    return j if math.isfinite(j) else 1e6


def tune(
    kind: Kind,
    to_overrides: Callable[[np.ndarray], dict[str, Any]],
    z0: np.ndarray,
    budget: int,
    noise: tuple[float, float, float],
) -> dict[str, Any]:
    """Nelder-Mead on the summed tuning-scenario objective, stopped after ``budget`` evaluations."""
    scenarios = [load_scenario(n) for n in TUNING]
    seen: list[float] = []

    def objective(z: np.ndarray) -> float:
        j = sum(run_cost(s, kind, to_overrides(z), noise) for s in scenarios)
        seen.append(j)
        return j

    t0 = time.perf_counter()
    j0 = objective(z0)
    sol = optimize.minimize(
        objective, z0, method="Nelder-Mead", options={"maxfev": budget - 1, "xatol": 1e-3, "fatol": 1e-6}
    )
    best = sol.x if sol.fun < j0 else z0
    return {
        "controller": kind.value,
        "start_cost": j0,
        "best_cost": float(min(sol.fun, j0)),
        "evaluations": len(seen),
        "wall_s": time.perf_counter() - t0,
        "overrides": to_overrides(best),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--budget", type=int, default=60, help="closed-loop evaluations per controller (default 60)")
    p.add_argument("--only", choices=["pid", "lpv-mpc"], default=None)
    p.add_argument("--noise", type=float, nargs=3, default=EKF_NOISE, metavar=("U", "Q", "R"))
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    noise = (float(args.noise[0]), float(args.noise[1]), float(args.noise[2]))
    jobs = {"pid": (Kind.PID, pid_overrides, pid_start()), "lpv-mpc": (Kind.LPV_MPC, mpc_overrides, mpc_start())}
    results = []
    for name, (kind, conv, z0) in jobs.items():
        if args.only not in (None, name):
            continue
        r = tune(kind, conv, z0, args.budget, noise)
        results.append(r)
        if not args.json:
            print(
                f"{name}: J {r['start_cost']:.4f} -> {r['best_cost']:.4f} in {r['evaluations']} evaluations "
                f"({r['wall_s']:.0f} s)"
            )
            print(f"  {json.dumps(r['overrides'], default=lambda v: round(float(v), 4))}", flush=True)
    if args.json:
        print(json.dumps(results, indent=2, default=float))


if __name__ == "__main__":
    main()
