"""Flight modes and their outer loops, as pure functions: pilot sticks and the estimated state in, the inner
controller's references (speed u, pitch rate q, yaw rate r) and the mode's new hold targets out.

Modes carry ArduSub's custom-mode numbers (ground stations decode MAV_TYPE_SUBMARINE with ArduSub's table):

- MANUAL (19): forward stick → speed, vertical → pitch rate, yaw → yaw rate; no outer loop.
- STABILIZE (0): holds pitch angle and heading (pitch → q, heading → r); the vertical and yaw sticks move them,
  the forward stick sets the speed.
- DEPTH_HOLD (2, ArduSub's ALT_HOLD): holds depth through pitch (depth → pitch → q) and heading; the vertical
  stick moves the held depth, the yaw stick the heading, the forward stick sets the speed.
- GUIDED (4): no sticks, no outer loop: the ground station's rate and speed setpoints (live or timed).
- SURFACE (9): a bounded nose-up ascent at a safe speed on the held heading, level near the surface.

The inner LPV-MPC (or PID) tracks (u, q, r) whatever the mode. Every rate reference is limited to what the fins
can hold at the current speed (`rate_limit`: fin authority grows with speed; at rest there is none).

Signs follow the state (autopilot/model/state.py): body FRD, q > 0 nose up, r > 0 turning to starboard (heading
increasing), depth positive down. A vertical stick up (> 0) means "up": nose up in MANUAL and STABILIZE,
shallower in DEPTH_HOLD.

No I/O, no clock: `dt_s` is passed in, targets live in the returned `Hold`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from autopilot.model.state import PHI, PSI, THETA, U, V, W, Z
from messages import mav

Array = npt.NDArray[np.float64]


class FlightMode(enum.IntEnum):
    """Custom-mode numbers, as ArduSub numbers them."""

    STABILIZE = 0
    DEPTH_HOLD = 2
    GUIDED = 4
    SURFACE = 9
    MANUAL = 19


MODE_NAMES: Mapping[FlightMode, str] = MappingProxyType(
    {
        FlightMode.MANUAL: "MANUAL",
        FlightMode.STABILIZE: "STABILIZE",
        FlightMode.DEPTH_HOLD: "DEPTH_HOLD",
        FlightMode.GUIDED: "GUIDED",
        FlightMode.SURFACE: "SURFACE",
    }
)
"""Names published to ground stations (AVAILABLE_MODES, STATUSTEXT). DEPTH_HOLD is ArduSub's ALT_HOLD (2)."""


class ModeRequestError(ValueError):
    """A mode change refused: the reason, for the COMMAND_ACK's STATUSTEXT."""


def requested_mode(base_mode: int, custom_mode: int, custom_sub_mode: int = 0) -> FlightMode:
    """The mode a DO_SET_MODE (or SET_MODE) asks for, or ModeRequestError with the reason: the custom-mode flag must be
    set, the number must be one of ours, and no sub-mode is implemented (MAVSDK's `hold()` asks for main mode 4
    with sub-mode 3: that is refused, not read as GUIDED)."""
    if not base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        raise ModeRequestError(f"mode: base mode {base_mode} without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED")
    try:
        mode = FlightMode(custom_mode)
    except ValueError:
        raise ModeRequestError(f"mode {custom_mode} not implemented") from None
    if custom_sub_mode:
        raise ModeRequestError(f"mode {MODE_NAMES[mode]}: sub-mode {custom_sub_mode} not implemented")
    return mode


PILOT_MODES = frozenset({FlightMode.MANUAL, FlightMode.STABILIZE, FlightMode.DEPTH_HOLD})
"""Modes flown with the sticks (MANUAL_CONTROL or RC_CHANNELS_OVERRIDE)."""


