"""In-process closed loop: plant + controller in one process, no links (the fast path, `sitl run --in-process`)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from autopilot.control.base import Array, Disturbance, Limits, Supervisor
from autopilot.control.factory import Kind, build_controller, limits_of
from autopilot.model.plant import Plant
from autopilot.model.vehicle import Vehicle, load_vehicle
from sitl.log import RunLog
from sitl.progress import ProgressBar
from sitl.scenario import Scenario
from sitl.setpoints import TIMED_AHEAD_S, held_references

DT_S = 0.01


@dataclass
class RunResult:
    controller: str
    scenario: Scenario
    vehicle: Vehicle
    limits: Limits
    log: RunLog


def scenario_vehicle(scenario: Scenario, vehicle: Vehicle | None = None) -> Vehicle:
    v = vehicle if vehicle is not None else load_vehicle(scenario.vehicle_file)
    return v.with_ballast(scenario.ballast_n) if scenario.ballast_n is not None else v


def run_in_process(
    scenario: Scenario,
    kind: Kind,
    vehicle: Vehicle | None = None,
    controller: Supervisor | None = None,
    progress: bool = True,
    feedback_noise: tuple[float, float, float] | None = None,
    plant_vehicle: Vehicle | None = None,
) -> RunResult:
    """Simulate the scenario, feeding the true state to the controller, and the references (and their preview) a
    lockstep process run's autopilot has from the scenario's timed profile.

    ``feedback_noise``: optional white-noise sigmas added to the fed-back u (m/s), q and r (rad/s), seeded by
    the scenario seed (used by the PID tuning, so that high gains pay for amplifying sensor noise).
    ``plant_vehicle``: simulate this plant instead while the controller keeps ``vehicle`` (or the nominal file)
    as its model: model mismatch for robustness campaigns. The scenario's ballast applies to both.
    """
    plant_vehicle = scenario_vehicle(scenario, plant_vehicle if plant_vehicle is not None else vehicle)
    # The controller's internal model is the nominal vehicle file (model mismatch is a plant-side change).
    model_vehicle = load_vehicle(scenario.vehicle_file) if vehicle is None else vehicle
    if scenario.ballast_n is not None:
        model_vehicle = model_vehicle.with_ballast(scenario.ballast_n)
    ctrl = controller if controller is not None else build_controller(kind, model_vehicle, scenario.controller)
    n = round(scenario.duration_s / DT_S)
    t_grid: Array = np.arange(n, dtype=np.float64) * DT_S
    refs = scenario.references(t_grid)  # what the run is judged against (as the process runs' truth log)
    # What the controller is given: the references a lockstep process run's autopilot has in force at each tick,
    # from the same timed profile, and as the preview the next TIMED_AHEAD_S of them (what it holds ahead; up to
    # the run's last tick, as the SITL flies no further).
    ahead = round(TIMED_AHEAD_S / DT_S)
    held = held_references(scenario, np.arange(n, dtype=np.int64) * round(DT_S * 1e6))
    plant = Plant(plant_vehicle, np.array(scenario.current_ned_m_s, dtype=float))
    state = plant.initial(np.array(scenario.x0, dtype=float))
    u_prev = state.actuators.copy()  # the command in force at t = 0: fins centred, thrust at trim
    # The runner feeds back the true state, so it hands the controller the true current too (a perfect
    # estimator); the lumped biases are left to the controller (LPV-MPC's observer, the PID's integrators).
    disturbance = Disturbance(current_ned_m_s=np.array(scenario.current_ned_m_s, dtype=float))
    ctrl.reset(u_prev)
    log = RunLog(n, DT_S, u_initial=u_prev.copy(), actual_initial=u_prev.copy())
    bar = ProgressBar(kind.value, n, progress and scenario.duration_s > 5.0)
    rng = np.random.default_rng(scenario.seed)
    noise = np.zeros((n, 12))
    if feedback_noise is not None:
        noise[:, [0, 4, 5]] = rng.normal(0.0, 1.0, (n, 3)) * np.asarray(feedback_noise)
    for k in range(n):
        x = state.x
        measured = x + noise[k]  # the sensor model, not the controller: outside the timing
        t0 = time.perf_counter_ns()
        tick = ctrl.step(measured, held[k], disturbance, held[k + 1 : k + 1 + ahead])
        tick_us = (time.perf_counter_ns() - t0) / 1e3
        state = plant.step(state, tick.u, DT_S)
        log.record(float(t_grid[k]), x, refs[k], tick, tick_us, state.actuators)
        if k % 50 == 0:
            bar.update(k)
    bar.close()
    return RunResult(kind.value, scenario, plant_vehicle, limits_of(model_vehicle), log)
