"""The SITL vehicle process: the lockstep state machine (sitl/lockstep.py) on a vehicle link, its truth log and
its command line.

Lockstep (default, messages/README.md "Lockstep contract"): the current step's frames are re-sent unchanged every
0.5 s of wall time until a REMUS_ACTUATOR answers them. With --wait-armed the vehicle holds at step 0 until that
answer is armed, so a scripted run starts at a deterministic vehicle time. Real time (--realtime): paced by the
wall clock, the newest command held for at most --actuator-timeout-s (then neutral fins and zero thrust, counted,
as servo and ESC nodes do). Either way the vehicle follows one autopilot session: a second one's HELLOs and
commands are refused, counted and reported (sitl/guards.py). The truth log (--log): sitl/truth_log.py.

Fault injection for tests (sitl/faults.py): --dvl-outage T0 T1 (DVL invalid over [T0, T1) s), --stuck-fin
FIN:DEG:T0 (the fin jams at DEG from T0 s whatever is commanded), --link-faults DROP,DUP,REORDER,SEED
(probabilities on the SITL's receive path of the vehicle link), --resend-s (lockstep resend period, default
0.5 s), --debug-events (print each HELLO received and, at exit, the HELLO count and real-time steps without a
fresh command). The counts of non-finite and out-of-limit commands received are printed at exit.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable

import numpy as np

from autopilot import cliargs
from autopilot.links.signing import SigningKeyError, load_signing_key
from autopilot.links.vehicle import VehicleLink, open_vehicle_link
from autopilot.model.vehicle import VehicleFileError, load_vehicle
from autopilot.shutdown import StopSignals, exit_code
from autopilot.spin import SPIN_IDLE_S, SpinCpuError, add_spin_arguments, non_negative_int, spin_cpu_option
from messages import mav
from messages.mav import Message
from sitl.faults import FaultyLink, parse_link_faults, parse_stuck_fin
from sitl.guards import ACTUATOR_TIMEOUT_S
from sitl.lockstep import DT_S, RESEND_S, Lockstep, SimConfig
from sitl.scenario import ScenarioError, load_scenario
from sitl.sensors import SensorSettings
from sitl.truth_log import TruthLog

MAX_DURATION_S = 30 * 86_400.0
"""--duration's bound (the process streams its log: nothing grows with the duration but the file)."""
SITL_COMPONENT = 25  # MAV_COMP_ID_USER1


class VehicleSim:
    """One simulated vehicle on one link. `run(stop)` returns when the duration is done or stop() is True."""

    def __init__(self, cfg: SimConfig, link: VehicleLink, log: TruthLog) -> None:
        self.cfg, self.link, self.log = cfg, link, log
        self.sim = Lockstep(cfg)
        self.stats = self.sim.stats
        self._sent_wall = 0.0
        self._stepped_wall = 0.0  # wall time of the last step taken (busy polling only while they come)
        self._grid_wall = math.nan  # real time: wall time the current step began, on a fixed 10 ms grid

    def _publish(self) -> None:
        self.link.send_many(self.sim.frames)  # one datagram (or one payload per channel) per step
        self._sent_wall = time.monotonic()

    def _admit(self, m: Message, hello: bool) -> bool:
        """One autopilot per vehicle: False (counted, reported once) for a second session's frame."""
        sim = self.sim
        ok = sim.admit(int(m.session), hello, time.monotonic())
        for session in sim.sessions.take_reports():
            print(
                f"sitl: refused a second autopilot session {session:#010x} on the link (the vehicle follows "
                f"session {sim.sessions.owner or 0:#010x})",
                file=sys.stderr,
                flush=True,
            )
        return ok

    def _hello_event(self, m: Message) -> None:
        if self.cfg.debug_events:
            print(f"sitl: HELLO seq {int(m.seq)} at step {self.sim.k}", file=sys.stderr, flush=True)

    def run(self, stop: Callable[[], bool]) -> None:
        sim = self.sim
        while not stop() and not sim.done:
            if self.cfg.realtime and sim.started:
                self._realtime_step(stop)
                continue
            # Busy-poll only while the autopilot answers (a step within SPIN_IDLE_S): not while it is gone.
            spin = self.cfg.spin_s if time.monotonic() - self._stepped_wall < SPIN_IDLE_S else 0.0
            for m in self.link.poll(0.005, spin):
                kind = mav.msg_type(m)
                if kind == "REMUS_SIM_CONTROL" and m.command == mav.REMUS_SIM_COMMAND_HELLO:
                    if self._admit(m, hello=True):
                        self._hello_event(m)
                        self.link.send(sim.on_hello())
                        self._publish()
                elif kind == "REMUS_ACTUATOR" and sim.started and self._admit(m, hello=False):
                    self._on_actuator(m)
                if sim.done:
                    break
            self.log.tick()
            if sim.started and not sim.done and time.monotonic() - self._sent_wall >= self.cfg.resend_s:
                self.stats.resends += 1
                self._publish()
        if sim.done:
            self.link.send(sim.control(mav.REMUS_SIM_COMMAND_STOP))

    def _on_actuator(self, m: Message) -> None:
        now = time.monotonic()
        row = self.sim.on_actuator(m, now)
        if row is None:
            return
        self._stepped_wall = now
        if not self.sim.done:
            self._publish()
        self.log.row(*row)

    def _realtime_step(self, stop: Callable[[], bool]) -> None:
        sim = self.sim
        # Steps begin on a fixed grid (not "now + 10 ms", which drifts by the step's own cost to ~0.9x real time);
        # a step that begins more than a period late restarts the grid (the lost time is not caught up in a burst).
        now = time.monotonic()
        if not now - self._grid_wall < DT_S:
            self._grid_wall = now
        deadline = self._grid_wall + DT_S
        self._grid_wall = deadline
        sim.prepare()
        self._publish()
        answered = False
        while not stop():
            for m in self.link.poll(max(0.0, min(0.002, deadline - time.monotonic()))):
                kind = mav.msg_type(m)
                if kind == "REMUS_SIM_CONTROL" and m.command == mav.REMUS_SIM_COMMAND_HELLO:
                    if self._admit(m, hello=True):
                        self._hello_event(m)
                        self.stats.hellos += 1
                        self.link.send(sim.control(mav.REMUS_SIM_COMMAND_HELLO_ACK))
                elif kind == "REMUS_ACTUATOR" and self._admit(m, hello=False):
                    answered = sim.hold(m) or answered
            if time.monotonic() >= deadline:
                break
        self.stats.missed += not answered
        self.log.row(*sim.advance(sim.realtime_command(), True, time.monotonic()))
        self.log.tick()


