"""The SITL vehicle process: plant (JitPlant RK4, ocean current), actuator model, sensors and the vehicle link.

Lockstep (default, messages/README.md "Lockstep contract"): nothing of step 0 is sent before a HELLO; step k's
frames (ATTITUDE, REMUS_DVL on DVL steps, HIL_SENSOR, then HIL_STATE_QUATERNION) carry time_usec = k * 10 000;
the plant advances to k + 1 only when a REMUS_ACTUATOR with step k's time_usec arrives (duplicates, late and
future commands are ignored and counted); step k's frames are re-sent unchanged every 0.5 s of wall time until it
does. With --wait-armed the vehicle also holds at step 0 until that answer is armed, so a scripted run starts at a
deterministic vehicle time. Real time (--realtime): paced by the wall clock, the newest command held.

The truth log (--log) is a CSV streamed and flushed at least once per wall second (also while waiting for the
autopilot, so kill -9 loses at most the last second): one row per step with the true state at t, the command
received for the step and the inputs the actuator model applied over [t, t + dt]. It holds only vehicle-time
quantities, so two lockstep runs with the same seed and commands are byte-identical.

Fault injection for tests: --dvl-outage T0 T1 (DVL invalid over [T0, T1) s), --stuck-fin FIN:DEG:T0 (the fin
jams at DEG from T0 s whatever is commanded), --link-faults DROP,DUP,REORDER,SEED (probabilities on the SITL's
receive path of the vehicle link), --resend-s (lockstep resend period, default 0.5 s), --debug-events (print each
HELLO received and, at exit, the HELLO count and real-time steps without a fresh command). Every REMUS_ACTUATOR
received is checked against the vehicle's limits: the counts of non-finite and out-of-limit commands are
printed at exit.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from autopilot import cliargs
from autopilot.control.base import Array
from autopilot.links.signing import SigningKeyError, load_signing_key
from autopilot.links.vehicle import VehicleLink, open_vehicle_link
from autopilot.model.plant import Plant
from autopilot.model.state import PHI, PSI, THETA, P, Q, R, U, W, X, Y, Z
from autopilot.model.vehicle import Vehicle, VehicleFileError, load_vehicle
from autopilot.shutdown import StopSignals, exit_code
from autopilot.spin import SPIN_IDLE_S, SpinCpuError, non_negative_int, spin_cpu_option
from messages import mav
from messages.mav import Message
from sitl.scenario import ScenarioError, load_scenario
from sitl.sensors import SensorFrame, SensorSettings, SensorSuite

DT_S = 0.01
DT_USEC = 10_000
RESEND_S = 0.5
MAX_DURATION_S = 30 * 86_400.0
"""--duration's bound (the process streams its log: nothing grows with the duration but the file)."""
FLUSH_S = 1.0
SITL_COMPONENT = 25  # MAV_COMP_ID_USER1
STATE_COLUMNS = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "x", "y", "z")
CMD_COLUMNS = ("cmd_stern_rad", "cmd_rudder_rad", "cmd_thrust_n")
APPLIED_COLUMNS = ("stern_rad", "rudder_rad", "thrust_n")
LOG_COLUMNS = ("t_s", *STATE_COLUMNS, *CMD_COLUMNS, "armed", *APPLIED_COLUMNS)
_M_PER_DEG = 111_320.0


@dataclass
class SimStats:
    steps: int = 0
    resends: int = 0
    duplicates: int = 0
    late: int = 0
    invalid: int = 0
    hellos: int = 0
    nonfinite_cmds: int = 0
    """REMUS_ACTUATOR received with a non-finite field (the autopilot must never send one)."""
    out_of_limit_cmds: int = 0
    """REMUS_ACTUATOR received outside the fin / thrust limits (the autopilot must never send one)."""
    missed: int = 0
    """Real time: steps integrated without a command answering them (lost or late); printed with --debug-events."""
    first_step_wall: float | None = None
    last_step_wall: float | None = None
    """Monotonic wall times (s) of the first and the last step taken."""

    def stepping_s(self) -> float:
        """Wall time from the first step to the last (s): what the closed loop took, without start-up and exit."""
        if self.first_step_wall is None or self.last_step_wall is None:
            return 0.0
        return self.last_step_wall - self.first_step_wall

    def speedup(self) -> float:
        """Simulated time over wall time between the first step and the last (0 when fewer than two steps)."""
        wall = self.stepping_s()
        return (self.steps - 1) * DT_S / wall if self.steps > 1 and wall > 0 else 0.0

    def as_dict(self) -> dict[str, float | int]:
        """The counters and the stepping figures, for --stats-json."""
        out: dict[str, float | int] = {k: v for k, v in vars(self).items() if isinstance(v, int)}
        return {**out, "stepping_wall_s": self.stepping_s(), "speedup": self.speedup()}


