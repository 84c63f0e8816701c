"""Tune the PID baseline reproducibly: minimise the MPC's own cost on the `tuning` scenario.

Method: Nelder-Mead (scipy) over the logarithms of the eight gains (u: kp, ki; q: kp, ki, kd; r: kp, ki, kd),
starting from hand-set gains, on the in-process closed loop of the `tuning` scenario (which is NOT the paper
scenario: other times, amplitudes and speeds). The objective is the paper's eq. 21 running cost with Table 1
weights, summed over the run: sum_k e_k^T Q e_k + du_k^T R du_k, Q = diag(0.1, 2, 0.2), R = diag(0.1)*I,
plus 1e3 per constraint violation (there should be none: the PID clips). The fed-back u, q, r carry the SITL's
default sensor noise (seeded, so the run is deterministic): a real PID sees a noisy gyro.

    .venv/bin/python scripts/tune_pid.py [--iters 150]

prints the best gains; they are the PidSettings defaults in autopilot/control/pid.py.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy import optimize

from autopilot.control.factory import Kind, build_controller
from autopilot.control.pid import PidGains
from sitl.metrics import compute_metrics
from sitl.runner import run_in_process, scenario_vehicle
from sitl.scenario import load_scenario

Q = np.array([0.1, 2.0, 0.2])
R = np.array([0.1, 0.1, 0.1])
# Sensor noise on the fed-back u, q, r (the SITL's default DVL and gyro noise): without it the optimiser drives
# the gains to the rate limits (bang-bang), which a real PID on a noisy gyro cannot afford.
FEEDBACK_NOISE = (0.01, 0.02, 0.02)


def gains_from(z: np.ndarray) -> dict[str, PidGains]:
    g = np.exp(z)
    return {"u": PidGains(g[0], g[1]), "q": PidGains(g[2], g[3], g[4]), "r": PidGains(g[5], g[6], g[7])}


def cost(z: np.ndarray) -> float:
    scenario = load_scenario("tuning")
    vehicle = scenario_vehicle(scenario)
    g = gains_from(z)
    pid = {k: {"kp": v.kp, "ki": v.ki, "kd": v.kd} for k, v in g.items()}
    ctrl = build_controller(Kind.PID, vehicle, {"pid": pid})
    res = run_in_process(scenario, Kind.PID, controller=ctrl, progress=False, feedback_noise=FEEDBACK_NOISE)
    log = res.log
    e = log.refs - log.states[:, [0, 4, 5]]
    du = np.diff(np.vstack([log.u_initial[None, :], log.inputs]), axis=0)
    m = compute_metrics(log, res.limits, "pid", scenario.name)
    j = float(np.sum(e**2 @ Q) + np.sum(du**2 @ R)) + 1e3 * m["constraints"]["violations"]
    return j if math.isfinite(j) else 1e12


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iters", type=int, default=150)
    args = p.parse_args()
    z0 = np.log([14.0, 3.0, 3.0, 2.0, 0.2, 3.0, 2.0, 0.2])  # hand-set start
    print(f"start cost {cost(z0):.4f}")
    sol = optimize.minimize(
        cost, z0, method="Nelder-Mead", options={"maxiter": args.iters, "xatol": 1e-3, "fatol": 1e-5}
    )
    best = gains_from(sol.x)
    print(f"best cost {sol.fun:.4f} after {sol.nit} iterations ({sol.nfev} runs)")
    for k, v in best.items():
        print(f"{k}: PidGains(kp={v.kp:.4g}, ki={v.ki:.4g}, kd={v.kd:.4g})")


if __name__ == "__main__":
    main()
