"""Setpoints: the envelope every setpoint is checked against, and the schedule of timed setpoints
(REMUS_TIMED_SETPOINT: a reference that takes effect at a vehicle time; wire spec in messages/README.md)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

DEFAULT_SPEED_M_S = 1.0
"""Speed reference at boot and for DO_CHANGE_SPEED param2 = -2 (m/s)."""
MAX_SPEED_M_S = 2.5
MAX_RATE_RAD_S = 0.35
"""Setpoint envelope: |q|, |r| above this are rejected."""
MAX_TIMED_SETPOINTS = 512
"""REMUS_TIMED_SETPOINTs held for later (10 s of a 50 Hz profile); a full schedule rejects the newest."""
MAX_TIMED_AHEAD_S = 60.0
"""A REMUS_TIMED_SETPOINT further ahead of the vehicle clock than this is rejected (a clock mix-up)."""


def finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def rates_in_envelope(q_rad_s: float, r_rad_s: float) -> bool:
    """Pitch and yaw rate references inside the setpoint envelope (MAX_RATE_RAD_S)."""
    return max(abs(q_rad_s), abs(r_rad_s)) <= MAX_RATE_RAD_S


def speed_in_envelope(u_m_s: float) -> bool:
    return 0.0 <= u_m_s <= MAX_SPEED_M_S


@dataclass(frozen=True)
class TimedSetpoint:
    """A reference (speed, pitch rate, yaw rate) that takes effect at vehicle time `time_usec`."""

    time_usec: int
    u_m_s: float
    q_rad_s: float
    r_rad_s: float
    sender: tuple[int, int]
    """The (sysid, compid) of the GCS that sent it."""


def timed_rejection(sp: TimedSetpoint, now_usec: int | None) -> str | None:
    """Why a timed setpoint is refused outright (envelope, clock), None when it is acceptable."""
    if not finite(sp.u_m_s, sp.q_rad_s, sp.r_rad_s):
        return "non-finite field"
    if not (speed_in_envelope(sp.u_m_s) and rates_in_envelope(sp.q_rad_s, sp.r_rad_s)):
        return "out of envelope"
    if sp.time_usec > (now_usec or 0) + MAX_TIMED_AHEAD_S * 1e6:
        return f"more than {MAX_TIMED_AHEAD_S:.0f} s ahead of the vehicle clock"
    return None


class TimedSchedule:
    """Timed setpoints held until their time, in time order. One for a time already held replaces it; one not
    newer than the last that took effect is stale (a duplicate or reordered frame) and dropped."""

    def __init__(self) -> None:
        self._held: deque[TimedSetpoint] = deque()
        self.applied_usec: int | None = None
        """time_usec of the last timed setpoint that took effect: anything not newer is stale."""

    def __len__(self) -> int:
        return len(self._held)

    def __bool__(self) -> bool:
        return bool(self._held)

    def __iter__(self) -> Iterator[TimedSetpoint]:
        """The setpoints held, in time order, without a copy (the vehicle core's preview reads them every tick)."""
        return iter(self._held)

    def held(self) -> list[TimedSetpoint]:
        """The setpoints held, in time order (a copy)."""
        return list(self._held)

    def full_for(self, sp: TimedSetpoint) -> bool:
        """Holding `sp` would exceed MAX_TIMED_SETPOINTS (a replacement of a held time never does)."""
        held = self._held
        if len(held) < MAX_TIMED_SETPOINTS:
            return False
        return not (sp.time_usec <= held[-1].time_usec and any(e.time_usec == sp.time_usec for e in held))

    def stale(self, time_usec: int) -> bool:
        return self.applied_usec is not None and time_usec <= self.applied_usec

    def hold(self, sp: TimedSetpoint) -> None:
        held = self._held
        if not held or sp.time_usec > held[-1].time_usec:
            held.append(sp)  # the usual case: a profile sent in time order
            return
        items = sorted([e for e in held if e.time_usec != sp.time_usec] + [sp], key=lambda e: e.time_usec)
        held.clear()
        held.extend(items)

    def due(self, time_usec: int) -> list[TimedSetpoint]:
        """Every held setpoint due by `time_usec`, in time order (taken out: they take effect now)."""
        held, out = self._held, []
        while held and held[0].time_usec <= time_usec:
            out.append(held.popleft())
        if out:
            self.applied_usec = out[-1].time_usec
        return out

    def mark_applied(self, time_usec: int) -> None:
        self.applied_usec = time_usec

    def keep_from(self, sender: tuple[int, int]) -> bool:
        """Drop the setpoints of every other sender; True if any were dropped."""
        kept = [e for e in self._held if e.sender == sender]
        if len(kept) == len(self._held):
            return False
        self._held.clear()
        self._held.extend(kept)
        return True

    def clear(self) -> bool:
        """Drop every held setpoint; True if there were any."""
        had = bool(self._held)
        self._held.clear()
        return had

    def restart(self) -> None:
        """The vehicle clock restarted: nothing held, nothing applied."""
        self._held.clear()
        self.applied_usec = None


def preview_references(
    ref: Array,
    held: Iterable[TimedSetpoint],
    now_usec: int,
    step_usec: int,
    steps: int,
    last_setpoint_usec: int,
    timeout_usec: int,
    out: Array | None = None,
) -> Array | None:
    """The references r_{k+1..k+steps} (steps, 3) that will be in force at the next ``steps`` ticks (vehicle times
    now + i step, i = 1..steps) if nothing arrives but the timed setpoints held (in time order, all later than
    now): each takes effect at the first tick at or after its time, the last of a tick winning, exactly as
    ``TimedSchedule.due`` applies them (a zero-order hold in vehicle time); ``ref`` (3,) is the reference in force.

    The setpoint timeout ends the preview: a held setpoint due after the tick at which the timeout would fire
    (more than ``timeout_usec`` after the last setpoint took effect, ``last_setpoint_usec``) is not previewed,
    and neither is anything after it (the failsafe's references are not known ahead): the rows from there on hold
    the reference in force. None when no held setpoint takes effect within the horizon (``ref`` held).

    ``out``: a (steps, 3) buffer to fill and return instead of a new array (the vehicle core's, so that its
    10 ms tick allocates nothing)."""
    end_usec = now_usec + steps * step_usec
    filled = False
    last = last_setpoint_usec
    for sp in held:
        if sp.time_usec > end_usec:
            break
        row = max(1, -(-(sp.time_usec - now_usec) // step_usec))  # first tick i with now + i step >= its time
        failsafe_row = (last + timeout_usec - now_usec) // step_usec + 1  # first tick i where the timeout fires
        if failsafe_row < row:
            break
        if not filled:
            out = np.empty((steps, 3)) if out is None else out
            out[:] = ref
            filled = True
        assert out is not None
        out[row - 1 :] = (sp.u_m_s, sp.q_rad_s, sp.r_rad_s)
        last = sp.time_usec
    return out if filled else None
