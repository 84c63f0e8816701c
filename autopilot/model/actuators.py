"""The actuator model: fin slew-rate limit and saturation, first-order thrust lag and thrust limits.

One model for every simulator (in-process runner, campaigns, SITL vehicle) and for the autopilot's own
predictions (the EKF's modelled actual inputs, the MPC's increment limits), all built from the vehicle file's
``[limits]`` section. Positions and commands are [stern plane rad, rudder rad, propeller thrust N]
(``autopilot.model.state`` STERN, RUDDER, THRUST).

Over one step of dt the fins move toward the saturated command by at most ``fin_rate * dt`` and the thrust follows
the saturated command through the exact zero-order-hold discretisation of ``tau * dT/dt = T_cmd - T``. The
position reached at the end of the step is the input held over the step (the plant's zero-order hold), so a fin
can never be ahead of its rate limit and the first step already feels the lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot.model.vehicle import Vehicle

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ActuatorModel:
    """The actuators of one vehicle. Methods are pure: they return new arrays and never modify their arguments."""

    fin_max_rad: float
    """Stern-plane and rudder deflection limit, symmetric (rad)."""
    fin_rate_rad_s: float
    """Fin slew-rate limit (rad/s)."""
    thrust_min_n: float
    """Lowest propeller thrust (N)."""
    thrust_max_n: float
    """Highest propeller thrust (N)."""
    thrust_time_constant_s: float
    """First-order thrust lag (s); 0 makes the thrust follow its command within the step."""

    def __post_init__(self) -> None:
        if not (self.fin_max_rad > 0.0 and self.fin_rate_rad_s > 0.0 and self.thrust_time_constant_s >= 0.0):
            raise ValueError(f"actuator limits must be positive: {self}")
        if not self.thrust_max_n > self.thrust_min_n:
            raise ValueError(f"thrust_max_n must exceed thrust_min_n: {self}")

    @classmethod
    def of(cls, vehicle: Vehicle) -> ActuatorModel:
        """The actuator model of a vehicle file's ``[limits]``."""
        lim = vehicle.limits
        return cls(
            fin_max_rad=lim.fin_max_rad,
            fin_rate_rad_s=math.radians(lim.fin_rate_max_deg_s),
            thrust_min_n=lim.thrust_min_n,
            thrust_max_n=lim.thrust_max_n,
            thrust_time_constant_s=lim.thrust_time_constant_s,
        )

    def fin_step_rad(self, dt_s: float) -> float:
        """Largest fin movement over one step of dt_s (rad): the rate limit as an increment limit."""
        return self.fin_rate_rad_s * dt_s

    def thrust_gain(self, dt_s: float) -> float:
        """alpha in T+ = T + alpha (T_cmd - T): 1 - exp(-dt / tau), the exact ZOH step of the first-order lag."""
        tau = self.thrust_time_constant_s
        return 1.0 - math.exp(-dt_s / tau) if tau > 0.0 else 1.0

    def saturate(self, command: Array) -> Array:
        """The command clipped to the deflection and thrust limits (a new array)."""
        fin = self.fin_max_rad
        return np.array(
            [
                min(max(float(command[0]), -fin), fin),
                min(max(float(command[1]), -fin), fin),
                min(max(float(command[2]), self.thrust_min_n), self.thrust_max_n),
            ]
        )

    def step(self, position: Array, command: Array, dt_s: float) -> Array:
        """Actual positions after dt_s, starting at ``position`` and driven by ``command`` (both (3,)).

        Guarantees: each fin moves by at most ``fin_step_rad(dt_s)``; a fin within its limit stays within it;
        the thrust moves a fraction ``thrust_gain(dt_s)`` of the way to the saturated command, so a thrust within
        its limits stays within them.
        """
        fin, step = self.fin_max_rad, self.fin_step_rad(dt_s)
        stern, rudder, thrust = (float(v) for v in position[:3])  # plain floats: the same IEEE result as np.clip
        stern_cmd, rudder_cmd, thrust_cmd = (float(v) for v in command[:3])
        stern += min(max(min(max(stern_cmd, -fin), fin) - stern, -step), step)
        rudder += min(max(min(max(rudder_cmd, -fin), fin) - rudder, -step), step)
        thrust_cmd = min(max(thrust_cmd, self.thrust_min_n), self.thrust_max_n)
        thrust += self.thrust_gain(dt_s) * (thrust_cmd - thrust)
        return np.array([stern, rudder, thrust])


def trim_thrust_n(vehicle: Vehicle, u_m_s: float) -> float:
    """Thrust that holds forward speed u in a straight run, within the thrust limits (N): X_prop = -X_u|u| u |u|."""
    lim = vehicle.limits
    return min(max(-vehicle.hydro.X_uu * u_m_s * abs(u_m_s), lim.thrust_min_n), lim.thrust_max_n)


def trim_position(vehicle: Vehicle, u_m_s: float) -> Array:
    """Actuator positions of a straight run at forward speed u: fins centred, thrust at trim (the start of a run)."""
    return np.array([0.0, 0.0, trim_thrust_n(vehicle, u_m_s)])
