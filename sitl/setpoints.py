"""What a ground station sends to fly references, and when: the message builders (COMMAND_LONG, rate-only
SET_ATTITUDE_TARGET, REMUS_TIMED_SETPOINT), a scenario as a timed profile, and `SetpointPlayer`, the schedule
both ground stations follow (`sitl run`'s in procrun, and `sitl gcs`). No I/O, no clock: the caller says what
time it is (vehicle time, or wall time since start)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from messages import mav
from messages.mav import Message
from sitl.scenario import Scenario

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

GCS_SYSID, GCS_COMPID = 255, 190
SETPOINT_PERIOD_S = 0.02
"""50 Hz rate setpoints (ATTITUDE requested at 50 Hz to pace them), and the grid of the timed profile."""
SETPOINT_LEAD_S = 0.01
"""Setpoints carry the reference half a period ahead, which centres the zero-order hold on the profile."""
TIMED_AHEAD_S = 2.0
"""In lockstep the profile goes out as REMUS_TIMED_SETPOINTs this far ahead of the vehicle clock (100 setpoints
held by the autopilot), so each one is there before its time whatever the speed-up: the run is repeatable."""
_RATE_MASK = 0x81 | 0x40  # BODY_ROLL_RATE_IGNORE | ATTITUDE_IGNORE | THROTTLE_IGNORE
_SPEED_RESEND_M_S = 1e-4  # a speed change smaller than this sends no new DO_CHANGE_SPEED

References = Callable[[float], tuple[float | None, float, float]]
"""Time (s) -> (speed m/s or None for no speed command, pitch rate rad/s, yaw rate rad/s)."""


def setpoint(q_rad_s: float, r_rad_s: float, time_boot_ms: int = 0) -> Message:
    """SET_ATTITUDE_TARGET with body pitch/yaw rates only (type_mask 0xC1), to system 1 component 1."""
    return mav.message(
        "SET_ATTITUDE_TARGET",
        time_boot_ms=time_boot_ms,
        target_system=1,
        target_component=1,
        type_mask=_RATE_MASK,
        q=[1.0, 0.0, 0.0, 0.0],
        body_roll_rate=0.0,
        body_pitch_rate=q_rad_s,
        body_yaw_rate=r_rad_s,
        thrust=0.0,
    )


def timed_setpoint(time_usec: int, speed_m_s: float, q_rad_s: float, r_rad_s: float) -> Message:
    """REMUS_TIMED_SETPOINT: u, q, r in force from vehicle time time_usec, to system 1 component 1."""
    return mav.message(
        "REMUS_TIMED_SETPOINT",
        time_usec=time_usec,
        target_system=1,
        target_component=1,
        speed_m_s=speed_m_s,
        pitch_rate_rad_s=q_rad_s,
        yaw_rate_rad_s=r_rad_s,
    )


def timed_samples(scenario: Scenario, first: int, until_s: float) -> tuple[IntArray, Array, int]:
    """The timed profile's samples from grid index `first` up to vehicle time until_s (and the scenario's end):
    their times on the SETPOINT_PERIOD_S grid (µs), the references each carries (the scenario's SETPOINT_LEAD_S
    later: the hold is centred on the profile), and the next grid index."""
    period_us = round(SETPOINT_PERIOD_S * 1e6)
    last_us = min(until_s, scenario.duration_s) * 1e6
    stop = max(first, math.floor(last_us / period_us) + 1)
    times = np.arange(first, stop, dtype=np.int64) * period_us
    refs = scenario.references(times.astype(np.float64) * 1e-6 + SETPOINT_LEAD_S)
    return times, refs, stop


def timed_profile(scenario: Scenario, first: int, until_s: float) -> tuple[list[Message], int]:
    """The scenario's references as REMUS_TIMED_SETPOINTs (``timed_samples``), from grid index `first` up to
    vehicle time until_s. Returns the messages and the next grid index."""
    times, refs, stop = timed_samples(scenario, first, until_s)
    msgs = [timed_setpoint(int(t), float(r[0]), float(r[1]), float(r[2])) for t, r in zip(times, refs, strict=True)]
    return msgs, stop


def held_references(scenario: Scenario, t_usec: IntArray) -> Array:
    """The reference in force at each vehicle time of ``t_usec`` (µs, ≥ 0) when the scenario is flown from its
    timed profile (a lockstep process run): the last sample at or before it, a zero-order hold in vehicle time,
    the last sample held after the scenario's end. The in-process runner feeds its controllers this, so that
    both kinds of run see the same references, and the same preview of them."""
    times, refs, _ = timed_samples(scenario, 0, scenario.duration_s)
    idx = np.searchsorted(times, t_usec, side="right") - 1
    out: Array = refs[np.maximum(idx, 0)]
    return out


def command(cmd: int, *params: float, target_component: int = 1) -> Message:
    """COMMAND_LONG `cmd` to system 1 with up to seven params (the rest 0)."""
    p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
    return mav.message(
        "COMMAND_LONG",
        target_system=1,
        target_component=target_component,
        command=cmd,
        confirmation=0,
        param1=p[0],
        param2=p[1],
        param3=p[2],
        param4=p[3],
        param5=p[4],
        param6=p[5],
        param7=p[6],
    )


def scenario_references(scenario: Scenario) -> References:
    """The scenario's (u, q, r) at a time, as `SetpointPlayer` takes them."""

    def refs(t_s: float) -> tuple[float | None, float, float]:
        r = scenario.references(np.array([t_s]))[0]
        return float(r[0]), float(r[1]), float(r[2])

    return refs


class SetpointPlayer:
    """The setpoints due at a time, sent by whoever holds the link.

    Timed (a scenario in lockstep): the profile's REMUS_TIMED_SETPOINTs up to TIMED_AHEAD_S ahead of the vehicle
    time, each sent once, so where each takes effect does not depend on how fast the caller runs. Live: every
    SETPOINT_PERIOD_S a SET_ATTITUDE_TARGET with the rates SETPOINT_LEAD_S ahead, preceded by a DO_CHANGE_SPEED
    whenever the speed changed."""

    def __init__(self, references: References | None, timed_scenario: Scenario | None = None) -> None:
        self.references, self.timed_scenario = references, timed_scenario
        self._next_timed = 0  # index of the next timed setpoint on the SETPOINT_PERIOD_S grid
        self._next_live_s = -math.inf
        self._speed_sent = math.nan

    @property
    def timed(self) -> bool:
        return self.timed_scenario is not None

    def due(self, t_s: float) -> list[Message]:
        """What to send now, at time `t_s` (s): [] when nothing is due."""
        if self.timed_scenario is not None:
            msgs, self._next_timed = timed_profile(self.timed_scenario, self._next_timed, t_s + TIMED_AHEAD_S)
            return msgs
        if self.references is None or t_s + 1e-9 < self._next_live_s:
            return []
        self._next_live_s = t_s + SETPOINT_PERIOD_S
        u, q, r = self.references(t_s + SETPOINT_LEAD_S)
        out = []
        if u is not None and (math.isnan(self._speed_sent) or abs(u - self._speed_sent) > _SPEED_RESEND_M_S):
            out.append(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, u, -1.0))
            self._speed_sent = u
        out.append(setpoint(q, r, int(t_s * 1000) & 0xFFFFFFFF))
        return out
