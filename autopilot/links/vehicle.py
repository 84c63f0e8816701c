"""The vehicle link: MAVLink 2 messages between the autopilot and the vehicle (or the SITL), over a pymavlink
connection string or Zenoh, behind one small protocol; and how connection strings are read."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from autopilot.links.signing import VEHICLE_LINK_ID
from autopilot.links.transport import Channel, Role, ZenohTransport
from messages import mav
from messages.mav import Message

_CHANNEL_OF: dict[str, Channel] = {
    "ATTITUDE": "sensor",
    "REMUS_DVL": "sensor",
    "HIL_SENSOR": "sensor",
    "HIL_STATE_QUATERNION": "truth",
    "REMUS_ACTUATOR": "actuator",
    "REMUS_SIM_CONTROL": "control",
}
"""The Zenoh channel (key) each vehicle-link message type travels on."""


class VehicleLink(Protocol):
    """Messages to and from the vehicle (or the autopilot, seen from the SITL)."""

    def send(self, msg: Message) -> None: ...
    def send_many(self, msgs: Sequence[Message]) -> None:
        """Send several messages as one datagram / one payload per channel, in order."""

    def poll(self, timeout_s: float, spin_s: float = 0.0) -> list[Message]:
        """Messages received; waits up to `timeout_s` for the first, busy-polling for up to `spin_s` of it."""

    def peer_alive(self) -> bool | None:
        """True/False where the transport knows (Zenoh liveliness), None where it cannot tell (UDP)."""

    def close(self) -> None: ...


class MavlinkVehicleLink:
    """The vehicle link over a pymavlink connection string."""

    def __init__(
        self, conn_str: str, source_system: int, source_component: int, signing_key: bytes | None = None
    ) -> None:
        self._conn = mav.Connection(conn_str, source_system, source_component)
        self.codec = self._conn.codec
        if signing_key is not None:
            self._conn.enable_signing(signing_key, VEHICLE_LINK_ID)

    def send(self, msg: Message) -> None:
        self._conn.send(msg)

    def send_many(self, msgs: Sequence[Message]) -> None:
        self._conn.send_many(msgs)

    def poll(self, timeout_s: float, spin_s: float = 0.0) -> list[Message]:
        return self._conn.poll(timeout_s, spin_s)

    def peer_alive(self) -> bool | None:
        return None

    def close(self) -> None:
        self._conn.close()


class ZenohVehicleLink:
    """The vehicle link over a Zenoh transport: MAVLink 2 frames per sample (one, or a batch), channel chosen by
    type; the transport (its session) is closed with the link."""

    def __init__(self, transport: ZenohTransport, source: tuple[int, int], signing_key: bytes | None = None) -> None:
        self.transport = transport
        self._codec = mav.Codec(*source)
        self.codec = self._codec
        if signing_key is not None:
            self._codec.enable_signing(signing_key, VEHICLE_LINK_ID)

    def send(self, msg: Message) -> None:
        self.transport.send(_CHANNEL_OF[mav.msg_type(msg)], self._codec.encode(msg))

    def send_many(self, msgs: Sequence[Message]) -> None:
        """Consecutive frames of one channel go out as one payload (the codec parses every frame in it)."""
        batch: list[bytes] = []
        channel: Channel | None = None
        for m in msgs:
            ch = _CHANNEL_OF[mav.msg_type(m)]
            if batch and ch != channel:
                self.transport.send(channel, b"".join(batch))  # type: ignore[arg-type]
                batch = []
            channel = ch
            batch.append(self._codec.encode(m))
        if batch:
            self.transport.send(channel, b"".join(batch))  # type: ignore[arg-type]

    def poll(self, timeout_s: float, spin_s: float = 0.0) -> list[Message]:
        out: list[Message] = []
        for _channel, frame in self.transport.recv(timeout_s, spin_s):
            out.extend(self._codec.decode(frame))
        return out

    def peer_alive(self) -> bool | None:
        return self.transport.peer_alive()

    def close(self) -> None:
        self.transport.close()


def open_vehicle_link(
    spec: str,
    role: Role,
    vehicle_id: str,
    source: tuple[int, int],
    signing_key: bytes | None = None,
    debug_listen: Sequence[str] = (),
    busy_poll: bool = False,
) -> VehicleLink:
    """`zenoh:ENDPOINT` (the autopilot connects to it, the SITL listens on it) or a pymavlink connection string.
    With `signing_key` every frame is signed and unsigned or wrongly signed frames are dropped (counted).
    `debug_listen`: extra Zenoh endpoints this end also listens on (debug: lets a test peer inject frames).
    `busy_poll` (lockstep --spin-us): a Zenoh link is polled from the calling thread over zenoh's low-latency
    transport (ZenohTransport polled, low_latency); a MAVLink link is the same either way."""
    if spec.startswith("zenoh:"):
        endpoint = spec.removeprefix("zenoh:")
        listen, connect = ([endpoint], []) if role == "sitl" else ([], [endpoint])
        listen = [*listen, *debug_listen]
        transport = ZenohTransport(vehicle_id, role, listen, connect, polled=busy_poll, low_latency=busy_poll)
        return ZenohVehicleLink(transport, source, signing_key)
    return MavlinkVehicleLink(spec, *source, signing_key=signing_key)


def gcs_connection_string(spec: str) -> str:
    """`udp:PORT` or `udp:HOST:PORT` -> `udpout:HOST:PORT` (HOST 127.0.0.1 by default): send to where ground
    stations listen, as ArduPilot SITL does. Anything else (udpin:, udpout:, tcp:, tcpin:, a serial path) as is."""
    if spec.startswith("udp:"):
        rest = spec.removeprefix("udp:")
        host, _, port = rest.rpartition(":")
        return f"udpout:{host or '127.0.0.1'}:{port}"
    return spec


def exposed_host(conn_str: str) -> str | None:
    """The non-loopback address a network connection string binds or talks to (None: loopback only, or serial).
    `udpin:0.0.0.0:14550` -> "0.0.0.0"; `udpout:127.0.0.1:14550` -> None."""
    for prefix in ("udpin:", "udpout:", "udpbcast:", "udp:", "tcpin:", "tcp:"):
        if conn_str.startswith(prefix):
            host = conn_str.removeprefix(prefix).rpartition(":")[0] or "0.0.0.0"
            return None if host == "localhost" or host.startswith("127.") else host
    return None
