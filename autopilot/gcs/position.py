"""A position for ground stations: the EKF's NED position (dead reckoning from the dive point: the vehicle has
no GNSS under water) placed on the map from a configured origin, as GLOBAL_POSITION_INT and HOME_POSITION
fields want it. Pure functions, no I/O.

The local tangent plane at the origin is mapped with the WGS-84 radii of curvature at the origin's latitude
(flat earth): within 10 km of the origin the error is below 1 m, far below a dead-reckoning drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A_M = 6_378_137.0
"""WGS-84 semi-major axis (m)."""
WGS84_E2 = 6.694_379_990_14e-3
"""WGS-84 first eccentricity squared."""


@dataclass(frozen=True)
class Origin:
    """Where the vehicle's NED origin (x = y = z = 0, the dive point at the surface) is on the earth."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    """Altitude of the water surface above mean sea level (m)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -89.0 <= self.lat_deg <= 89.0):
            raise ValueError(f"origin latitude must be within ±89°, got {self.lat_deg!r}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"origin longitude must be within ±180°, got {self.lon_deg!r}")
        if not math.isfinite(self.alt_m):
            raise ValueError(f"origin altitude must be finite, got {self.alt_m!r}")


def parse_origin(text: str) -> Origin:
    """`LAT,LON` or `LAT,LON,ALT` (degrees, degrees, m) as given to `--origin`; ValueError with the reason."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in (2, 3):
        raise ValueError(f"origin must be LAT,LON[,ALT], got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"origin must be LAT,LON[,ALT] in degrees (and m), got {text!r}") from None
    return Origin(*values)


def radii_m(lat_deg: float) -> tuple[float, float]:
    """(meridian, prime-vertical) radii of curvature of WGS-84 at latitude `lat_deg` (m)."""
    s2 = math.sin(math.radians(lat_deg)) ** 2
    w = math.sqrt(1.0 - WGS84_E2 * s2)
    return WGS84_A_M * (1.0 - WGS84_E2) / w**3, WGS84_A_M / w


def geodetic_from_ned(origin: Origin, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
    """(latitude °, longitude °, altitude m MSL) of the NED point (m from the origin; down is depth)."""
    r_n, r_e = radii_m(origin.lat_deg)
    lat = origin.lat_deg + math.degrees(north_m / r_n)
    lon = origin.lon_deg + math.degrees(east_m / (r_e * math.cos(math.radians(origin.lat_deg))))
    lon = (lon + 180.0) % 360.0 - 180.0
    return lat, lon, origin.alt_m - down_m


def ned_from_geodetic(origin: Origin, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """The inverse of `geodetic_from_ned` (m from the origin, NED)."""
    r_n, r_e = radii_m(origin.lat_deg)
    d_lon = (lon_deg - origin.lon_deg + 180.0) % 360.0 - 180.0
    north = math.radians(lat_deg - origin.lat_deg) * r_n
    east = math.radians(d_lon) * r_e * math.cos(math.radians(origin.lat_deg))
    return north, east, origin.alt_m - alt_m


def heading_cdeg(psi_rad: float) -> int:
    """Heading as GLOBAL_POSITION_INT.hdg wants it: centidegrees 0..35999 (0 = north, clockwise)."""
    return round(math.degrees(psi_rad) * 100.0) % 36000
