"""The EKF's own estimate error in closed loop, nominal and under model error (issue 12's estimator floor).

In-process closed loop on the actuator-model plant with the SITL's sensor models: LPV-MPC on the EKF's estimate,
current and biases, the EKF predicting with the modelled actual actuator positions (as the autopilot process does).
Cases: ``nominal`` (the paper scenario, the vehicle the filter knows, no current) and ``model-error`` (the
filter's model-error test: every hydrodynamic coefficient x U(0.8, 1.2), buoyancy +-5 %, a 0.3 m/s current the
filter is not told about; two seeds). Printed per case: RMS of (estimate - truth) of u, q, r after the first
second, the measurements gated out (of good ones), and the filter's health.

    python scripts/estimator_floor.py [--json] [--set FIELD=VALUE ...] [--cases nominal,model-error]

``--set`` overrides an EkfSettings field (e.g. ``--set q_heave_m2_s3=3e-4``, the PSD before round 3), to compare
variants side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.estimation.ekf import EkfSettings, Sensor
from autopilot.model.state import Q, R, U
from autopilot.model.vehicle import Vehicle, load_vehicle
from sitl.scenario import Scenario, load_scenario, parse_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout: the profile lives in tests.support
from tests.support.estimator_loop import DT, fly_estimator
from tests.support.scenarios import MODEL_ERROR_MANOEUVRES, mismatched_vehicle

SKIP_S = 1.0


@dataclass(frozen=True)
class Floor:
    """One closed-loop run's estimate error."""

    case: str
    rms_u_m_s: float
    rms_q_deg_s: float
    rms_r_deg_s: float
    gated: int
    """Measurements gated out (every one here is good: the sensors have no faults)."""
    healthy: bool
    current_error_m_s: float
    """|estimated - true| horizontal current at the end."""


def fly(case: str, scenario: Scenario, plant_vehicle: Vehicle, current: np.ndarray, seed: int, s: EkfSettings) -> Floor:
    run = fly_estimator(scenario, plant_vehicle, current, seed, s)
    est, err = run.estimator, run.err
    rms = np.sqrt(np.mean(np.square(err[round(SKIP_S / DT) :]), axis=0))
    gated = sum(est.stats(sensor).outliers for sensor in Sensor)
    c_err = float(np.hypot(*(est.current_ned[:2] - current[:2])))
    return Floor(
        case,
        float(rms[U]),
        math.degrees(float(rms[Q])),
        math.degrees(float(rms[R])),
        gated,
        est.healthy,
        c_err,
    )


def cases(names: list[str], s: EkfSettings) -> list[Floor]:
    out = []
    if "nominal" in names:
        paper = load_scenario("paper")
        out.append(fly("nominal (paper)", paper, load_vehicle().with_ballast(0.0), np.zeros(3), paper.seed, s))
    if "model-error" in names:
        sc = parse_scenario(MODEL_ERROR_MANOEUVRES)
        for seed, b_err, cur in ((1, 0.05, (0.0, 0.3, 0.0)), (2, -0.05, (0.3, 0.0, 0.0))):
            out.append(fly(f"model error seed {seed}", sc, mismatched_vehicle(seed, b_err), np.array(cur), seed, s))
    return out


def settings_of(overrides: list[str]) -> EkfSettings:
    values: dict[str, float] = {}
    names = {f.name for f in dataclasses.fields(EkfSettings)}
    for item in overrides:
        name, _, value = item.partition("=")
        if name not in names:
            raise SystemExit(f"error: --set: {name}: not an EkfSettings field")
        values[name] = float(value)
    return dataclasses.replace(EkfSettings(), **values)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument("--cases", default="nominal,model-error")
    args = ap.parse_args(argv)
    rows = cases(args.cases.split(","), settings_of(args.set))
    if args.json:
        print(json.dumps([dataclasses.asdict(r) for r in rows]))
        return 0
    print(f"settings: {' '.join(args.set) or 'defaults'}")
    print("| case | RMS u m/s | RMS q °/s | RMS r °/s | gated | healthy | current error m/s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r.case} | {r.rms_u_m_s:.4f} | {r.rms_q_deg_s:.3f} | {r.rms_r_deg_s:.3f} | {r.gated} | {r.healthy} "
            f"| {r.current_error_m_s:.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