@dataclass(frozen=True)
class ModeSettings:
    """Scaling, limits and gains of the pilot modes and outer loops."""

    dead_band: float = 0.05
    """Stick travel around centre read as zero (fraction of full travel); the rest is rescaled to 0..1."""
    speed_max_m_s: float = 2.0
    """Forward speed at full forward stick (m/s); a stick back of centre asks for 0 (no astern)."""
    rate_per_speed_rad_s: float = math.radians(5.0)
    """Largest pitch or yaw rate reference per m/s of speed ((rad/s)/(m/s)): the plant turns ~6.5 °/s per m/s
    at 4-8° of rudder (tests/test_modes.py), so 5 leaves fin travel for the controller to correct with."""
    rate_cap_rad_s: float = math.radians(10.0)
    """Largest pitch or yaw rate reference at any speed (rad/s)."""
    rate_slew_rad_s2: float = math.radians(3.0)
    """Fastest change of a pitch or yaw rate reference in the pilot and hold modes (rad/s²): a stick flicked
    over is a ramp, not a step (a step in a rate asks for unbounded angular acceleration, so the fins bang)."""
    pitch_max_rad: float = math.radians(20.0)
    """Largest held pitch angle, either way (rad)."""
    pitch_stick_rad_s: float = math.radians(5.0)
    """STABILIZE: how fast a full vertical stick moves the held pitch (rad/s)."""
    heading_stick_rad_s: float = math.radians(10.0)
    """STABILIZE / DEPTH_HOLD: how fast a full yaw stick moves the held heading (rad/s)."""
    heading_lead_max_rad: float = math.radians(30.0)
    """The held heading never leads the vehicle's by more than this (rad): releasing the stick stops the turn."""
    depth_stick_m_s: float = 0.3
    """DEPTH_HOLD: how fast a full vertical stick moves the held depth (m/s)."""
    k_pitch: float = 1.0
    """Pitch loop: pitch-rate reference per rad of pitch error (1/s)."""
    k_heading: float = 1.0
    """Heading loop: heading-rate reference per rad of heading error (1/s)."""
    k_depth: float = 0.25
    """Depth loop: pitch per m of depth error (rad/m)."""
    k_depth_rate: float = 0.6
    """Depth loop: pitch per m/s of depth rate (rad/(m/s)): damping."""
    ki_depth: float = 0.02
    """Depth loop: pitch per m·s of integrated depth error (rad/(m·s)): trims out buoyancy and speed effects."""
    depth_integral_max_rad: float = math.radians(10.0)
    """The integral term's largest share of the pitch reference (rad): anti-windup."""
    surface_pitch_rad: float = math.radians(15.0)
    """SURFACE: nose-up pitch of the ascent (rad)."""
    surface_speed_m_s: float = 1.0
    """SURFACE: speed of the ascent (m/s), enough for fin authority."""
    surface_level_depth_m: float = 2.0
    """SURFACE: above this depth the pitch is brought back towards level, in proportion (m)."""
    surfaced_depth_m: float = 0.3
    """SURFACE: at or above this depth the vehicle is surfaced: the propeller stops (m)."""

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ModeSettings.{name} must be finite and >= 0, got {value!r}")
        if self.dead_band >= 1.0:
            raise ValueError("ModeSettings.dead_band must be < 1")


@dataclass(frozen=True)
class Sticks:
    """Pilot input, each axis in [-1, 1] with 0 at centre."""

    forward: float = 0.0
    """Forward (> 0) / back: speed."""
    vertical: float = 0.0
    """Up (> 0) / down."""
    yaw: float = 0.0
    """Right (> 0, starboard) / left."""


CENTRED = Sticks()


def sticks_from_manual_control(x: int, z: int, r: int) -> Sticks:
    """MAVLink MANUAL_CONTROL as ArduSub reads it: x (forward) and r (yaw) in -1000..1000, z (vertical) in
    0..1000 with 500 at centre; values outside are clipped. (y, lateral, has no actuator on this vehicle.)"""
    return Sticks(_clip(x / 1000.0), _clip((z - 500) / 500.0), _clip(r / 1000.0))


RC_FORWARD, RC_VERTICAL, RC_YAW = 4, 2, 3
"""RC_CHANNELS_OVERRIDE channel indices (0-based) as ArduSub maps them: chan5 forward, chan3 throttle
(vertical), chan4 yaw."""


def sticks_from_rc(channels_us: tuple[int, ...] | list[int], previous: Sticks = CENTRED) -> Sticks:
    """RC_CHANNELS_OVERRIDE (µs, 1100..1900, 1500 centre). A channel at 0 or UINT16_MAX ("release" / "ignore"
    in the MAVLink spec) keeps the axis of `previous`."""

    def axis(i: int, old: float) -> float:
        us = channels_us[i] if i < len(channels_us) else 0
        return old if us in (0, 65535) else _clip((us - 1500) / 400.0)

    return Sticks(axis(RC_FORWARD, previous.forward), axis(RC_VERTICAL, previous.vertical), axis(RC_YAW, previous.yaw))


