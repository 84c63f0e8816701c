"""The SITL vehicle as a state machine on vehicle time, apart from its process loop (sitl/vehicle_sim.py).

Lockstep (messages/README.md "Lockstep contract"): nothing of step 0 is sent before a HELLO; step k's frames carry
time_usec = k * 10 000; the plant advances to k + 1 only when a REMUS_ACTUATOR with step k's time_usec arrives
(duplicates, late and future commands are ignored and counted). With `wait_armed` the vehicle also holds at step
0 until that answer is armed. Real time: the newest command is held (zero-order hold) and the caller advances
once per wall period. Every REMUS_ACTUATOR received is checked against the vehicle's limits and counted.

No sockets and no clock: the caller hands in the messages received and the wall time (for the stepping
figures only), and sends what `frames` and `control` give it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.base import Array
from autopilot.model.plant import Plant
from autopilot.model.vehicle import Vehicle
from messages import mav
from messages.mav import Message
from sitl.faults import StuckFin
from sitl.frames import DT_USEC, step_frames
from sitl.guards import ACTUATOR_TIMEOUT_S, ActuatorTimeout, SessionGuard
from sitl.sensors import SensorSettings, SensorSuite
from sitl.truth_log import LogRow

DT_S = 0.01
RESEND_S = 0.5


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
    actuator_timeouts: int = 0
    """Real time: how often no fresh command came for the actuator timeout (fins neutral, thrust zero)."""
    timeout_steps: int = 0
    """Real time: steps flown neutral because of the actuator timeout."""
    foreign_frames: int = 0
    """Frames of a second autopilot session refused (one autopilot per vehicle)."""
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
    actuator_timeout_s: float = ACTUATOR_TIMEOUT_S
    """Real time: no fresh command for this long -> neutral fins, zero thrust (sitl/guards.py)."""


class Lockstep:
    """One simulated vehicle: plant, actuators, sensors, the step counter and the frames of the current step."""

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.plant = Plant(cfg.vehicle, cfg.current_ned)
        self.sensors = SensorSuite(cfg.sensors, cfg.seed)
        self.stats = SimStats()
        self.k = 0
        self.state = self.plant.initial(cfg.x0)  # fins centred, thrust at trim: as the in-process runner starts
        self.x = self.state.x
        self.frames: list[Message] = []
        """The current step's frames, to send (and re-send until answered)."""
        self.started = False
        """A HELLO has been answered: step 0's frames exist."""
        self.held_command = np.zeros(3)  # real time: the command in force (zero-order hold)
        self._held_usec = -1
        self.timeout = ActuatorTimeout(cfg.actuator_timeout_s, DT_S)
        self.sessions = SessionGuard()
        self._seq = 0
        self.plant.body.rk4_step(self.x, np.zeros(3), DT_S, cfg.current_ned)  # compile before the link carries traffic

    @property
    def done(self) -> bool:
        return self.k >= self.cfg.n_steps

    def control(self, command: int) -> Message:
        """A REMUS_SIM_CONTROL `command` at the current step, numbered."""
        m = mav.message("REMUS_SIM_CONTROL", time_usec=self.k * DT_USEC, step=self.k, command=command, seq=self._seq)
        self._seq += 1
        return m

    def on_hello(self) -> Message:
        """A HELLO: count it, prepare step 0 the first time; returns the HELLO_ACK (then send `frames`)."""
        self.stats.hellos += 1
        ack = self.control(mav.REMUS_SIM_COMMAND_HELLO_ACK)
        if not self.started:
            self.started = True
            self.prepare()
        return ack

    def prepare(self) -> None:
        """Sample the sensors at the current step and build its frames."""
        self.frames = step_frames(self.k, self.x, self.sensors.sample(self.k * DT_S, self.x))

    def check_command(self, m: Message) -> None:
        """Count a non-finite or out-of-limit REMUS_ACTUATOR (the autopilot must never send one)."""
        cmd = np.array([m.stern_rad, m.rudder_rad, m.thrust_n], dtype=float)
        if not np.all(np.isfinite(cmd)):
            self.stats.nonfinite_cmds += 1
        elif not command_within_limits(self.cfg.vehicle, cmd):
            self.stats.out_of_limit_cmds += 1

    def on_actuator(self, m: Message, wall_s: float) -> LogRow | None:
        """Lockstep: a REMUS_ACTUATOR. When it answers the current step, advance (and prepare the next step's
        frames unless done) and return the answered step's truth-log row; otherwise count it and return None."""
        self.check_command(m)
        t, want = int(m.time_usec), self.k * DT_USEC
        if t < want:
            self.stats.duplicates += 1
            return None
        if t > want:
            self.stats.invalid += 1
            return None
        cmd = np.array([m.stern_rad, m.rudder_rad, m.thrust_n], dtype=float)
        armed = int(m.armed) == 1
        if not np.all(np.isfinite(cmd)):
            self.stats.invalid += 1
            armed = False
        if self.cfg.wait_armed and self.k == 0 and not armed:
            return None  # hold at step 0 until the autopilot is armed
        row = self.advance(cmd, armed, wall_s)
        if not self.done:
            self.prepare()
        return row

    def hold(self, m: Message) -> bool:
        """Real time: a REMUS_ACTUATOR; the newest one becomes the command held. True when it answers the
        current step."""
        self.check_command(m)
        t = int(m.time_usec)
        if t < self.k * DT_USEC:
            self.stats.late += 1
        if t > self._held_usec:
            cmd = np.array([m.stern_rad, m.rudder_rad, m.thrust_n], dtype=float)
            ok = int(m.armed) == 1 and bool(np.all(np.isfinite(cmd)))
            self.held_command = cmd if ok else np.zeros(3)
            self._held_usec = t
            self.timeout.fresh(self.k)
        return t == self.k * DT_USEC

    def realtime_command(self) -> Array:
        """Real time: the command to fly step k with: the held one, or neutral once it outlived the actuator
        timeout (as a servo or ESC node: a command never outlives it)."""
        neutral = self.timeout.neutral(self.k)
        self.stats.actuator_timeouts, self.stats.timeout_steps = self.timeout.timeouts, self.timeout.neutral_steps
        return np.zeros(3) if neutral else self.held_command

    def admit(self, session: int, hello: bool, wall_s: float) -> bool:
        """One autopilot per vehicle: False (counted) for a frame of a second session."""
        ok = self.sessions.admit(session, hello, wall_s)
        if not ok:
            self.stats.foreign_frames += 1
        return ok

    def advance(self, command: Array, armed: bool, wall_s: float) -> LogRow:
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
        st.last_step_wall = wall_s
        if st.first_step_wall is None:
            st.first_step_wall = wall_s
        return row
