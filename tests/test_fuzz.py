"""Hostile input at every boundary: the codec never raises, the autopilot core never emits a non-finite or
out-of-limit actuator command whatever arrives, and a running autopilot survives thousands of fuzzed frames on
its GCS port and on its vehicle link (MAVLink UDP and Zenoh) while the SITL runs in real time."""

from __future__ import annotations

import functools
import json
import math
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from proc_pair import realtime_pair as start_realtime_pair

from autopilot.app import AppConfig, Autopilot
from autopilot.control.factory import Kind
from autopilot.manager.params import ParamTable
from autopilot.model.vehicle import load_vehicle
from messages import mav
from messages.mav import Message
from sitl.gcs import GCS_FOCUS, VEHICLE_FOCUS, Fuzzer, RawGcs, UdpRelay
from sitl.procrun import command, free_port, setpoint, stop_process
from sitl.vehicle_sim import command_within_limits

CI_GCS_FRAMES = 3000
CI_VEHICLE_FRAMES = 1500
CI_ZENOH_FRAMES = 1200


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
class _FakeGcs:
    """Stands in for mav.Connection: encodes what the autopilot sends (so unencodable output would fail)."""

    def __init__(self) -> None:
        self.codec = mav.Codec(1, 1)
        self.sent: list[Message] = []

    def send(self, m: Message) -> None:
        self.codec.encode(m)
        self.sent.append(m)

    def send_many(self, msgs: list[Message]) -> None:
        for m in msgs:
            self.send(m)

    def poll(self, _timeout_s: float = 0.0) -> list[Message]:
        return []


class _FakeLink:
    def __init__(self) -> None:
        self.codec = mav.Codec(1, 1)
        self.sent: list[Message] = []

    def send(self, m: Message) -> None:
        self.codec.encode(m)
        self.sent.append(m)

    def poll(self, _timeout_s: float) -> list[Message]:
        return []

    def peer_alive(self) -> bool | None:
        return None

    def close(self) -> None:
        pass


@functools.cache
def _core() -> tuple[Autopilot, _FakeGcs, _FakeLink]:
    vehicle = load_vehicle(None)
    gcs, link = _FakeGcs(), _FakeLink()
    app = Autopilot(AppConfig(vehicle=vehicle, params=ParamTable(vehicle, Kind.LPV_MPC)), gcs, link)  # type: ignore[arg-type]
    app.warm_up()
    return app, gcs, link


def _sensor_step(k: int, u_m_s: float = 1.2) -> list[Message]:
    t = k * 10_000
    att = mav.message(
        "ATTITUDE", time_boot_ms=t // 1000, roll=0.0, pitch=0.0, yaw=0.1, rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0
    )
    dvl = mav.message("REMUS_DVL", time_usec=t, vx=u_m_s, vy=0.0, vz=0.0, fom=0.01, valid=1)
    hil = mav.message(
        "HIL_SENSOR",
        time_usec=t,
        xacc=0.0, yacc=0.0, zacc=0.0, xgyro=0.0, ygyro=0.0, zgyro=0.0, xmag=0.0, ymag=0.0, zmag=0.0,
        abs_pressure=1013.25 + 5.0, diff_pressure=0.0, pressure_alt=0.0, temperature=0.0, fields_updated=0x238, id=0,
    )  # fmt: skip
    return [att, dvl, hil]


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
        for m in _sensor_step(k):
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
    app.on_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))
    gcs.sent.clear()
    app.status.allow_next()
    n0 = app.core.count.rejected_inputs
    app.on_gcs(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, math.nan, -1.0))
    app.on_gcs(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.0, math.inf))
    sp = setpoint(0.0, 0.0)
    sp.thrust = math.nan
    app.on_gcs(sp)
    app.on_gcs(setpoint(1.0, 0.0))  # outside the envelope
    n_before = app.core.params["MPC_N"]
    for value, ptype in ((math.nan, 9), (math.inf, 9), (500.0, 9), (5.0, 6)):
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
    assert [a.result for a in acks] == [mav.MAV_RESULT_DENIED] * 2
    assert len(values) == 4 and all(v.param_value == n_before for v in values)
    assert app.core.params["MPC_N"] == n_before
    assert app.core.count.rejected_inputs - n0 == 9
    texts = [m.text for m in gcs.sent if mav.msg_type(m) == "STATUSTEXT"]
    assert len(texts) == 1  # rate limited: one per second, the rest summed later


# ------------------------------------------------------------------------------------------------ processes
SITL_COUNTS = re.compile(r"(\d+) steps.* (\d+) non-finite commands, (\d+) out-of-limit commands")


@pytest.fixture
def fuzz_rig(tmp_path: Path) -> Iterator[tuple[RawGcs, UdpRelay, dict[str, subprocess.Popen[bytes]]]]:
    gcs_port, sitl_port = free_port(), free_port()
    gcs = RawGcs(gcs_port)
    relay = UdpRelay(sitl_port)
    try:
        with start_realtime_pair(tmp_path, gcs_port, sitl_port, relay.port, 120.0) as procs:
            yield gcs, relay, procs
    finally:
        relay.close()
        gcs.close()


