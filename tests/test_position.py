"""The dead-reckoned position on the map (autopilot/gcs/position.py): the NED ↔ geodetic mapping round-trips,
has the right scale, and the origin is checked."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.gcs.position import Origin, geodetic_from_ned, heading_cdeg, ned_from_geodetic, parse_origin

origins = st.builds(Origin, st.floats(-80.0, 80.0), st.floats(-180.0, 180.0), st.floats(-10.0, 10.0))
metres = st.floats(-10_000.0, 10_000.0)


@given(origins, metres, metres, st.floats(0.0, 100.0))
def test_round_trip_within_a_millimetre(o: Origin, n: float, e: float, d: float) -> None:
    back = ned_from_geodetic(o, *geodetic_from_ned(o, n, e, d))
    assert back == pytest.approx((n, e, d), abs=1e-3)


def test_scale_and_directions() -> None:
    o = Origin(42.0, -70.0)
    lat, lon, alt = geodetic_from_ned(o, 1000.0, 0.0, 5.0)
    assert (lat - 42.0) * 111_000 == pytest.approx(1000.0, rel=0.01) and lon == -70.0 and alt == -5.0
    lat, lon, _ = geodetic_from_ned(o, 0.0, 1000.0, 0.0)
    assert lat == 42.0 and (lon + 70.0) * 111_000 * math.cos(math.radians(42.0)) == pytest.approx(1000.0, rel=0.01)


def test_heading_in_centidegrees() -> None:
    assert heading_cdeg(0.0) == 0 and heading_cdeg(math.pi / 2) == 9000 and heading_cdeg(-math.pi / 2) == 27000
    assert 0 <= heading_cdeg(-1e-9) <= 35999


def test_origin_is_checked() -> None:
    assert parse_origin("41.5, -70.7") == Origin(41.5, -70.7)
    assert parse_origin("41.5,-70.7,2") == Origin(41.5, -70.7, 2.0)
    for bad in ("41.5", "a,b", "95,0", "0,200", "nan,0"):
        with pytest.raises(ValueError):
            parse_origin(bad)
