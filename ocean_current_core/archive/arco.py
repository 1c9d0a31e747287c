"""Archives as others publish them: Copernicus Marine's "ARCO" Zarr stores and their kin.

What is read (the layouts of the ``copernicusmarine`` toolbox's stores, and what xarray writes
for a packed NetCDF): a Zarr group (format 2 with consolidated ``.zmetadata``, or format 3),
arrays named by ``_ARRAY_DIMENSIONS`` (format 2) or ``dimension_names`` (format 3):

* ``uo``/``vo`` (or the variables whose ``standard_name`` is eastward/northward sea water
  velocity) on ``(time, elevation|depth, latitude, longitude)``;
* ``elevation`` negative and ascending (-5727.9 .. -0.494 m), turned into depth; or ``depth``
  positive down;
* float32 with the fill value 9.969e36 declared as the array's fill value, or int16 packed with
  ``scale_factor``/``add_offset``/``_FillValue``: both decoded to m/s with NaN where invalid;
* ``time`` in ``<units> since <date>`` (hours since 1950-01-01 for CMEMS), any chunking (the
  ``geoChunked`` 177 x 2 x 32 x 64 and ``timeChunked`` 1 x 1 x 512 x 2048 layouts alike).

A chunk that is not there (a 404 over HTTP) is read as the fill value: all-invalid, not an
error, as Zarr specifies. A local path or an ``http(s)://`` URL (through fsspec) are the same
code path. Read-only: the project's own archives are written by ``zarr_archive``. A region's
chunks (``u`` and ``v`` alike) are requested together, at most ``concurrency`` at once
(:mod:`.fetch`).
"""

from __future__ import annotations

import os
from collections.abc import Hashable
from typing import Any

import numpy as np

from ..errors import DatabaseError, TimeSelectionError
from ..memory import MemoryBudget, default_budget
from ..snapshot import Region, Snapshot
from ..source import GridAxes, path_location
from .concurrency import resolve_concurrency
from .. import times as _times

EAST = ("eastward_sea_water_velocity",)
NORTH = ("northward_sea_water_velocity",)


def _dims(array: Any) -> tuple[str, ...]:
    names = getattr(array.metadata, "dimension_names", None)
    if names:
        return tuple(names)
    return tuple(array.attrs.get("_ARRAY_DIMENSIONS", ()))


