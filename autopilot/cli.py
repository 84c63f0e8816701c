"""The `autopilot` console script: argv, signals and the two links around `autopilot.app.Autopilot`."""

from __future__ import annotations

import argparse
import secrets
import sys

from autopilot import cliargs
from autopilot.app import AppConfig, Autopilot, ControllerHook
from autopilot.cliargs import InputError, OneLineParser
from autopilot.control.factory import Kind, params_check
from autopilot.gcs.position import Origin, parse_origin
from autopilot.gcs.profiles import PROFILES, link_kind
from autopilot.links.signing import GCS_LINK_ID, SIGNING_ALLOW_UNSIGNED, SigningKeyError, load_signing_key
from autopilot.links.vehicle import exposed_host, gcs_connection_string, open_vehicle_link
from autopilot.manager.param_file import ParamFileError, load_params
from autopilot.manager.params import ParamTable
from autopilot.model.vehicle import VehicleFileError, load_vehicle
from autopilot.shutdown import StopSignals, exit_code
from autopilot.spin import SpinCpuError, add_spin_arguments, spin_cpu_option
from messages import mav

EPILOG = """\
ground-station link (--mavlink):
  udp:PORT or udp:HOST:PORT   send to where ground stations listen: udpout to HOST (default 127.0.0.1):PORT,
                              as ArduPilot SITL does (note: plain pymavlink would bind instead); the GCS
                              listens, e.g. QGC on 14550 or MAVProxy --master=udpin:127.0.0.1:14550
  udpin:/udpout:/tcp:/tcpin:/serial device   passed to pymavlink unchanged

vehicle link (--vehicle):
  a pymavlink connection string (e.g. udpout:127.0.0.1:14560 to a SITL on udpin:127.0.0.1:14560), or
  zenoh:ENDPOINT (e.g. zenoh:tcp/127.0.0.1:7447, the SITL's listen endpoint; key prefix remus/<--vehicle-id>)

modes (MAV_CMD_DO_SET_MODE, ArduSub numbers; docs/ground-stations.md): GUIDED 4 (at boot: setpoints),
  MANUAL 19, STABILIZE 0, DEPTH_HOLD 2 (sticks: MANUAL_CONTROL / RC_CHANNELS_OVERRIDE), SURFACE 9

failsafes (each announced by STATUSTEXT, cleared with another when the cause goes away):
  setpoint loss     no valid setpoint (GUIDED) or stick input (MANUAL, STABILIZE, DEPTH_HOLD) for
                    FS_SP_TIMEOUT s (vehicle time) while armed: FS_ACTION 0 holds depth and heading at
                    FS_SPEED, 1 surfaces; the next setpoint or stick input returns to the chosen mode
  sensors stale     --realtime only: no HIL_SENSOR for FS_SENS_TIMEOUT s (wall clock); in lockstep the
                    vehicle waits for us, so there is nothing to command
  estimator         EKF unhealthy: neutral fins, zero thrust, EKF re-initialised from the next ATTITUDE/DVL;
                    cleared only once the filter has converged again (1 s of vehicle time, as the pre-arm check); with
                    FS_EST_ACTION = 1 then SURFACE, latched until another mode is chosen
  vehicle link      Zenoh peer token gone, or no sensor frame for 2 s: reported (CRITICAL), HELLO re-sent

signing (--signing-key FILE, --vehicle-signing-key FILE): MAVLink 2 signing of the link, key file mode 600,
  32 raw bytes or one passphrase line (key = sha256(passphrase), as MAVProxy's `signing setup`). With a GCS key
  only HEARTBEAT and RADIO_STATUS are accepted unsigned; every other unsigned, wrongly signed or replayed frame
  is dropped, counted (SYS_STATUS errors_count1) and announced by STATUSTEXT (at most 1/s). Without a key, a
  GCS link reachable from another host (e.g. udpin:0.0.0.0:14550) draws a warning on stderr and by STATUSTEXT.

busy polling (--spin-us N, lockstep only, default 0 = off): after each step the autopilot busy-polls the
  vehicle link for up to N us (non-blocking reads, yielding the core to any runnable task) before it sleeps.
  It saves the sleeping process's wake-up on every lockstep exchange, which dominates the step time when
  the SITL runs on the same host, and keeps one core 100 % busy: give each spinning process a core of its own
  with --spin-cpu (`sitl run` does, when it may use two CPUs: the first for the SITL, the second for us).
  A Zenoh vehicle link is then also polled from the main thread (zenoh's FIFO channel instead of a callback)
  and asks for zenoh's low-latency transport (negotiated: a peer without it gets the ordinary one).
  --spin-cpu C: the main thread alone on CPU C, every thread the links start (zenoh's runtime) on the others.
  Both are refused with --realtime, where the vehicle paces the link and spinning would only burn the core.

control ownership: the GCS (sysid, compid) that armed the vehicle is the only one whose commands, setpoints
  and parameter writes count until it disarms; others get COMMAND_ACK DENIED / are ignored, with a STATUSTEXT
  (telemetry requests SET_MESSAGE_INTERVAL and REQUEST_MESSAGE stay open to all).

telemetry streams: a serial device (--mavlink /dev/ttyUSB0,57600) gets the radio profile (about 10 % of a
  57 600 baud radio, docs/ground-stations.md), a network link every stream at 10 Hz; MAV_CMD_SET_MESSAGE_INTERVAL
  changes any stream either way.

position (--origin LAT,LON[,ALT]): the EKF's position placed from the dive point LAT,LON (degrees; ALT: the
  water surface above MSL, m) is sent as GLOBAL_POSITION_INT, the dive point as HOME_POSITION. It is DEAD
  RECKONING (DVL and heading, no GNSS under water): it drifts. Without --origin neither message is sent.

parameters (--param-file FILE): loaded at start (a bad file is refused, exit 2, naming the line and the
  reason; its values win over --controller), rewritten atomically (at most once a second, and at exit) after
  a PARAM_SET changed a value.

SIGTERM / SIGINT stop the loop, close both links and exit 0.
"""


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="autopilot",
        description="REMUS 100 autopilot: EKF + LPV-MPC/PID, MAVLink ground-station link, lockstep vehicle link. "
        "`autopilot bench [--json]` measures the controller tick instead (see `autopilot bench --help`).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--mavlink",
        default="udp:14550",
        type=cliargs.gcs_link_spec,
        help="ground-station link (default udp:14550, see below)",
    )
    p.add_argument(
        "--vehicle",
        default="udpout:127.0.0.1:14560",
        type=cliargs.vehicle_link_spec,
        help="vehicle link: pymavlink string or zenoh:ENDPOINT (default udpout:127.0.0.1:14560, where "
        "`sitl vehicle` listens by default)",
    )
    p.add_argument(
        "--vehicle-id", default="1", type=cliargs.vehicle_id, help="Zenoh key namespace remus/<id> (default 1)"
    )
    p.add_argument(
        "--controller",
        choices=[Kind.LPV_MPC.value, Kind.PID.value],  # the NMPC is a benchmark peer (sitl run --in-process)
        default=Kind.LPV_MPC.value,
        help="controller above the engage speed (default lpv-mpc; parameter CTRL_KIND switches it while disarmed)",
    )
    p.add_argument("--vehicle-file", default=None, help="vehicle TOML (default: the built-in REMUS 100)")
    p.add_argument("--ballast-n", type=cliargs.number_type(-100.0, 100.0), default=None, help="W - B override (N)")
    p.add_argument("--sysid", type=cliargs.sysid, default=1, help="MAVLink system id 1..255 (default 1)")
    p.add_argument("--realtime", action="store_true", help="vehicle link in real time (enables sensor-stale failsafe)")
    add_spin_arguments(
        p,
        "lockstep simulation speed: busy-poll the vehicle link up to N us before sleeping (costs a core; "
        "default 0 = never; not with --realtime; see below)",
        "with --spin-us: run the polling main thread alone on CPU C and the links' threads on the others",
    )
    p.add_argument(
        "--telemetry-clock",
        choices=["wall", "vehicle"],
        default="wall",
        help="clock pacing the 10 Hz telemetry streams (vehicle: for lockstep scripts); heartbeats stay wall",
    )
    p.add_argument(
        "--log",
        metavar="FILE",
        type=cliargs.output_file,
        default=None,
        help="run log CSV (appended; see RUN_LOG_COLUMNS)",
    )
    p.add_argument(
        "--debug-vehicle-listen",
        type=cliargs.zenoh_endpoint,
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="debug: the Zenoh vehicle link also listens on ENDPOINT (a test peer can inject frames)",
    )
    p.add_argument(
        "--origin",
        type=_origin,
        default=None,
        metavar="LAT,LON[,ALT]",
        help="where the NED origin (the dive point) is: GLOBAL_POSITION_INT (dead reckoning) and HOME_POSITION",
    )
    p.add_argument(
        "--param-file",
        type=cliargs.output_file,
        default=None,
        metavar="FILE",
        help="parameters loaded at start and saved after every change (NAME VALUE lines, see below)",
    )
    p.add_argument("--signing-key", metavar="FILE", default=None, help="MAVLink 2 signing key of the GCS link")
    p.add_argument(
        "--vehicle-signing-key", metavar="FILE", default=None, help="signing key of the vehicle link (the SITL's)"
    )
    return p


