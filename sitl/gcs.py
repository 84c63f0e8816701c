"""A scriptable ground station (`sitl gcs ...`): heartbeat wait, parameters, arming, setpoints, telemetry lines.

It speaks to the autopilot like QGC or MAVProxy would (system 255, component 190) through messages.mav.
Setpoints go out at 10 Hz: in wall time, or with --lockstep-time in vehicle time read from ATTITUDE.time_boot_ms
(run the autopilot with --telemetry-clock vehicle so ATTITUDE comes every 0.1 s of vehicle time).
"""

from __future__ import annotations

import argparse
import math
import random
import select
import signal
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any

import numpy as np

from autopilot import cliargs
from autopilot.gcs.protocol import ACCEPTED_MASKS
from autopilot.links.signing import GCS_LINK_ID, SIGNING_ALLOW_UNSIGNED, SigningKeyError, load_signing_key
from autopilot.manager.params import SPECS
from autopilot.shutdown import exit_code
from messages import mav
from messages.mav import Message
from sitl.procrun import GCS_COMPID, GCS_SYSID, SETPOINT_PERIOD_S, TIMED_AHEAD_S, command, setpoint, timed_profile
from sitl.scenario import Scenario, ScenarioError, load_scenario

TELEMETRY_PERIOD_S = 1.0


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


class UdpRelay:
    """A UDP relay thread between the autopilot (udpout to `port`) and the SITL (udpin at `sitl_port`) that can
    inject frames toward the autopilot as if the vehicle sent them."""

    def __init__(self, sitl_port: int) -> None:
        self.ap_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ap_side.bind(("127.0.0.1", 0))
        self.port = int(self.ap_side.getsockname()[1])
        self.sitl_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sitl_side.bind(("127.0.0.1", 0))
        self.sitl_addr = ("127.0.0.1", sitl_port)
        self.ap_addr: tuple[str, int] | None = None
        self.forwarded = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.ap_side, self.sitl_side], [], [], 0.05)
            for s in ready:
                data, addr = s.recvfrom(65535)
                self.forwarded += 1
                if s is self.ap_side:
                    self.ap_addr = addr
                    self.sitl_side.sendto(data, self.sitl_addr)
                elif self.ap_addr is not None:
                    self.ap_side.sendto(data, self.ap_addr)

    def inject(self, frame: bytes) -> None:
        if self.ap_addr is not None:
            self.ap_side.sendto(frame, self.ap_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.ap_side.close()
        self.sitl_side.close()


def build_parser() -> argparse.ArgumentParser:
    p = cliargs.OneLineParser(prog="sitl gcs", description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument(
        "--connect", default="udpin:127.0.0.1:14550", type=cliargs.mavlink_spec, help="pymavlink connection string"
    )
    p.add_argument("--arm", action="store_true", help="arm once the vehicle link is up (retried)")
    p.add_argument(
        "--speed", type=cliargs.number_type(-3.0, 3.0), default=None, metavar="M_S", help="DO_CHANGE_SPEED (m/s)"
    )
    p.add_argument(
        "--rates", type=cliargs.number_type(-60.0, 60.0), nargs=2, default=None, metavar=("Q_DEG_S", "R_DEG_S")
    )
    p.add_argument("--scenario", default=None, help="play this scenario's references")
    p.add_argument("--lockstep-time", action="store_true", help="scenario/setpoints in vehicle time")
    p.add_argument(
        "--timed",
        action="store_true",
        help="with --scenario: send the references as REMUS_TIMED_SETPOINTs on the vehicle clock, 2 s ahead of it "
        "(vehicle time; a lockstep run is then repeatable whatever the speed-up)",
    )
    p.add_argument("--param-list", action="store_true")
    p.add_argument("--param-set", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))  # checked in main
    p.add_argument(
        "--duration",
        type=cliargs.number_type(0.0, 1e7),
        default=10.0,
        help="seconds to run (wall, or vehicle with --lockstep-time)",
    )
    p.add_argument("--tlog", default=None, type=cliargs.output_file, help="telemetry log (tlog) file")
    p.add_argument(
        "--timeout",
        type=cliargs.number_type(0.0, 1e6, lo_open=True),
        default=30.0,
        help="seconds to wait for the vehicle heartbeat",
    )
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        default=None,
        help="MAVLink 2 signing key (mode 600; 32 raw bytes or a passphrase line, key = sha256 as MAVProxy)",
    )
    return p


