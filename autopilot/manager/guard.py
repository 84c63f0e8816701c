"""The output guard: the last word before REMUS_ACTUATOR."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autopilot.model.vehicle import Limits

Array = NDArray[np.float64]


def guard_command(u: Array, limits: Limits) -> tuple[Array, bool]:
    """[stern_rad, rudder_rad, thrust_n] made safe: non-finite -> neutral (0), then clipped to the vehicle's
    limits. Returns a new array (never `u` itself) and whether anything changed (a controller bug or bad input
    got this far). Property: the result is always finite and inside the limits."""
    fin = limits.fin_max_rad
    stern, rudder, thrust = raw = np.asarray(u, dtype=float).reshape(3).tolist()
    safe = [
        min(max(stern if math.isfinite(stern) else 0.0, -fin), fin),
        min(max(rudder if math.isfinite(rudder) else 0.0, -fin), fin),
        min(max(thrust if math.isfinite(thrust) else 0.0, limits.thrust_min_n), limits.thrust_max_n),
    ]
    return np.array(safe), safe != raw  # NaN != 0.0: a replaced non-finite value counts too
