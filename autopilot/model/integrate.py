"""Fixed-step integrators, kept outside the model."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def rk4_step(f: Callable[[Array], Array], x: Array, dt: float) -> Array:
    """One classical Runge-Kutta step of dx/dt = f(x) with step dt (fourth-order: global error ~ dt^4)."""
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
