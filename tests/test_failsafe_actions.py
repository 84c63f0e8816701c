"""The failsafe actions through the autopilot's core and protocol (no processes): on setpoint loss the vehicle holds
depth and heading at FS_SPEED (FS_ACTION 0) or surfaces (1), and the next setpoint returns it to the intended mode;
sticks take over the same way; an estimator failure surfaces, latched. The closed-loop behaviour of the holds is
flown on the plant in tests/test_modes.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.app import AppConfig, Autopilot
from autopilot.control.factory import Kind, params_check
from autopilot.manager.modes import FlightMode
from autopilot.manager.params import ParamTable
from autopilot.model.vehicle import load_vehicle
from messages import mav
from sitl.setpoints import command, setpoint
from tests.support.fakes import FakeGcs as _FakeGcs
from tests.support.fakes import FakeLink as _FakeLink
from tests.support.fakes import sensor_step as _sensor_step

GCS = (255, 190)


def _from(m: mav.Message, src: tuple[int, int] = GCS) -> list[mav.Message]:
    return mav.Codec(1, 1).decode(mav.Codec(*src).encode(m))


class Rig:
    def __init__(self) -> None:
        vehicle = load_vehicle(None)
        self.gcs, self.link = _FakeGcs(), _FakeLink()
        self.app = Autopilot(
            AppConfig(vehicle=vehicle, params=ParamTable(Kind.LPV_MPC, params_check(vehicle))), self.gcs, self.link
        )  # type: ignore[arg-type]
        self.k = 0

    def send(self, m: mav.Message, src: tuple[int, int] = GCS) -> None:
        for d in _from(m, src):
            self.app.on_gcs(d)

    def step(self, n: int = 1, u_m_s: float = 1.2) -> None:
        for _ in range(n):
            self.k += 1
            for m in _sensor_step(self.k, u_m_s):
                self.app.on_vehicle(m)

    def ack(self, cmd: int) -> int:
        acks = [m for m in self.gcs.sent if mav.msg_type(m) == "COMMAND_ACK" and int(m.command) == cmd]
        return int(acks[-1].result)

    @property
    def core(self):  # type: ignore[no-untyped-def]
        return self.app.core


@pytest.fixture(scope="module")
def warm() -> None:
    Rig().app.warm_up()  # compile once for the module


def _set(r: Rig, name: str, value: float) -> None:
    r.send(mav.message("PARAM_SET", target_system=1, target_component=1, param_id=name, param_value=value,
                       param_type=mav.MAV_PARAM_TYPE_REAL32))  # fmt: skip


def _armed_rig(fs_action: int) -> Rig:
    """Armed in GUIDED, FS_SP_TIMEOUT 0.3 s: the fake sensor frames do not follow the commands, so the EKF gives up
    after about a second of armed flight; every failsafe here fires well before."""
    r = Rig()
    _set(r, "FS_ACTION", float(fs_action))
    _set(r, "FS_SP_TIMEOUT", 0.3)
    r.step(150)  # the pre-arm check wants the estimator converged for 1 s
    r.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    assert r.ack(mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED
    return r


@pytest.mark.parametrize(("fs_action", "mode"), [(0, FlightMode.DEPTH_HOLD), (1, FlightMode.SURFACE)])
def test_setpoint_loss_acts_and_the_next_setpoint_returns(warm: None, fs_action: int, mode: FlightMode) -> None:
    r = _armed_rig(fs_action)
    r.send(setpoint(0.0, math.radians(2.0)))
    r.step(20)
    assert r.core.pilot.mode is FlightMode.GUIDED and not r.core.fs.setpoint
    for _ in range(150):  # FS_SP_TIMEOUT (1 s) of vehicle time without a setpoint
        r.step()
        if r.core.fs.setpoint:
            break
    assert r.core.fs.setpoint and r.core.pilot.mode is mode and r.core.pilot.intended is FlightMode.GUIDED
    assert any("setpoint timeout" in t for t in r.core.count.status)
    held = r.core.pilot.hold
    assert held is not None and held.depth_m == pytest.approx(r.core.ekf.x[11], abs=0.5)
    ref = r.core.pilot.references(r.core.ekf.x, r.core.ref, 0.01)
    if mode is FlightMode.DEPTH_HOLD:
        assert ref[0] == r.core.params["FS_SPEED"]  # the safe speed, not the 2 °/s turn of the lost setpoints
    else:
        assert ref[0] in (0.0, r.core.pilot.settings.surface_speed_m_s)  # climbing, or surfaced: propeller off
    r.send(setpoint(0.0, 0.0))
    assert not r.core.fs.setpoint and r.core.pilot.mode is FlightMode.GUIDED
    hb = (
        next(m for m in reversed(r.gcs.sent) if mav.msg_type(m) == "HEARTBEAT")
        if any(mav.msg_type(m) == "HEARTBEAT" for m in r.gcs.sent)
        else None
    )
    assert hb is None or hb.custom_mode in (int(mode), int(FlightMode.GUIDED))


def test_sticks_keep_a_pilot_mode_alive_and_setpoints_are_refused_there(warm: None) -> None:
    r = _armed_rig(0)
    r.send(command(mav.MAV_CMD_DO_SET_MODE, 1.0, 19.0))
    assert r.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_ACCEPTED and r.core.pilot.mode is FlightMode.MANUAL
    for _ in range(4):
        r.send(mav.message("MANUAL_CONTROL", target=1, x=600, y=0, z=500, r=500, buttons=0))
        r.step(5)
    assert not r.core.fs.setpoint and r.core.pilot.sticks.yaw == 0.5
    r.send(setpoint(0.0, 0.0))
    assert r.core.count.rejected_setpoints >= 1  # GUIDED setpoints in MANUAL: refused with the reason
    for _ in range(150):
        r.step()
        if r.core.fs.setpoint:
            break
    assert r.core.fs.setpoint and r.core.pilot.mode is FlightMode.DEPTH_HOLD
    r.send(mav.message("MANUAL_CONTROL", target=1, x=600, y=0, z=500, r=0, buttons=0))
    assert r.core.pilot.mode is FlightMode.MANUAL and not r.core.fs.setpoint


def test_unimplemented_mode_and_sub_mode_are_denied_with_the_reason(warm: None) -> None:
    r = Rig()
    r.send(command(mav.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0))  # MAVSDK's hold(): GUIDED + sub-mode 3
    assert r.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_DENIED
    r.send(command(mav.MAV_CMD_DO_SET_MODE, 1.0, 3.0))  # ArduSub AUTO: not implemented
    assert r.ack(mav.MAV_CMD_DO_SET_MODE) == mav.MAV_RESULT_DENIED
    texts = [str(m.text) for m in r.gcs.sent if mav.msg_type(m) == "STATUSTEXT"]
    assert any("sub-mode 3 not implemented" in t for t in texts)
    assert any("mode 3 not implemented" in t for t in texts)


def test_setpoints_of_a_gcs_that_did_not_arm_are_dropped_at_arming(warm: None) -> None:
    r = Rig()
    r.step(150)  # the pre-arm check wants the estimator converged for 1 s
    r.send(setpoint(0.0, math.radians(3.0)), src=(255, 1))  # another ground station, before arming
    assert r.core.ref[2] == pytest.approx(math.radians(3.0))
    r.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))  # GCS arms
    assert r.ack(mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED
    assert np.array_equal(r.core.ref[1:], [0.0, 0.0])
    assert any("dropped at arming" in t for t in r.core.count.status)


def test_estimator_failure_surfaces_latched(warm: None) -> None:
    r = _armed_rig(0)
    r.step(10)
    r.core.pilot.surface_latched(r.core.ekf.x)  # what the core does on a failure (tested through the EKF elsewhere)
    r.send(setpoint(0.0, 0.0))
    assert r.core.pilot.mode is FlightMode.SURFACE and r.core.pilot.intended is FlightMode.SURFACE
    r.send(command(mav.MAV_CMD_DO_SET_MODE, 1.0, 4.0))  # the operator takes it back
    assert r.core.pilot.mode is FlightMode.GUIDED