def _origin(text: str) -> Origin:
    try:
        return parse_origin(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def exposure_warning(gcs_str: str, gcs_key: bytes | None) -> str | None:
    """The loud warning for an unsigned ground-station link reachable from another host, or None."""
    exposed = exposed_host(gcs_str) if gcs_key is None else None
    if exposed is None:
        return None
    return (
        f"autopilot: WARNING: the ground-station link {gcs_str} is reachable from {exposed} WITHOUT MAVLink "
        "signing: anyone on that network can arm and steer the vehicle. Use --signing-key FILE."
    )


def _keys(args: argparse.Namespace) -> tuple[bytes | None, bytes | None]:
    gcs = load_signing_key(args.signing_key) if args.signing_key else None
    veh = load_signing_key(args.vehicle_signing_key) if args.vehicle_signing_key else None
    return gcs, veh


def main(argv: list[str] | None = None, configure_controller: ControllerHook | None = None) -> int:
    """The autopilot process; `configure_controller`: AppConfig's debug hook (tests inject solver faults)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["bench"]:
        from autopilot.bench import main_bench

        return main_bench(argv[1:])
    try:
        return _main(argv, configure_controller)
    except (InputError, VehicleFileError, SigningKeyError, SpinCpuError, ParamFileError) as exc:
        print(f"autopilot: error: {cliargs.one_line(exc)}", file=sys.stderr)
        return 2


def _main(argv: list[str], configure_controller: ControllerHook | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.spin_us and args.realtime:
        parser.error("--spin-us is for lockstep runs only (in real time the vehicle paces the link)")
    spin_cpu = spin_cpu_option(parser, args.spin_cpu, args.spin_us)
    gcs_key, vehicle_key = _keys(args)
    vehicle = load_vehicle(args.vehicle_file)
    if args.ballast_n is not None:
        vehicle = vehicle.with_ballast(args.ballast_n)
    params = ParamTable(Kind(args.controller), params_check(vehicle))
    if args.param_file is not None:
        params = load_params(args.param_file, params)
    cfg = AppConfig(
        vehicle=vehicle,
        params=params,
        sysid=args.sysid,
        realtime=args.realtime,
        telemetry_clock=args.telemetry_clock,
        configure_controller=configure_controller,
        log_path=args.log,
        vehicle_spin_s=args.spin_us * 1e-6,
        session_id=secrets.randbits(32) or 1,
        stream_profile=PROFILES[link_kind(args.mavlink)],
        origin=args.origin,
        param_file=args.param_file,
    )
    stop = StopSignals()  # before any link opens: threads started from here on cannot take the signals
    source = (args.sysid, mav.MAV_COMP_ID_AUTOPILOT1)
    if spin_cpu is not None:
        spin_cpu.before_links()
    gcs_str = gcs_connection_string(args.mavlink)
    warning = exposure_warning(gcs_str, gcs_key)
    if warning is not None:
        print(warning, file=sys.stderr, flush=True)
        cfg.link_warning = f"UNSIGNED GCS link open to {exposed_host(gcs_str)}"[:50]
    try:
        gcs = mav.Connection(gcs_str, *source)
    except cliargs.link_open_errors() as exc:
        raise cliargs.open_error("--mavlink", args.mavlink, exc) from exc
    if gcs_key is not None:
        gcs.enable_signing(gcs_key, GCS_LINK_ID, lambda msg_id: msg_id in SIGNING_ALLOW_UNSIGNED)
    try:
        link = open_vehicle_link(
            args.vehicle,
            "autopilot",
            args.vehicle_id,
            source,
            vehicle_key,
            args.debug_vehicle_listen,
            busy_poll=args.spin_us > 0,
        )
    except cliargs.link_open_errors() as exc:
        gcs.close()
        raise cliargs.open_error("--vehicle", args.vehicle, exc) from exc
    except BaseException:
        gcs.close()
        raise
    codec = getattr(link, "codec", None)
    if isinstance(codec, mav.Codec):  # ground truth is for loggers: not decoded on the lockstep's critical path
        codec.ignore(frozenset({mav.msg_id("HIL_STATE_QUATERNION")}))
    app: Autopilot | None = None
    try:
        if spin_cpu is not None:
            spin_cpu.after_links()
        app = Autopilot(cfg, gcs, link)
        app.send_message("HEARTBEAT")
        app.warm_up()
        app.run(stop)
    finally:
        if app is not None:
            app.close()
        link.close()
        gcs.close()
    return 0


def run() -> int:
    """The console script's entry point: main() for a process of its own."""
    return exit_code(main())


if __name__ == "__main__":
    sys.exit(run())
