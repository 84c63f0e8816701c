"""Hostile input at every boundary, without processes: the codec never raises, and the autopilot core never emits
a non-finite or out-of-limit actuator command whatever arrives (the running processes: tests/processes/)."""

from __future__ import annotations

import functools
import math
import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.app import Autopilot
from autopilot.model.vehicle import load_vehicle
from messages import mav
from messages.mav import Message
from sitl.lockstep import command_within_limits
from sitl.setpoints import command, setpoint
from tests.support.fakes import FakeGcs, FakeLink, make_core, sensor_step
from tests.support.fuzz import GCS_FOCUS, VEHICLE_FOCUS, Fuzzer


# ------------------------------------------------------------------------------------------------ codec
@given(st.binary(max_size=600))
def test_codec_never_raises_on_random_bytes(data: bytes) -> None:
    codec = mav.Codec(1, 1)
    codec.decode(data)
    assert codec.good_frames + codec.bad_frames >= 0


@given(st.integers(0, 2**32 - 1))
def test_codec_drops_mutated_frames_and_counts_them(seed: int) -> None:
    fuzz = Fuzzer(seed)
    codec = mav.Codec(1, 1)
    for _ in range(20):
        codec.decode(fuzz.frame())
    bad = fuzz.counts["truncated"] + fuzz.counts["random"]
    assert codec.bad_frames >= min(bad, 1) if bad else True


def test_codec_counts_truncated_bitflipped_and_unknown_frames() -> None:
    codec = mav.Codec(1, 1)
    frame = mav.Codec(255, 190).encode(setpoint(0.0, 0.0))
    codec.decode(frame[:-3])
    flipped = bytearray(frame)
    flipped[12] ^= 0x10
    codec.decode(bytes(flipped))
    unknown = bytearray(frame)
    unknown[7:10] = (60000).to_bytes(3, "little")  # no such message id: cannot be CRC-checked
    codec.decode(bytes(unknown))
    assert codec.bad_frames >= 3 and codec.good_frames == 0
    assert len(codec.decode(frame)) == 1


# ------------------------------------------------------------------------------------------------ core
@functools.cache
def _core() -> tuple[Autopilot, FakeGcs, FakeLink]:
    core = make_core()
    core[0].warm_up()
    return core


def _assert_actuators_safe(sent: list[Message]) -> int:
    vehicle = load_vehicle(None)
    n = 0
    for m in sent:
        if mav.msg_type(m) == "REMUS_ACTUATOR":
            cmd = np.array([m.stern_rad, m.rudder_rad, m.thrust_n], dtype=float)
            assert np.all(np.isfinite(cmd)), cmd
            assert command_within_limits(vehicle, cmd), cmd
            n += 1
    return n


@settings(max_examples=40, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1))
def test_core_never_emits_an_unsafe_actuator_command(seed: int) -> None:
    app, gcs, link = _core()
    link.sent.clear()
    gcs.sent.clear()
    decoder = mav.Codec(1, 1)
    for m in decoder.decode(mav.Codec(255, 190).encode(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0))):
        app.on_gcs(m)
    gcs_fuzz, veh_fuzz = Fuzzer(seed, GCS_FOCUS, owner=(255, 190)), Fuzzer(seed + 1, VEHICLE_FOCUS)
    k0 = (app.core.t_vehicle_usec or 0) // 10_000 + 1
    if k0 > 2**40:  # a fuzzed HIL_SENSOR set the clock near 2**64: our steps go back in time (a restart)
        k0 = 1
    for k in range(k0, k0 + 20):
        for frame in (gcs_fuzz.frame(), gcs_fuzz.frame()):
            for m in decoder.decode(frame):
                app.on_gcs(m)
        for m in decoder.decode(veh_fuzz.frame()):
            app.on_vehicle(m)
        for m in sensor_step(k):
            app.on_vehicle(m)
        app.housekeeping(time.monotonic())
    assert _assert_actuators_safe(link.sent) > 0
    assert app.core.count.handler_errors == 0, list(app.core.count.status)[-5:]


def test_core_guards_a_non_finite_controller_output() -> None:
    app, _gcs, link = _core()
    before = app.core.count.actuator_guard
    safe = app.core.guard(np.array([math.nan, 5.0, -1e9]))
    lim = app.cfg.vehicle.limits
    assert safe[0] == 0.0 and safe[1] == lim.fin_max_rad and safe[2] == lim.thrust_min_n
    assert app.core.count.actuator_guard == before + 1
    assert _assert_actuators_safe(link.sent) >= 0


def test_core_rejects_bad_gcs_inputs_with_the_documented_answers() -> None:
    app, gcs, _link = _core()
    for m in mav.Codec(1, 1).decode(mav.Codec(255, 190).encode(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))):
        app.on_gcs(m)  # disarmed by whoever armed the shared core (the fuzz test does, as 255/190)
    assert not app.core.armed and app.core.owner is None
    app.on_gcs(command(mav.MAV_CMD_DO_SET_MODE, 1.0, 4.0))  # GUIDED (the fuzzer may have chosen another mode)
    gcs.sent.clear()
    app.status.allow_next()
    n0 = app.core.count.rejected_inputs
    app.on_gcs(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, math.nan, -1.0))  # NaN speed: "no change" (accepted)
    app.on_gcs(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, math.inf, -1.0))
    app.on_gcs(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 9.0, -1.0))  # out of the envelope
    sp = setpoint(0.0, 0.0)
    sp.body_pitch_rate = math.nan
    app.on_gcs(sp)
    ignored = setpoint(0.0, 0.0)
    ignored.thrust = math.nan  # type_mask 0xC1 ignores thrust: anything may be there
    app.on_gcs(ignored)
    app.on_gcs(setpoint(1.0, 0.0))  # outside the envelope
    n_before = app.core.params["MPC_N"]
    for value, ptype in ((math.nan, 9), (math.inf, 9), (500.0, 9), (mav.param_to_wire(500, 6), 6), (5.0, 4)):
        app.on_gcs(
            mav.message(
                "PARAM_SET", target_system=1, target_component=1, param_id="MPC_N", param_value=value, param_type=ptype
            )
        )
    app.on_gcs(
        mav.message("PARAM_SET", target_system=1, target_component=1, param_id="NO_SUCH", param_value=1.0, param_type=9)
    )
    acks = [m for m in gcs.sent if mav.msg_type(m) == "COMMAND_ACK"]
    values = [m for m in gcs.sent if mav.msg_type(m) == "PARAM_VALUE"]
    errors = [m for m in gcs.sent if mav.msg_type(m) == "PARAM_ERROR"]
    assert [a.result for a in acks] == [mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED, mav.MAV_RESULT_DENIED], [
        m.text for m in gcs.sent if mav.msg_type(m) == "STATUSTEXT"
    ]
    assert len(values) == 5
    assert all(v.param_type == mav.MAV_PARAM_TYPE_INT32 for v in values)  # an integer parameter, bytewise
    assert all(mav.param_from_wire(v.param_value, v.param_type) == n_before for v in values)
    assert [(e.param_id, e.error) for e in errors] == [("NO_SUCH", mav.MAV_PARAM_ERROR_DOES_NOT_EXIST)]
    assert app.core.params["MPC_N"] == n_before
    assert app.core.count.rejected_inputs - n0 == 10
    texts = [m.text for m in gcs.sent if mav.msg_type(m) == "STATUSTEXT"]
    assert texts  # each refusal says why (rate-limited per reason)


# ------------------------------------------------------------------------------------------------ processes
