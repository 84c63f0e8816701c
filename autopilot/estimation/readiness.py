"""Is the estimate good enough to fly on? Convergence of the EKF over a window and freshness of each sensor:
the inputs of the pre-arm checks (ArduPilot's PreArm as the model) and of leaving the estimator failsafe.

Pure: the caller feeds vehicle times and the filter's standard deviations; nothing here reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from autopilot.model.state import PHI, PSI, THETA, U, W

CONVERGE_WINDOW_S = 1.0
"""Vehicle time the convergence criteria must hold without a break (after an initialisation)."""
MAX_VELOCITY_STD_M_S = 0.1
"""Largest standard deviation of u, v, w accepted as converged (the initial one is 0.5 m/s)."""
MAX_ROLL_PITCH_STD_RAD = math.radians(3.0)
MAX_YAW_STD_RAD = math.radians(10.0)

SENSOR_MAX_AGE_S = {"gyro": 0.1, "attitude": 0.1, "depth": 0.1, "dvl": 1.0}
"""Vehicle time since the last valid sample beyond which a sensor is stale for arming (the DVL runs slower)."""


@dataclass
class Convergence:
    """Tracks how long (vehicle time) the filter has been healthy with small enough standard deviations.

    ``converged`` is True once the criteria have held for ``window_s``, or, while vehicle time has not moved
    since the initialisation (a lockstep vehicle held at one step until armed: the estimate is exactly the
    sensors of that step, nothing can have drifted), once the filter is healthy with a small attitude
    uncertainty (the velocity may not be observed yet: the DVL comes at 5 Hz)."""

    window_s: float = CONVERGE_WINDOW_S
    held_s: float = 0.0
    """How long the criteria have held (vehicle s)."""
    ok_now: bool = False
    attitude_ok: bool = False
    _init_t_s: float | None = None
    _last_t_s: float | None = None

    def reset(self, t_s: float | None) -> None:
        """The filter was (re)initialised at vehicle time ``t_s`` (None: not yet)."""
        self.held_s, self.ok_now, self.attitude_ok = 0.0, False, False
        self._init_t_s = self._last_t_s = t_s

    def observe(self, t_s: float, std: NDArray[np.float64], healthy: bool) -> None:
        """The filter's state after the update of the step at vehicle time ``t_s``; ``std``: sqrt(diag P)."""
        if self._init_t_s is None:
            self._init_t_s = t_s
        dt = 0.0 if self._last_t_s is None else max(0.0, t_s - self._last_t_s)
        self._last_t_s = t_s
        s = std.tolist()  # plain floats: a handful of comparisons, every step
        self.attitude_ok = (
            healthy
            and all(math.isfinite(v) for v in s)
            and max(s[PHI : THETA + 1]) <= MAX_ROLL_PITCH_STD_RAD
            and s[PSI] <= MAX_YAW_STD_RAD
        )
        self.ok_now = self.attitude_ok and max(s[U : W + 1]) <= MAX_VELOCITY_STD_M_S
        self.held_s = self.held_s + dt if self.ok_now else 0.0

    @property
    def settled(self) -> bool:
        """The criteria held for the whole window (what leaving the estimator failsafe needs)."""
        return self.ok_now and self.held_s >= self.window_s

    @property
    def converged(self) -> bool:
        """Settled, or the attitude good while vehicle time has not moved since the initialisation (pre-arm)."""
        held_still = self._init_t_s is not None and self._last_t_s == self._init_t_s
        return self.settled or (held_still and self.attitude_ok)


@dataclass
class SensorAges:
    """Vehicle time of the last valid sample of each sensor; `stale(t_s)` names the first one too old."""

    last_t_s: dict[str, float] = field(default_factory=dict)
    first_t_s: float | None = None
    """The first step seen: a sensor not heard yet is stale only once its age limit has passed since then."""

    def observe(self, t_s: float, valid: dict[str, bool]) -> None:
        if self.first_t_s is None:
            self.first_t_s = t_s
        for name, ok in valid.items():
            if ok:
                self.last_t_s[name] = t_s

    def stale(self, t_s: float) -> str | None:
        for name, max_age in SENSOR_MAX_AGE_S.items():
            last = self.last_t_s.get(name, self.first_t_s)
            if last is None or t_s - last > max_age + 1e-9:
                return name
        return None


def prearm_failure(link_up: bool, stale_sensor: str | None, initialised: bool, converged: bool) -> str | None:
    """The first failed pre-arm check as a STATUSTEXT ("PreArm: ..."), or None when arming is safe."""
    if not link_up:
        return "PreArm: vehicle link down"
    if stale_sensor is not None:
        return f"PreArm: {stale_sensor} not fresh"
    if not initialised:
        return "PreArm: estimator not initialised"
    if not converged:
        return "PreArm: estimator not converged"
    return None
