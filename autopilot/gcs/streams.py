"""Telemetry streams: one small builder per message in a typed registry, and the schedule that paces them.

Each builder reads the vehicle core (and the links' error counters) and returns one message; none sends.
"""

from __future__ import annotations

import importlib.metadata
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from autopilot.control.base import Mode, Status
from autopilot.gcs.mode_messages import current_mode
from autopilot.gcs.position import Origin, geodetic_from_ned, heading_cdeg
from autopilot.gcs.profiles import OFF, StreamProfile
from autopilot.manager.core import VehicleCore
from autopilot.manager.modes import FlightMode
from autopilot.model.kinematics import J1, euler_to_quaternion
from autopilot.model.state import PHI, PSI, THETA, P, Q, R, U, V, W, X, Y, Z
from autopilot.model.vehicle import Limits
from messages import mav, wire
from messages.mav import Message

MIN_STREAM_INTERVAL_S = 0.01
"""Shortest telemetry interval granted by MAV_CMD_SET_MESSAGE_INTERVAL (100 Hz)."""
SENSORS = 1 | 8 | 2097152 | 32768  # MAV_SYS_STATUS 3D_GYRO | ABSOLUTE_PRESSURE | AHRS | MOTOR_OUTPUTS
_AHRS = 2097152
CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
"""What AUTOPILOT_VERSION advertises: parameters (integers bytewise), COMMAND_INT, attitude-target setpoints,
MAVLink 2; no missions. The read-only FTP server (component metadata) is not advertised: a client that sees the
FTP bit may try it for parameters too."""


def _package_version() -> tuple[int, int, int]:
    """(major, minor, patch) of the installed package, (0, 0, 0) when run from an uninstalled source tree."""
    try:
        parts = [*importlib.metadata.version("remus-autopilot").split("."), "0", "0"][:3]
        return int(parts[0]), int(parts[1]), int("".join(ch for ch in parts[2] if ch.isdigit()) or 0)
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return 0, 0, 0


VERSION = _package_version()
"""Flight software version reported in AUTOPILOT_VERSION (major, minor, patch of the package)."""


@dataclass(frozen=True)
class LinkErrors:
    """The links' error counters SYS_STATUS reports."""

    comm: int
    """Malformed or badly signed frames dropped on both links."""
    signing: int
    """GCS-link frames dropped by signing."""


@dataclass(frozen=True)
class StreamContext:
    """What the builders read: the core, the vehicle's limits, our system id, and the links' counters."""

    core: VehicleCore
    limits: Limits
    sysid: int
    link_errors: Callable[[], LinkErrors]
    origin: Origin | None = None
    """Where the NED origin is on the earth (`--origin`); None: no GLOBAL_POSITION_INT or HOME_POSITION."""


Builder = Callable[[StreamContext], Message]


def _u16(n: int) -> int:
    return min(max(n, 0), 65535)


def heartbeat(ctx: StreamContext) -> Message:
    c = ctx.core
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if c.armed else 0)
    base |= _MODE_FLAGS[c.pilot.mode]
    status = mav.MAV_STATE_CRITICAL if c.fs.any else (mav.MAV_STATE_ACTIVE if c.armed else mav.MAV_STATE_STANDBY)
    return mav.message(
        "HEARTBEAT",
        type=mav.MAV_TYPE_SUBMARINE,
        autopilot=mav.MAV_AUTOPILOT_GENERIC,
        base_mode=base,
        custom_mode=c.mode,
        system_status=status,
        mavlink_version=3,
    )


_MODE_FLAGS = {
    FlightMode.MANUAL: mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    FlightMode.STABILIZE: mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED,
    FlightMode.DEPTH_HOLD: mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED,
    FlightMode.GUIDED: mav.MAV_MODE_FLAG_STABILIZE_ENABLED | mav.MAV_MODE_FLAG_GUIDED_ENABLED,
    FlightMode.SURFACE: mav.MAV_MODE_FLAG_STABILIZE_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED,
}
"""HEARTBEAT base-mode flags per mode, besides CUSTOM_MODE_ENABLED and SAFETY_ARMED."""


def current_mode_msg(ctx: StreamContext) -> Message:
    return current_mode(ctx.core.pilot.mode, ctx.core.pilot.intended)


