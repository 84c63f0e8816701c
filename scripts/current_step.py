"""A step in the ocean current under constant references: how fast the yaw-rate error comes back (issue 12).

In-process closed loop on the actuator-model plant (``autopilot.model.plant``): the vehicle holds u = 1.5 m/s,
q = 0 and a constant yaw rate; at t = 20 s a 0.3 m/s current switches on across the track. Each controller runs
twice: on the true state with the true current (``truth``: a perfect estimator, what ``sitl run --in-process``
does) and through the EKF on sensor noise (``ekf``: the estimator's state, current and biases, as the autopilot
process hands them over; ``--no-bias``: the current only, the biases left to the controller). Printed per run:
the settling time after the step of the true yaw-rate error (raw, and as a trailing 1 s mean) into ±0.1 deg/s,
the peak, and, because through the EKF the 1 s mean already wanders beyond ±0.1 deg/s in still water (the
estimate's noise passed into the fins), the time the 1 s mean takes to come back within the band it kept over the
10 s before the step (at least ±0.1 deg/s).

    python scripts/current_step.py [--json] [--r-deg-s 3] [--current 0.3] [--direction-deg 90] [--mpc horizon=50]
        [--no-bias]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from autopilot.control.base import Disturbance
from autopilot.control.factory import Kind, build_controller
from autopilot.estimation.ekf import Estimator, Sensor
from autopilot.model.actuators import ActuatorModel
from autopilot.model.plant import Plant
from autopilot.model.state import R
from autopilot.model.vehicle import load_vehicle
from sitl.evaluate import parse_mpc
from sitl.sensors import SensorSettings, SensorSuite

DT = 0.01
STEP_S = 20.0
DURATION_S = 40.0
BAND_DEG_S = 0.1


def fly(
    kind: Kind,
    through_ekf: bool,
    r_deg_s: float,
    current_ned: np.ndarray,
    seed: int = 1,
    mpc: dict[str, Any] | None = None,
    pass_bias: bool = True,
) -> np.ndarray:
    """The true yaw-rate error (deg/s) at each tick of one run (``mpc``: LPV-MPC settings over the product's;
    ``pass_bias``: hand the EKF's bias states to the controller with the current, as the autopilot does)."""
    vehicle = load_vehicle().with_ballast(0.0)
    still, stepped = Plant(vehicle), Plant(vehicle, current_ned)
    x0 = np.zeros(12)
    x0[0] = 1.5
    state = still.initial(x0)
    ctrl = build_controller(kind, vehicle, {"mpc": mpc} if mpc else None)
    command = state.actuators.copy()
    ctrl.reset(command)
    est = Estimator(vehicle, x0=x0.copy())
    sensors = SensorSuite(SensorSettings(), seed)
    actuators, modelled = ActuatorModel.of(vehicle), command.copy()
    n = round(DURATION_S / DT)
    err = np.zeros(n)
    for k in range(n):
        t = k * DT
        ref = np.array([1.5, 0.0, math.radians(r_deg_s) * min(1.0, t / 5.0)])
        if through_ekf:
            f = sensors.sample(t, state.x)
            if k > 0:
                modelled = actuators.step(modelled, command, DT)
                est.predict(modelled, DT)
            meas: dict[Sensor, float | np.ndarray] = {}
            for sensor, z in ((Sensor.GYRO, f.gyro_rad_s), (Sensor.ATTITUDE, f.attitude_rad)):
                if z is not None:
                    meas[sensor] = z
            if f.dvl_m_s is not None:
                meas[Sensor.DVL] = f.dvl_m_s
            if f.depth_m is not None:
                meas[Sensor.DEPTH] = f.depth_m
            est.update(meas)
            x, dist = est.x, Disturbance(est.current_ned, est.bias if pass_bias else None)  # as VehicleCore
        else:
            x, dist = state.x, Disturbance(current_ned if t >= STEP_S else np.zeros(3))
        command = ctrl.step(x, ref, dist).u
        err[k] = math.degrees(float(ref[2] - state.x[R]))
        state = (stepped if t >= STEP_S else still).step(state, command, DT)
    return err


def settling_s(err: np.ndarray, band: float) -> float | None:
    """Time after the step from which |err| stays within band (s), None if it never does before the end."""
    k0 = round(STEP_S / DT)
    outside = np.nonzero(np.abs(err[k0:]) > band)[0]
    if outside.size == 0:
        return 0.0
    last = int(outside[-1]) + 1
    return None if k0 + last >= err.size else last * DT


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--r-deg-s", type=float, default=3.0, help="constant yaw-rate reference (deg/s)")
    p.add_argument("--current", type=float, default=0.3, help="current speed after the step (m/s)")
    p.add_argument("--direction-deg", type=float, default=90.0, help="direction the current flows to (deg from N)")
    p.add_argument("--mpc", action="append", default=[], metavar="KEY=VALUE", help="an LPV-MPC setting (horizon=10)")
    p.add_argument("--no-bias", action="store_true", help="hand the controller the EKF's current only, not its biases")
    a = p.parse_args(argv)
    try:
        mpc = parse_mpc(a.mpc)
    except ValueError as exc:
        p.error(str(exc))
    c = a.current * np.array([math.cos(math.radians(a.direction_deg)), math.sin(math.radians(a.direction_deg)), 0.0])
    rows = []
    for kind in (Kind.LPV_MPC, Kind.PID):
        for through_ekf in (False, True):
            err = fly(kind, through_ekf, a.r_deg_s, c, mpc=mpc, pass_bias=not a.no_bias)
            smooth = np.convolve(err, np.ones(100) / 100, mode="full")[: err.size]  # trailing 1 s mean
            k0 = round(STEP_S / DT)
            before = max(BAND_DEG_S, float(np.max(np.abs(smooth[k0 - 1000 : k0]))))
            rows.append(
                {
                    "controller": kind.value,
                    "feedback": "ekf" if through_ekf else "truth",
                    "settling_s_raw": settling_s(err, BAND_DEG_S),
                    "settling_s_1s_mean": settling_s(smooth, BAND_DEG_S),
                    "band_before_step_deg_s": before,
                    "settling_s_1s_mean_to_band_before": settling_s(smooth, before),
                    "peak_deg_s": float(np.max(np.abs(err[k0:]))),
                    "rms_last_10s_deg_s": float(np.sqrt(np.mean(err[-1000:] ** 2))),
                }
            )
    if a.json:
        json.dump(rows, sys.stdout, indent=1)
        print()
        return 0
    print(
        f"current step 0 -> {a.current} m/s towards {a.direction_deg:.0f} deg at t = {STEP_S:.0f} s; u 1.5 m/s, "
        f"r {a.r_deg_s} deg/s; yaw-rate error settling into +-{BAND_DEG_S} deg/s"
    )
    print("controller  feedback  settle raw  settle 1 s mean  band before  settle to it  peak deg/s  RMS last 10 s")
    for r in rows:
        s1, s2, s3 = (
            "never" if r[k] is None else f"{r[k]:.2f} s"
            for k in ("settling_s_raw", "settling_s_1s_mean", "settling_s_1s_mean_to_band_before")
        )
        print(
            f"{r['controller']:<11} {r['feedback']:<9} {s1:>10}  {s2:>15}  {r['band_before_step_deg_s']:>11.3f}  "
            f"{s3:>12}  {r['peak_deg_s']:>10.3f}  {r['rms_last_10s_deg_s']:>13.3f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
