"""Local offsets (metres from a deployment point) <-> geographic coordinates.

``spherical`` is the paper's Equation 3 on a sphere of radius ``R = 6 371 393 m``::

    lat = lat0 + 180 * north / (pi * R)
    lon = lon0 + 180 * east / (pi * R * cos(lat))      # cosine of the *new* latitude

(the paper names its second axis ``s`` but adds it to the latitude: it is the northward
offset). ``wgs84`` goes through the local tangent plane (ENU) at the origin on the WGS84
ellipsoid, with PROJ's ``topocentric`` conversion. The two differ mostly by the sphere's radius
against the ellipsoid's local radii of curvature (about 0.3 % at 30 N): some 3 m at 1 km, 31 m
at 10 km and 0.5 km at 100 km (see the README's table, made by ``geodesy_table``).
Axes are ENU (x east, y north, z up; depth = -z, REP-103).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import GeodesyError

R_PAPER = 6371393.0  # m, the paper's Earth radius
GEODESY_MODELS = ("spherical", "wgs84")
MAX_ABS_LAT = 89.999  # beyond this the east offset has no meaning: a pole


def wrap_lon(lon: ArrayLike) -> np.ndarray:
    """Longitude wrapped into [-180, 180)."""
    return (np.asarray(lon, dtype=np.float64) + 180.0) % 360.0 - 180.0


def _check_origin(lat0: float, lon0: float) -> None:
    if not (np.isfinite(lat0) and np.isfinite(lon0)):
        raise GeodesyError(f"origin ({lat0}, {lon0}) is not a finite latitude/longitude")
    if abs(lat0) > MAX_ABS_LAT:
        raise GeodesyError(f"origin latitude {lat0} is at a pole (|lat| must be < "
                           f"{MAX_ABS_LAT}): east offsets are undefined there")


def _check_model(geodesy: str) -> None:
    if geodesy not in GEODESY_MODELS:
        raise GeodesyError(f"unknown geodesy {geodesy!r} (choose {' or '.join(GEODESY_MODELS)})")


@functools.lru_cache(maxsize=64)
def _topocentric(lat0: float, lon0: float) -> Any:
    from pyproj import Transformer
    return Transformer.from_pipeline(
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        "+step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0=0")


def offset_to_geographic(lat0: float, lon0: float, east: ArrayLike, north: ArrayLike,
                         geodesy: str = "spherical", up: ArrayLike = 0.0) -> tuple[Any, Any]:
    """(lat, lon) in degrees of a point ``east``/``north`` metres from the origin.

    Scalars or arrays. Longitudes are wrapped into [-180, 180). A result at or beyond a pole is
    a :class:`GeodesyError`.
    """
    if geodesy == "spherical" and type(east) is float and type(north) is float:
        return _spherical_scalar(lat0, lon0, east, north)
    _check_model(geodesy)
    _check_origin(lat0, lon0)
    e = np.asarray(east, dtype=np.float64)
    n = np.asarray(north, dtype=np.float64)
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(n))):
        raise GeodesyError("east/north offsets must be finite numbers")
    if geodesy == "spherical":
        lat = lat0 + 180.0 * n / (np.pi * R_PAPER)
        if np.any(np.abs(lat) > MAX_ABS_LAT):
            raise GeodesyError(f"a north offset of {float(np.max(np.abs(n))):.0f} m from "
                               f"latitude {lat0} reaches a pole")
        lon = lon0 + 180.0 * e / (np.pi * R_PAPER * np.cos(np.radians(lat)))
    else:
        u = np.broadcast_to(np.asarray(up, dtype=np.float64), np.broadcast(e, n).shape)
        lon, lat, _ = _topocentric(float(lat0), float(lon0)).transform(
            *np.broadcast_arrays(e, n), u, direction="INVERSE")
        lat, lon = np.asarray(lat), np.asarray(lon)
        if not np.all(np.isfinite(lat)) or np.any(np.abs(lat) > MAX_ABS_LAT):
            raise GeodesyError(f"offsets from ({lat0}, {lon0}) leave the valid range "
                               "(a pole or beyond the tangent plane)")
    lon = wrap_lon(lon)
    if lat.ndim == 0:
        return float(lat), float(lon)
    return lat, lon


def _spherical_scalar(lat0: float, lon0: float, east: float, north: float
                      ) -> tuple[float, float]:
    """Equation 3 for one point in plain Python (the hot path of poses and floats)."""
    if not (math.isfinite(lat0) and math.isfinite(lon0) and math.isfinite(east)
            and math.isfinite(north)):
        raise GeodesyError(f"origin ({lat0}, {lon0}) and offsets ({east}, {north}) must be "
                           "finite numbers")
    if abs(lat0) > MAX_ABS_LAT:
        raise GeodesyError(f"origin latitude {lat0} is at a pole (|lat| must be < "
                           f"{MAX_ABS_LAT}): east offsets are undefined there")
    lat = lat0 + 180.0 * north / (math.pi * R_PAPER)
    if abs(lat) > MAX_ABS_LAT:
        raise GeodesyError(f"a north offset of {abs(north):.0f} m from latitude {lat0} reaches "
                           "a pole")
    lon = lon0 + 180.0 * east / (math.pi * R_PAPER * math.cos(math.radians(lat)))
    return lat, (lon + 180.0) % 360.0 - 180.0


def geographic_to_offset(lat0: float, lon0: float, lat: ArrayLike, lon: ArrayLike,
                         geodesy: str = "spherical") -> tuple[Any, Any]:
    """(east, north) in metres of a geographic point from the origin: the inverse conversion."""
    _check_model(geodesy)
    _check_origin(lat0, lon0)
    la = np.asarray(lat, dtype=np.float64)
    lo = np.asarray(lon, dtype=np.float64)
    if np.any(~np.isfinite(la)) or np.any(np.abs(la) > MAX_ABS_LAT):
        raise GeodesyError("latitude must be finite and away from the poles")
    if geodesy == "spherical":
        north = (la - lat0) * np.pi * R_PAPER / 180.0
        east = wrap_lon(lo - lon0) * np.pi * R_PAPER * np.cos(np.radians(la)) / 180.0
    else:
        # The exact inverse of offset_to_geographic: the point of the tangent plane (up = 0)
        # whose geodetic latitude/longitude are (lat, lon). Start from the ellipsoid point's
        # ENU coordinates and correct by the local metric a few times (converges to < 1 um).
        t = _topocentric(float(lat0), float(lon0))
        la, lo = np.broadcast_arrays(la, wrap_lon(lo))
        e, n, _ = t.transform(lo, la, np.zeros(la.shape))
        e, n = np.asarray(e, dtype=np.float64), np.asarray(n, dtype=np.float64)
        for _ in range(12):
            glon, glat, _ = t.transform(e, n, np.zeros(la.shape), direction="INVERSE")
            dn = (la - np.asarray(glat)) * np.pi * 6.3e6 / 180.0
            de = wrap_lon(lo - np.asarray(glon)) * np.pi * 6.3e6 * np.cos(np.radians(la)) / 180.0
            e, n = e + de, n + dn
            if np.max(np.abs(de), initial=0) < 1e-9 and np.max(np.abs(dn), initial=0) < 1e-9:
                break
        east, north = e, n
    if np.ndim(east) == 0:
        return float(east), float(north)
    return east, north


def great_circle_distance(lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike,
                          radius: float = R_PAPER) -> Any:
    """Great-circle distance in metres (the paper's Equation 4), by the haversine formula,
    which is the same distance as the spherical law of cosines but exact for short ones."""
    p1, p2 = np.radians(lat1), np.radians(lat2)
    dphi = p2 - p1
    dlmb = np.radians(np.asarray(lon2, dtype=np.float64) - np.asarray(lon1, dtype=np.float64))
    h = np.sin(dphi / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dlmb / 2) ** 2
    d = 2.0 * radius * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))
    return float(d) if np.ndim(d) == 0 else d


def geodesy_table(lat0: float = 30.0, lon0: float = 130.0,
                  distances_m: tuple[float, ...] = (1e3, 1e4, 1e5)) -> list[dict]:
    """How far the spherical and WGS84 conversions put the same offset apart (metres),
    for an offset along north, east and north-east at each distance."""
    rows = []
    for d in distances_m:
        worst = 0.0
        for bearing in (0.0, 45.0, 90.0):
            e = d * np.sin(np.radians(bearing))
            n = d * np.cos(np.radians(bearing))
            a = offset_to_geographic(lat0, lon0, e, n, "spherical")
            b = offset_to_geographic(lat0, lon0, e, n, "wgs84")
            worst = max(worst, great_circle_distance(a[0], a[1], b[0], b[1]))
        rows.append({"distance_m": d, "max_separation_m": worst})
    return rows