def arm(gcs: RawGcs, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        ack = gcs.wait(lambda m: mav.msg_type(m) == "COMMAND_ACK" and m.command == 400, 1.0)
        if ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED:
            return
        time.sleep(0.2)
    raise TimeoutError("could not arm")


@pytest.mark.processes
def test_running_autopilot_survives_fuzz_on_both_links(
    fuzz_rig: tuple[RawGcs, UdpRelay, dict[str, subprocess.Popen[bytes]]], tmp_path: Path
) -> None:
    gcs, relay, procs = fuzz_rig
    assert gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 30.0) is not None
    arm(gcs)
    gcs_fuzz, veh_fuzz = Fuzzer(1234, GCS_FOCUS), Fuzzer(4321, VEHICLE_FOCUS)
    sent_gcs = sent_veh = 0
    next_sp = 0.0
    while sent_gcs < CI_GCS_FRAMES:
        for _ in range(10):
            gcs.send_raw(gcs_fuzz.frame())
        sent_gcs += 10
        if sent_gcs % 20 == 0 and sent_veh < CI_VEHICLE_FRAMES:
            for _ in range(10):
                relay.inject(veh_fuzz.frame())
            sent_veh += 10
        if time.monotonic() >= next_sp:
            next_sp = time.monotonic() + 0.1
            gcs.send(setpoint(0.02, -0.03))
        gcs.poll(0.0)
        time.sleep(0.015)  # ~650 frames/s: the fuzz spans several seconds of real-time control
        assert procs["autopilot"].poll() is None, "the autopilot died under fuzz"
    # Still alive and answering: a heartbeat on request, and SYS_STATUS with the error counters.
    gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, 0.0))
    assert gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 5.0) is not None
    gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("SYS_STATUS"))))
    status = gcs.wait(lambda m: mav.msg_type(m) == "SYS_STATUS", 5.0)
    assert status is not None and status.errors_comm > 0 and status.errors_count2 > 0
    assert procs["autopilot"].poll() is None
    for p in procs.values():
        assert stop_process(p) == 0
    steps = _sitl_steps_all_commands_valid(tmp_path)
    print(f"fuzzed {sent_gcs} GCS + {sent_veh} vehicle frames; SYS_STATUS errors_comm={status.errors_comm} "
          f"rejected={status.errors_count2} sensors={status.errors_count3}; sitl {steps} steps")  # fmt: skip


def _sitl_steps_all_commands_valid(tmp_path: Path) -> int:
    """The SITL's step count, after checking that the autopilot never crashed and that the SITL received no
    non-finite or out-of-limit actuator command (its exit summary), over more than 200 steps."""
    assert "Traceback" not in (tmp_path / "autopilot.err").read_text()
    sitl_err = (tmp_path / "sitl.err").read_text()
    found = SITL_COUNTS.search(sitl_err)
    assert found is not None, sitl_err
    steps, nonfinite, out_of_limit = (int(g) for g in found.groups())
    assert steps > 200 and nonfinite == 0 and out_of_limit == 0
    return steps


def _raw_zenoh_peer(connect: str) -> zenoh.Session:
    """A bare zenoh session configured like autopilot.transport.zenoh_config (peer, no scouting) but with no
    liveliness token, so the autopilot does not mistake it for a second SITL."""
    cfg = {
        "mode": "peer",
        "listen": {"endpoints": []},
        "connect": {"endpoints": [connect]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))


@pytest.mark.processes
def test_running_autopilot_survives_fuzz_on_the_zenoh_vehicle_link(tmp_path: Path) -> None:
    gcs_port = free_port()
    sitl_ep, debug_ep = (f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}" for _ in range(2))
    cmds = {
        "sitl": [sys.executable, "-m", "sitl.vehicle_sim", "--link", f"zenoh:{sitl_ep}", "--realtime"],
        "autopilot": [sys.executable, "-m", "autopilot.cli", "--mavlink", f"udp:{gcs_port}", "--realtime"],
    }
    cmds["sitl"] += ["--scenario", "paper", "--duration", "120"]
    # The peers run zenoh's default peer_to_peer routing with gossip off: a third peer connected to the SITL is
    # not routed to the autopilot, so the fuzzer connects to an extra (debug) endpoint of the autopilot's session.
    cmds["autopilot"] += ["--vehicle", f"zenoh:{sitl_ep}", "--debug-vehicle-listen", debug_ep, "--ballast-n", "0"]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    gcs = RawGcs(gcs_port)
    session: zenoh.Session | None = None
    with ExitStack() as files:
        try:
            for name, cmd in cmds.items():
                err = files.enter_context((tmp_path / f"{name}.err").open("wb"))
                procs[name] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
            assert gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 30.0) is not None
            arm(gcs)
            session = _raw_zenoh_peer(debug_ep)
            fuzz = Fuzzer(2468, VEHICLE_FOCUS)
            keys = ("sensor", "sensor", "sensor", "control", "truth")
            sent, next_sp = 0, 0.0
            while sent < CI_ZENOH_FRAMES:
                for _ in range(10):
                    session.put(f"remus/1/{keys[sent % len(keys)]}", fuzz.frame())
                    sent += 1
                if time.monotonic() >= next_sp:
                    next_sp = time.monotonic() + 0.1
                    gcs.send(setpoint(0.02, -0.03))
                gcs.poll(0.0)
                time.sleep(0.02)  # ~400 frames/s: the fuzz spans seconds of real-time control
                assert procs["autopilot"].poll() is None, "the autopilot died under fuzz"
            gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, 0.0))
            assert gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 5.0) is not None
            gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("SYS_STATUS"))))
            status = gcs.wait(lambda m: mav.msg_type(m) == "SYS_STATUS", 5.0)
            assert status is not None and status.errors_comm > 0  # the fuzz arrived and was counted
            assert procs["autopilot"].poll() is None
            for p in procs.values():
                assert stop_process(p) == 0
        finally:
            if session is not None:
                session.close()  # type: ignore[no-untyped-call]
            for p in procs.values():
                stop_process(p)
            gcs.close()
    steps = _sitl_steps_all_commands_valid(tmp_path)
    print(f"zenoh fuzz: {sent} payloads {dict(fuzz.counts)}; SYS_STATUS errors_comm={status.errors_comm} "
          f"sensors={status.errors_count3}; sitl {steps} steps, 0 non-finite, 0 out-of-limit")  # fmt: skip