class Station:
    def __init__(self, conn: mav.Connection, args: argparse.Namespace) -> None:
        self.conn, self.args = conn, args
        self.scenario: Scenario | None = load_scenario(args.scenario) if args.scenario else None
        self.armed = False
        self.params: dict[str, float] = {}
        self.param_count = -1
        self.vehicle_t_s = 0.0
        self._speed_sent = math.nan
        self._next_sp = 0.0
        self._next_timed = 0  # next REMUS_TIMED_SETPOINT on the SETPOINT_PERIOD_S grid (--timed)
        self._next_line = 0.0
        self._attitude: Message | None = None

    def handle(self, m: Message) -> None:
        kind = mav.msg_type(m)
        if kind == "HEARTBEAT" and m.type != mav.MAV_TYPE_GCS:
            armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed != self.armed:
                print("ARMED" if armed else "DISARMED", flush=True)
            self.armed = armed
        elif kind == "STATUSTEXT":
            print(f"STATUSTEXT {m.text}", flush=True)
        elif kind == "PARAM_VALUE":
            self.params[str(m.param_id)] = float(m.param_value)
            self.param_count = int(m.param_count)
            print(f"PARAM {m.param_id} = {m.param_value:g}", flush=True)
        elif kind == "COMMAND_ACK":
            print(f"ACK command {m.command} result {m.result}", flush=True)
        elif kind == "ATTITUDE":
            self._attitude = m
            self.vehicle_t_s = int(m.time_boot_ms) / 1000.0

    def references(self, t_s: float) -> tuple[float | None, float, float] | None:
        if self.scenario is not None:
            r = self.scenario.references(np.array([t_s]))[0]
            return float(r[0]), float(r[1]), float(r[2])
        if self.args.rates is not None:
            return self.args.speed, math.radians(self.args.rates[0]), math.radians(self.args.rates[1])
        return None

    def tick(self, now_s: float) -> None:
        """Setpoints and telemetry lines due at `now_s` (wall or vehicle time)."""
        if self.args.timed and self.scenario is not None:
            msgs, self._next_timed = timed_profile(self.scenario, self._next_timed, self.vehicle_t_s + TIMED_AHEAD_S)
            for m in msgs:
                self.conn.send(m)
        elif now_s >= self._next_sp:
            self._next_sp = now_s + SETPOINT_PERIOD_S
            refs = self.references(now_s)
            if refs is not None:
                u, q, r = refs
                if u is not None and (math.isnan(self._speed_sent) or abs(u - self._speed_sent) > 1e-4):
                    self.conn.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, u, -1.0))
                    self._speed_sent = u
                self.conn.send(setpoint(q, r))
        a = self._attitude
        if now_s >= self._next_line and a is not None:
            self._next_line = now_s + TELEMETRY_PERIOD_S
            print(
                f"t={self.vehicle_t_s:7.2f}s roll={math.degrees(a.roll):6.2f} pitch={math.degrees(a.pitch):6.2f} "
                f"yaw={math.degrees(a.yaw):7.2f} deg q={math.degrees(a.pitchspeed):6.2f} "
                f"r={math.degrees(a.yawspeed):6.2f} deg/s",
                flush=True,
            )


def main_gcs(argv: Sequence[str] | None = None) -> int:
    try:
        return _main_gcs(argv)
    except (cliargs.InputError, ScenarioError, SigningKeyError) as exc:
        print(f"sitl gcs: error: {cliargs.one_line(exc)}", file=sys.stderr)
        return 2


def _main_gcs(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.timed and not args.scenario:
        parser.error("--timed needs --scenario (the profile to schedule)")
    for name, value in args.param_set:
        try:
            cliargs.finite_float(value)
        except argparse.ArgumentTypeError as exc:
            parser.error(f"argument --param-set {name}: {exc}")
    if args.scenario:
        load_scenario(args.scenario)  # a bad scenario is refused before the link opens
    args.lockstep_time = args.lockstep_time or args.timed
    stopping = False

    def on_signal(_sig: int, _frame: FrameType | None) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    key = load_signing_key(args.signing_key) if args.signing_key else None
    try:
        connection = mav.Connection(args.connect, GCS_SYSID, GCS_COMPID, tlog_path=args.tlog)
    except cliargs.LINK_OPEN_ERRORS as exc:
        raise cliargs.open_error("--connect", args.connect, exc) from exc
    with connection as conn:
        if key is not None:
            conn.enable_signing(key, GCS_LINK_ID, lambda msg_id: msg_id in SIGNING_ALLOW_UNSIGNED)
        st = Station(conn, args)
        deadline = time.monotonic() + args.timeout
        heard = False
        while not heard and not stopping:
            if time.monotonic() > deadline:
                print("no vehicle heartbeat", file=sys.stderr)
                return 1
            for m in conn.poll(0.1):
                st.handle(m)
                heard = heard or (mav.msg_type(m) == "HEARTBEAT" and m.type == mav.MAV_TYPE_SUBMARINE)
        if args.param_list:
            conn.send(mav.message("PARAM_REQUEST_LIST", target_system=1, target_component=1))
        for name, value in args.param_set:
            conn.send(
                mav.message(
                    "PARAM_SET",
                    target_system=1,
                    target_component=1,
                    param_id=name,
                    param_value=float(value),
                    param_type=9,
                )
            )
        if args.speed is not None and args.scenario is None and args.rates is None:
            conn.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, args.speed, -1.0))
        start = time.monotonic()
        last_arm = -math.inf
        while not stopping:
            wall = time.monotonic()
            now = st.vehicle_t_s if args.lockstep_time else wall - start
            if now >= args.duration:
                break
            if args.arm and not st.armed and wall - last_arm >= 1.0:
                last_arm = wall
                conn.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
            for m in conn.poll(0.01):
                st.handle(m)
            st.tick(st.vehicle_t_s if args.lockstep_time else time.monotonic() - start)
        c = conn.codec
        if c.signing:
            print(
                f"signing: {c.good_signatures} good, {c.bad_signatures} bad, {c.unsigned_rejected} unsigned rejected",
                file=sys.stderr,
            )
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main_gcs()))
