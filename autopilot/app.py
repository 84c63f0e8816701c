"""The autopilot process core: one single-threaded loop over the vehicle link and the ground-station link.

Per HIL_SENSOR (the lockstep trigger, vehicle time): EKF predict with the command last applied, updates from the
frames of that step (gyro and depth from HIL_SENSOR, ATTITUDE, REMUS_DVL), then one controller tick when armed
(disarmed: neutral fins, zero thrust), answered by one REMUS_ACTUATOR carrying the same time_usec. All control
timing (EKF dt, setpoint timeout) is vehicle time; heartbeats are paced by the wall clock, the 10 Hz telemetry by
the wall clock or (``telemetry_clock="vehicle"``) by vehicle time.

Failsafes, each announced by STATUSTEXT and cleared (announced) when the cause goes away:

- setpoint loss: no valid SET_ATTITUDE_TARGET for FS_SP_TIMEOUT s of vehicle time while armed -> hold the speed
  reference, pitch- and yaw-rate references zero; the next valid setpoint clears it;
- sensors stale (real-time mode only; in lockstep the vehicle waits for us): no HIL_SENSOR for FS_SENS_TIMEOUT s of
  wall time -> reported; the next command is neutral until sensors return;
- estimator unhealthy -> neutral fins, zero thrust, EKF re-initialised from the next ATTITUDE (and DVL);
- vehicle link lost (Zenoh liveliness token gone, or no sensor frame for 2 s of wall time).

The wire protocol is messages/README.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, Protocol

import numpy as np

from autopilot.control.base import Array, Mode, Status, Supervisor, Tick
from autopilot.control.factory import MpcController, build_controller
from autopilot.control.qp import QpResult, QpSolver, SolveStatus
from autopilot.estimation.ekf import EkfSettings, Estimator, Sensor
from autopilot.model.actuators import trim_thrust_n
from autopilot.model.state import PHI, PSI, THETA, P, Q, R, U, W, Z
from autopilot.model.vehicle import Vehicle
from autopilot.params import CONTROLLER_PARAMS, ParamError, ParamTable
from autopilot.transport import Channel, Role, ZenohTransport
from autopilot.watchdog import SystemdNotifier
from messages import mav
from messages.mav import Message

DEFAULT_SPEED_M_S = 1.0
"""Speed reference at boot and for DO_CHANGE_SPEED param2 = -2 (m/s)."""
MAX_SPEED_M_S = 2.5
MAX_RATE_RAD_S = 0.35
"""Setpoint envelope: |q|, |r| above this are rejected."""
FORCE_MAGIC = 21196
MAX_TIMED_SETPOINTS = 512
"""REMUS_TIMED_SETPOINTs held for later (10 s of a 50 Hz profile); a full schedule rejects the newest."""
MAX_TIMED_AHEAD_S = 60.0
"""A REMUS_TIMED_SETPOINT further ahead of the vehicle clock than this is rejected (a clock mix-up)."""
STATUS_HISTORY = 100
MAX_PREDICT_DT_S = 1.0
"""A larger step in vehicle time between sensor frames re-initialises the EKF instead of predicting across it."""
MIN_STREAM_INTERVAL_S = 0.01
"""Shortest telemetry interval granted by MAV_CMD_SET_MESSAGE_INTERVAL (100 Hz)."""
LINK_DOWN_WALL_S = 2.0
SPIN_IDLE_S = 0.5
"""--spin-us busy-polls only while a vehicle frame arrived within this wall time (a stopped SITL costs no core)."""
HELLO_PERIOD_S = 0.2
MODE_MANUAL = 19  # ArduSub custom-mode numbers (MAVProxy decodes MAV_TYPE_SUBMARINE with the ArduSub table)
MODE_GUIDED = 4
MODES = {MODE_MANUAL: "MANUAL", MODE_GUIDED: "GUIDED"}
ACCEPTED_MASKS = (0x80, 0x81, 0xC0, 0xC1)
GYRO_ABS_PRESSURE_BITS = 0x238
_SENSORS = 1 | 8 | 2097152 | 32768  # MAV_SYS_STATUS 3D_GYRO | ABSOLUTE_PRESSURE | AHRS | MOTOR_OUTPUTS

SIGNING_ALLOW_UNSIGNED = frozenset({mav.msg_id("HEARTBEAT"), mav.msg_id("RADIO_STATUS")})
"""With a signing key, the only messages accepted unsigned on the GCS link (MAVProxy's default plus HEARTBEAT, so
an unkeyed GCS still sees the vehicle and the vehicle sees it): no command, setpoint or parameter write."""
GCS_LINK_ID, VEHICLE_LINK_ID = 0, 1
REJECT_TEXT_PERIOD_S = 1.0
"""Rejections (signing, bad input, foreign GCS) are announced by STATUSTEXT at most once per this wall time."""
MIN_PASSPHRASE_CHARS = 8
_TELEMETRY_COMMANDS = frozenset(
    {mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES}
)
"""Commands any GCS may send while another one owns the vehicle (they change no motion)."""


def _package_version() -> tuple[int, int, int]:
    """(major, minor, patch) of the installed package, (0, 0, 0) when run from an uninstalled source tree."""
    try:
        parts = [*importlib.metadata.version("remus-autopilot").split("."), "0", "0"][:3]
        return int(parts[0]), int(parts[1]), int("".join(ch for ch in parts[2] if ch.isdigit()) or 0)
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return 0, 0, 0


VERSION = _package_version()
"""Flight software version reported in AUTOPILOT_VERSION (major, minor, patch of the package)."""
_CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
"""What AUTOPILOT_VERSION advertises: float parameters, attitude-target setpoints, MAVLink 2; no MAVLink FTP."""
_FTP_NAK, _FTP_ACK = 129, 128  # MAVLink FTP opcodes (payload byte 3)
_FTP_OPEN_OPCODES = frozenset({3, 4, 6, 11, 14})  # ListDirectory, OpenFileRO, CreateFile, OpenFileWO, CalcFileCRC32
_FTP_ERR_UNKNOWN_COMMAND, _FTP_ERR_FILE_NOT_FOUND = 7, 10
_ON_REQUEST = frozenset({"AUTOPILOT_VERSION"})
"""Messages sent only on request (MAV_CMD_REQUEST_MESSAGE), not streamed."""
_CONTROL_MESSAGES = frozenset({"COMMAND_LONG", "SET_ATTITUDE_TARGET", "REMUS_TIMED_SETPOINT", "PARAM_SET"})

_SENSOR_TYPES = {"ATTITUDE": "sensor", "REMUS_DVL": "sensor", "HIL_SENSOR": "sensor"}
_CHANNEL_OF: dict[str, Channel] = {
    "ATTITUDE": "sensor",
    "REMUS_DVL": "sensor",
    "HIL_SENSOR": "sensor",
    "HIL_STATE_QUATERNION": "truth",
    "REMUS_ACTUATOR": "actuator",
    "REMUS_SIM_CONTROL": "control",
}


# ------------------------------------------------------------------------------------------------ link security
class SigningKeyError(ValueError):
    """A signing key file refused: missing, unreadable, readable by group/others, or too short."""


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key in file `path`.

    A file of exactly 32 bytes is the raw key. Anything else is a passphrase: the first line (UTF-8, line end
    stripped, at least MIN_PASSPHRASE_CHARS characters) hashed with SHA-256, which is what MAVProxy's
    `signing setup <passphrase>` does. The file must not be accessible by group or others (mode & 0o077 == 0).
    Raises SigningKeyError naming the file."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        if mode & 0o077:
            raise SigningKeyError(
                f"signing key file {p} is accessible by group/others (mode {mode & 0o777:03o}): chmod 600 {p}"
            )
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {p}: {exc.strerror or exc}") from exc
    if len(data) == 32:
        return data
    try:
        lines = data.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise SigningKeyError(f"signing key file {p}: neither 32 raw bytes nor a UTF-8 passphrase line") from exc
    phrase = lines[0] if lines else ""
    if len(phrase) < MIN_PASSPHRASE_CHARS:
        raise SigningKeyError(
            f"signing key file {p}: too short ({len(data)} bytes): need 32 raw bytes or a passphrase of at "
            f"least {MIN_PASSPHRASE_CHARS} characters"
        )
    return hashlib.sha256(phrase.encode("utf-8")).digest()


def exposed_host(conn_str: str) -> str | None:
    """The non-loopback address a network connection string binds or talks to (None: loopback only, or serial).
    `udpin:0.0.0.0:14550` -> "0.0.0.0"; `udpout:127.0.0.1:14550` -> None."""
    for prefix in ("udpin:", "udpout:", "udpbcast:", "udp:", "tcpin:", "tcp:"):
        if conn_str.startswith(prefix):
            host = conn_str.removeprefix(prefix).rpartition(":")[0] or "0.0.0.0"
            return None if host == "localhost" or host.startswith("127.") else host
    return None


# ------------------------------------------------------------------------------------------------ vehicle links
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
    """The vehicle link over Zenoh: MAVLink 2 frames per sample (one, or a batch), channel chosen by type."""

    def __init__(
        self,
        vehicle_id: str,
        role: Role,
        listen: list[str],
        connect: list[str],
        source: tuple[int, int],
        signing_key: bytes | None = None,
        busy_poll: bool = False,
    ) -> None:
        self.transport = ZenohTransport(vehicle_id, role, listen, connect, polled=busy_poll, low_latency=busy_poll)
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
        return ZenohVehicleLink(vehicle_id, role, listen, connect, source, signing_key, busy_poll)
    return MavlinkVehicleLink(spec, *source, signing_key=signing_key)


def gcs_connection_string(spec: str) -> str:
    """`udp:PORT` or `udp:HOST:PORT` -> `udpout:HOST:PORT` (HOST 127.0.0.1 by default): send to where ground
    stations listen, as ArduPilot SITL does. Anything else (udpin:, udpout:, tcp:, tcpin:, a serial path) as is."""
    if spec.startswith("udp:"):
        rest = spec.removeprefix("udp:")
        host, _, port = rest.rpartition(":")
        return f"udpout:{host or '127.0.0.1'}:{port}"
    return spec


# ------------------------------------------------------------------------------------------------ debug, run log
class FailingSolver:
    """A QpSolver whose every `every`-th solve reports FAILED (fault injection; the MPC must fall back)."""

    def __init__(self, inner: QpSolver, every: int) -> None:
        self.inner, self.every, self.calls, self.failed = inner, every, 0, 0

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        self.calls += 1
        if self.calls % self.every == 0:
            self.failed += 1
            return QpResult(np.full_like(f, np.nan), SolveStatus.FAILED, 0, math.nan, 0)
        return self.inner.solve(H, f, lb_box, ub_box, lb_cum, ub_cum, warm)


INJECTED_DEADLINE_US = 2000.0
"""The MPC solve budget (µs) set by --inject-deadline-overrun-every when the settings have none."""


class SlowSolver:
    """A QpSolver whose every `every`-th solve takes longer than `deadline_us` (fault injection: the MPC must
    see a deadline overrun and fall back). The solution itself is the inner solver's."""

    def __init__(self, inner: QpSolver, every: int, deadline_us: float) -> None:
        self.inner, self.every, self.deadline_us, self.calls, self.slowed = inner, every, deadline_us, 0, 0

    def solve(
        self, H: Array, f: Array, lb_box: Array, ub_box: Array, lb_cum: Array, ub_cum: Array, warm: Array | None
    ) -> QpResult:
        self.calls += 1
        result = self.inner.solve(H, f, lb_box, ub_box, lb_cum, ub_cum, warm)
        if self.calls % self.every == 0:
            self.slowed += 1
            time.sleep(1.5e-6 * self.deadline_us)  # 1.5 x the budget
        return result


