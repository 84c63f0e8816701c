"""A serial radio link as the autopilot sees one: `--mavlink DEVICE,57600` on one end of a pty pair (pyserial opens
it as it opens /dev/ttyUSB0), a MAVLink client (pymavlink's parser, through messages.mav.Codec in stream mode) on
the other. The session must speak the same protocol as the UDP one."""

from __future__ import annotations

import os
import select
import time
import tty
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from autopilot.manager.params import SPECS
from messages import mav
from messages.mav import Message
from sitl.procrun import free_port
from sitl.setpoints import command
from tests.support.gcs import arm_retrying
from tests.support.messages import is_msg
from tests.support.procs import realtime_pair


class PtyGcs:
    """A ground station on the master side of a pty pair; the autopilot opens the slave by its path."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo or line editing before pyserial configures the port
        self.device = os.ttyname(self._slave)
        self.codec = mav.Codec(255, 190, stream=True)
        self.texts: list[str] = []
        self._pending: deque[Message] = deque()

    def send(self, m: Message) -> None:
        os.write(self.master, self.codec.encode(m))

    def wait(self, pred: Callable[[Message], bool], timeout_s: float = 10.0) -> Message:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self._pending:
                ready, _, _ = select.select([self.master], [], [], 0.05)
                if ready:
                    self._pending.extend(self.codec.decode(os.read(self.master, 4096)))
            while self._pending:
                m = self._pending.popleft()
                if mav.msg_type(m) == "STATUSTEXT":
                    self.texts.append(str(m.text))
                if mav.source(m) == (1, 1) and pred(m):
                    return m
        raise TimeoutError("no matching message")

    def close(self) -> None:
        os.close(self.master)
        os.close(self._slave)


@pytest.fixture
def pty_pair(tmp_path: Path) -> Iterator[PtyGcs]:
    gcs = PtyGcs()
    veh_port = free_port()
    try:
        with realtime_pair(tmp_path, 0, veh_port, veh_port, 60.0, mavlink=f"{gcs.device},57600"):
            yield gcs
    finally:
        gcs.close()


def test_serial_session_heartbeat_parameters_commands_and_arming(pty_pair: PtyGcs) -> None:
    gcs = pty_pair
    hb = gcs.wait(is_msg("HEARTBEAT"), timeout_s=60.0)
    assert hb.type == mav.MAV_TYPE_SUBMARINE

    gcs.send(mav.message("PARAM_REQUEST_LIST", target_system=1, target_component=1))
    seen: set[str] = set()
    while len(seen) < len(SPECS):
        seen.add(str(gcs.wait(is_msg("PARAM_VALUE")).param_id))
    assert seen == {s.name for s in SPECS}

    gcs.send(command(31000, 1.0))
    assert gcs.wait(is_msg("COMMAND_ACK", command=31000)).result == mav.MAV_RESULT_UNSUPPORTED

    arm_retrying(gcs, 80)  # retried until the vehicle link is up
    gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))
    assert gcs.wait(is_msg("COMMAND_ACK", command=mav.MAV_CMD_COMPONENT_ARM_DISARM)).result == mav.MAV_RESULT_ACCEPTED


def test_serial_link_streams_the_radio_profile_and_honours_set_message_interval(pty_pair: PtyGcs) -> None:
    gcs = pty_pair
    gcs.wait(is_msg("HEARTBEAT"), timeout_s=60.0)
    kinds: list[str] = []
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        try:
            kinds.append(mav.msg_type(gcs.wait(lambda m: True, timeout_s=deadline - time.monotonic())))
        except TimeoutError:
            break
    # The radio profile (autopilot/gcs/profiles.py): ATTITUDE at 5 Hz, no EKF covariance (ODOMETRY).
    assert "ODOMETRY" not in kinds and "ACTUATOR_OUTPUT_STATUS" not in kinds
    assert 8 <= kinds.count("ATTITUDE") <= 20, kinds.count("ATTITUDE")
    gcs.send(command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, float(mav.msg_id("ODOMETRY")), 200_000.0))
    ack = gcs.wait(is_msg("COMMAND_ACK", command=mav.MAV_CMD_SET_MESSAGE_INTERVAL))
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    gcs.wait(is_msg("ODOMETRY"), timeout_s=5.0)
