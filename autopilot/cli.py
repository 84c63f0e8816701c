"""The `autopilot` console script: argv, signals and the two links around `autopilot.app.Autopilot`."""

from __future__ import annotations

import argparse
import signal
import sys
from types import FrameType

from autopilot.app import AppConfig, Autopilot, gcs_connection_string, open_vehicle_link
from autopilot.controllers import Kind
from autopilot.params import ParamTable
from autopilot.vehicle import load_vehicle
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

failsafes (each announced by STATUSTEXT, cleared with another when the cause goes away):
  setpoint loss     no valid SET_ATTITUDE_TARGET for FS_SP_TIMEOUT s (vehicle time) while armed:
                    hold the speed reference, pitch and yaw rate references zero; next setpoint clears it
  sensors stale     --realtime only: no HIL_SENSOR for FS_SENS_TIMEOUT s (wall clock); in lockstep the
                    vehicle waits for us, so there is nothing to command
  estimator         EKF unhealthy: neutral fins, zero thrust, EKF re-initialised from the next ATTITUDE/DVL
  vehicle link      Zenoh peer token gone, or no sensor frame for 2 s: reported (CRITICAL), HELLO re-sent

SIGTERM / SIGINT stop the loop, close both links and exit 0.
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="autopilot",
        description="REMUS 100 autopilot: EKF + LPV-MPC/PID, MAVLink ground-station link, lockstep vehicle link. "
        "`autopilot bench [--json]` measures the controller tick instead (see `autopilot bench --help`).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--mavlink", default="udp:14550", help="ground-station link (default udp:14550, see below)")
    p.add_argument("--vehicle", required=True, help="vehicle link: pymavlink string or zenoh:ENDPOINT")
    p.add_argument("--vehicle-id", default="1", help="Zenoh key namespace remus/<id> (default 1)")
    p.add_argument("--controller", choices=[k.value for k in Kind], default=Kind.LPV_MPC.value)
    p.add_argument("--vehicle-file", default=None, help="vehicle TOML (default: the built-in REMUS 100)")
    p.add_argument("--ballast-n", type=float, default=None, help="W - B override of the model (N)")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--realtime", action="store_true", help="vehicle link in real time (enables sensor-stale failsafe)")
    p.add_argument(
        "--telemetry-clock",
        choices=["wall", "vehicle"],
        default="wall",
        help="clock pacing the 10 Hz telemetry streams (vehicle: for lockstep scripts); heartbeats stay wall",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["bench"]:
        from autopilot.bench import main_bench

        return main_bench(argv[1:])
    args = build_parser().parse_args(argv)
    vehicle = load_vehicle(args.vehicle_file)
    if args.ballast_n is not None:
        vehicle = vehicle.with_ballast(args.ballast_n)
    cfg = AppConfig(
        vehicle=vehicle,
        params=ParamTable(vehicle, Kind(args.controller)),
        sysid=args.sysid,
        realtime=args.realtime,
        telemetry_clock=args.telemetry_clock,
    )
    stopping = False

    def on_signal(_sig: int, _frame: FrameType | None) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    source = (args.sysid, mav.MAV_COMP_ID_AUTOPILOT1)
    gcs = mav.Connection(gcs_connection_string(args.mavlink), *source)
    try:
        link = open_vehicle_link(args.vehicle, "autopilot", args.vehicle_id, source)
    except BaseException:
        gcs.close()
        raise
    try:
        app = Autopilot(cfg, gcs, link)
        app.send_message("HEARTBEAT")
        app.warm_up()
        app.run(lambda: stopping)
    finally:
        link.close()
        gcs.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
