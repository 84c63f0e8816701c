"""The flight mode in force and the references it gives the inner controller, including the failsafe actions.

`Pilot` keeps the mode the operator chose (`intended`) and the one in force (`mode`: they differ while a
failsafe acts), the targets the hold modes keep, and the pilot's last sticks. Each controller tick asks it for
the (u, q, r) references (`references`), given the estimated state and the ground station's setpoints (used in
GUIDED). No I/O, no clock: the tick's dt is passed in.

Failsafe actions (FS_ACTION): on ground-station or setpoint loss, HOLD holds depth and heading at FS_SPEED (DEPTH_HOLD
on the depth and heading of the moment it fired, sticks ignored) and SURFACE climbs to the surface; the next
setpoint or stick input returns to the intended mode. On estimator failure the vehicle surfaces, latched: SURFACE
becomes the intended mode until the operator chooses another.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np

from autopilot.manager.modes import (
    CENTRED,
    PILOT_MODES,
    Array,
    FlightMode,
    Hold,
    ModeSettings,
    Sticks,
    capture,
    depth_hold,
    manual,
    stabilize,
    surface,
)
from autopilot.model.state import Q, R


class FailsafeAction(enum.IntEnum):
    """What the vehicle does when it loses its ground station or setpoints (parameter FS_ACTION)."""

    HOLD = 0
    """Hold depth and heading at FS_SPEED."""
    SURFACE = 1
    """Climb to the surface (SURFACE mode)."""


@dataclass
class Pilot:
    """Mode, hold targets and sticks (see the module docstring)."""

    settings: ModeSettings = field(default_factory=ModeSettings)
    intended: FlightMode = FlightMode.GUIDED
    """The mode the operator chose."""
    mode: FlightMode = FlightMode.GUIDED
    """The mode in force."""
    hold: Hold | None = None
    """What STABILIZE / DEPTH_HOLD / SURFACE hold (captured on entry)."""
    sticks: Sticks = CENTRED
    failsafe_speed_m_s: float | None = None
    """While a HOLD failsafe acts: the speed it holds (sticks are ignored)."""
    last_ref: Array | None = None
    """The references of the last tick outside GUIDED (their rates are slew-limited from there)."""

    @property
    def takes_sticks(self) -> bool:
        """The mode in force is flown with the sticks (and no failsafe overrides them)."""
        return self.mode in PILOT_MODES and self.failsafe_speed_m_s is None

    @property
    def takes_setpoints(self) -> bool:
        """The mode in force follows the ground station's rate and speed setpoints."""
        return self.mode is FlightMode.GUIDED

    @property
    def in_failsafe(self) -> bool:
        return self.mode is not self.intended or self.failsafe_speed_m_s is not None

    def set_mode(self, mode: FlightMode, x: Array) -> None:
        """The operator's choice (x: estimated state, captured by the hold modes). Ends any failsafe action."""
        self.intended = mode
        self._enter(mode, x)

    def on_sticks(self, sticks: Sticks) -> None:
        self.sticks = sticks

    def failsafe(self, action: FailsafeAction, speed_m_s: float, x: Array) -> None:
        """Setpoint or ground-station loss: act as `action` says until `clear_failsafe`."""
        if action is FailsafeAction.SURFACE:
            self._enter(FlightMode.SURFACE, x)
        else:
            self._enter(FlightMode.DEPTH_HOLD, x)
            self.failsafe_speed_m_s = speed_m_s

    def clear_failsafe(self, x: Array) -> None:
        """Input is back: return to the intended mode (its holds captured afresh)."""
        if self.in_failsafe:
            self._enter(self.intended, x)

    def surface_latched(self, x: Array) -> None:
        """Estimator failure: surface, and stay in SURFACE until the operator chooses another mode."""
        self.intended = FlightMode.SURFACE
        self._enter(FlightMode.SURFACE, x)

    def references(self, x: Array, guided_ref: Array, dt_s: float) -> Array:
        """The (u, q, r) references of this tick. `guided_ref`: the ground station's setpoints (GUIDED); in the
        other modes the rates move at most `rate_slew_rad_s2` per second, starting from the measured rates."""
        if self.mode is FlightMode.GUIDED:
            self.last_ref = None
            return np.array(guided_ref, dtype=float)
        ref = self._mode_references(x, dt_s)
        prev = self.last_ref if self.last_ref is not None else np.array([ref[0], x[Q], x[R]])
        step = self.settings.rate_slew_rad_s2 * dt_s
        ref[1:] = np.clip(ref[1:], prev[1:] - step, prev[1:] + step)
        self.last_ref = ref.copy()
        return ref

    def _mode_references(self, x: Array, dt_s: float) -> Array:
        s = self.settings
        if self.mode is FlightMode.MANUAL:
            return manual(self.sticks, x, s).as_array()
        hold = self.hold if self.hold is not None else capture(x)
        if self.mode is FlightMode.SURFACE:
            self.hold = hold
            return surface(hold, x, s).as_array()
        if self.mode is FlightMode.STABILIZE:
            ref, self.hold = stabilize(hold, self.sticks, x, dt_s, s)
            return ref.as_array()
        if self.failsafe_speed_m_s is not None:
            ref, self.hold = depth_hold(hold, CENTRED, x, dt_s, s)
            return replace(ref, u_m_s=self.failsafe_speed_m_s).as_array()
        ref, self.hold = depth_hold(hold, self.sticks, x, dt_s, s)
        return ref.as_array()

    def _enter(self, mode: FlightMode, x: Array) -> None:
        self.mode = mode
        self.last_ref = None  # the new mode's rates ramp from the measured ones
        self.failsafe_speed_m_s = None
        self.hold = capture(x)
