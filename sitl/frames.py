"""One lockstep step on the wire: the SITL's sensor frames (ATTITUDE, REMUS_DVL, HIL_SENSOR) and the ground
truth (HIL_STATE_QUATERNION) for step k, packed as pymavlink would (messages/README.md). Pure functions."""

from __future__ import annotations

import math

from autopilot.control.base import Array
from autopilot.model.state import PHI, PSI, THETA, P, Q, R, U, W, X, Y, Z
from messages import mav, wire
from messages.mav import Message
from sitl.sensors import SensorFrame

DT_USEC = wire.STEP_USEC
"""One lockstep step of vehicle time (µs)."""
_M_PER_DEG = 111_320.0


def euler_to_quaternion(phi: float, theta: float, psi: float) -> list[float]:
    """[w, x, y, z] of the ZYX Euler rotation NED -> body."""
    cr, sr, cp, sp = math.cos(phi / 2), math.sin(phi / 2), math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def step_frames(k: int, x: Array, s: SensorFrame) -> list[Message]:
    """Step k's frames in wire order: ATTITUDE, REMUS_DVL (DVL steps), HIL_SENSOR, HIL_STATE_QUATERNION (truth).

    Packed at once (`mav.packed_message`: one struct.pack each, byte-identical frames), since they are built
    on the lockstep's critical path every step."""
    t_usec = k * DT_USEC
    out: list[Message] = []
    gyro = s.gyro_rad_s.tolist() if s.gyro_rad_s is not None else [math.nan] * 3
    if s.attitude_rad is not None:
        a = s.attitude_rad.tolist()
        out.append(
            mav.packed_message(
                "ATTITUDE",
                time_boot_ms=wire.boot_ms(t_usec),
                roll=float(a[0]),
                pitch=float(a[1]),
                yaw=float(a[2]),
                rollspeed=float(gyro[0]),
                pitchspeed=float(gyro[1]),
                yawspeed=float(gyro[2]),
            )
        )
    if s.dvl_m_s is not None:
        v = s.dvl_m_s.tolist() if s.dvl_valid else [0.0] * 3
        out.append(
            mav.packed_message(
                "REMUS_DVL",
                time_usec=t_usec,
                vx=float(v[0]),
                vy=float(v[1]),
                vz=float(v[2]),
                fom=0.01,
                valid=int(s.dvl_valid),
            )
        )
    pressure = s.abs_pressure_hpa
    out.append(
        mav.packed_message(
            "HIL_SENSOR",
            time_usec=t_usec,
            xacc=0.0,
            yacc=0.0,
            zacc=0.0,
            xgyro=float(gyro[0]),
            ygyro=float(gyro[1]),
            zgyro=float(gyro[2]),
            xmag=0.0,
            ymag=0.0,
            zmag=0.0,
            abs_pressure=float(pressure) if pressure is not None else float("nan"),
            diff_pressure=0.0,
            pressure_alt=0.0,
            temperature=0.0,
            fields_updated=0x238,
            id=0,
        )
    )
    out.append(truth_frame(t_usec, x))
    return out


def truth_frame(t_usec: int, x: Array) -> Message:
    def cm_s(v: float) -> int:
        return int(max(-32768, min(32767, round(v * 100))))

    xs: list[float] = x.tolist()
    phi, theta, psi = xs[PHI], xs[THETA], xs[PSI]
    c, s = math.cos, math.sin
    # Body -> NED velocity (Fossen J1).
    u, v, w = xs[U], xs[U + 1], xs[W]
    vn = c(psi) * c(theta) * u + (-s(psi) * c(phi) + c(psi) * s(theta) * s(phi)) * v
    vn += (s(psi) * s(phi) + c(psi) * c(phi) * s(theta)) * w
    ve = s(psi) * c(theta) * u + (c(psi) * c(phi) + s(phi) * s(theta) * s(psi)) * v
    ve += (-c(psi) * s(phi) + s(theta) * s(psi) * c(phi)) * w
    vd = -s(theta) * u + c(theta) * s(phi) * v + c(theta) * c(phi) * w
    return mav.packed_message(
        "HIL_STATE_QUATERNION",
        time_usec=t_usec,
        attitude_quaternion=euler_to_quaternion(phi, theta, psi),
        rollspeed=xs[P],
        pitchspeed=xs[Q],
        yawspeed=xs[R],
        lat=round(xs[X] / _M_PER_DEG * 1e7),
        lon=round(xs[Y] / _M_PER_DEG * 1e7),
        alt=round(-xs[Z] * 1000),
        vx=cm_s(vn),
        vy=cm_s(ve),
        vz=cm_s(vd),
        ind_airspeed=0,
        true_airspeed=0,
        xacc=0,
        yacc=0,
        zacc=0,
    )
