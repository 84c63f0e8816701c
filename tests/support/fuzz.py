"""`Fuzzer`: seeded hostile MAVLink traffic for the fuzz tests and scripts/fuzz_soak.py, scripts/soak.py."""

from __future__ import annotations

import math
import random
from collections import Counter
from collections.abc import Sequence
from typing import Any

from autopilot.gcs.protocol import ACCEPTED_MASKS
from autopilot.manager.params import SPECS
from messages import mav
from messages.mav import Message
from sitl.setpoints import GCS_COMPID, GCS_SYSID

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 3.4e38, -3.4e38, 1e-45, 1.0, -1.0, 0.3, 21196.0)
GCS_FOCUS = ("COMMAND_LONG", "SET_ATTITUDE_TARGET", "PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST")
VEHICLE_FOCUS = ("HIL_SENSOR", "ATTITUDE", "REMUS_DVL", "REMUS_SIM_CONTROL")
_COMMANDS = (
    mav.MAV_CMD_COMPONENT_ARM_DISARM,
    mav.MAV_CMD_DO_SET_MODE,
    mav.MAV_CMD_DO_CHANGE_SPEED,
    mav.MAV_CMD_SET_MESSAGE_INTERVAL,
    mav.MAV_CMD_REQUEST_MESSAGE,
    31000,
)
_PARAM_NAMES = tuple(s.name for s in SPECS)
FRAME_KINDS = ("valid", "bitflip", "truncated", "random", "concatenated")


class Fuzzer:
    """Seeded hostile MAVLink traffic: valid frames of every message of the dialect with random field values
    (NaN, inf, extremes; biased toward `focus` messages and toward fields the autopilot acts on), bit-flipped,
    truncated and concatenated frames, and random bytes. `counts` tallies the frames made by kind."""

    def __init__(self, seed: int, focus: Sequence[str] = GCS_FOCUS, owner: tuple[int, int] = (GCS_SYSID, GCS_COMPID)):
        self.rng = random.Random(seed)
        self.focus = tuple(focus)
        self.names = mav.message_names()
        self.owner = owner
        self.counts: Counter[str] = Counter()
        self._codecs: dict[tuple[int, int], mav.Codec] = {}

    def _float(self) -> float:
        r = self.rng
        return r.choice(_SPECIAL_FLOATS) if r.random() < 0.3 else r.gauss(0.0, 1.0) * 10 ** r.randint(-3, 3)

    def _scalar(self, ctype: str) -> Any:
        if ctype in ("float", "double"):
            return self._float()
        lo, hi = _INT_RANGES[ctype]
        r = self.rng
        return r.choice((lo, hi, 0, 1)) if r.random() < 0.3 else r.randint(lo, hi)

    def _field(self, name: str, field: str, ctype: str, n: int) -> Any:
        r = self.rng
        if ctype == "char":
            if field == "param_id" and r.random() < 0.7:
                return r.choice(_PARAM_NAMES)
            return bytes(r.randrange(256) for _ in range(r.randint(0, n)))
        if n:
            return [self._scalar(ctype) for _ in range(n)]
        if field == "target_system" and r.random() < 0.8:
            return r.choice((0, 1, 1, 1, 2))
        if field == "target_component" and r.random() < 0.8:
            return r.choice((0, 1, 1, 7))
        if name == "COMMAND_LONG" and field == "command" and r.random() < 0.8:
            return r.choice(_COMMANDS)
        if name == "PARAM_SET" and field == "param_type" and r.random() < 0.7:
            return mav.MAV_PARAM_TYPE_REAL32
        if name == "SET_ATTITUDE_TARGET" and field == "type_mask" and r.random() < 0.7:
            return r.choice(ACCEPTED_MASKS)
        return self._scalar(ctype)

    def message(self) -> Message:
        """One valid message with random contents."""
        r = self.rng
        name = r.choice(self.focus) if self.focus and r.random() < 0.6 else r.choice(self.names)
        fields = {f: self._field(name, f, t, n) for f, t, n in mav.message_fields(name)}
        return mav.message(name, **fields)

    def _encode(self, m: Message) -> bytes:
        r = self.rng
        src = self.owner if r.random() < 0.5 else (r.randint(0, 255), r.randint(0, 255))
        codec = self._codecs.setdefault(src, mav.Codec(*src))
        return codec.encode(m)

    def frame(self) -> bytes:
        """One datagram of hostile traffic."""
        r = self.rng
        kind = r.choices(FRAME_KINDS, weights=(50, 20, 15, 10, 5))[0]
        self.counts[kind] += 1
        if kind == "random":
            return bytes(r.randrange(256) for _ in range(r.randint(1, 300)))
        if kind == "concatenated":
            return b"".join(self._encode(self.message()) for _ in range(r.randint(2, 5)))
        frame = bytearray(self._encode(self.message()))
        if kind == "bitflip":
            for _ in range(r.randint(1, 3)):
                frame[r.randrange(len(frame))] ^= 1 << r.randrange(8)
        elif kind == "truncated":
            frame = frame[: r.randrange(len(frame))]
        return bytes(frame)