def sys_status(ctx: StreamContext) -> Message:
    c, errors = ctx.core, ctx.link_errors()
    healthy = SENSORS if not (c.fs.sensors or c.fs.link) else 0
    if c.fs.estimator:
        healthy &= ~_AHRS
    return mav.message(
        "SYS_STATUS",
        onboard_control_sensors_present=SENSORS,
        onboard_control_sensors_enabled=SENSORS,
        onboard_control_sensors_health=healthy,
        load=min(1000, int(c.tick.solve_us + c.tick.build_us) // 10),  # per mille of a 10 ms step
        voltage_battery=65535,
        current_battery=-1,
        battery_remaining=-1,
        drop_rate_comm=0,
        errors_comm=_u16(errors.comm),
        errors_count1=_u16(errors.signing),
        errors_count2=_u16(c.count.rejected_inputs),
        errors_count3=_u16(c.count.invalid_sensors + c.count.handler_errors),
        errors_count4=_u16(c.count.actuator_guard),
    )


def attitude(ctx: StreamContext) -> Message:
    x = ctx.core.ekf.x
    return mav.message(
        "ATTITUDE",
        time_boot_ms=wire.boot_ms(ctx.core.time_usec()),
        roll=float(x[PHI]),
        pitch=float(x[THETA]),
        yaw=float(x[PSI]),
        rollspeed=float(x[P]),
        pitchspeed=float(x[Q]),
        yawspeed=float(x[R]),
    )


def local_position_ned(ctx: StreamContext) -> Message:
    x = ctx.core.ekf.x
    v_ned = J1(float(x[PHI]), float(x[THETA]), float(x[PSI])) @ x[U : W + 1]
    return mav.message(
        "LOCAL_POSITION_NED",
        time_boot_ms=wire.boot_ms(ctx.core.time_usec()),
        x=float(x[X]),
        y=float(x[Y]),
        z=float(x[Z]),
        vx=float(v_ned[0]),
        vy=float(v_ned[1]),
        vz=float(v_ned[2]),
    )


def odometry(ctx: StreamContext) -> Message:
    """The EKF's estimate with its covariance: pose in LOCAL_NED, velocities in BODY_FRD (the filter's own)."""
    ekf = ctx.core.ekf
    x, Pm = ekf.x, ekf.P
    pose_idx, vel_idx = [X, Y, Z, PHI, THETA, PSI], [U, V, W, P, Q, R]

    def upper(idx: list[int]) -> list[float]:  # row-major upper-right triangle of the 6x6 block (21)
        return [float(Pm[idx[i], idx[j]]) for i in range(6) for j in range(i, 6)]

    return mav.message(
        "ODOMETRY",
        time_usec=ctx.core.time_usec(),
        frame_id=mav.MAV_FRAME_LOCAL_NED,
        child_frame_id=mav.MAV_FRAME_BODY_FRD,
        x=float(x[X]),
        y=float(x[Y]),
        z=float(x[Z]),
        q=euler_to_quaternion(float(x[PHI]), float(x[THETA]), float(x[PSI])),
        vx=float(x[U]),
        vy=float(x[V]),
        vz=float(x[W]),
        rollspeed=float(x[P]),
        pitchspeed=float(x[Q]),
        yawspeed=float(x[R]),
        pose_covariance=upper(pose_idx),
        velocity_covariance=upper(vel_idx),
        reset_counter=0,
        estimator_type=8,  # MAV_ESTIMATOR_TYPE_AUTOPILOT
        quality=100 if ekf.healthy else 0,
    )


def _origin(ctx: StreamContext) -> Origin:
    if ctx.origin is None:
        raise ValueError("no origin (--origin LAT,LON)")
    return ctx.origin


def _deg_e7(deg: float) -> int:
    return round(deg * 1e7)


def global_position_int(ctx: StreamContext) -> Message:
    """The EKF's position placed from the origin: DEAD RECKONING (no GNSS under water), drifting with the DVL's
    and the heading's errors. alt is MSL (the origin's altitude minus depth), relative_alt is -depth (mm)."""
    origin, x = _origin(ctx), ctx.core.ekf.x
    lat, lon, alt = geodetic_from_ned(origin, float(x[X]), float(x[Y]), float(x[Z]))
    v_ned = J1(float(x[PHI]), float(x[THETA]), float(x[PSI])) @ x[U : W + 1]
    vx, vy, vz = (max(-32768, min(32767, round(100.0 * float(v)))) for v in v_ned)
    return mav.message(
        "GLOBAL_POSITION_INT",
        time_boot_ms=wire.boot_ms(ctx.core.time_usec()),
        lat=_deg_e7(lat),
        lon=_deg_e7(lon),
        alt=round(alt * 1000.0),
        relative_alt=round(-float(x[Z]) * 1000.0),
        vx=vx,
        vy=vy,
        vz=vz,
        hdg=heading_cdeg(float(x[PSI])),
    )


def home_position(ctx: StreamContext) -> Message:
    """Home is the origin (the dive point at the surface: x = y = z = 0)."""
    origin = _origin(ctx)
    return mav.message(
        "HOME_POSITION",
        latitude=_deg_e7(origin.lat_deg),
        longitude=_deg_e7(origin.lon_deg),
        altitude=round(origin.alt_m * 1000.0),
        x=0.0,
        y=0.0,
        z=0.0,
        q=[1.0, 0.0, 0.0, 0.0],
        approach_x=0.0,
        approach_y=0.0,
        approach_z=0.0,
        time_usec=ctx.core.time_usec(),
    )


def servo_output_raw(ctx: StreamContext) -> Message:
    lim = ctx.limits
    fin = lim.fin_max_rad
    u = ctx.core.u_last
    thrust = 1000 + 1000 * (u[2] - lim.thrust_min_n) / (lim.thrust_max_n - lim.thrust_min_n)
    servos = [1500 + 500 * u[0] / fin, 1500 + 500 * u[1] / fin, thrust] + [0.0] * 13
    fields = {f"servo{i + 1}_raw": int(min(max(round(v), 0), 65535)) for i, v in enumerate(servos)}
    return mav.message("SERVO_OUTPUT_RAW", time_usec=ctx.core.time_usec() & 0xFFFFFFFF, port=0, **fields)


def actuator_output_status(ctx: StreamContext) -> Message:
    act = [float(v) for v in ctx.core.u_last] + [0.0] * 29
    return mav.message("ACTUATOR_OUTPUT_STATUS", time_usec=ctx.core.time_usec(), active=0b111, actuator=act)


def remus_mpc_status(ctx: StreamContext) -> Message:
    c = ctx.core
    t = c.tick
    return mav.message(
        "REMUS_MPC_STATUS",
        time_usec=c.time_usec(),
        solve_time_us=int(min(t.solve_us, 2**32 - 1)),
        qp_iterations=int(min(t.iterations, 65535)),
        solver_status=int(t.status if t.mode != Mode.NONE else Status.NOT_RUN),
        cost=float(t.cost),
        active_constraints=int(min(t.active_constraints, 65535)),
        fallback_count=c.count.fallbacks,
        controller=int(t.mode),
    )


def autopilot_version(ctx: StreamContext) -> Message:
    major, minor, patch = VERSION
    return mav.message(
        "AUTOPILOT_VERSION",
        capabilities=CAPABILITIES,
        flight_sw_version=major << 24 | minor << 16 | patch << 8,  # type byte 0: FIRMWARE_VERSION_TYPE_DEV
        middleware_sw_version=0,
        os_sw_version=0,
        board_version=0,
        flight_custom_version=[0] * 8,
        middleware_custom_version=[0] * 8,
        os_custom_version=[0] * 8,
        vendor_id=0,
        product_id=0,
        uid=ctx.sysid,
    )


@dataclass(frozen=True)
class StreamSpec:
    """One telemetry message: its builder and its default interval (None: sent only on request)."""

    build: Builder
    default_interval_s: float | None


STREAMS: Mapping[str, StreamSpec] = {
    "HEARTBEAT": StreamSpec(heartbeat, 1.0),
    "SYS_STATUS": StreamSpec(sys_status, 1.0),
    "ATTITUDE": StreamSpec(attitude, 0.1),
    "LOCAL_POSITION_NED": StreamSpec(local_position_ned, 0.1),
    "ODOMETRY": StreamSpec(odometry, 0.1),
    "SERVO_OUTPUT_RAW": StreamSpec(servo_output_raw, 0.1),
    "ACTUATOR_OUTPUT_STATUS": StreamSpec(actuator_output_status, 0.1),
    "REMUS_MPC_STATUS": StreamSpec(remus_mpc_status, 0.1),
    "CURRENT_MODE": StreamSpec(current_mode_msg, 2.0),
    "GLOBAL_POSITION_INT": StreamSpec(global_position_int, 0.2),
    "HOME_POSITION": StreamSpec(home_position, 5.0),
    "AUTOPILOT_VERSION": StreamSpec(autopilot_version, None),
}
"""Every message the ground-station side builds, by name (MAV_CMD_REQUEST_MESSAGE asks by id)."""
NEEDS_ORIGIN = frozenset({"GLOBAL_POSITION_INT", "HOME_POSITION"})
"""Messages that exist only when the autopilot has an origin (`--origin`)."""


@dataclass
class _Slot:
    interval_s: float
    default_s: float
    due: float = 0.0


class StreamSchedule:
    """When each streamed message is due, on the clock of whoever calls (wall or vehicle time, s)."""

    def __init__(self, profile: StreamProfile | None = None, unavailable: frozenset[str] = frozenset()) -> None:
        """Streams start at the profile's intervals (STREAMS' defaults for a stream it does not name, OFF for one
        it turns off); an `unavailable` stream has no slot (SET_MESSAGE_INTERVAL: UNSUPPORTED)."""
        given = profile.intervals_s if profile is not None else {}
        self._slots: dict[str, _Slot] = {}
        for n, spec in STREAMS.items():
            if spec.default_interval_s is None or n in unavailable:
                continue
            dt = given.get(n, spec.default_interval_s)
            dt = -1.0 if dt == OFF or dt <= 0 else dt
            self._slots[n] = _Slot(dt, dt)
        # telemetry_due is asked on every loop pass (~200 a second) and is due ~10 times a second: between
        # [_quiet_from, _quiet_until) no telemetry slot can be due nor see its clock go back, so it returns at once.
        self._quiet_from, self._quiet_until = math.inf, -math.inf

    def __contains__(self, name: object) -> bool:
        return name in self._slots

    def take_due(self, name: str, now: float) -> bool:
        """True when stream `name` is due at `now`; it is then scheduled for its next slot. Taking a telemetry
        slot here (not through telemetry_due) moves it: the quiet window is recomputed by the next call."""
        if name != "HEARTBEAT":
            self._quiet_from = math.inf
        return _take(self._slots[name], now)

    def telemetry_due(self, now: float) -> list[str]:
        """The streams other than HEARTBEAT due at `now`, in registry order (each then rescheduled)."""
        if self._quiet_from <= now < self._quiet_until:
            return []
        due = [name for name, s in self._slots.items() if name != "HEARTBEAT" and _take(s, now)]
        live = [s for n, s in self._slots.items() if n != "HEARTBEAT" and s.interval_s > 0]
        self._quiet_from = max((s.due - 2 * s.interval_s for s in live), default=-math.inf)
        self._quiet_until = min((s.due for s in live), default=math.inf)
        return due

    def set_interval(self, name: str, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: 0 the default, < 0 off, else at most MIN_STREAM_INTERVAL_S; MAV_RESULT_*."""
        slot = self._slots.get(name)
        if slot is None:
            return mav.MAV_RESULT_UNSUPPORTED
        if name == "HEARTBEAT" and interval_us < 0:
            return mav.MAV_RESULT_DENIED  # the heartbeat is what tells a GCS we are alive
        # Streams faster than MIN_STREAM_INTERVAL_S would only load the loop: raised to it.
        if interval_us == 0:
            slot.interval_s = slot.default_s
        else:
            slot.interval_s = -1.0 if interval_us < 0 else max(interval_us * 1e-6, MIN_STREAM_INTERVAL_S)
        slot.due = 0.0
        self._quiet_from = math.inf
        return mav.MAV_RESULT_ACCEPTED


def _take(s: _Slot, now: float) -> bool:
    """True when slot `s` is due at `now`, and then schedules its next slot."""
    if now < s.due - 2 * s.interval_s:
        s.due = now  # the clock went back (vehicle restart)
    if s.interval_s <= 0 or now < s.due:
        return False
    s.due = max(s.due + s.interval_s, now) if s.due > 0 else now + s.interval_s
    return True