EST_COLUMNS = tuple(f"est_{c}" for c in ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "x", "y", "z"))
RUN_LOG_COLUMNS = (
    "t_s",
    *EST_COLUMNS,
    "ref_u",
    "ref_q",
    "ref_r",
    "cmd_stern_rad",
    "cmd_rudder_rad",
    "cmd_thrust_n",
    "armed",
    "mode",
    "solver_status",
    "fallback",
    "failsafes",
    "res_q",
    "res_r",
    "solve_us",
)
"""The autopilot run log: vehicle time, EKF estimate, references, command sent, mode (REMUS_CONTROLLER),
solver status (REMUS_SOLVER_STATUS), fallback (0/1), failsafes (bits: 1 setpoint, 2 sensors, 4 estimator, 8 link),
res_q/res_r: the fin monitor's filtered gyro residuals (measured minus EKF-predicted pitch/yaw rate, rad/s),
solve_us: the controller's solve time of the tick (us; 0 when it did not run)."""
FLUSH_S = 1.0


class RunLogWriter:
    """Appends one CSV row per fresh vehicle step (header only into an empty file); flushed when FLUSH_S of wall
    time has passed, from the step or from `tick()` while waiting, so a kill -9 loses at most the last second."""

    def __init__(self, path: Path) -> None:
        self._fh = path.open("a", encoding="ascii", newline="")
        if self._fh.tell() == 0:
            self._fh.write(",".join(RUN_LOG_COLUMNS) + "\n")
        self._flushed = time.monotonic()
        self._dirty = False

    def row(self, values: list[str]) -> None:
        self._fh.write(",".join(values) + "\n")
        self._dirty = True
        self.tick()

    def tick(self) -> None:
        now = time.monotonic()
        if self._dirty and now - self._flushed >= FLUSH_S:
            self._fh.flush()
            self._flushed, self._dirty = now, False

    def close(self) -> None:
        self._fh.close()


def read_run_log(path: Path) -> dict[str, Array]:
    """The run log as columns; a partial last line (a process killed mid-write) is dropped."""
    text = path.read_text(encoding="ascii", errors="replace")
    lines = text.split("\n")
    header = lines[0].split(",")
    rows = []
    for line in lines[1:-1]:  # the last piece is "" or a line cut mid-write (even mid-number): never used
        parts = line.split(",")
        if len(parts) != len(header):
            continue  # the cut last line (or an empty one)
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            continue
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


# ------------------------------------------------------------------------------------------------ fin monitor
FIN_RESIDUAL_TAU_S = 1.0
FIN_RESIDUAL_LIMIT_RAD_S = (0.006, 0.015)
"""Filtered |measured - predicted| pitch / yaw rate beyond which the stern plane / rudder is reported."""
FIN_FAULT_HOLD_S = 2.0
FIN_SETTLE_S = 2.0
"""The monitor only listens after the controller has been engaged this long (vehicle time): the first seconds
after arming or a hand-over carry estimator and actuator transients that look like a fin not following."""
FIN_MIN_SPEED_M_S = 0.8
"""Below this forward speed the fins have too little authority for a residual to mean anything."""