def dead_band(value: float, band: float) -> float:
    """`value` in [-1, 1] with |value| <= band read as 0 and the rest rescaled to reach ±1: continuous, odd,
    monotone."""
    v = _clip(value)
    mag = abs(v) - band
    return 0.0 if mag <= 0.0 else math.copysign(mag / (1.0 - band), v)


@dataclass(frozen=True)
class References:
    """What the inner controller tracks."""

    u_m_s: float
    q_rad_s: float
    r_rad_s: float

    def as_array(self) -> Array:
        return np.array([self.u_m_s, self.q_rad_s, self.r_rad_s])


@dataclass(frozen=True)
class Hold:
    """The targets the hold modes keep (what they captured on entry, moved by the sticks since)."""

    pitch_rad: float
    heading_rad: float
    depth_m: float
    depth_integral_m_s: float = 0.0
    """Integrated depth error (m·s)."""


def capture(x: Array) -> Hold:
    """Hold what the vehicle does now: entering STABILIZE, DEPTH_HOLD or SURFACE (x: estimated state)."""
    return Hold(float(x[THETA]), float(x[PSI]), float(x[Z]))


def rate_limit(u_m_s: float, s: ModeSettings) -> float:
    """Largest |q| and |r| reference at forward speed u (rad/s): proportional to speed, capped; 0 at rest."""
    return min(s.rate_cap_rad_s, s.rate_per_speed_rad_s * max(u_m_s, 0.0))


def speed_from_stick(forward: float, s: ModeSettings) -> float:
    """Speed reference of a forward stick (m/s): 0 at centre and back, speed_max_m_s at full forward."""
    return s.speed_max_m_s * max(dead_band(forward, s.dead_band), 0.0)


def manual(sticks: Sticks, x: Array, s: ModeSettings) -> References:
    """MANUAL: forward → speed, vertical → pitch rate, yaw → yaw rate, each rate at full stick the speed's
    `rate_limit`. sign(r_ref) == sign(yaw stick) outside the dead band while moving."""
    lim = rate_limit(float(x[U]), s)
    return References(
        speed_from_stick(sticks.forward, s),
        lim * dead_band(sticks.vertical, s.dead_band),
        lim * dead_band(sticks.yaw, s.dead_band),
    )


def stabilize(hold: Hold, sticks: Sticks, x: Array, dt_s: float, s: ModeSettings) -> tuple[References, Hold]:
    """STABILIZE: hold pitch and heading; the vertical and yaw sticks move them."""
    pitch = _clip(
        hold.pitch_rad + dead_band(sticks.vertical, s.dead_band) * s.pitch_stick_rad_s * dt_s, s.pitch_max_rad
    )
    heading = _steer_heading(hold.heading_rad, sticks, x, dt_s, s)
    q, r = _attitude_loop(pitch, heading, x, s)
    return References(speed_from_stick(sticks.forward, s), q, r), replace(hold, pitch_rad=pitch, heading_rad=heading)


def depth_hold(hold: Hold, sticks: Sticks, x: Array, dt_s: float, s: ModeSettings) -> tuple[References, Hold]:
    """DEPTH_HOLD: hold depth through pitch, and heading; the vertical stick moves the depth (up = shallower;
    the stick never takes it above the surface), the yaw stick the heading."""
    up_m = dead_band(sticks.vertical, s.dead_band) * s.depth_stick_m_s * dt_s
    depth = hold.depth_m - up_m
    if up_m > 0.0:  # the stick never raises the held depth above the surface (a held depth is kept as captured)
        depth = max(depth, min(hold.depth_m, 0.0))
    heading = _steer_heading(hold.heading_rad, sticks, x, dt_s, s)
    pitch, integral = depth_to_pitch(depth, hold.depth_integral_m_s, x, dt_s, s)
    q, r = _attitude_loop(pitch, heading, x, s)
    new = Hold(pitch, heading, depth, integral)
    return References(speed_from_stick(sticks.forward, s), q, r), new


