"""Kinematics of the ZYX Euler angles, written once: body <-> NED rotation (J1), Euler-rate transform (J2), the
quaternion of the same rotation, and heading wrap. Pure functions (Fossen 2011, ch. 2)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# |cos(theta)| below this is treated as the Euler-angle singularity (theta = +-90 deg).
_COS_THETA_MIN = 1e-6


class GimbalLockError(ValueError):
    """Pitch reached +-90 deg, where the ZYX Euler-rate transform J2 is singular."""


def J1(phi: float, theta: float, psi: float) -> Array:
    """Body-to-NED rotation R_zyx(phi, theta, psi) (Fossen eq. 2.18). Orthonormal, det +1."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
            [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
            [-st, ct * sf, ct * cf],
        ]
    )


def J2(phi: float, theta: float) -> Array:
    """Euler-angle rate transform: [phi_dot, theta_dot, psi_dot] = J2 [p, q, r] (Fossen eq. 2.28).

    Raises GimbalLockError at theta = +-90 deg, where it is singular.
    """
    ct = math.cos(theta)
    if abs(ct) < _COS_THETA_MIN:
        raise GimbalLockError(f"pitch theta = {math.degrees(theta):.4f} deg: Euler-rate transform J2 is singular")
    cf, sf, tt = math.cos(phi), math.sin(phi), math.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def euler_to_quaternion(phi: float, theta: float, psi: float) -> list[float]:
    """[w, x, y, z] of the ZYX Euler rotation body -> NED, the same rotation as J1 (unit norm; Fossen eq. 2.40)."""
    cr, sr, cp, sp = math.cos(phi / 2), math.sin(phi / 2), math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    a = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if a == -math.pi else a