class FinMonitor:
    """Detects a fin that does not follow its command: the EKF predicts the pitch and yaw rates from the commands
    it believes applied, so a jammed stern plane or rudder leaves a persistent one-step gyro residual (measured
    minus predicted). Each residual is low-passed (FIN_RESIDUAL_TAU_S); beyond its limit for FIN_FAULT_HOLD_S of
    vehicle time the fin is reported once (and again only after the residual has come back under half the limit)."""

    NAMES = ("stern plane", "rudder")

    def __init__(self) -> None:
        self._residual = [0.0, 0.0]  # floats: on the lockstep's critical path, cheaper than a numpy pair
        self._over_s = [0.0, 0.0]
        self._engaged_s = 0.0
        self.reported = [False, False]

    @property
    def residual(self) -> Array:
        """The low-passed residuals [q, r] (rad/s), a copy."""
        return np.array(self._residual)

    def observe(self, residual_q_rad_s: float, residual_r_rad_s: float, dt: float, active: bool) -> str | None:
        """Feed one gyro residual (measured minus predicted pitch and yaw rate, rad/s) over dt; returns a fault
        text when one is newly detected. ``active``: the controller is engaged and the vehicle above
        FIN_MIN_SPEED_M_S."""
        finite = math.isfinite(residual_q_rad_s) and math.isfinite(residual_r_rad_s)
        if not (active and 0 < dt <= MAX_PREDICT_DT_S and finite):
            self._over_s = [0.0, 0.0]
            self._engaged_s = 0.0
            return None
        self._engaged_s += dt
        if self._engaged_s < FIN_SETTLE_S:
            self._residual = [0.0, 0.0]
            return None
        a = min(1.0, dt / FIN_RESIDUAL_TAU_S)
        res = self._residual
        res[0] += a * (residual_q_rad_s - res[0])
        res[1] += a * (residual_r_rad_s - res[1])
        out = None
        for i, limit in enumerate(FIN_RESIDUAL_LIMIT_RAD_S):
            level = abs(res[i])
            self._over_s[i] = self._over_s[i] + dt if level > limit else 0.0
            if self._over_s[i] >= FIN_FAULT_HOLD_S and not self.reported[i]:
                self.reported[i] = True
                out = f"fault: {self.NAMES[i]} not responding"
            elif self.reported[i] and level < 0.5 * limit:
                self.reported[i] = False
        return out


# ------------------------------------------------------------------------------------------------ the core
@dataclass
class AppConfig:
    """How the autopilot runs (from argv)."""

    vehicle: Vehicle
    """The controller's and the EKF's model of the vehicle."""
    params: ParamTable
    """Initial parameters (CTRL_KIND selects the controller)."""
    sysid: int = 1
    compid: int = mav.MAV_COMP_ID_AUTOPILOT1
    realtime: bool = False
    """Real-time vehicle link (enables the wall-clock sensor-stale failsafe)."""
    telemetry_clock: Literal["wall", "vehicle"] = "wall"
    """Clock pacing the 10 Hz streams: wall (a GCS at human speed) or vehicle time (lockstep scripts)."""
    inject_solver_failure_every: int = 0
    """Debug: every Nth QP solve reports FAILED (0: never), to exercise the MPC fallback."""
    inject_deadline_overrun_every: int = 0
    """Debug: every Nth QP solve overruns the MPC deadline (0: never; sets a deadline of INJECTED_DEADLINE_US
    if the settings have none), to exercise the overrun fallback (REMUS_MPC_STATUS DEADLINE_OVERRUN)."""
    log_path: Path | None = None
    """Run log CSV (RUN_LOG_COLUMNS), appended, flushed at least once per second of wall time."""
    link_warning: str | None = None
    """Sent by STATUSTEXT WARNING at start and to the first GCS heard (e.g. an unsigned link open to the network)."""
    vehicle_spin_s: float = 0.0
    """Lockstep only: busy-poll the vehicle link up to this long before sleeping (0: never; costs a core)."""


@dataclass
class _Stream:
    interval_s: float
    default_s: float
    due: float = 0.0


@dataclass
class _Step:
    """The answer already given for one HIL_SENSOR time (duplicates are re-answered, never re-stepped)."""

    time_usec: int
    armed: bool
    actuator: Message


@dataclass
class _Frames:
    attitude: Message | None = None
    dvl: Message | None = None


@dataclass
class Failsafes:
    setpoint: bool = False
    sensors: bool = False
    estimator: bool = False
    link: bool = False

    @property
    def any(self) -> bool:
        return self.setpoint or self.sensors or self.estimator or self.link


@dataclass
class Counters:
    steps: int = 0
    duplicates: int = 0
    gaps: int = 0
    restarts: int = 0
    fallbacks: int = 0
    rejected_setpoints: int = 0
    late_setpoints: int = 0
    """REMUS_TIMED_SETPOINTs that arrived, while armed, after their vehicle time had come (applied at once)."""
    rejected_commands: int = 0
    rejected_params: int = 0
    foreign: int = 0
    """Control messages from a GCS other than the one that armed the vehicle."""
    invalid_frames: int = 0
    invalid_sensors: int = 0
    """Sensor frames with a non-finite value (dropped before the EKF)."""
    handler_errors: int = 0
    """Inbound messages whose handling raised (dropped; a bug, but never a crash)."""
    actuator_guard: int = 0
    """REMUS_ACTUATOR commands clipped to the limits or with a non-finite value replaced by neutral."""
    status: deque[str] = field(default_factory=lambda: deque(maxlen=STATUS_HISTORY))
    """The last STATUSTEXTs sent (bounded: a long run must not grow memory)."""

    @property
    def rejected_inputs(self) -> int:
        return self.rejected_setpoints + self.rejected_commands + self.rejected_params + self.foreign