def surface(hold: Hold, x: Array, s: ModeSettings) -> References:
    """SURFACE: climb nose-up at `surface_pitch_rad` and `surface_speed_m_s` on the held heading; above
    `surface_level_depth_m` the pitch comes back towards level in proportion to depth, and at
    `surfaced_depth_m` the propeller stops (speed 0: the fins go neutral and buoyancy holds it up)."""
    depth = float(x[Z])
    if depth <= s.surfaced_depth_m:
        return References(0.0, 0.0, 0.0)
    pitch = s.surface_pitch_rad * min(1.0, depth / s.surface_level_depth_m)
    q, r = _attitude_loop(pitch, hold.heading_rad, x, s)
    return References(s.surface_speed_m_s, q, r)


def depth_to_pitch(
    depth_ref_m: float, integral_m_s: float, x: Array, dt_s: float, s: ModeSettings
) -> tuple[float, float]:
    """The pitch that brings the vehicle to `depth_ref_m` (rad, limited to ±pitch_max_rad) and the new integral.

    Too deep (depth error e > 0) asks for nose up: θ_ref = k_z e + k_ż ż + k_i ∫e, with ż the NED depth rate
    from the body velocities (row 3 of J1: ż = -sinθ u + cosθ sinφ v + cosθ cosφ w). The integral stops
    growing at `depth_integral_max_rad` and while the reference is saturated the same way (anti-windup)."""
    e = float(x[Z]) - depth_ref_m
    phi, theta = float(x[PHI]), float(x[THETA])
    z_dot = -math.sin(theta) * x[U] + math.cos(theta) * (math.sin(phi) * x[V] + math.cos(phi) * x[W])
    i_max = s.depth_integral_max_rad / s.ki_depth if s.ki_depth > 0 else 0.0
    unclamped = s.k_depth * e + s.k_depth_rate * float(z_dot) + s.ki_depth * integral_m_s
    if abs(unclamped) < s.pitch_max_rad or math.copysign(1.0, e) != math.copysign(1.0, unclamped):
        integral_m_s = _clip(integral_m_s + e * dt_s, i_max)
    pitch = s.k_depth * e + s.k_depth_rate * float(z_dot) + s.ki_depth * integral_m_s
    return _clip(pitch, s.pitch_max_rad), integral_m_s


def _steer_heading(heading_rad: float, sticks: Sticks, x: Array, dt_s: float, s: ModeSettings) -> float:
    moved = heading_rad + dead_band(sticks.yaw, s.dead_band) * s.heading_stick_rad_s * dt_s
    lead = _clip(_wrap(moved - float(x[PSI])), s.heading_lead_max_rad)
    return _wrap(float(x[PSI]) + lead)


def _attitude_loop(pitch_ref_rad: float, heading_ref_rad: float, x: Array, s: ModeSettings) -> tuple[float, float]:
    """(q, r) references that drive pitch and heading to their targets, each limited to `rate_limit`.

    The loops ask for Euler-angle rates θ̇ = k_θ (θ_ref - θ), ψ̇ = k_ψ wrap(ψ_ref - ψ); the body rates that give
    them invert the ZYX kinematics θ̇ = q cosφ - r sinφ, ψ̇ = (q sinφ + r cosφ) / cosθ:
    q = cosφ θ̇ + sinφ cosθ ψ̇, r = -sinφ θ̇ + cosφ cosθ ψ̇ (so the vehicle's ~5° of roll does not couple them)."""
    phi, theta = float(x[PHI]), float(x[THETA])
    theta_dot = s.k_pitch * (pitch_ref_rad - theta)
    psi_dot = s.k_heading * _wrap(heading_ref_rad - float(x[PSI]))
    q = math.cos(phi) * theta_dot + math.sin(phi) * math.cos(theta) * psi_dot
    r = -math.sin(phi) * theta_dot + math.cos(phi) * math.cos(theta) * psi_dot
    lim = rate_limit(float(x[U]), s)
    return _clip(q, lim), _clip(r, lim)


def _wrap(angle_rad: float) -> float:
    """Angle in [-π, π]."""
    return math.remainder(angle_rad, math.tau)


def _clip(v: float, lim: float = 1.0) -> float:
    return min(max(v, -lim), lim)