_FINS = {"stern": 0, "rudder": 1}
_LIMIT_TOL = 1e-6  # float32 rounding of a command clipped exactly to the limit


def command_within_limits(vehicle: Vehicle, cmd: Array) -> bool:
    """True when [stern rad, rudder rad, thrust N] is inside the vehicle's limits (finite values assumed)."""
    lim = vehicle.limits
    fin = lim.fin_max_rad * (1 + _LIMIT_TOL) + _LIMIT_TOL
    return bool(
        abs(cmd[0]) <= fin
        and abs(cmd[1]) <= fin
        and lim.thrust_min_n - _LIMIT_TOL <= cmd[2] <= lim.thrust_max_n + _LIMIT_TOL
    )


@dataclass(frozen=True)
class StuckFin:
    """A fin jammed at `angle_rad` from vehicle time `t0_s` on."""

    index: int
    """0 stern plane, 1 rudder (the input order)."""
    angle_rad: float
    t0_s: float


def parse_stuck_fin(text: str) -> StuckFin:
    """`rudder:DEG:T0` or `stern:DEG:T0`."""
    try:
        fin, deg, t0 = text.split(":")
        jam = StuckFin(_FINS[fin], math.radians(float(deg)), float(t0))
        if not (math.isfinite(jam.angle_rad) and math.isfinite(jam.t0_s)):
            raise ValueError(text)
        return jam
    except (ValueError, KeyError) as exc:
        raise argparse.ArgumentTypeError(f"--stuck-fin wants FIN:DEG:T0 with FIN stern|rudder, got {text!r}") from exc


@dataclass(frozen=True)
class LinkFaultSpec:
    drop_p: float
    dup_p: float
    reorder_p: float
    seed: int


def parse_link_faults(text: str) -> LinkFaultSpec:
    """`DROP,DUP,REORDER,SEED`, e.g. `0.2,0.1,0.1,7`."""
    try:
        d, u, r, seed = text.split(",")
        spec = LinkFaultSpec(float(d), float(u), float(r), int(seed))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--link-faults wants DROP,DUP,REORDER,SEED, got {text!r}") from exc
    if not all(0.0 <= p <= 1.0 for p in (spec.drop_p, spec.dup_p, spec.reorder_p)):
        raise argparse.ArgumentTypeError("--link-faults probabilities must be in [0, 1]")
    return spec


class FaultyLink:
    """A vehicle link losing, duplicating and reordering the messages it receives (seeded)."""

    def __init__(self, inner: VehicleLink, spec: LinkFaultSpec) -> None:
        self.inner, self.spec = inner, spec
        self._rng = random.Random(spec.seed)
        self._held: list[Message] = []
        self.dropped = self.duplicated = self.reordered = 0

    def _mangle(self, msgs: list[Message], held: list[Message]) -> list[Message]:
        out: list[Message] = []
        for m in msgs:
            x = self._rng.random()
            if x < self.spec.drop_p:
                self.dropped += 1
                continue
            if x < self.spec.drop_p + self.spec.reorder_p and not held:
                self.reordered += 1
                held.append(m)  # delivered right after the next one
                continue
            out.append(m)
            if held:
                out.extend(held)
                held.clear()
            if self._rng.random() < self.spec.dup_p:
                self.duplicated += 1
                out.append(m)
        return out

    def send(self, msg: Message) -> None:
        self.inner.send(msg)

    def send_many(self, msgs: Sequence[Message]) -> None:
        self.inner.send_many(msgs)

    def poll(self, timeout_s: float, spin_s: float = 0.0) -> list[Message]:
        return self._mangle(self.inner.poll(timeout_s, spin_s), self._held)

    def peer_alive(self) -> bool | None:
        return self.inner.peer_alive()

    def close(self) -> None:
        self.inner.close()


