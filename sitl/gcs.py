"""A scriptable ground station (`sitl gcs ...`): heartbeat wait, parameters, arming, setpoints, telemetry lines.

It speaks to the autopilot like QGC or MAVProxy would (system 255, component 190) through messages.mav.
Setpoints go out at 10 Hz: in wall time, or with --lockstep-time in vehicle time read from ATTITUDE.time_boot_ms
(run the autopilot with --telemetry-clock vehicle so ATTITUDE comes every 0.1 s of vehicle time).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Sequence
from types import FrameType

from autopilot import cliargs
from autopilot.links.signing import GCS_LINK_ID, SIGNING_ALLOW_UNSIGNED, SigningKeyError, load_signing_key
from autopilot.shutdown import exit_code
from messages import mav
from messages.mav import Message
from sitl.scenario import Scenario, ScenarioError, load_scenario
from sitl.setpoints import GCS_COMPID, GCS_SYSID, References, SetpointPlayer, command, scenario_references

TELEMETRY_PERIOD_S = 1.0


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
    """`sitl gcs`'s state: what the vehicle reported (armed, parameters, vehicle time) and the setpoints to send."""

    def __init__(self, conn: mav.Connection, args: argparse.Namespace) -> None:
        self.conn, self.args = conn, args
        self.scenario: Scenario | None = load_scenario(args.scenario) if args.scenario else None
        self.armed = False
        self.params: dict[str, float] = {}
        self.param_count = -1
        self.vehicle_t_s = 0.0
        self.player = SetpointPlayer(self._references(), self.scenario if args.timed else None)
        self._next_line = 0.0
        self._attitude: Message | None = None

    def _references(self) -> References | None:
        if self.scenario is not None:
            return scenario_references(self.scenario)
        if self.args.rates is not None:
            fixed = (self.args.speed, math.radians(self.args.rates[0]), math.radians(self.args.rates[1]))
            return lambda _t_s: fixed
        return None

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
            self.params[str(m.param_id)] = mav.param_from_wire(float(m.param_value), int(m.param_type))
            self.param_count = int(m.param_count)
            print(f"PARAM {m.param_id} = {self.params[str(m.param_id)]:g}", flush=True)
        elif kind == "COMMAND_ACK":
            print(f"ACK command {m.command} result {m.result}", flush=True)
        elif kind == "ATTITUDE":
            self._attitude = m
            self.vehicle_t_s = int(m.time_boot_ms) / 1000.0

    def tick(self, now_s: float) -> None:
        """Setpoints and telemetry lines due at `now_s` (wall or vehicle time; timed setpoints: vehicle time)."""
        for m in self.player.due(self.vehicle_t_s if self.player.timed else now_s):
            self.conn.send(m)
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
    except cliargs.link_open_errors() as exc:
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
