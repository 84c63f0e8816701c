"""MAVLink 2 signing against a running autopilot: unsigned, wrongly signed and replayed frames rejected, commands
for other systems ignored, the GCS that armed owns the vehicle, and a signed lockstep vehicle link."""

from __future__ import annotations

import hashlib
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from messages import mav
from messages.mav import Message
from sitl.procrun import free_port, stop_process
from sitl.setpoints import command, setpoint
from tests.support.gcs import RawGcs
from tests.support.keys import PASSPHRASE, PASSPHRASE_KEY, key_file
from tests.support.messages import is_msg

FORCE = 21196.0  # COMMAND_LONG param2 that forces arming (no vehicle link in these tests)


@contextmanager
def autopilot(tmp_path: Path, *extra: str) -> Iterator[tuple[RawGcs, subprocess.Popen[bytes]]]:
    """An autopilot sending to a RawGcs on a free port; its vehicle link points at a port nobody serves (the
    tests arm with the force magic). Always stopped."""
    gcs_port, veh_port = free_port(), free_port()
    gcs = RawGcs(gcs_port)
    cmd = [sys.executable, "-m", "autopilot.cli", "--mavlink", f"udp:{gcs_port}"]
    cmd += ["--vehicle", f"udpout:127.0.0.1:{veh_port}", *extra]
    proc: subprocess.Popen[bytes] | None = None
    try:
        with (tmp_path / "autopilot.err").open("wb") as err:
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
            assert gcs.wait(is_msg("HEARTBEAT"), timeout_s=30.0) is not None
            yield gcs, proc
    finally:
        if proc is not None:
            stop_process(proc)
        gcs.close()


def _ack(gcs: RawGcs, cmd: int, timeout_s: float = 3.0) -> int | None:
    m = gcs.wait(is_msg("COMMAND_ACK", command=cmd), timeout_s)
    return None if m is None else int(m.result)


def _sys_status(gcs: RawGcs) -> Message:
    m = gcs.wait(is_msg("SYS_STATUS"), timeout_s=3.0)
    assert m is not None
    return m


def test_signed_link_rejects_unsigned_wrong_key_and_replayed_frames(tmp_path: Path) -> None:
    key_path = key_file(tmp_path, f"{PASSPHRASE}\n".encode())
    with autopilot(tmp_path, "--signing-key", str(key_path)) as (gcs, _proc):
        good = gcs.codec_for(255, 190, PASSPHRASE_KEY)
        wrong = gcs.codec_for(255, 190, hashlib.sha256(b"another passphrase").digest())
        speed = command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.5, -1.0)

        # Unsigned and wrongly signed: no answer, counted, announced (at most once a second).
        gcs.send(speed)
        gcs.send(speed, wrong)
        gcs.send(setpoint(0.01, 0.0), wrong)
        gcs.send(
            mav.message(
                "PARAM_SET", target_system=1, target_component=1, param_id="MPC_N", param_value=3.0, param_type=9
            )
        )
        assert _ack(gcs, mav.MAV_CMD_DO_CHANGE_SPEED, 1.5) is None
        assert gcs.wait_text("signing: ", timeout_s=3.0)
        assert _sys_status(gcs).errors_count1 >= 4

        # Signed with the key: accepted; the same frame replayed (old timestamp): rejected.
        frame = gcs.send(speed, good)
        assert _ack(gcs, mav.MAV_CMD_DO_CHANGE_SPEED) == mav.MAV_RESULT_ACCEPTED
        before = int(_sys_status(gcs).errors_count1)
        gcs.send_raw(frame)
        gcs.send_raw(frame)
        assert _ack(gcs, mav.MAV_CMD_DO_CHANGE_SPEED, 1.5) is None
        assert int(_sys_status(gcs).errors_count1) >= before + 2

        # Parameter write signed: applied.
        gcs.send(
            mav.message(
                "PARAM_SET", target_system=1, target_component=1, param_id="MPC_N", param_value=7.0, param_type=9
            ),
            good,
        )
        pv = gcs.wait(is_msg("PARAM_VALUE", param_id="MPC_N"))
        assert pv is not None and mav.param_from_wire(pv.param_value, pv.param_type) == 7.0  # MPC_N: INT32

        # What the autopilot sends is signed.
        hb = gcs.wait(is_msg("HEARTBEAT"))
        assert hb is not None and hb.get_msgbuf()[2] & 0x01  # MAVLINK_IFLAG_SIGNED


def test_commands_for_another_system_are_ignored(tmp_path: Path) -> None:
    with autopilot(tmp_path) as (gcs, _proc):
        other = command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE)
        other.target_system = 2
        gcs.send(other)
        assert _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.5) is None
        gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE))
        assert _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED


def test_only_the_gcs_that_armed_may_command_until_it_disarms(tmp_path: Path) -> None:
    with autopilot(tmp_path) as (gcs, _proc):
        intruder = gcs.codec_for(254, 190)
        gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE))
        assert _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED

        gcs.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 2.0, -1.0), intruder)
        assert _ack(gcs, mav.MAV_CMD_DO_CHANGE_SPEED) == mav.MAV_RESULT_DENIED
        assert gcs.wait_text("ignored GCS 254/190", timeout_s=3.0)
        gcs.send(setpoint(0.1, 0.1), intruder)
        gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0), intruder)
        assert _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_DENIED
        # Telemetry requests stay open to everyone.
        gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("SYS_STATUS"))), intruder)
        assert _ack(gcs, mav.MAV_CMD_REQUEST_MESSAGE) == mav.MAV_RESULT_ACCEPTED
        assert _sys_status(gcs).errors_count2 >= 3

        # The owner disarms; now the other GCS may arm (and owns the vehicle).
        gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))
        assert _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED
        gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE), intruder)
        assert _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED
        gcs.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 2.0, -1.0))
        assert _ack(gcs, mav.MAV_CMD_DO_CHANGE_SPEED) == mav.MAV_RESULT_DENIED


def test_signed_vehicle_link_runs_lockstep_and_refuses_an_unkeyed_sitl(tmp_path: Path) -> None:
    key_path = key_file(tmp_path, f"{PASSPHRASE}\n".encode())
    for keyed_sitl in (True, False):
        gcs_port, veh_port = free_port(), free_port()
        gcs = RawGcs(gcs_port)
        sitl = [sys.executable, "-m", "sitl.vehicle_sim", "--link", f"udpin:127.0.0.1:{veh_port}", "--wait-armed"]
        sitl += ["--duration", "1.0", "--log", str(tmp_path / f"truth-{keyed_sitl}.csv")]
        sitl += ["--signing-key", str(key_path)] if keyed_sitl else []
        ap = [sys.executable, "-m", "autopilot.cli", "--mavlink", f"udp:{gcs_port}", "--telemetry-clock", "vehicle"]
        ap += ["--vehicle", f"udpout:127.0.0.1:{veh_port}", "--vehicle-signing-key", str(key_path)]
        procs: list[subprocess.Popen[bytes]] = []
        try:
            for name, cmd in (("sitl", sitl), ("autopilot", ap)):
                with (tmp_path / f"{name}-{keyed_sitl}.err").open("wb") as err:
                    procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err))
            assert gcs.wait(is_msg("HEARTBEAT"), timeout_s=30.0) is not None
            result = None
            for _ in range(40 if keyed_sitl else 6):  # retried while the SITL comes up
                gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
                result = _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
                if result == mav.MAV_RESULT_ACCEPTED:
                    break
                time.sleep(0.5)
            if keyed_sitl:
                logs = [(tmp_path / f"{n}-True.err").read_text() for n in ("sitl", "autopilot")]
                assert result == mav.MAV_RESULT_ACCEPTED, (gcs.texts, logs)
                assert procs[0].wait(30.0) == 0  # the 100 lockstep steps ran over the signed link
                assert (tmp_path / f"truth-{keyed_sitl}.csv").read_text().count("\n") == 101
            else:
                assert result == mav.MAV_RESULT_TEMPORARILY_REJECTED  # unsigned vehicle frames dropped
                errors = 0
                for _ in range(20):  # the SITL answers HELLO once it is up; its unsigned frames are dropped
                    gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("SYS_STATUS"))))
                    errors = int(_sys_status(gcs).errors_comm)  # (vehicle-clock telemetry: ask for it)
                    if errors > 0:
                        break
                    time.sleep(0.5)
                assert errors > 0
        finally:
            for p in procs:
                stop_process(p)
            gcs.close()


def test_a_signed_arm_captured_on_the_wire_is_refused_after_the_autopilot_restarts(tmp_path: Path) -> None:
    kf = key_file(tmp_path, f"{PASSPHRASE}\n".encode())
    arm = command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, FORCE)
    with autopilot(tmp_path, "--signing-key", str(kf)) as (gcs, _proc):
        captured = gcs.send(arm, gcs.codec_for(255, 190, PASSPHRASE_KEY))
        assert _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED
    with autopilot(tmp_path, "--signing-key", str(kf)) as (gcs, _proc):
        gcs.send_raw(captured)
        assert _ack(gcs, mav.MAV_CMD_COMPONENT_ARM_DISARM, 2.0) is None
        hb = gcs.wait(is_msg("HEARTBEAT"))
        assert hb is not None and not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert gcs.wait_text("signing: ", timeout_s=3.0)
