"""The fin monitor: a stern plane or rudder that does not follow its command, seen in the EKF's gyro residual."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autopilot.estimation.sensor_step import MAX_PREDICT_DT_S

Array = NDArray[np.float64]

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
