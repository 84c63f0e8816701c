"""`RawGcs`: a ground station on a plain UDP socket that can send anything, and `arm`, which arms through it."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Protocol

from autopilot.links.signing import SIGNING_ALLOW_UNSIGNED
from messages import mav
from messages.mav import Message
from sitl.setpoints import GCS_COMPID, GCS_SYSID, command
from tests.support.messages import is_msg


class RawGcs:
    """A ground station on a plain UDP socket bound to 127.0.0.1:`port` (where an autopilot with `--mavlink
    udp:PORT` sends), for tests and fuzzing: it can send any bytes (garbage, replays, other senders' frames) to
    the autopilot's address, learnt from the first datagram received. Decoding uses a messages.mav.Codec."""

    def __init__(self, port: int, sysid: int = GCS_SYSID, compid: int = GCS_COMPID) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.codec = mav.Codec(sysid, compid)
        self.peer: tuple[str, int] | None = None
        self.texts: list[str] = []

    def codec_for(self, sysid: int, compid: int, key: bytes | None = None) -> mav.Codec:
        """An encoder for another sender (another GCS, or the same one with another key)."""
        c = mav.Codec(sysid, compid)
        if key is not None:
            c.enable_signing(key, 0, lambda msg_id: msg_id in SIGNING_ALLOW_UNSIGNED)
        return c

    def send_raw(self, data: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(data, self.peer)

    def send(self, m: Message, codec: mav.Codec | None = None) -> bytes:
        """Encode with `codec` (default this GCS's) and send; returns the frame (to replay it)."""
        frame = (codec or self.codec).encode(m)
        self.send_raw(frame)
        return frame

    def poll(self, timeout_s: float = 0.0) -> list[Message]:
        """Every message received so far; waits up to `timeout_s` for the first datagram."""
        out: list[Message] = []
        wait = timeout_s
        while True:
            if wait > 0:
                self.sock.settimeout(wait)
            else:
                self.sock.setblocking(False)
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, TimeoutError):
                break
            wait = 0.0
            self.peer = addr
            for m in self.codec.decode(data):
                if mav.msg_type(m) == "STATUSTEXT":
                    self.texts.append(str(m.text))
                out.append(m)
        return out

    def wait(self, pred: Callable[[Message], bool], timeout_s: float = 10.0) -> Message | None:
        """The first message from the autopilot (1, 1) matching `pred` within `timeout_s`, else None."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            for m in self.poll(min(left, 0.05)):
                if mav.source(m) == (1, 1) and pred(m):
                    return m
        return None

    def wait_text(self, part: str, timeout_s: float = 10.0) -> bool:
        """True once a STATUSTEXT containing `part` was seen (also before this call); the texts are then cleared."""
        found = any(part in t for t in self.texts) or (
            self.wait(lambda m: mav.msg_type(m) == "STATUSTEXT" and part in str(m.text), timeout_s) is not None
        )
        self.texts.clear()
        return found

    def close(self) -> None:
        self.sock.close()


def try_arm(gcs: RawGcs, timeout_s: float = 30.0) -> bool:
    """Send arm commands through `gcs` until the autopilot ACCEPTs one (True) or `timeout_s` passed (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
        ack = gcs.wait(lambda m: mav.msg_type(m) == "COMMAND_ACK" and m.command == 400, 1.0)
        if ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED:
            return True
        time.sleep(0.2)
    return False


def arm(gcs: RawGcs, timeout_s: float = 30.0) -> None:
    """As `try_arm`, but a TimeoutError when the vehicle could not be armed."""
    if not try_arm(gcs, timeout_s):
        raise TimeoutError("could not arm")


class Station(Protocol):
    """What arm_retrying needs of a test ground station (on UDP, a pty, a mav.Connection)."""

    def send(self, m: Message) -> object: ...

    def wait(self, pred: Callable[[Message], bool], timeout_s: float = ...) -> Message | None: ...


def arm_retrying(gcs: Station, attempts: int, pause_s: float = 0.25) -> None:
    """Arm, retried while the vehicle link comes up, until ACCEPTED (asserted), then wait for the armed HEARTBEAT."""
    arm_cmd = mav.MAV_CMD_COMPONENT_ARM_DISARM
    ack = None
    for _ in range(attempts):
        gcs.send(command(arm_cmd, 1.0))
        ack = gcs.wait(is_msg("COMMAND_ACK", command=arm_cmd))
        if ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED:
            break
        time.sleep(pause_s)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT" and bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED))
