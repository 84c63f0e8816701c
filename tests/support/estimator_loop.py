"""The estimator in closed loop, in-process: the SITL's sensor models on the actuator-model plant, LPV-MPC on the
EKF's estimate, current and biases, the EKF predicting with the modelled actual actuator positions (as the
autopilot process does). Shared by tests/test_estimator.py and scripts/estimator_floor.py."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autopilot.control.base import Array, Disturbance
from autopilot.control.factory import Kind, build_controller
from autopilot.estimation.ekf import EkfSettings, Estimator, Sensor
from autopilot.estimation.fins import FinMonitor
from autopilot.model.actuators import ActuatorModel
from autopilot.model.plant import Plant
from autopilot.model.state import NX, Q, R, U
from autopilot.model.vehicle import Vehicle, load_vehicle
from sitl.scenario import Scenario
from sitl.sensors import SensorSettings, SensorSuite

DT = 0.01
"""Controller, estimator and plant step (s)."""


@dataclass
class EstimatorRun:
    """What one closed-loop run left: the filter at the end and its error on the way."""

    estimator: Estimator
    err: Array
    """(n, 12) estimate minus truth after each tick's update."""
    fin_faults: list[str] = field(default_factory=list)
    """The fin monitor's fault texts (when it watched the gyro residual)."""


def fly_estimator(
    scenario: Scenario,
    plant_vehicle: Vehicle,
    current_ned_m_s: Array,
    seed: int,
    settings: EkfSettings | None = None,
    controller: dict[str, Any] | None = None,
    watch_fins: bool = False,
) -> EstimatorRun:
    """Fly ``scenario`` on ``plant_vehicle`` in the constant current (NED, m/s, the filter is not told) with the
    filter and controller on the neutral nominal vehicle; ``controller`` overrides its settings, ``watch_fins``
    feeds each one-step gyro residual to a FinMonitor."""
    nominal = load_vehicle().with_ballast(0.0)
    plant = Plant(plant_vehicle, current_ned_m_s)
    state = plant.initial(np.array(scenario.x0))
    est = Estimator(nominal, settings, x0=state.x.copy())
    ctrl = build_controller(Kind.LPV_MPC, nominal, controller)
    actuators, modelled = ActuatorModel.of(nominal), state.actuators.copy()
    command = modelled.copy()
    ctrl.reset(command)
    sensors, fins = SensorSuite(SensorSettings(), seed), FinMonitor()
    n = round(scenario.duration_s / DT)
    refs = scenario.references(np.arange(n) * DT)
    run = EstimatorRun(est, np.zeros((n, NX)))
    for k in range(n):
        f = sensors.sample(k * DT, state.x)
        if k > 0:
            modelled = actuators.step(modelled, command, DT)  # the EKF predicts with the modelled actual inputs
            est.predict(modelled, DT)
            if watch_fins:
                prior = est.x
                text = fins.observe(
                    float(f.gyro_rad_s[1] - prior[Q]), float(f.gyro_rad_s[2] - prior[R]), DT, prior[U] >= 0.5
                )
                if text is not None:
                    run.fin_faults.append(text)
        meas: dict[Sensor, float | np.ndarray] = {Sensor.GYRO: f.gyro_rad_s, Sensor.ATTITUDE: f.attitude_rad}
        if f.dvl_m_s is not None and f.dvl_valid:
            meas[Sensor.DVL] = f.dvl_m_s
        if f.depth_m is not None:
            meas[Sensor.DEPTH] = f.depth_m
        est.update(meas)
        run.err[k] = est.x - state.x
        command = ctrl.step(est.x, refs[k], Disturbance(est.current_ned, est.bias)).u
        state = plant.step(state, command, DT)
    return run