def build_parser() -> argparse.ArgumentParser:
    p = cliargs.OneLineParser(prog="sitl vehicle", description="REMUS 100 SITL vehicle (plant + sensors + link)")
    p.add_argument(
        "--link",
        default="udpin:127.0.0.1:14560",
        type=cliargs.vehicle_link_spec,
        help="pymavlink string or zenoh:ENDPOINT to listen on (default udpin:127.0.0.1:14560, where the "
        "autopilot sends by default)",
    )
    p.add_argument("--vehicle-id", default="1", type=cliargs.vehicle_id, help="Zenoh key namespace remus/<id>")
    p.add_argument("--scenario", default="paper", help="scenario name or TOML (initial state, current, ballast)")
    p.add_argument("--vehicle-file", default=None)
    p.add_argument(
        "--duration",
        type=cliargs.number_type(DT_S, MAX_DURATION_S),
        default=None,
        help="sim time (s); default the scenario's",
    )
    p.add_argument("--seed", type=non_negative_int, default=None, help="sensor noise seed; default the scenario's")
    p.add_argument("--noise-scale", type=cliargs.number_type(0.0, 100.0), default=1.0, help="sensor noise multiplier")
    p.add_argument("--realtime", action="store_true", help="wall-clock paced instead of lockstep")
    add_spin_arguments(
        p,
        "lockstep simulation speed: busy-poll the link up to N us before sleeping, which saves a wake-up per "
        "step and keeps a core busy (give the SITL a core of its own: --spin-cpu); a Zenoh link is then polled "
        "from the main thread over zenoh's low-latency transport; default 0 = never; not with --realtime",
        "with --spin-us: run the polling main thread alone on CPU C and the link's threads (zenoh's runtime) "
        "on the other CPUs",
    )
    p.add_argument("--wait-armed", action="store_true", help="lockstep: hold at step 0 until an armed command")
    p.add_argument("--log", type=cliargs.output_file, default=None, help="truth log CSV")
    p.add_argument(
        "--stats-json",
        type=cliargs.output_file,
        default=None,
        metavar="FILE",
        help="at exit, write the counters and the stepping speed (wall time first to last step, sim s per wall s) "
        "as JSON",
    )
    p.add_argument("--signing-key", metavar="FILE", default=None, help="MAVLink 2 signing key of the vehicle link")
    p.add_argument(
        "--dvl-outage",
        type=cliargs.finite_float,
        nargs=2,
        action="append",
        default=[],
        metavar=("T0", "T1"),
        help="DVL out over [T0, T1) s",
    )
    p.add_argument("--stuck-fin", type=parse_stuck_fin, default=None, metavar="FIN:DEG:T0", help="jam a fin")
    p.add_argument(
        "--resend-s",
        type=cliargs.number_type(0.0, 60.0, lo_open=True),
        default=RESEND_S,
        help="lockstep resend period (wall s)",
    )
    p.add_argument(
        "--actuator-timeout-s",
        type=cliargs.number_type(DT_S, 60.0),
        default=ACTUATOR_TIMEOUT_S,
        metavar="S",
        help=f"real time: no fresh command for S s -> fins neutral, zero thrust (default {ACTUATOR_TIMEOUT_S})",
    )
    p.add_argument("--link-faults", type=parse_link_faults, default=None, metavar="DROP,DUP,REORDER,SEED")
    p.add_argument(
        "--debug-events", action="store_true", help="debug: print each HELLO received, HELLO and missed counts at exit"
    )
    return p