class Autopilot:
    """The control core plus the GCS protocol. `run(stop)` loops until `stop()` is True."""

    def __init__(self, cfg: AppConfig, gcs: mav.Connection, link: VehicleLink) -> None:
        self.cfg, self.gcs, self.link = cfg, gcs, link
        self.params = cfg.params
        self.ekf = Estimator(cfg.vehicle, EkfSettings())
        self.ctrl: Supervisor = self._build()
        self.armed = False
        self.mode = MODE_MANUAL
        self.ref = np.array([DEFAULT_SPEED_M_S, 0.0, 0.0])
        self.u_last = np.zeros(3)
        self._thrust_applied = 0.0
        self.tick: Tick = Tick(u=np.zeros(3), mode=Mode.NONE)
        self.fs = Failsafes()
        self.count = Counters()
        self._frames = _Frames()
        self._last_step: _Step | None = None
        self._t_vehicle_usec: int | None = None
        self._step_usec = 10_000
        """Vehicle time between the last two sensor steps (µs): the dt the next predict is prepared for."""
        self._last_setpoint_s = 0.0
        self._timed: deque[tuple[int, float, float, float, tuple[int, int]]] = deque()
        """Pending REMUS_TIMED_SETPOINTs (time_usec, u, q, r, sender), in time order."""
        self._timed_applied_usec: int | None = None
        """time_usec of the last timed setpoint that took effect: anything not newer is stale (a duplicate)."""
        self._ekf_needs_init = True
        self._link_up = False
        self._sensor_wall = time.monotonic()
        self._hello_wall = 0.0
        self._hello_seq = 0
        self._heard_vehicle = False
        self.owner: tuple[int, int] | None = None
        """The GCS (sysid, compid) that armed the vehicle: the only one whose control messages count until disarm."""
        self._reject_wall = -math.inf
        self._reject_pending = 0
        self._signing_seen = 0
        self._gcs_heard = False
        self._log = RunLogWriter(cfg.log_path) if cfg.log_path is not None else None
        self.fins = FinMonitor()
        self._notifier = SystemdNotifier()  # no-op unless run by systemd (Type=notify, WatchdogSec=)
        self._streams = {
            "HEARTBEAT": _Stream(1.0, 1.0),
            "SYS_STATUS": _Stream(1.0, 1.0),
            "ATTITUDE": _Stream(0.1, 0.1),
            "LOCAL_POSITION_NED": _Stream(0.1, 0.1),
            "ODOMETRY": _Stream(0.1, 0.1),
            "SERVO_OUTPUT_RAW": _Stream(0.1, 0.1),
            "ACTUATOR_OUTPUT_STATUS": _Stream(0.1, 0.1),
            "REMUS_MPC_STATUS": _Stream(0.1, 0.1),
        }

    def warm_up(self) -> None:
        """Compile the JIT kernels (EKF, MPC) before the links carry traffic; the state is reset afterwards."""
        x = np.zeros(12)
        x[U] = 1.0
        self.ekf.reset(x)
        self.ekf.prepare_predict(np.zeros(3), 0.01)
        self.ekf.predict(np.zeros(3), 0.01)
        self.ekf.update({Sensor.GYRO: x[P : R + 1], Sensor.DEPTH: 0.0, Sensor.ATTITUDE: np.zeros(3)})
        self.ekf.reset()
        self.ctrl.reset(np.zeros(3))
        for _ in range(2):
            self.ctrl.step(x, np.array([1.0, 0.0, 0.0]))
        self.ctrl.reset(np.zeros(3))

    # ---------------------------------------------------------------- loop
    def run(self, stop: Callable[[], bool]) -> None:
        if self.cfg.link_warning:
            self.statustext(mav.MAV_SEVERITY_WARNING, self.cfg.link_warning)
        self._send_hello()
        self._notifier.ready()  # both links open, JIT warm: serving (waiting for the vehicle is not a hang)
        while not stop():
            # Busy-poll only while the vehicle is stepping (a frame within SPIN_IDLE_S): not while it is gone.
            spin = self.cfg.vehicle_spin_s if time.monotonic() - self._sensor_wall < SPIN_IDLE_S else 0.0
            for m in self.link.poll(0.002, spin):
                self.on_vehicle(m)
            for m in self.gcs.poll(0.0):
                self.on_gcs(m)
            self._housekeeping(time.monotonic())
            self._notifier.ping()  # rate-limited; a hung loop stops pinging and systemd restarts the service
        self._notifier.stopping()

    def _housekeeping(self, wall: float) -> None:
        if not self._heard_vehicle and wall - self._hello_wall >= HELLO_PERIOD_S:
            self._send_hello()
        alive = self.link.peer_alive()
        lost = (alive is False and self._link_up) or (
            alive is None and self._link_up and wall - self._sensor_wall > LINK_DOWN_WALL_S
        )
        if lost and not self.fs.link:
            self.fs.link = True
            self._link_up = False
            self._heard_vehicle = False  # say HELLO again: a restarted SITL waits for one
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "vehicle link lost")
        stale = self.cfg.realtime and self._link_up and wall - self._sensor_wall > self.params["FS_SENS_TIMEOUT"]
        if stale and not self.fs.sensors:
            self.fs.sensors = True
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "failsafe: sensors stale")
        self._report_rejections(wall)
        if self._log is not None:
            self._log.tick()
        self._stream_due("HEARTBEAT", wall)
        if self.cfg.telemetry_clock == "wall":
            self._send_streams(wall)

    def signing_rejections(self) -> int:
        """GCS-link frames dropped by signing: unsigned (not allowed), wrongly signed or replayed."""
        c = self.gcs.codec
        return c.unsigned_rejected + c.bad_signatures

    def _reject(self, text: str) -> None:
        """Announce a rejected input by STATUSTEXT, at most one per REJECT_TEXT_PERIOD_S (the rest are summed)."""
        wall = time.monotonic()
        if wall - self._reject_wall >= REJECT_TEXT_PERIOD_S:
            self._reject_wall = wall
            self.statustext(mav.MAV_SEVERITY_WARNING, text)
        else:
            self._reject_pending += 1

    def _report_rejections(self, wall: float) -> None:
        if wall - self._reject_wall < REJECT_TEXT_PERIOD_S:
            return
        n_sig = self.signing_rejections()
        if n_sig > self._signing_seen:
            self._reject_wall = wall
            self.statustext(mav.MAV_SEVERITY_WARNING, f"signing: {n_sig - self._signing_seen} frames rejected")
            self._signing_seen = n_sig
        elif self._reject_pending:
            self._reject_wall = wall
            self.statustext(mav.MAV_SEVERITY_WARNING, f"{self._reject_pending} more inputs rejected")
            self._reject_pending = 0

    def _stream_due(self, name: str, now: float) -> None:
        if self._take_due(name, now):
            self.send_message(name)

    def _take_due(self, name: str, now: float) -> bool:
        """True when stream `name` is due at `now` (its clock's time, s); it is then scheduled for its next slot."""
        s = self._streams[name]
        if now < s.due - 2 * s.interval_s:
            s.due = now  # the clock went back (vehicle restart)
        if s.interval_s <= 0 or now < s.due:
            return False
        s.due = max(s.due + s.interval_s, now) if s.due > 0 else now + s.interval_s
        return True

    def _send_streams(self, now: float) -> None:
        """The telemetry streams (all but HEARTBEAT) due at `now`, in one datagram: one write, so one wake-up of
        the ground station instead of one per message (a GCS parses every frame of a datagram)."""
        due = [name for name in self._streams if name != "HEARTBEAT" and self._take_due(name, now)]
        if len(due) == 1:
            self.send_message(due[0])
        elif due:
            try:
                self.gcs.send_many([getattr(self, f"_msg_{name.lower()}")() for name in due])
            except ValueError:  # a field out of its wire range (a bug): one by one, so only that one is lost
                for name in due:
                    self.send_message(name)

    def _send_hello(self) -> None:
        self._hello_wall = time.monotonic()
        t = self._t_vehicle_usec or 0
        self.link.send(
            mav.message(
                "REMUS_SIM_CONTROL",
                time_usec=t,
                step=t // 10_000,
                command=mav.REMUS_SIM_COMMAND_HELLO,
                seq=self._hello_seq,
            )
        )
        self._hello_seq += 1

    # ---------------------------------------------------------------- vehicle side
    def on_vehicle(self, m: Message) -> None:
        try:
            self._on_vehicle(m)
        except Exception as exc:  # a malformed frame must never stop the loop: count, report, drop
            self.count.handler_errors += 1
            self._reject(f"vehicle {mav.msg_type(m)} dropped: {type(exc).__name__}"[:50])

    def _on_vehicle(self, m: Message) -> None:
        kind = mav.msg_type(m)
        if kind == "REMUS_SIM_CONTROL":
            if m.command == mav.REMUS_SIM_COMMAND_HELLO_ACK:
                self._heard_vehicle = True
            elif m.command == mav.REMUS_SIM_COMMAND_RESET:
                self._restart("vehicle reset")
            return
        if kind not in _SENSOR_TYPES:
            return
        self._heard_vehicle = True
        if kind == "ATTITUDE":
            ok = _finite(m.roll, m.pitch, m.yaw)
            self._frames.attitude = m if ok else None
        elif kind == "REMUS_DVL":
            ok = int(m.valid) != 1 or _finite(m.vx, m.vy, m.vz)
            self._frames.dvl = m if ok else None
        else:
            ok = _finite(m.xgyro, m.ygyro, m.zgyro, m.abs_pressure)
            self.on_hil_sensor(m)  # a non-finite gyro or pressure is skipped by the EKF; the step is still answered
        if not ok:
            self.count.invalid_sensors += 1

    def on_hil_sensor(self, m: Message) -> None:
        self._sensor_wall = time.monotonic()
        if not self._link_up:
            self._link_up = True
            self.fs.link = False
            self.statustext(mav.MAV_SEVERITY_INFO, "vehicle link up")
        if self.fs.sensors:
            self.fs.sensors = False
            self.statustext(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: sensors back")
        t_usec = int(m.time_usec)
        last = self._last_step
        if last is not None and t_usec == last.time_usec:
            self.count.duplicates += 1
            if last.armed == self.armed:
                self.link.send(last.actuator)
                return
            # Armed or disarmed since: answer again (a disarmed answer stepped no controller, so none steps twice).
        elif last is not None and t_usec < last.time_usec:
            self._restart("vehicle time went back")
        self._step(m, t_usec)

    def _restart(self, why: str) -> None:
        self.count.restarts += 1
        self._last_step = None
        self._t_vehicle_usec = None
        self._ekf_needs_init = True
        self.u_last = np.zeros(3)
        self.ctrl.reset(self.u_last)
        self._cancel_timed("vehicle clock restarted")
        self._timed_applied_usec = None
        self.statustext(mav.MAV_SEVERITY_WARNING, f"peer restart: {why}")

    def _step(self, m: Message | None, t_usec: int) -> None:
        t_s = t_usec * 1e-6
        prev = self._t_vehicle_usec
        fresh = prev is None or t_usec > prev
        if fresh and m is not None:
            if prev is not None and t_usec - prev > 10_000:
                self.count.gaps += 1
            if prev is not None and t_usec > prev:
                self._step_usec = t_usec - prev
            self._estimate(m, t_usec, prev)
            self._t_vehicle_usec = t_usec
            self._apply_timed_setpoints(t_usec)
            self._check_setpoint_timeout(t_s)
        u, armed_cmd = np.zeros(3), False
        # A repeated time steps the controller only if the earlier answer did not (it was disarmed).
        first_armed_answer = fresh or (self._last_step is not None and not self._last_step.armed)
        if self.armed and first_armed_answer and not (self.fs.estimator or self.fs.sensors):
            ref = self.ref.copy()
            if self.fs.setpoint:
                ref[1:] = 0.0
            tick = self.ctrl.step(self.ekf.x, ref)
            self.tick = tick
            if tick.fallback:
                self.count.fallbacks += 1
            u, armed_cmd = np.asarray(tick.u, dtype=float), True
        else:
            self.tick = Tick(u=np.zeros(3), mode=Mode.NONE)
        if not armed_cmd and self.armed:
            self.ctrl.reset(np.zeros(3))
        u = self._guard(u)
        self.u_last = u
        act = mav.message(
            "REMUS_ACTUATOR",
            time_usec=t_usec,
            step=(t_usec // 10_000) & 0xFFFFFFFF,
            stern_rad=float(u[0]),
            rudder_rad=float(u[1]),
            thrust_n=float(u[2]),
            armed=int(armed_cmd),
        )
        self.link.send(act)
        self._last_step = _Step(t_usec, self.armed, act)
        self.count.steps += 1
        # Everything below is off the lockstep's critical path: the vehicle is already integrating the step.
        self._predict_ahead()
        if self._log is not None and fresh:
            self._log_row(t_s, u, armed_cmd)
        if self.cfg.telemetry_clock == "vehicle" and fresh:
            self._send_streams(t_s)

    def _log_row(self, t_s: float, u: Array, armed: bool) -> None:
        assert self._log is not None
        fs = self.fs
        bits = int(fs.setpoint) | int(fs.sensors) << 1 | int(fs.estimator) << 2 | int(fs.link) << 3
        t = self.tick
        vals = [f"{t_s:.4f}", *(f"{v:.9g}" for v in self.ekf.x), *(f"{v:.9g}" for v in self.ref)]
        vals += [*(f"{v:.9g}" for v in u), str(int(armed)), str(int(t.mode)), str(int(t.status)), str(int(t.fallback))]
        self._log.row([*vals, str(bits), *(f"{v:.6g}" for v in self.fins.residual), f"{t.solve_us:.1f}"])

    def close(self) -> None:
        """Close the run log (the links belong to the caller)."""
        if self._log is not None:
            self._log.close()
            self._log = None

    def _guard(self, u: Array) -> Array:
        """The last word before REMUS_ACTUATOR: non-finite -> neutral (0), then clipped to the vehicle's limits.
        Counted when it changed anything (a controller bug or bad input got this far)."""
        lim = self.cfg.vehicle.limits
        fin = lim.fin_max_rad
        raw = [float(v) for v in np.asarray(u, dtype=float).reshape(3)]
        bounds = ((-fin, fin), (-fin, fin), (lim.thrust_min_n, lim.thrust_max_n))
        safe = [min(max(v if math.isfinite(v) else 0.0, lo), hi) for v, (lo, hi) in zip(raw, bounds, strict=True)]
        if safe != raw:  # NaN != 0.0: a replaced non-finite value counts too
            self.count.actuator_guard += 1
            self._reject("actuator command guarded")
        return np.array(safe)

    def _estimate(self, m: Message, t_usec: int, prev: int | None) -> None:
        att, dvl = self._frames.attitude, self._frames.dvl
        att_ok = att is not None and int(att.time_boot_ms) == (t_usec // 1000) & 0xFFFFFFFF
        dvl_ok = dvl is not None and int(dvl.time_usec) == t_usec and int(dvl.valid) == 1
        gyro = np.array([m.xgyro, m.ygyro, m.zgyro], dtype=float)
        depth = (float(m.abs_pressure) - 1013.25) * 100.0 / (1025.0 * 9.81)
        stepped = not self._ekf_needs_init and prev is not None
        if self._ekf_needs_init:
            if not att_ok or att is None:
                return
            x0 = np.zeros(12)
            x0[PHI : PSI + 1] = [att.roll, att.pitch, att.yaw]
            if np.all(np.isfinite(gyro)):
                x0[P : R + 1] = gyro
            if math.isfinite(depth):
                x0[Z] = depth
            if dvl_ok and dvl is not None:
                x0[U : W + 1] = [dvl.vx, dvl.vy, dvl.vz]
            self.ekf.reset(x0)
            self._ekf_needs_init = False
        measurements: dict[Sensor, float | Array] = {Sensor.GYRO: gyro, Sensor.DEPTH: depth}
        if att_ok and att is not None:
            measurements[Sensor.ATTITUDE] = np.array([att.roll, att.pitch, att.yaw], dtype=float)
        if dvl_ok and dvl is not None:
            measurements[Sensor.DVL] = np.array([dvl.vx, dvl.vy, dvl.vz], dtype=float)
        with np.errstate(all="ignore"):  # a diverging filter is reported below, not by numpy warnings
            if stepped and prev is not None:
                dt = (t_usec - prev) * 1e-6
                if dt > MAX_PREDICT_DT_S:  # a jump in vehicle time: start the estimate again from the sensors
                    self._estimator_failed("vehicle time jumped")
                    return
                self._thrust_applied, u_applied = self._applied_input(dt)
                with contextlib.suppress(ValueError):
                    self.ekf.predict(u_applied, dt)  # installs the prediction made ahead when dt and inputs match
                x = self.ekf.x
                active = self.armed and self.tick.mode in (Mode.LPV_MPC, Mode.PID) and float(x[U]) >= FIN_MIN_SPEED_M_S
                fault = self.fins.observe(float(gyro[1] - x[Q]), float(gyro[2] - x[R]), dt, active)
                if fault is not None:
                    self.statustext(mav.MAV_SEVERITY_CRITICAL, fault)
            try:
                self.ekf.update(measurements)  # one filterpy update; each sensor keeps its own model and gate
            except (ValueError, np.linalg.LinAlgError):
                self._estimator_failed("update failed")
                return
        healthy = self.ekf.healthy
        if not healthy:
            self._estimator_failed(str(self.ekf.reason))
        elif self.fs.estimator and not self._ekf_needs_init:
            self.fs.estimator = False
            self.ctrl.reset(self.u_last)
            self.statustext(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: estimator healthy")

    def _applied_input(self, dt: float) -> tuple[float, Array]:
        """The thrust the propeller reaches after dt (s) of the command last sent, and the inputs the EKF predicts
        with. The thruster does not follow its command at once: the first-order lag of the vehicle file (the
        fins' rate limit is the controllers' own per-tick limit, so they need none)."""
        tau = self.cfg.vehicle.limits.thrust_time_constant_s
        stern, rudder, thrust_cmd = self.u_last.tolist()  # floats: the same arithmetic as numpy scalars, cheaper
        thrust = self._thrust_applied + (thrust_cmd - self._thrust_applied) * min(1.0, max(dt, 0.0) / tau)
        return thrust, np.array([stern, rudder, thrust])

    def _predict_ahead(self) -> None:
        """Prepare the EKF predict of the next step, assuming it comes one step period (the last one) later with
        the command just sent: the next HIL_SENSOR then only installs it (a different dt is predicted afresh)."""
        if self._ekf_needs_init or self._t_vehicle_usec is None:
            return
        dt = self._step_usec * 1e-6
        with contextlib.suppress(ValueError), np.errstate(all="ignore"):
            self.ekf.prepare_predict(self._applied_input(dt)[1], dt)

    def _estimator_failed(self, reason: str) -> None:
        self._ekf_needs_init = True
        if not self.fs.estimator:
            self.fs.estimator = True
            self.statustext(mav.MAV_SEVERITY_CRITICAL, f"failsafe: estimator unhealthy: {reason}"[:50])

    def _check_setpoint_timeout(self, t_s: float) -> None:
        if self.armed and not self.fs.setpoint and t_s - self._last_setpoint_s > self.params["FS_SP_TIMEOUT"]:
            self.fs.setpoint = True
            self.statustext(mav.MAV_SEVERITY_CRITICAL, "failsafe: setpoint timeout")

    # ---------------------------------------------------------------- GCS side
    def on_gcs(self, m: Message) -> None:
        kind = mav.msg_type(m)
        if not self._gcs_heard:
            self._gcs_heard = True
            if self.cfg.link_warning:
                self.statustext(mav.MAV_SEVERITY_WARNING, self.cfg.link_warning)
        handler = {
            "COMMAND_LONG": self._on_command,
            "SET_ATTITUDE_TARGET": self._on_setpoint,
            "REMUS_TIMED_SETPOINT": self._on_timed_setpoint,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }.get(kind)
        if handler is None:
            return
        if int(getattr(m, "target_system", 0)) not in (0, self.cfg.sysid):
            return
        if int(getattr(m, "target_component", 0)) not in (0, self.cfg.compid):
            return
        if kind in _CONTROL_MESSAGES and not self._from_owner(m, kind):
            return
        try:
            handler(m)
        except Exception as exc:  # a malformed message must never stop the loop: count, report, drop
            self.count.handler_errors += 1
            self._reject(f"{kind} dropped: {type(exc).__name__}"[:50])

    def _from_owner(self, m: Message, kind: str) -> bool:
        """While armed only the GCS that armed may command, send setpoints or write parameters; any GCS may ask
        for telemetry. A foreign command gets COMMAND_ACK DENIED, a foreign PARAM_SET the unchanged value."""
        src = mav.source(m)
        if self.owner is None or src == self.owner:
            return True
        if kind == "COMMAND_LONG" and int(m.command) in _TELEMETRY_COMMANDS:
            return True
        self.count.foreign += 1
        self._reject(f"ignored GCS {src[0]}/{src[1]}: owner {self.owner[0]}/{self.owner[1]}")
        if kind == "COMMAND_LONG":
            self._ack(m, mav.MAV_RESULT_DENIED)
        elif kind == "PARAM_SET":
            name = str(m.param_id).rstrip("\x00")
            if name in self.params.names:
                self.gcs.send(self._param_value(name))
        return False

    def vehicle_time_s(self) -> float:
        return 0.0 if self._t_vehicle_usec is None else self._t_vehicle_usec * 1e-6

    def _on_setpoint(self, m: Message) -> None:
        q, r = float(m.body_pitch_rate), float(m.body_yaw_rate)
        if int(m.type_mask) not in ACCEPTED_MASKS:
            self.count.rejected_setpoints += 1
            self._reject(f"setpoint ignored: type_mask {int(m.type_mask):#x}")
            return
        if not _finite(*m.q, m.body_roll_rate, q, r, m.thrust):
            self.count.rejected_setpoints += 1
            self._reject("setpoint rejected: non-finite field")
            return
        if max(abs(q), abs(r)) > MAX_RATE_RAD_S:
            self.count.rejected_setpoints += 1
            self._reject("setpoint rejected: rate out of envelope")
            return
        self._cancel_timed("live setpoint")
        self.ref[1], self.ref[2] = q, r
        self._setpoint_received(self.vehicle_time_s())

    def _setpoint_received(self, t_s: float) -> None:
        """A rate setpoint took effect at vehicle time t_s: the setpoint timeout restarts from there."""
        self._last_setpoint_s = t_s
        if self.fs.setpoint:
            self.fs.setpoint = False
            self.statustext(mav.MAV_SEVERITY_NOTICE, "failsafe cleared: setpoint received")

    def _on_timed_setpoint(self, m: Message) -> None:
        """Hold a REMUS_TIMED_SETPOINT until the vehicle clock reaches its time_usec (wire spec: timed setpoints).
        Same envelope as the live setpoints; one for a time already held replaces it; one not newer than the
        last that took effect is a stale duplicate and dropped; one whose time has come takes effect at once
        (counted late while armed)."""
        t_usec, u, q, r = int(m.time_usec), float(m.speed_m_s), float(m.pitch_rate_rad_s), float(m.yaw_rate_rad_s)
        timed = self._timed
        held = any(e[0] == t_usec for e in timed) if timed and t_usec <= timed[-1][0] else False
        why = None
        if not _finite(u, q, r):
            why = "non-finite field"
        elif not (0.0 <= u <= MAX_SPEED_M_S and max(abs(q), abs(r)) <= MAX_RATE_RAD_S):
            why = "out of envelope"
        elif t_usec > (self._t_vehicle_usec or 0) + MAX_TIMED_AHEAD_S * 1e6:
            why = f"more than {MAX_TIMED_AHEAD_S:.0f} s ahead of the vehicle clock"
        elif len(timed) >= MAX_TIMED_SETPOINTS and not held:
            why = "schedule full"
        if why is not None:
            self.count.rejected_setpoints += 1
            self._reject(f"timed setpoint rejected: {why}")
            return
        if self._timed_applied_usec is not None and t_usec <= self._timed_applied_usec:
            return  # a duplicate (or reordered frame) of one already in effect or superseded: harmless
        now = self._t_vehicle_usec
        if now is not None and t_usec <= now:  # due already: in force from now on
            if self.armed:  # (before arming, the profile's first setpoint is due at the vehicle's t = 0)
                self.count.late_setpoints += 1
                self._reject("timed setpoint arrived late")
            self._timed_applied_usec = t_usec
            self.ref[:] = (u, q, r)
            self._setpoint_received(now * 1e-6)
            return
        entry = (t_usec, u, q, r, mav.source(m))
        if not timed or t_usec > timed[-1][0]:
            timed.append(entry)  # the usual case: a profile sent in time order
            return
        items = sorted([e for e in timed if e[0] != t_usec] + [entry], key=lambda e: e[0])
        timed.clear()
        timed.extend(items)

    def _apply_timed_setpoints(self, t_usec: int) -> None:
        """Every held timed setpoint due by vehicle time t_usec takes effect now, in time order."""
        timed = self._timed
        while timed and timed[0][0] <= t_usec:
            due, u, q, r, _src = timed.popleft()
            self._timed_applied_usec = due
            self.ref[:] = (u, q, r)
            self._setpoint_received(due * 1e-6)

    def _keep_timed_from(self, owner: tuple[int, int]) -> None:
        """On arming: timed setpoints queued by another GCS while disarmed are dropped (the owner rule)."""
        kept = [e for e in self._timed if e[4] == owner]
        if len(kept) != len(self._timed):
            self._timed.clear()
            self._timed.extend(kept)
            self.statustext(mav.MAV_SEVERITY_NOTICE, "timed setpoints of other GCSs dropped at arming")

    def _cancel_timed(self, why: str) -> None:
        if self._timed:
            self._timed.clear()
            self.statustext(mav.MAV_SEVERITY_NOTICE, f"timed setpoints cancelled: {why}")

    def _ack(self, m: Message, result: int) -> None:
        src_sys, src_comp = mav.source(m)
        self.gcs.send(
            mav.message(
                "COMMAND_ACK",
                command=int(m.command),
                result=result,
                progress=0,
                result_param2=0,
                target_system=src_sys,
                target_component=src_comp,
            )
        )

    def _on_command(self, m: Message) -> None:
        cmd = int(m.command)
        params = [float(getattr(m, f"param{i}")) for i in range(1, 8)]
        if not _finite(*params):
            self.count.rejected_commands += 1
            self._reject(f"command {cmd} denied: non-finite param")
            self._ack(m, mav.MAV_RESULT_DENIED)
            return
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm(params[0] >= 0.5, params[1] == FORCE_MAGIC)
            if result == mav.MAV_RESULT_ACCEPTED:
                self.owner = mav.source(m) if self.armed else None
                if self.owner is not None:
                    self._keep_timed_from(self.owner)
            self._ack(m, result)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            ok = int(m.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and int(m.param2) in MODES
            if ok and self.mode != int(m.param2):
                self.mode = int(m.param2)
                self.statustext(mav.MAV_SEVERITY_INFO, f"mode {MODES[self.mode]}")
            self._ack(m, mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED)
        elif cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            speed = float(m.param2)
            if speed == -1.0:
                self._ack(m, mav.MAV_RESULT_ACCEPTED)
            elif speed == -2.0 or (math.isfinite(speed) and 0.0 <= speed <= MAX_SPEED_M_S):
                self._cancel_timed("live speed setpoint")
                self.ref[0] = DEFAULT_SPEED_M_S if speed == -2.0 else speed
                self._ack(m, mav.MAV_RESULT_ACCEPTED)
            else:
                self.count.rejected_commands += 1
                self._ack(m, mav.MAV_RESULT_DENIED)
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = mav.msg_name(int(m.param1))
            stream = self._streams.get(name or "")
            if stream is None:
                self._ack(m, mav.MAV_RESULT_UNSUPPORTED)
                return
            us = float(m.param2)
            if name == "HEARTBEAT" and us < 0:
                self._ack(m, mav.MAV_RESULT_DENIED)  # the heartbeat is what tells a GCS we are alive
                return
            # Streams faster than MIN_STREAM_INTERVAL_S would only load the loop: raised to it.
            stream.interval_s = (
                stream.default_s if us == 0 else (-1.0 if us < 0 else max(us * 1e-6, MIN_STREAM_INTERVAL_S))
            )
            stream.due = 0.0
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
        elif cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(m, mav.MAV_RESULT_ACCEPTED)
            self.send_message("AUTOPILOT_VERSION")
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            name = mav.msg_name(int(m.param1))
            if name in self._streams or name in _ON_REQUEST:
                self._ack(m, mav.MAV_RESULT_ACCEPTED)
                self.send_message(name or "")
            else:
                self._ack(m, mav.MAV_RESULT_UNSUPPORTED)
        else:
            self._ack(m, mav.MAV_RESULT_UNSUPPORTED)

    def _arm(self, arm: bool, force: bool) -> int:
        if arm == self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if arm and not force and (not self._link_up or self._ekf_needs_init or self.fs.estimator):
            self.statustext(mav.MAV_SEVERITY_WARNING, "arming refused: vehicle link or EKF not ready")
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        self.armed = arm
        if arm:  # the command in force: what was sent, at least the trim thrust of the estimated speed (as in-process)
            u_est = float(self.ekf.x[U])
            trim = trim_thrust_n(self.cfg.vehicle, u_est) if math.isfinite(u_est) else 0.0
            self.ctrl.reset(np.array([*self.u_last[:2], max(float(self.u_last[2]), trim)]))
            self._last_setpoint_s = self.vehicle_time_s()
            self.statustext(mav.MAV_SEVERITY_INFO, "armed")
            self.statustext(mav.MAV_SEVERITY_INFO, f"controller {self.params.kind.value} engaged")
        else:
            self.fs.setpoint = False
            self._cancel_timed("disarmed")
            self.statustext(mav.MAV_SEVERITY_INFO, "disarmed")
        # Answer the step in hand again with the new arming state: a vehicle holding for arming moves on now.
        last = self._last_step
        if last is not None and self._t_vehicle_usec is not None:
            self._step(None, last.time_usec)
        return mav.MAV_RESULT_ACCEPTED

    # ---------------------------------------------------------------- parameters
    def _param_value(self, name: str) -> Message:
        return mav.message(
            "PARAM_VALUE",
            param_id=name,
            param_value=self.params[name],
            param_type=mav.MAV_PARAM_TYPE_REAL32,
            param_count=len(self.params),
            param_index=self.params.index(name),
        )

    def _on_param_list(self, _m: Message) -> None:
        for name in self.params.names:
            self.gcs.send(self._param_value(name))

    def _on_param_read(self, m: Message) -> None:
        idx = int(m.param_index)
        names = self.params.names
        if idx >= 0:
            if idx < len(names):
                self.gcs.send(self._param_value(names[idx]))
            return
        name = str(m.param_id).rstrip("\x00")
        if name in names:
            self.gcs.send(self._param_value(name))

    def _on_param_set(self, m: Message) -> None:
        name = str(m.param_id).rstrip("\x00")
        if name not in self.params.names:
            self.count.rejected_params += 1
            self._reject(f"unknown parameter {name!r}"[:50])
            return
        if int(m.param_type) != mav.MAV_PARAM_TYPE_REAL32:
            self.count.rejected_params += 1
            self._reject(f"{name}: param_type {int(m.param_type)} is not REAL32"[:50])
            self.gcs.send(self._param_value(name))
            return
        try:
            old_kind = self.params.kind
            changed = self.params[name] != self.params.set(name, float(m.param_value))
        except ParamError as exc:
            self.count.rejected_params += 1
            self._reject(str(exc)[:50])
        else:
            if changed and name in CONTROLLER_PARAMS:
                self.ctrl = self._build()
                self.ctrl.reset(self.u_last)
                if self.params.kind != old_kind:
                    self.statustext(mav.MAV_SEVERITY_INFO, f"controller {self.params.kind.value} engaged")
        self.gcs.send(self._param_value(name))

    def _build(self) -> Supervisor:
        ov = self.params.controller_overrides()
        ctrl = build_controller(self.params.kind, self.cfg.vehicle, ov)
        every = self.cfg.inject_solver_failure_every
        if every > 0 and isinstance(ctrl.main, MpcController):
            mpc = ctrl.main.mpc
            mpc.wrap_solver(lambda inner: FailingSolver(inner, every))  # debug fault injection only
        slow = self.cfg.inject_deadline_overrun_every
        if slow > 0 and isinstance(ctrl.main, MpcController):
            mpc = ctrl.main.mpc
            if mpc.settings.deadline_us is None:
                mpc.settings = replace(mpc.settings, deadline_us=INJECTED_DEADLINE_US)
            assert mpc.settings.deadline_us is not None
            budget = mpc.settings.deadline_us
            mpc.wrap_solver(lambda inner: SlowSolver(inner, slow, budget))  # debug fault injection only
        return ctrl

    # ---------------------------------------------------------------- telemetry
    def statustext(self, severity: int, text: str) -> None:
        self.count.status.append(text)
        self.gcs.send(mav.message("STATUSTEXT", severity=severity, text=text[:50], id=0, chunk_seq=0))

    def send_message(self, name: str) -> None:
        build = getattr(self, f"_msg_{name.lower()}")
        try:
            self.gcs.send(build())
        except ValueError as exc:  # a field out of its wire range (a bug): never let telemetry stop the loop
            self.count.handler_errors += 1
            self._reject(f"{name} not sent: {exc}"[:50])

    def _t_usec(self) -> int:
        """Vehicle time as the exact integer received (µs), 0 before the first sensor frame."""
        return self._t_vehicle_usec or 0

    def _on_ftp(self, m: Message) -> None:
        """No MAVLink FTP here (AUTOPILOT_VERSION does not advertise it): every request gets a NAK at once, so a
        ground station that tries FTP first (MAVProxy's parameter download) falls back to the parameter protocol
        instead of waiting for its timeout. Opens are refused with FileNotFound, anything else UnknownCommand."""
        req = list(m.payload)
        opcode = req[3]
        if opcode in (_FTP_ACK, _FTP_NAK):
            return  # replies are never answered
        seq = (req[0] | req[1] << 8) + 1 & 0xFFFF
        error = _FTP_ERR_FILE_NOT_FOUND if opcode in _FTP_OPEN_OPCODES else _FTP_ERR_UNKNOWN_COMMAND
        payload = [seq & 0xFF, seq >> 8, req[2], _FTP_NAK, 1, opcode, 0, 0, 0, 0, 0, 0, error]
        src_sys, src_comp = mav.source(m)
        self.gcs.send(
            mav.message(
                "FILE_TRANSFER_PROTOCOL",
                target_network=0,
                target_system=src_sys,
                target_component=src_comp,
                payload=payload + [0] * (251 - len(payload)),
            )
        )

    def _msg_autopilot_version(self) -> Message:
        major, minor, patch = VERSION
        return mav.message(
            "AUTOPILOT_VERSION",
            capabilities=_CAPABILITIES,
            flight_sw_version=major << 24 | minor << 16 | patch << 8,  # type byte 0: FIRMWARE_VERSION_TYPE_DEV
            middleware_sw_version=0,
            os_sw_version=0,
            board_version=0,
            flight_custom_version=[0] * 8,
            middleware_custom_version=[0] * 8,
            os_custom_version=[0] * 8,
            vendor_id=0,
            product_id=0,
            uid=self.cfg.sysid,
        )

    def _msg_heartbeat(self) -> Message:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        status = (
            mav.MAV_STATE_CRITICAL if self.fs.any else (mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY)
        )
        return mav.message(
            "HEARTBEAT",
            type=mav.MAV_TYPE_SUBMARINE,
            autopilot=mav.MAV_AUTOPILOT_GENERIC,
            base_mode=base,
            custom_mode=self.mode,
            system_status=status,
            mavlink_version=3,
        )

    def _msg_sys_status(self) -> Message:
        healthy = _SENSORS if not (self.fs.sensors or self.fs.link) else 0
        if self.fs.estimator:
            healthy &= ~2097152
        return mav.message(
            "SYS_STATUS",
            onboard_control_sensors_present=_SENSORS,
            onboard_control_sensors_enabled=_SENSORS,
            onboard_control_sensors_health=healthy,
            load=min(1000, int(self.tick.solve_us + self.tick.build_us) // 10),  # per mille of a 10 ms step
            voltage_battery=65535,
            current_battery=-1,
            battery_remaining=-1,
            drop_rate_comm=0,
            errors_comm=_u16(self.gcs.codec.bad_frames + self.vehicle_bad_frames()),
            errors_count1=_u16(self.signing_rejections()),
            errors_count2=_u16(self.count.rejected_inputs),
            errors_count3=_u16(self.count.invalid_sensors + self.count.handler_errors),
            errors_count4=_u16(self.count.actuator_guard),
        )

    def vehicle_bad_frames(self) -> int:
        """Malformed, truncated, unknown-id or badly signed frames dropped on the vehicle link (0 if unknown)."""
        codec = getattr(self.link, "codec", None)
        if not isinstance(codec, mav.Codec):
            return 0
        return codec.bad_frames + codec.bad_signatures + codec.unsigned_rejected

    def _msg_attitude(self) -> Message:
        x = self.ekf.x
        return mav.message(
            "ATTITUDE",
            time_boot_ms=(self._t_usec() // 1000) & 0xFFFFFFFF,
            roll=float(x[PHI]),
            pitch=float(x[THETA]),
            yaw=float(x[PSI]),
            rollspeed=float(x[P]),
            pitchspeed=float(x[4]),
            yawspeed=float(x[R]),
        )

    def _msg_local_position_ned(self) -> Message:
        x = self.ekf.x
        v_ned = body_to_ned(x[PHI : PSI + 1]) @ x[U : W + 1]
        return mav.message(
            "LOCAL_POSITION_NED",
            time_boot_ms=(self._t_usec() // 1000) & 0xFFFFFFFF,
            x=float(x[9]),
            y=float(x[10]),
            z=float(x[Z]),
            vx=float(v_ned[0]),
            vy=float(v_ned[1]),
            vz=float(v_ned[2]),
        )

    def _msg_odometry(self) -> Message:
        """The EKF's estimate with its covariance: pose in LOCAL_NED, velocities in BODY_FRD (the filter's own)."""
        x, Pm = self.ekf.x, self.ekf.P
        half = 0.5 * x[PHI : PSI + 1]
        cr, cp, cy = np.cos(half)
        sr, sp, sy = np.sin(half)
        quat = [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
        pose_idx, vel_idx = [9, 10, Z, PHI, THETA, PSI], [U, 1, W, P, 4, R]

        def upper(idx: list[int]) -> list[float]:  # row-major upper-right triangle of the 6x6 block (21)
            return [float(Pm[idx[i], idx[j]]) for i in range(6) for j in range(i, 6)]

        return mav.message(
            "ODOMETRY",
            time_usec=self._t_usec(),
            frame_id=mav.MAV_FRAME_LOCAL_NED,
            child_frame_id=mav.MAV_FRAME_BODY_FRD,
            x=float(x[9]),
            y=float(x[10]),
            z=float(x[Z]),
            q=[float(v) for v in quat],
            vx=float(x[U]),
            vy=float(x[1]),
            vz=float(x[W]),
            rollspeed=float(x[P]),
            pitchspeed=float(x[4]),
            yawspeed=float(x[R]),
            pose_covariance=upper(pose_idx),
            velocity_covariance=upper(vel_idx),
            reset_counter=0,
            estimator_type=8,  # MAV_ESTIMATOR_TYPE_AUTOPILOT
            quality=100 if self.ekf.healthy else 0,
        )

    def _msg_servo_output_raw(self) -> Message:
        lim = self.cfg.vehicle.limits
        fin = lim.fin_max_rad
        u = self.u_last
        thrust = 1000 + 1000 * (u[2] - lim.thrust_min_n) / (lim.thrust_max_n - lim.thrust_min_n)
        servos = [1500 + 500 * u[0] / fin, 1500 + 500 * u[1] / fin, thrust] + [0.0] * 13
        fields = {f"servo{i + 1}_raw": int(min(max(round(v), 0), 65535)) for i, v in enumerate(servos)}
        return mav.message("SERVO_OUTPUT_RAW", time_usec=self._t_usec() & 0xFFFFFFFF, port=0, **fields)

    def _msg_actuator_output_status(self) -> Message:
        act = [float(v) for v in self.u_last] + [0.0] * 29
        return mav.message("ACTUATOR_OUTPUT_STATUS", time_usec=self._t_usec(), active=0b111, actuator=act)

    def _msg_remus_mpc_status(self) -> Message:
        t = self.tick
        return mav.message(
            "REMUS_MPC_STATUS",
            time_usec=self._t_usec(),
            solve_time_us=int(min(t.solve_us, 2**32 - 1)),
            qp_iterations=int(min(t.iterations, 65535)),
            solver_status=int(t.status if t.mode != Mode.NONE else Status.NOT_RUN),
            cost=float(t.cost),
            active_constraints=int(min(t.active_constraints, 65535)),
            fallback_count=self.count.fallbacks,
            controller=int(t.mode),
        )


def _finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def _u16(n: int) -> int:
    return min(max(n, 0), 65535)


def body_to_ned(euler_rad: Array) -> Array:
    """Rotation J1(eta2) body FRD -> NED for ZYX Euler angles (Fossen eq. 2.18)."""
    phi, theta, psi = (float(a) for a in euler_rad)
    cf, sf, ct, st, cp, sp = (
        math.cos(phi),
        math.sin(phi),
        math.cos(theta),
        math.sin(theta),
        math.cos(psi),
        math.sin(psi),
    )
    return np.array(
        [
            [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
            [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
            [-st, ct * sf, ct * cf],
        ]
    )