def euler_to_quaternion(phi: float, theta: float, psi: float) -> list[float]:
    """[w, x, y, z] of the ZYX Euler rotation NED -> body."""
    cr, sr, cp, sp = math.cos(phi / 2), math.sin(phi / 2), math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def step_frames(k: int, x: Array, s: SensorFrame) -> list[Message]:
    """Step k's frames in wire order: ATTITUDE, REMUS_DVL (DVL steps), HIL_SENSOR, HIL_STATE_QUATERNION (truth).

    Packed at once (`mav.packed_message`: one struct.pack each, byte-identical frames), since they are built
    on the lockstep's critical path every step."""
    t_usec = k * DT_USEC
    out: list[Message] = []
    gyro = s.gyro_rad_s.tolist() if s.gyro_rad_s is not None else [math.nan] * 3
    if s.attitude_rad is not None:
        a = s.attitude_rad.tolist()
        out.append(
            mav.packed_message(
                "ATTITUDE",
                time_boot_ms=(t_usec // 1000) & 0xFFFFFFFF,
                roll=float(a[0]),
                pitch=float(a[1]),
                yaw=float(a[2]),
                rollspeed=float(gyro[0]),
                pitchspeed=float(gyro[1]),
                yawspeed=float(gyro[2]),
            )
        )
    if s.dvl_m_s is not None:
        v = s.dvl_m_s.tolist() if s.dvl_valid else [0.0] * 3
        out.append(
            mav.packed_message(
                "REMUS_DVL",
                time_usec=t_usec,
                vx=float(v[0]),
                vy=float(v[1]),
                vz=float(v[2]),
                fom=0.01,
                valid=int(s.dvl_valid),
            )
        )
    pressure = s.abs_pressure_hpa
    out.append(
        mav.packed_message(
            "HIL_SENSOR",
            time_usec=t_usec,
            xacc=0.0,
            yacc=0.0,
            zacc=0.0,
            xgyro=float(gyro[0]),
            ygyro=float(gyro[1]),
            zgyro=float(gyro[2]),
            xmag=0.0,
            ymag=0.0,
            zmag=0.0,
            abs_pressure=float(pressure) if pressure is not None else float("nan"),
            diff_pressure=0.0,
            pressure_alt=0.0,
            temperature=0.0,
            fields_updated=0x238,
            id=0,
        )
    )
    out.append(truth_frame(t_usec, x))
    return out


def truth_frame(t_usec: int, x: Array) -> Message:
    def cm_s(v: float) -> int:
        return int(max(-32768, min(32767, round(v * 100))))

    xs: list[float] = x.tolist()
    phi, theta, psi = xs[PHI], xs[THETA], xs[PSI]
    c, s = math.cos, math.sin
    # Body -> NED velocity (Fossen J1).
    u, v, w = xs[U], xs[U + 1], xs[W]
    vn = c(psi) * c(theta) * u + (-s(psi) * c(phi) + c(psi) * s(theta) * s(phi)) * v
    vn += (s(psi) * s(phi) + c(psi) * c(phi) * s(theta)) * w
    ve = s(psi) * c(theta) * u + (c(psi) * c(phi) + s(phi) * s(theta) * s(psi)) * v
    ve += (-c(psi) * s(phi) + s(theta) * s(psi) * c(phi)) * w
    vd = -s(theta) * u + c(theta) * s(phi) * v + c(theta) * c(phi) * w
    return mav.packed_message(
        "HIL_STATE_QUATERNION",
        time_usec=t_usec,
        attitude_quaternion=euler_to_quaternion(phi, theta, psi),
        rollspeed=xs[P],
        pitchspeed=xs[Q],
        yawspeed=xs[R],
        lat=round(xs[X] / _M_PER_DEG * 1e7),
        lon=round(xs[Y] / _M_PER_DEG * 1e7),
        alt=round(-xs[Z] * 1000),
        vx=cm_s(vn),
        vy=cm_s(ve),
        vz=cm_s(vd),
        ind_airspeed=0,
        true_airspeed=0,
        xacc=0,
        yacc=0,
        zacc=0,
    )


class TruthLog:
    """CSV of the truth, streamed; flushed when FLUSH_S of wall time has passed (and on close)."""

    def __init__(self, path: Path | None) -> None:
        self._fh: IO[str] | None = path.open("w") if path is not None else None
        self._flushed = time.monotonic()
        if self._fh is not None:
            self._fh.write(",".join(LOG_COLUMNS) + "\n")

    def row(self, t_s: float, x: Array, cmd: Array, armed: bool, applied: Array) -> None:
        if self._fh is None:
            return
        vals = [f"{t_s:.4f}", *(f"{v:.9g}" for v in x), *(f"{v:.9g}" for v in cmd), str(int(armed))]
        vals += [f"{v:.9g}" for v in applied]
        self._fh.write(",".join(vals) + "\n")
        self.tick()

    def tick(self) -> None:
        """Flush if FLUSH_S of wall time has passed since the last flush (call it while waiting, too)."""
        now = time.monotonic()
        if self._fh is not None and now - self._flushed >= FLUSH_S:
            self._fh.flush()
            self._flushed = now

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


_LogRow = tuple[float, Array, Array, bool, Array]
"""TruthLog.row's arguments: t (s), true state, command received, armed, inputs applied."""


@dataclass
class SimConfig:
    vehicle: Vehicle
    x0: Array
    current_ned: Array | None
    n_steps: int
    sensors: SensorSettings
    seed: int
    realtime: bool = False
    wait_armed: bool = False
    stuck_fin: StuckFin | None = None
    resend_s: float = RESEND_S
    debug_events: bool = False
    """Print each HELLO received (an autopilot start or restart) and, at exit, the HELLO and missed counts."""
    spin_s: float = 0.0
    """Lockstep only: busy-poll the link up to this long (s) before sleeping (0: never; costs a core)."""


class VehicleSim:
    """One simulated vehicle on one link. `run(stop)` returns when the duration is done or stop() is True."""

    def __init__(self, cfg: SimConfig, link: VehicleLink, log: TruthLog) -> None:
        self.cfg, self.link, self.log = cfg, link, log
        self.plant = Plant(cfg.vehicle, cfg.current_ned)
        self.sensors = SensorSuite(cfg.sensors, cfg.seed)
        self.stats = SimStats()
        self.k = 0
        self.state = self.plant.initial(cfg.x0)  # fins centred, thrust at trim: as the in-process runner starts
        self.x = self.state.x
        self._frames: list[Message] = []
        self._seq = 0
        self._started = False
        self._sent_wall = 0.0
        self._stepped_wall = 0.0  # wall time of the last step taken (busy polling only while they come)
        self._cmd = np.zeros(3)  # real time: the command in force (zero-order hold)
        self._cmd_usec = -1
        self.plant.body.rk4_step(self.x, np.zeros(3), DT_S, cfg.current_ned)  # compile before the link carries traffic

    def _control(self, command: int) -> None:
        t = self.k * DT_USEC
        self.link.send(mav.message("REMUS_SIM_CONTROL", time_usec=t, step=self.k, command=command, seq=self._seq))
        self._seq += 1

    def _prepare(self) -> None:
        frame = self.sensors.sample(self.k * DT_S, self.x)
        self._frames = step_frames(self.k, self.x, frame)

    def _publish(self) -> None:
        self.link.send_many(self._frames)  # one datagram (or one payload per channel) per step
        self._sent_wall = time.monotonic()

    def _advance(self, command: Array, armed: bool) -> _LogRow:
        """Integrate step k with `command` and move to k + 1; returns step k's truth-log row, for the caller to
        write once the next step's frames are out (off the lockstep's critical path)."""
        cmd = command if armed and np.all(np.isfinite(command)) else np.zeros(3)
        jam = self.cfg.stuck_fin
        stuck = (jam.index, jam.angle_rad) if jam is not None and self.k * DT_S >= jam.t0_s else None
        x = self.x
        self.state = self.plant.step(self.state, cmd, DT_S, stuck)
        self.x = self.state.x
        row = (self.k * DT_S, x, command if np.all(np.isfinite(command)) else cmd, armed, self.state.actuators)
        self.k += 1
        st = self.stats
        st.steps += 1
        st.last_step_wall = time.monotonic()
        if st.first_step_wall is None:
            st.first_step_wall = st.last_step_wall
        return row

    def _hello_event(self, m: Message) -> None:
        if self.cfg.debug_events:
            print(f"sitl: HELLO seq {int(m.seq)} at step {self.k}", file=sys.stderr, flush=True)

    def _on_hello(self) -> None:
        self.stats.hellos += 1
        self._control(mav.REMUS_SIM_COMMAND_HELLO_ACK)
        if not self._started:
            self._started = True
            self._prepare()
        self._publish()

    def run(self, stop: Callable[[], bool]) -> None:
        while not stop() and self.k < self.cfg.n_steps:
            if self.cfg.realtime and self._started:
                self._realtime_step(stop)
                continue
            # Busy-poll only while the autopilot answers (a step within SPIN_IDLE_S): not while it is gone.
            spin = self.cfg.spin_s if time.monotonic() - self._stepped_wall < SPIN_IDLE_S else 0.0
            for m in self.link.poll(0.005, spin):
                kind = mav.msg_type(m)
                if kind == "REMUS_SIM_CONTROL" and m.command == mav.REMUS_SIM_COMMAND_HELLO:
                    self._hello_event(m)
                    self._on_hello()
                elif kind == "REMUS_ACTUATOR" and self._started:
                    self._on_actuator(m)
                if self.k >= self.cfg.n_steps:
                    break
            self.log.tick()
            if self._started and self.k < self.cfg.n_steps and time.monotonic() - self._sent_wall >= self.cfg.resend_s:
                self.stats.resends += 1
                self._publish()
        if self.k >= self.cfg.n_steps:
            self._control(mav.REMUS_SIM_COMMAND_STOP)

    def _check_command(self, m: Message) -> None:
        cmd = np.array([m.stern_rad, m.rudder_rad, m.thrust_n], dtype=float)
        if not np.all(np.isfinite(cmd)):
            self.stats.nonfinite_cmds += 1
        elif not command_within_limits(self.cfg.vehicle, cmd):
            self.stats.out_of_limit_cmds += 1

    def _on_actuator(self, m: Message) -> None:
        self._check_command(m)
        t = int(m.time_usec)
        want = self.k * DT_USEC
        if t < want:
            self.stats.duplicates += 1
            return
        if t > want:
            self.stats.invalid += 1
            return
        cmd = np.array([m.stern_rad, m.rudder_rad, m.thrust_n], dtype=float)
        armed = int(m.armed) == 1
        if not np.all(np.isfinite(cmd)):
            self.stats.invalid += 1
            armed = False
        if self.cfg.wait_armed and self.k == 0 and not armed:
            return  # hold at step 0 until the autopilot is armed
        self._stepped_wall = time.monotonic()
        row = self._advance(cmd, armed)
        if self.k < self.cfg.n_steps:
            self._prepare()
            self._publish()
        self.log.row(*row)

    def _realtime_step(self, stop: Callable[[], bool]) -> None:
        deadline = time.monotonic() + DT_S
        self._prepare()
        self._publish()
        answered = False
        while not stop():
            for m in self.link.poll(max(0.0, min(0.002, deadline - time.monotonic()))):
                kind = mav.msg_type(m)
                if kind == "REMUS_SIM_CONTROL" and m.command == mav.REMUS_SIM_COMMAND_HELLO:
                    self._hello_event(m)
                    self.stats.hellos += 1
                    self._control(mav.REMUS_SIM_COMMAND_HELLO_ACK)
                elif kind == "REMUS_ACTUATOR":
                    self._check_command(m)
                    t = int(m.time_usec)
                    if t < self.k * DT_USEC:
                        self.stats.late += 1
                    answered = answered or t == self.k * DT_USEC
                    if t > self._cmd_usec:
                        ok = int(m.armed) == 1
                        cmd = np.array([m.stern_rad, m.rudder_rad, m.thrust_n], dtype=float)
                        self._cmd = cmd if ok and np.all(np.isfinite(cmd)) else np.zeros(3)
                        self._cmd_usec = t
            if time.monotonic() >= deadline:
                break
        self.stats.missed += not answered
        self.log.row(*self._advance(self._cmd, True))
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
    p.add_argument(
        "--spin-us",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="lockstep simulation speed: busy-poll the link up to N us before sleeping, which saves a wake-up per "
        "step and keeps a core busy (give the SITL a core of its own: --spin-cpu); a Zenoh link is then polled "
        "from the main thread over zenoh's low-latency transport; default 0 = never; not with --realtime",
    )
    p.add_argument(
        "--spin-cpu",
        type=non_negative_int,
        default=None,
        metavar="C",
        help="with --spin-us: run the polling main thread alone on CPU C and the link's threads (zenoh's runtime) "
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
    except cliargs.LINK_OPEN_ERRORS as exc:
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
            f"{s.invalid} invalid, {s.nonfinite_cmds} non-finite commands, {s.out_of_limit_cmds} out-of-limit commands",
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
