"""Telemetry stream profiles: which messages the autopilot streams to a ground station, how often, per kind of link.

A profile is data: message name → default interval (s). It is what a stream starts at and what
MAV_CMD_SET_MESSAGE_INTERVAL with interval 0 ("default") returns it to; SET_MESSAGE_INTERVAL still sets any
stream of the table (including one the profile leaves off) for the session. GLOBAL_POSITION_INT and
HOME_POSITION are sent only when the autopilot has an origin (`--origin`). A network link (UDP, TCP) carries
every stream at 10 Hz; a serial radio gets the `radio` profile, sized for 57 600 baud with at least 30 % of the
line left for the parameter protocol, commands, status text and retries (`link_load`).

No I/O: the numbers are checked against the frame sizes of the dialect by tests/test_stream_profiles.py.
"""

from __future__ import annotations

import enum
import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from messages import mav

OFF = -1.0
"""Interval of a stream the profile does not send (SET_MESSAGE_INTERVAL can still turn it on)."""

BITS_PER_BYTE_8N1 = 10
"""A serial byte on the line: start bit, 8 data bits, stop bit."""


class LinkKind(enum.Enum):
    """What carries the ground-station link; it chooses the default stream profile."""

    NETWORK = "network"
    """UDP or TCP: bandwidth is not the limit."""
    RADIO = "radio"
    """A serial device (telemetry radio, modem, USB-serial cable): 57 600 baud is the common radio rate."""


@dataclass(frozen=True)
class StreamProfile:
    """Default intervals of the telemetry streams on one kind of link."""

    name: str
    intervals_s: Mapping[str, float]
    """Message name → default interval (s); OFF for a stream that is not sent unless asked for."""


_NETWORK = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "ATTITUDE": 0.1,
    "LOCAL_POSITION_NED": 0.1,
    "ODOMETRY": 0.1,
    "SERVO_OUTPUT_RAW": 0.1,
    "ACTUATOR_OUTPUT_STATUS": 0.1,
    "REMUS_MPC_STATUS": 0.1,
    "CURRENT_MODE": 2.0,
    "GLOBAL_POSITION_INT": 0.2,
    "HOME_POSITION": 5.0,
}

# A radio operator needs attitude for the horizon, position for the map and the controller's health; the EKF
# covariance (ODOMETRY, 245 B) and the duplicate actuator view (ACTUATOR_OUTPUT_STATUS, 152 B) stay off.
_RADIO = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "ATTITUDE": 0.2,
    "LOCAL_POSITION_NED": 0.5,
    "ODOMETRY": OFF,
    "SERVO_OUTPUT_RAW": 1.0,
    "ACTUATOR_OUTPUT_STATUS": OFF,
    "REMUS_MPC_STATUS": 1.0,
    "CURRENT_MODE": 2.0,
    "GLOBAL_POSITION_INT": 1.0,
    "HOME_POSITION": 10.0,
}

PROFILES: Mapping[LinkKind, StreamProfile] = MappingProxyType(
    {
        LinkKind.NETWORK: StreamProfile("network", MappingProxyType(_NETWORK)),
        LinkKind.RADIO: StreamProfile("radio", MappingProxyType(_RADIO)),
    }
)

_SERIAL = re.compile(r"^(/dev/|COM\d)|^[^:]+,\d+$")


def link_kind(conn_str: str) -> LinkKind:
    """The kind of a `--mavlink` connection string: a device path (`/dev/ttyUSB0`, `/dev/ttyUSB0,57600`, `COM3`)
    is a radio; `udp:`, `udpin:`, `udpout:`, `tcp:`, `tcpin:` are network links."""
    return LinkKind.RADIO if _SERIAL.search(conn_str) else LinkKind.NETWORK


@dataclass(frozen=True)
class LinkLoad:
    """What a profile's streams cost on a serial line, at their longest frames."""

    bytes_per_s: float
    """Stream bytes per second (every frame at its longest, MAVLink 2, signed if asked)."""
    line_bytes_per_s: float
    """What the line carries per second (baud / BITS_PER_BYTE_8N1)."""

    @property
    def fraction(self) -> float:
        """Share of the line the streams take (0..)."""
        return self.bytes_per_s / self.line_bytes_per_s

    @property
    def headroom(self) -> float:
        """Share of the line left for everything else (1 - fraction)."""
        return 1.0 - self.fraction


def link_load(intervals_s: Mapping[str, float], baud: int, *, signed: bool = False) -> LinkLoad:
    """The load of streams at `intervals_s` on a `baud` 8N1 line; a stream at OFF (or ≤ 0) costs nothing."""
    rate = sum(mav.frame_max_len(name, signed=signed) / dt for name, dt in intervals_s.items() if dt > 0)
    return LinkLoad(rate, baud / BITS_PER_BYTE_8N1)