def main_vehicle(argv: list[str] | None = None) -> int:
    try:
        return _main_vehicle(argv)
    except (cliargs.InputError, VehicleFileError, ScenarioError, SigningKeyError, SpinCpuError) as exc:
        print(f"sitl vehicle: error: {cliargs.one_line(exc)}", file=sys.stderr)
        return 2


def _main_vehicle(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.spin_us and args.realtime:
        parser.error("--spin-us is for lockstep runs only (in real time the wall clock paces the steps)")
    for t0, t1 in args.dvl_outage:
        if t1 <= t0:
            parser.error(f"argument --dvl-outage: T1 must be after T0, got {t0:g} {t1:g}")
    spin_cpu = spin_cpu_option(parser, args.spin_cpu, args.spin_us)
    sc = load_scenario(args.scenario)
    vehicle = load_vehicle(args.vehicle_file if args.vehicle_file is not None else sc.vehicle_file)
    if sc.ballast_n is not None:
        vehicle = vehicle.with_ballast(sc.ballast_n)
    current = np.array(sc.current_ned_m_s, dtype=float)
    duration = args.duration if args.duration is not None else sc.duration_s
    cfg = SimConfig(
        vehicle=vehicle,
        x0=np.array(sc.x0, dtype=float),
        current_ned=current if np.any(current != 0.0) else None,
        n_steps=round(duration / DT_S),
        sensors=SensorSettings(noise_scale=args.noise_scale, dvl_outages_s=tuple(tuple(o) for o in args.dvl_outage)),
        seed=args.seed if args.seed is not None else sc.seed,
        realtime=args.realtime,
        wait_armed=args.wait_armed,
        stuck_fin=args.stuck_fin,
        resend_s=args.resend_s,
        actuator_timeout_s=args.actuator_timeout_s,
        debug_events=args.debug_events,
        spin_s=args.spin_us * 1e-6,
    )
    key = load_signing_key(args.signing_key) if args.signing_key else None
    stop = StopSignals()  # before any link opens: threads started from here on cannot take the signals
    if spin_cpu is not None:
        spin_cpu.before_links()
    try:
        link: VehicleLink = open_vehicle_link(
            args.link, "sitl", args.vehicle_id, (1, SITL_COMPONENT), key, busy_poll=args.spin_us > 0
        )
    except cliargs.link_open_errors() as exc:
        raise cliargs.open_error("--link", args.link, exc) from exc
    if args.link_faults is not None:
        link = FaultyLink(link, args.link_faults)
    log = TruthLog(args.log)
    try:
        if spin_cpu is not None:
            spin_cpu.after_links()
        sim = VehicleSim(cfg, link, log)
        sim.run(stop)
        s = sim.stats
        print(
            f"sitl: first to last step in {s.stepping_s():.2f} s of wall time ({s.speedup():.1f}x real time)",
            file=sys.stderr,
            flush=True,
        )
        if args.stats_json is not None:
            args.stats_json.write_text(json.dumps(s.as_dict(), indent=2) + "\n")
        print(
            f"sitl: {s.steps} steps, {s.resends} resends, {s.duplicates} duplicates, {s.late} late, "
            f"{s.invalid} invalid, {s.nonfinite_cmds} non-finite commands, "
            f"{s.out_of_limit_cmds} out-of-limit commands, {s.actuator_timeouts} actuator timeouts "
            f"({s.timeout_steps} steps neutral), {s.foreign_frames} frames of a second autopilot refused",
            file=sys.stderr,
            flush=True,
        )
        if cfg.debug_events:
            print(f"sitl: debug: {s.hellos} hellos, {s.missed} steps without a fresh command", file=sys.stderr)
    finally:
        log.close()
        link.close()
    return 0


if __name__ == "__main__":
    sys.exit(exit_code(main_vehicle()))
