"""Geodesy: the paper's Equation 3, WGS84 through the tangent plane, round trips, edges."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ocean_current_core.errors import GeodesyError
from ocean_current_core.geodesy import (R_PAPER, geodesy_table, geographic_to_offset,
                                        great_circle_distance, offset_to_geographic, wrap_lon)


def test_equation_3_by_hand():
    lat, lon = offset_to_geographic(30.0, 130.0, 1000.0, 2000.0)
    lat_expected = 30.0 + 180.0 * 2000.0 / (math.pi * R_PAPER)
    lon_expected = 130.0 + 180.0 * 1000.0 / (math.pi * R_PAPER * math.cos(math.radians(
        lat_expected)))
    assert lat == pytest.approx(lat_expected, abs=1e-13)
    assert lon == pytest.approx(lon_expected, abs=1e-13)


def test_great_circle_distance_equation_4():
    # One degree of latitude on the paper's sphere.
    assert great_circle_distance(10.0, 20.0, 11.0, 20.0) == pytest.approx(
        math.pi * R_PAPER / 180.0, rel=1e-12)
    assert great_circle_distance(0.0, 179.5, 0.0, -179.5) == pytest.approx(
        math.pi * R_PAPER / 180.0, rel=1e-12)


def test_longitude_wraps_across_180():
    lat, lon = offset_to_geographic(10.0, 179.99, 5000.0, 0.0)
    assert -180.0 <= lon < -179.9
    e, n = geographic_to_offset(10.0, 179.99, lat, lon)
    assert e == pytest.approx(5000.0, abs=1e-6) and n == pytest.approx(0.0, abs=1e-6)
    assert wrap_lon(540.0) == -180.0


def test_poles_and_bad_values_are_clear_errors():
    with pytest.raises(GeodesyError, match="at a pole"):
        offset_to_geographic(90.0, 0.0, 10.0, 10.0)
    with pytest.raises(GeodesyError, match="reaches a pole"):
        offset_to_geographic(89.0, 0.0, 0.0, 200e3)
    with pytest.raises(GeodesyError, match="finite"):
        offset_to_geographic(10.0, 0.0, float("nan"), 0.0)
    with pytest.raises(GeodesyError, match="unknown geodesy 'flat'"):
        offset_to_geographic(10.0, 0.0, 0.0, 0.0, "flat")


def test_wgs84_differs_from_the_sphere_by_a_fraction_of_a_percent():
    rows = geodesy_table(30.0, 130.0)
    for r in rows:
        assert 0.0005 * r["distance_m"] < r["max_separation_m"] < 0.01 * r["distance_m"]


@settings(max_examples=200, deadline=None)
@given(st.floats(-80, 80), st.floats(-180, 180), st.floats(-2e5, 2e5), st.floats(-2e5, 2e5),
       st.sampled_from(["spherical", "wgs84"]))
def test_round_trips(lat0, lon0, east, north, model):
    lat, lon = offset_to_geographic(lat0, lon0, east, north, model)
    e, n = geographic_to_offset(lat0, lon0, lat, lon, model)
    assert e == pytest.approx(east, abs=1e-5) and n == pytest.approx(north, abs=1e-5)


def test_arrays():
    lat, lon = offset_to_geographic(0.0, 0.0, np.array([0.0, 1000.0]), np.array([0.0, 0.0]))
    assert lat.shape == (2,) and lon[0] == 0.0 and lon[1] > 0
