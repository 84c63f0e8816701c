"""A running autopilot survives thousands of fuzzed frames on its GCS port and on its vehicle link (MAVLink UDP
and Zenoh) while the SITL runs in real time."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest
import zenoh

from messages import mav
from sitl.procrun import free_port, stop_process
from sitl.setpoints import command, setpoint
from tests.support.fuzz import GCS_FOCUS, VEHICLE_FOCUS, Fuzzer
from tests.support.gcs import RawGcs, arm
from tests.support.procs import realtime_pair as start_realtime_pair
from tests.support.relay import UdpRelay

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


CI_GCS_FRAMES = 3000


CI_VEHICLE_FRAMES = 1500


CI_ZENOH_FRAMES = 1200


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
    """A bare zenoh session configured like autopilot.links.transport.zenoh_config (peer, no scouting) but with no
    liveliness token, so the autopilot does not mistake it for a second SITL."""
    cfg = {
        "mode": "peer",
        "listen": {"endpoints": []},
        "connect": {"endpoints": [connect]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
