"""The vehicle manager without sockets or clocks: the core (sensor step in, actuator answer out, announcements to
a reporter), the timed-setpoint schedule, the setpoint envelope and the output guard."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.app import AppConfig, controller_builder
from autopilot.control.factory import Kind, params_check
from autopilot.estimation.sensor_step import SensorStep
from autopilot.manager.core import VehicleCore
from autopilot.manager.guard import guard_command
from autopilot.manager.modes import FlightMode
from autopilot.manager.params import ParamError, ParamTable
from autopilot.manager.setpoints import (
    MAX_TIMED_SETPOINTS,
    TimedSchedule,
    TimedSetpoint,
    rates_in_envelope,
    timed_rejection,
)
from autopilot.model.vehicle import load_vehicle
from autopilot.runlog import CsvLog, read_run_log
from messages import mav, wire

VEHICLE = load_vehicle(None)
GCS = (255, 190)


class Recorder:
    """A Reporter that keeps what the core announced: (severity, text); rejections with severity None."""

    def __init__(self) -> None:
        self.said: list[tuple[int | None, str]] = []

    def say(self, severity: int, text: str) -> None:
        self.said.append((severity, text))

    def reject(self, text: str) -> None:
        self.said.append((None, text))

    def texts(self) -> list[str]:
        return [t for _, t in self.said]


def make_core(kind: Kind = Kind.PID) -> tuple[VehicleCore, Recorder]:
    params = ParamTable(kind, params_check(VEHICLE))
    report = Recorder()
    build = controller_builder(AppConfig(vehicle=VEHICLE, params=params))
    return VehicleCore(VEHICLE, params, report, build), report


def step(k: int, u_m_s: float = 1.2, attitude: bool = True) -> SensorStep:
    return SensorStep(
        time_usec=k * wire.STEP_USEC,
        gyro_rad_s=np.zeros(3),
        depth_m=5.0,
        attitude_rad=np.array([0.0, 0.0, 0.1]) if attitude else None,
        dvl_m_s=np.array([u_m_s, 0.0, 0.0]),
    )


def test_a_step_is_answered_with_one_actuator_frame_of_the_same_time() -> None:
    core, report = make_core()
    answer = core.on_sensor_step(step(1))
    assert mav.msg_type(answer.actuator) == "REMUS_ACTUATOR"
    assert answer.actuator.time_usec == wire.STEP_USEC and answer.actuator.step == 1
    assert answer.fresh and not answer.repeat and not answer.armed_cmd
    assert np.all(answer.u == 0.0)  # disarmed: neutral
    assert "vehicle link up" in report.texts()
    assert not core.estimator.needs_init  # initialised from the step's attitude


def test_a_repeated_time_is_answered_again_and_never_stepped_twice() -> None:
    core, _ = make_core()
    first = core.on_sensor_step(step(1))
    again = core.on_sensor_step(step(1))
    assert again.repeat and again.actuator is first.actuator
    assert core.count.duplicates == 1 and core.count.steps == 1


def test_time_going_back_restarts_the_core() -> None:
    core, report = make_core()
    for k in (1, 2, 3):
        core.on_sensor_step(step(k))
    core.on_sensor_step(step(1))
    assert core.count.restarts == 1
    assert "peer restart: vehicle time went back" in report.texts()


def test_arming_needs_a_ready_estimate_unless_forced() -> None:
    core, report = make_core()
    assert core.arm(True, False, GCS).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert core.arm(True, True, GCS).result == mav.MAV_RESULT_ACCEPTED  # forced: no step in hand, no answer
    assert core.armed and core.owner == GCS
    core.arm(False, False, GCS)
    core.on_sensor_step(step(1))
    outcome = core.arm(True, False, GCS)
    assert outcome.result == mav.MAV_RESULT_ACCEPTED and core.owner == GCS
    assert outcome.answer is not None and outcome.answer.armed_cmd  # the step in hand answered again, armed
    assert report.texts()[-2:] == ["armed", "controller pid engaged"]


def test_disarming_drops_ownership_and_neutralises() -> None:
    core, _ = make_core()
    core.on_sensor_step(step(1))
    core.arm(True, False, GCS)
    outcome = core.arm(False, False, GCS)
    assert core.owner is None and not core.armed
    assert outcome.answer is not None and not outcome.answer.armed_cmd and np.all(outcome.answer.u == 0.0)


def test_setpoint_timeout_runs_on_vehicle_time_and_a_setpoint_clears_it() -> None:
    core, report = make_core()
    core.on_sensor_step(step(1))
    core.arm(True, False, GCS)
    timeout_steps = int(core.params["FS_SP_TIMEOUT"] * 100) + 2
    for k in range(2, 2 + timeout_steps):
        core.on_sensor_step(step(k))
    assert core.fs.setpoint and any(t.startswith("failsafe: setpoint timeout") for t in report.texts())
    assert core.live_rates(0.0, 0.1)
    assert not core.fs.setpoint and any(t.startswith("failsafe cleared") for t in report.texts())


def test_live_rates_outside_the_envelope_are_rejected_and_counted() -> None:
    core, report = make_core()
    assert not core.live_rates(1.0, 0.0)
    assert core.count.rejected_setpoints == 1 and report.said[-1][0] is None
    assert float(core.ref[1]) == 0.0


def test_modes_and_speed_commands() -> None:
    core, _ = make_core()
    core.set_mode(FlightMode.MANUAL)
    assert core.mode == FlightMode.MANUAL
    core.set_mode(FlightMode.GUIDED)
    assert core.mode == FlightMode.GUIDED
    assert core.change_speed(1.5) is None and float(core.ref[0]) == 1.5  # None: taken
    assert core.change_speed(-2.0) is None and float(core.ref[0]) == 1.0  # the default
    assert core.change_speed(-1.0) is None and float(core.ref[0]) == 1.0  # no change
    assert core.change_speed(9.0) is not None and core.count.rejected_commands == 1  # why not


def test_a_controller_parameter_rebuilds_the_controller() -> None:
    core, report = make_core(Kind.PID)
    before = core.ctrl
    core.set_param("CTRL_KIND", 0.0)
    assert core.ctrl is not before and core.params.kind is Kind.LPV_MPC
    assert report.texts()[-1] == "controller lpv-mpc engaged"


def test_an_estimator_failure_is_announced_once_and_neutralises() -> None:
    core, report = make_core()
    core.on_sensor_step(step(1))
    core.arm(True, False, GCS)
    core.on_sensor_step(step(1000))  # 10 s jump in vehicle time: the estimate is dropped
    assert core.fs.estimator and core.estimator.needs_init
    answer = core.on_sensor_step(step(1001))  # re-initialised from this step
    assert core.fs.estimator  # held until the filter has converged again (1 s of vehicle time)
    for k in range(1002, 1200):
        answer = core.on_sensor_step(step(k))
    assert not core.fs.estimator and "failsafe cleared: estimator healthy" in report.texts()
    assert answer.armed_cmd
    assert sum("estimator unhealthy" in t for t in report.texts()) == 1


def sp(t_usec: int, u: float = 1.2, sender: tuple[int, int] = GCS) -> TimedSetpoint:
    return TimedSetpoint(t_usec, u, 0.0, 0.0, sender)


def test_schedule_keeps_time_order_and_replaces_a_held_time() -> None:
    s = TimedSchedule()
    for t, u in ((30, 1.3), (10, 1.1), (20, 1.2), (10, 1.4)):
        s.hold(sp(t, u))
    assert [(e.time_usec, e.u_m_s) for e in s.held()] == [(10, 1.4), (20, 1.2), (30, 1.3)]
    assert [e.time_usec for e in s.due(20)] == [10, 20] and s.applied_usec == 20
    assert s.stale(20) and not s.stale(21)


def test_schedule_full_only_for_a_new_time() -> None:
    s = TimedSchedule()
    for t in range(MAX_TIMED_SETPOINTS):
        s.hold(sp(t + 1))
    assert s.full_for(sp(MAX_TIMED_SETPOINTS + 1)) and not s.full_for(sp(5))


def test_schedule_keep_from_drops_other_senders() -> None:
    s = TimedSchedule()
    s.hold(sp(1, sender=(200, 190)))
    s.hold(sp(2))
    assert s.keep_from(GCS) and [e.time_usec for e in s.held()] == [2]
    assert not s.keep_from(GCS)


def test_timed_rejection_reasons() -> None:
    assert timed_rejection(sp(1, u=math.nan), 0) == "non-finite field"
    assert timed_rejection(sp(1, u=9.0), 0) == "out of envelope"
    assert timed_rejection(sp(int(61e6)), 0) is not None
    assert timed_rejection(sp(1), 0) is None


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True))
def test_rates_envelope_is_symmetric(q: float, r: float) -> None:
    assert rates_in_envelope(q, r) == rates_in_envelope(-q, -r)


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@given(st.tuples(finite_or_not, finite_or_not, finite_or_not))
def test_guard_output_is_finite_and_inside_the_limits(u: tuple[float, float, float]) -> None:
    raw = np.array(u)
    safe, changed = guard_command(raw, VEHICLE.limits)
    lim = VEHICLE.limits
    assert np.all(np.isfinite(safe)) and safe is not raw
    assert np.all(np.abs(safe[:2]) <= lim.fin_max_rad) and lim.thrust_min_n <= safe[2] <= lim.thrust_max_n
    assert changed == (not np.array_equal(safe, raw))
    assert np.array_equal(raw, np.array(u), equal_nan=True)  # the caller's array untouched


@pytest.mark.parametrize("depth_m", [0.0, 1.0, 37.5, 100.0])
def test_wire_pressure_round_trip(depth_m: float) -> None:
    p = wire.depth_to_abs_pressure_hpa(depth_m)
    assert wire.abs_pressure_hpa_to_depth(p) == pytest.approx(depth_m, abs=1e-12)


def test_wire_time_fields_wrap_as_uint32() -> None:
    t = (2**32 + 5) * 1000
    assert wire.boot_ms(t) == 5
    assert wire.step_of(wire.STEP_USEC * (2**32 + 7)) == 7


def test_csv_log_header_once_rows_flushed_on_close(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    log = CsvLog(path, ("a", "b"), append=True)
    log.row(["1", "2"])
    log.close()
    again = CsvLog(path, ("a", "b"), append=True)  # appended: no second header
    again.row(["3", "4"])
    again.close()
    assert path.read_text() == "a,b\n1,2\n3,4\n"
    assert read_run_log(path)["b"].tolist() == [2.0, 4.0]


def test_the_parameter_table_refuses_what_its_injected_check_refuses() -> None:
    seen: list[dict[str, Any]] = []

    def check(overrides: dict[str, Any]) -> None:
        seen.append(overrides)
        if overrides["mpc"]["Q"][0] > 100.0:
            raise ValueError("too big")

    table = ParamTable(check=check)
    assert table.set("MPC_Q_U", 50.0) == 50.0
    with pytest.raises(ParamError, match="MPC_Q_U rejected: too big"):
        table.set("MPC_Q_U", 500.0)
    assert table["MPC_Q_U"] == 50.0 and seen[-1]["mpc"]["Q"][0] == 500.0  # the candidate was checked, not kept
    assert ParamTable().set("MPC_Q_U", 500.0) == 500.0  # without a check: the range alone
    assert ParamTable(check=params_check(VEHICLE)).set("MPC_N", 37.0) == 37.0