class ArcoArchive:
    """A published Zarr store of currents, read as a source (see the module docstring)."""

    def __init__(self, location: str, *, budget: MemoryBudget | None = None,
                 concurrency: int | None = None) -> None:
        import warnings

        from .fetch import open_read_group, read_regions

        self.path = location
        self.budget = budget or default_budget()
        self.concurrency = resolve_concurrency(concurrency)
        self._read_regions = read_regions
        self._chunk_key = ("arco chunk", path_location(location))  # a published store is fixed
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Consolidated metadata")
                self._group: Any = open_read_group(location, self.concurrency)
            arrays: dict[str, Any] = {name: self._group[name]
                                      for name in self._group.array_keys()}
        except (OSError, ValueError, KeyError, FileNotFoundError) as exc:
            raise DatabaseError(f"{location}: cannot open the Zarr store ({exc})") from None
        except Exception as exc:  # aiohttp/fsspec errors for an unreachable URL
            raise DatabaseError(f"{location}: cannot reach the Zarr store "
                                f"({type(exc).__name__}: {exc})") from None
        self.u_name = self._pick(arrays, EAST, ("uo", "u", "water_u"), "eastward")
        self.v_name = self._pick(arrays, NORTH, ("vo", "v", "water_v"), "northward")
        u = arrays[self.u_name]
        dims = _dims(u)
        if len(dims) != 4:
            raise DatabaseError(f"{location}: {self.u_name!r} has dimensions {dims}; expected "
                                "(time, elevation|depth, latitude, longitude)")
        self._dims = dims
        t_name, z_name, y_name, x_name = dims
        for name in dims:
            if name not in arrays:
                raise DatabaseError(f"{location}: no coordinate array {name!r}")
        lon = np.asarray(arrays[x_name][:], dtype=np.float64)
        lat = np.asarray(arrays[y_name][:], dtype=np.float64)
        z = np.asarray(arrays[z_name][:], dtype=np.float64)
        elevation = z_name == "elevation" or str(arrays[z_name].attrs.get("positive", "")) == "up"
        depth = -z if elevation else z
        self._flip = {"z": bool(depth.size > 1 and depth[0] > depth[-1]),
                      "y": bool(lat.size > 1 and lat[0] > lat[-1])}
        if lon.size > 1 and not np.all(np.diff(lon) > 0):
            raise DatabaseError(f"{location}: longitude {x_name!r} is not ascending")
        self._axes = GridAxes(lon=lon, lat=lat[::-1].copy() if self._flip["y"] else lat,
                              depth=depth[::-1].copy() if self._flip["z"] else depth)
        self._times = self._decode_times(arrays[t_name])
        self._index = {t: k for k, t in enumerate(self._times)}
        self._decode = {name: self._codec(arrays[name]) for name in (self.u_name, self.v_name)}
        self.tile = tuple(int(c) for c in u.chunks[2:4])
        self._arrays = {n: arrays[n] for n in (self.u_name, self.v_name)}  # opened once

    def _pick(self, arrays: dict, standard: tuple[str, ...], names: tuple[str, ...],
              what: str) -> str:
        for n, a in arrays.items():
            if str(a.attrs.get("standard_name", "")) in standard:
                return n
        for n in names:
            if n in arrays:
                return n
        raise DatabaseError(f"{self.path}: no {what} velocity (no array with standard_name "
                            f"{standard[0]!r}, nor one named {'/'.join(names)})")

    def _decode_times(self, array: Any) -> list[str]:
        units = str(array.attrs.get("units", ""))
        calendar = str(array.attrs.get("calendar", "standard"))
        if " since " not in units:
            raise DatabaseError(f"{self.path}: time has units {units!r}, expected "
                                "'<unit> since <date>'")
        values = np.asarray(array[:], dtype=np.float64)
        out = []
        import cftime  # here: only an ARCO store's times need it
        for d in np.atleast_1d(cftime.num2date(values, units, calendar,
                                               only_use_cftime_datetimes=True)):
            out.append(f"{d.year:04d}-{d.month:02d}-{d.day:02d}T{d.hour:02d}:{d.minute:02d}:"
                       f"{d.second:02d}Z")
        if out != sorted(out) or len(set(out)) != len(out):
            raise DatabaseError(f"{self.path}: times are not strictly ascending")
        return out

    def _codec(self, array: Any) -> tuple[float | None, float, float]:
        """(fill value, scale, offset) of a variable: CF attributes, else the array's own."""
        attrs = array.attrs
        fill = attrs.get("_FillValue", attrs.get("missing_value", array.fill_value))
        scale = float(attrs.get("scale_factor", 1.0))
        offset = float(attrs.get("add_offset", 0.0))
        units = str(attrs.get("units", "m s-1")).strip()
        if units not in ("m s-1", "m/s", "m.s-1", "meter second-1", "m s**-1"):
            raise DatabaseError(f"{self.path}: {array.name!r} has units {units!r}; this "
                                "reader takes m s-1")
        return (None if fill is None else float(fill)), scale, offset

    # ------------------------------------------------------------------ the source protocol
    @property
    def name(self) -> str:
        """The store's path or URL."""
        return self.path

    def times(self) -> list[str]:
        """Every snapshot time, ascending."""
        return list(self._times)

    def resolve_time(self, time: str | None) -> str:
        """The one snapshot that ``time`` names (None: the first)."""
        return _times.resolve_snapshot(self._times, time, self.path)

    def bracket(self, instant: str) -> tuple[tuple[str, float], tuple[str, float]]:
        """The snapshots just before/at and just after ``instant``, with their epochs."""
        return _times.bracket(self._times, [_times.epoch_seconds(t) for t in self._times],
                              instant, self.path)

    def change_token(self, time: str) -> Hashable:
        """The time step's index (a published store does not change under us)."""
        return self._index.get(time)

    def grid(self, time: str) -> GridAxes:
        """The store's axes (depth positive down, ascending)."""
        return self._axes

    def read_region(self, time: str, region: Region) -> Snapshot:
        """The columns of ``region`` of time ``time``, decoded: only their chunks are read."""
        k = self._index.get(time)
        if k is None:
            raise TimeSelectionError(f"no time {time} in {self.path}")
        ax = self._axes
        region.check(ax.lat.size, ax.lon.size)
        key = ("arco", self.path, time, region)

        def read() -> tuple[Snapshot, int]:
            rows, cols = self._stored(region)
            out = []
            names = (self.u_name, self.v_name)
            try:  # both variables' chunks requested together
                raws = self._read_regions([(self._arrays[name], k, rows, cols)
                                           for name in names], self.budget, self._chunk_key)
            except Exception as exc:  # a damaged chunk, a server gone or failing
                raise DatabaseError(f"{self.path}: cannot read {'/'.join(names)} at {time} "
                                    f"({type(exc).__name__}: {exc})") from None
            for name, raw in zip(names, raws):
                fill, scale, offset = self._decode[name]
                data = raw.astype(np.float64)
                bad = ~np.isfinite(data)
                if fill is not None:
                    bad |= raw == np.asarray(fill).astype(raw.dtype)
                data = data * scale + offset
                data[bad] = np.nan
                if self._flip["z"]:
                    data = data[::-1]
                if self._flip["y"]:
                    data = data[:, ::-1]
                out.append(np.ascontiguousarray(data))
            u, v = out
            invalid = ~(np.isfinite(u) & np.isfinite(v))
            u[invalid] = np.nan
            v[invalid] = np.nan
            whole = region == ax.whole
            snap = Snapshot(time=time, lon=ax.lon[cols], lat=ax.lat[region.j0:region.j1],
                            depth=ax.depth, u=u, v=v, source=os.path.basename(self.path),
                            snapshot_id=k, region=None if whole else region)
            return snap, snap.nbytes
        if region != ax.whole:
            # A tile: its interpolator holds it (in the budget), so it is not kept twice.
            return read()[0]
        return self.budget.get_or_make(key, read)

    def _stored(self, region: Region) -> tuple[slice, slice]:
        """The rows and columns of the stored arrays that hold ``region``."""
        ny = self._axes.lat.size
        rows = slice(ny - region.j1, ny - region.j0) if self._flip["y"] else \
            slice(region.j0, region.j1)
        return rows, slice(region.i0, region.i1)

    def read_ahead(self, time: str, region: Region) -> list[tuple]:
        """Start reading the chunks of ``region`` at ``time`` that a later
        :meth:`read_region` of it will take (:func:`.fetch.read_ahead`); their keys."""
        k = self._index.get(time)
        if k is None:
            return []
        from .fetch import read_ahead
        rows, cols = self._stored(region)
        return read_ahead([(self._arrays[name], k, rows, cols)
                           for name in (self.u_name, self.v_name)], self.budget, self._chunk_key)

    def snapshot(self, time: str | None = None) -> Snapshot:
        """A whole snapshot (decoded)."""
        return self.read_region(self.resolve_time(time), self._axes.whole)

    def catalog_sources(self) -> list[dict]:
        """The store itself: its name and global attributes."""
        import json
        attrs = dict(self._group.attrs)
        return [{"name": os.path.basename(self.path.rstrip("/")),
                 "attributes": json.dumps(attrs, default=str)[:2000], "synthetic":
                 str(attrs.get("synthetic", "")).lower() in ("true", "1", "yes")}]

    def close(self) -> None:
        """Nothing to close."""

    def __enter__(self) -> ArcoArchive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
