"""The vehicle core under careless or hostile input (issue 15): pre-arm checks naming what failed, the
estimator failsafe held until the filter has converged again, structural parameters only while disarmed and
controller rebuilds rate-limited. The core runs in this process on fake links; time is vehicle time."""

from __future__ import annotations

import pytest

from autopilot.app import Autopilot
from autopilot.estimation.readiness import CONVERGE_WINDOW_S
from autopilot.manager.core import REBUILD_MIN_INTERVAL_S
from messages import mav
from sitl.setpoints import command
from tests.support.fakes import FakeGcs as _FakeGcs
from tests.support.fakes import FakeLink as _FakeLink
from tests.support.fakes import make_core
from tests.support.fakes import sensor_step as _sensor_step

STEPS_PER_S = 100


def _core() -> tuple[Autopilot, _FakeGcs, _FakeLink]:
    """A fresh autopilot on fake links."""
    core = make_core()
    core[0].warm_up()
    return core


def _steps(app: Autopilot, k0: int, n: int) -> int:
    for k in range(k0, k0 + n):
        for m in _sensor_step(k):
            app.on_vehicle(m)
    return k0 + n


def _arm(app: Autopilot, gcs: _FakeGcs) -> int:
    gcs.sent.clear()
    app.status.allow_next()
    app.on_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    acks = [m for m in gcs.sent if mav.msg_type(m) == "COMMAND_ACK"]
    return int(acks[-1].result)


def _texts(gcs: _FakeGcs) -> list[str]:
    return [str(m.text) for m in gcs.sent if mav.msg_type(m) == "STATUSTEXT"]


def test_arming_is_refused_naming_the_vehicle_link_before_any_sensor_step() -> None:
    app, gcs, _link = _core()
    assert _arm(app, gcs) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert "PreArm: vehicle link down" in _texts(gcs)


def test_arming_waits_until_the_estimator_has_converged_for_the_window() -> None:
    app, gcs, _link = _core()
    k = _steps(app, 0, 10)  # initialised at step 0, time moving: the window counts
    assert _arm(app, gcs) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert "PreArm: estimator not converged" in _texts(gcs)
    _steps(app, k, int(CONVERGE_WINDOW_S * STEPS_PER_S))
    assert _arm(app, gcs) == mav.MAV_RESULT_ACCEPTED


def test_a_vehicle_held_at_its_first_step_can_be_armed() -> None:
    app, gcs, _link = _core()
    _steps(app, 0, 1)  # lockstep --wait-armed: the vehicle holds step 0 until armed
    assert _arm(app, gcs) == mav.MAV_RESULT_ACCEPTED


def test_after_a_reinitialisation_the_estimator_failsafe_holds_until_converged() -> None:
    app, gcs, link = _core()
    k = _steps(app, 0, 150)
    assert _arm(app, gcs) == mav.MAV_RESULT_ACCEPTED
    k = _steps(app, k + 300, 1)  # a 3 s jump in vehicle time (a stalled loop, SIGSTOP): the EKF starts again
    assert app.core.fs.estimator
    k = _steps(app, k, int(0.5 * CONVERGE_WINDOW_S * STEPS_PER_S))
    assert app.core.fs.estimator  # re-initialised, healthy, not yet converged: still neutral
    last = [m for m in link.sent if mav.msg_type(m) == "REMUS_ACTUATOR"][-1]
    assert last.armed == 0 and last.thrust_n == 0.0
    _steps(app, k, int(0.6 * CONVERGE_WINDOW_S * STEPS_PER_S) + 2)
    assert not app.core.fs.estimator


def _param_set(app: Autopilot, name: str, value: float) -> None:
    app.on_gcs(
        mav.message("PARAM_SET", target_system=1, target_component=1, param_id=name, param_value=value, param_type=9)
    )


@pytest.mark.parametrize("name", ["MPC_N", "CTRL_KIND"])
def test_structural_parameters_change_only_while_disarmed(name: str) -> None:
    app, gcs, _link = _core()
    _param_set(app, name, 1.0 if name == "CTRL_KIND" else 12.0)
    assert app.core.params[name] == (1.0 if name == "CTRL_KIND" else 12.0)  # disarmed: applied
    _param_set(app, name, 0.0 if name == "CTRL_KIND" else 10.0)
    _steps(app, 0, 150)
    assert _arm(app, gcs) == mav.MAV_RESULT_ACCEPTED
    before = app.core.params[name]
    _param_set(app, name, 1.0 if name == "CTRL_KIND" else 37.0)
    assert app.core.params[name] == before
    values = [m for m in gcs.sent if mav.msg_type(m) == "PARAM_VALUE"]
    last = values[-1]
    assert mav.param_from_wire(last.param_value, last.param_type) == before  # the unchanged value (INT32)


def test_a_parameter_flood_rebuilds_the_controller_at_most_once_per_interval() -> None:
    app, gcs, _link = _core()
    k = _steps(app, 0, 150)
    assert _arm(app, gcs) == mav.MAV_RESULT_ACCEPTED
    rebuilds = app.core.count.rebuilds
    seconds = 2.0
    for i in range(int(seconds * STEPS_PER_S)):
        for j in range(20):  # 2 000 PARAM_SETs per second of vehicle time
            _param_set(app, "MPC_Q_U", 1.0 + (i * 20 + j) % 7)
        k = _steps(app, k, 1)
    done = app.core.count.rebuilds - rebuilds
    assert 1 <= done <= seconds / REBUILD_MIN_INTERVAL_S + 1
    assert app.core.params["MPC_Q_U"] == 1.0 + (int(seconds * STEPS_PER_S) * 20 - 1) % 7


def test_a_second_vehicle_with_our_system_id_on_the_gcs_link_is_warned_about_once() -> None:
    app, gcs, _link = _core()
    twin = mav.Codec(1, 1)  # another autopilot with system id 1
    hb = mav.message(
        "HEARTBEAT", type=mav.MAV_TYPE_SUBMARINE, autopilot=3, base_mode=0, custom_mode=0, system_status=4,
        mavlink_version=3,
    )  # fmt: skip
    for _ in range(3):
        for m in mav.Codec(2, 2).decode(twin.encode(hb)):
            app.on_gcs(m)
    assert app.core.count.twin_heartbeats == 3
    assert sum("another vehicle uses sysid 1" in t for t in _texts(gcs)) == 1
    gcs_hb = mav.message(
        "HEARTBEAT", type=mav.MAV_TYPE_GCS, autopilot=8, base_mode=0, custom_mode=0, system_status=4,
        mavlink_version=3,
    )  # fmt: skip
    for m in mav.Codec(2, 2).decode(mav.Codec(1, 190).encode(gcs_hb)):
        app.on_gcs(m)  # a ground station that happens to use id 1 is not a vehicle
    assert app.core.count.twin_heartbeats == 3
