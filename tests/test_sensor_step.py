"""The EKF front end without sockets: a sensor step assembled from the frames of one vehicle time."""

from __future__ import annotations

import math

import numpy as np

from autopilot.estimation.ekf import Sensor
from autopilot.estimation.sensor_step import EstimatorFrontEnd, SensorStep, SensorStepAssembler
from autopilot.model.vehicle import load_vehicle
from messages import mav, wire
from messages.mav import Message

T = 120 * wire.STEP_USEC


def attitude(t_usec: int, roll: float = 0.01) -> Message:
    return mav.message(
        "ATTITUDE", time_boot_ms=wire.boot_ms(t_usec), roll=roll, pitch=-0.02, yaw=0.5,
        rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0,
    )  # fmt: skip


def dvl(t_usec: int, valid: int = 1, vx: float = 1.2) -> Message:
    return mav.message("REMUS_DVL", time_usec=t_usec, vx=vx, vy=0.0, vz=0.0, fom=0.01, valid=valid)


def hil(t_usec: int, depth_m: float = 3.0, gyro: float = 0.0) -> Message:
    return mav.message(
        "HIL_SENSOR", time_usec=t_usec, xacc=0.0, yacc=0.0, zacc=0.0, xgyro=gyro, ygyro=0.0, zgyro=0.0,
        xmag=0.0, ymag=0.0, zmag=0.0, abs_pressure=wire.depth_to_abs_pressure_hpa(depth_m), diff_pressure=0.0,
        pressure_alt=0.0, temperature=0.0, fields_updated=0x238, id=0,
    )  # fmt: skip


def offer_all(a: SensorStepAssembler, *frames: Message) -> list[object]:
    return [a.offer(m, mav.msg_type(m)) for m in frames]


def test_the_frames_of_the_step_time_complete_the_step() -> None:
    a = SensorStepAssembler()
    *_, step = offer_all(a, attitude(T), dvl(T), hil(T, depth_m=3.0))
    assert step is not None
    assert step.time_usec == T  # type: ignore[attr-defined]
    assert math.isclose(step.depth_m, 3.0, abs_tol=1e-9)  # type: ignore[attr-defined]
    assert np.allclose(step.attitude_rad, [0.01, -0.02, 0.5])  # type: ignore[attr-defined]
    assert np.allclose(step.dvl_m_s, [1.2, 0.0, 0.0])  # type: ignore[attr-defined]


def test_frames_of_another_time_or_invalid_dvl_are_not_used() -> None:
    a = SensorStepAssembler()
    step = offer_all(a, attitude(T - wire.STEP_USEC), dvl(T, valid=0), hil(T))[-1]
    assert step.attitude_rad is None and step.dvl_m_s is None  # type: ignore[attr-defined]


def test_non_finite_frames_are_counted_and_attitude_dropped() -> None:
    a = SensorStepAssembler()
    step = offer_all(a, attitude(T, roll=math.nan), hil(T, gyro=math.inf))[-1]
    assert a.invalid == 2 and step is not None and step.attitude_rad is None  # type: ignore[attr-defined]


def test_the_front_end_initialises_from_attitude_then_predicts_with_the_lagged_thrust() -> None:
    fe = EstimatorFrontEnd(load_vehicle(None))
    a = SensorStepAssembler()
    first = offer_all(a, hil(T))[-1]
    assert fe.estimate(first, None, np.zeros(3)).updated is False and fe.needs_init  # type: ignore[arg-type]
    second = offer_all(a, attitude(T), dvl(T), hil(T))[-1]
    assert fe.estimate(second, None, np.zeros(3)).updated and not fe.needs_init  # type: ignore[arg-type]
    t2 = T + wire.STEP_USEC
    third = offer_all(a, attitude(t2), dvl(t2), hil(t2))[-1]
    out = fe.estimate(third, T, np.array([0.0, 0.0, 10.0]))  # type: ignore[arg-type]
    assert out.updated and out.residual is not None and math.isclose(out.residual.dt_s, 0.01)
    jump = offer_all(a, hil(t2 + 2_000_000))[-1]
    assert fe.estimate(jump, t2, np.zeros(3)).failure == "vehicle time jumped" and fe.needs_init  # type: ignore[arg-type]


def _straight_run(fe: EstimatorFrontEnd, u_m_s: float, n: int) -> tuple[float, float]:
    """A fresh front end on a vehicle found flying straight at u_m_s at trim thrust (where every simulated run
    starts), the trim command sent every step: the largest |u estimate - u| and the largest |estimated current|."""
    from autopilot.model.actuators import trim_position
    from autopilot.model.plant import Plant
    from sitl.sensors import SensorSuite

    vehicle = load_vehicle().with_ballast(0.0)
    x0 = np.zeros(12)
    x0[0] = u_m_s
    plant = Plant(vehicle)
    state, sensors, command = plant.initial(x0), SensorSuite(seed=3), trim_position(vehicle, u_m_s)
    prev: int | None = None
    worst_u = 0.0
    for k in range(n):
        f = sensors.sample(k * 0.01, state.x)
        assert f.gyro_rad_s is not None and f.depth_m is not None
        dvl_m_s = f.dvl_m_s if f.dvl_valid else None
        step = SensorStep(k * wire.STEP_USEC, f.gyro_rad_s, f.depth_m, f.attitude_rad, dvl_m_s)
        assert fe.estimate(step, prev, np.zeros(3) if k == 0 else command).failure is None
        prev = step.time_usec
        worst_u = max(worst_u, abs(float(fe.ekf.x[0] - state.x[0])))
        state = plant.step(state, command, 0.01)
    return worst_u, float(np.hypot(*fe.ekf.current_ned[:2]))


def test_a_fresh_front_end_starts_the_thrust_at_trim_and_invents_no_current() -> None:
    """Nothing was sent yet, so the modelled actuators start where a run starts (fins centred, thrust at trim for
    the initial speed), not at 0 N: at 2.2 m/s the thrust lag from 0 N left 7.8 N unexplained for ~0.3 s, the
    filter invented a 3 m/s current, gated 14 DVL pings and put u 1.5 m/s off (eval_fast_light's process runs)."""
    fe = EstimatorFrontEnd(load_vehicle().with_ballast(0.0))
    worst_u, current = _straight_run(fe, 2.2, 300)
    assert worst_u < 0.05 and current < 0.1, (worst_u, current)
    assert fe.ekf.stats(Sensor.DVL).outliers == 0
    assert math.isclose(fe.actuator_position[2], 7.84, abs_tol=0.05)  # trim at 2.2 m/s, held by the trim command
    fe.forget_actuators()  # the vehicle restarted: its actuators are back at the start of its run
    fe.needs_init = True
    worst_u, _ = _straight_run(fe, 2.2, 50)
    assert worst_u < 0.05
