"""Wire encodings both ends of a link share (messages/README.md): pressure <-> depth, vehicle time <-> lockstep
step and boot milliseconds, the setpoint type masks the autopilot accepts. Pure functions, no pymavlink."""

from __future__ import annotations

SURFACE_PRESSURE_HPA = 1013.25
"""Absolute pressure at the surface (hPa): the standard atmosphere."""
WATER_DENSITY_KG_M3 = 1025.0
GRAVITY_M_S2 = 9.81
STEP_USEC = 10_000
"""One lockstep step of vehicle time (µs): REMUS_ACTUATOR.step = time_usec // STEP_USEC."""

SETPOINT_TYPE_MASKS = (0x81, 0xC1)
"""SET_ATTITUDE_TARGET type_masks the autopilot takes (messages/README.md): attitude (0x80) and roll rate (0x01)
ignored, thrust (0x40) may be ignored too. Any other mask is rejected."""


def depth_to_abs_pressure_hpa(depth_m: float) -> float:
    """Absolute pressure (hPa) at depth (m, positive down): 1013.25 + rho g z / 100, HIL_SENSOR.abs_pressure."""
    return SURFACE_PRESSURE_HPA + WATER_DENSITY_KG_M3 * GRAVITY_M_S2 * depth_m / 100.0


def abs_pressure_hpa_to_depth(pressure_hpa: float) -> float:
    """Inverse of :func:`depth_to_abs_pressure_hpa` (m, positive down)."""
    return (pressure_hpa - SURFACE_PRESSURE_HPA) * 100.0 / (WATER_DENSITY_KG_M3 * GRAVITY_M_S2)


def boot_ms(time_usec: int) -> int:
    """time_boot_ms (uint32, wraps) of vehicle time `time_usec` (µs): how ATTITUDE is matched to its step."""
    return (time_usec // 1000) & 0xFFFFFFFF


def step_of(time_usec: int) -> int:
    """The lockstep step number (uint32, wraps) of vehicle time `time_usec` (µs)."""
    return (time_usec // STEP_USEC) & 0xFFFFFFFF
