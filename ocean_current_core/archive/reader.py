"""Reading the project's Zarr archive (:mod:`.layout`: the layout and the commit protocol):
:class:`ArchiveReader`, the archive as a current source behind the source protocol, read a
region (whole chunks) at a time; it sees the archive as committed when it opened, and refuses
a read whose slot a later compaction dropped. A region's chunks (``u``, ``v`` and the level
depths alike) are requested together, at most ``concurrency`` at once (:mod:`.fetch`)."""

from __future__ import annotations

import json
import os
from collections.abc import Hashable
from typing import Any, Self, cast

import numpy as np

from ..errors import DatabaseError, TimeSelectionError
from ..memory import MemoryBudget, default_budget
from ..snapshot import Region, Snapshot
from ..source import GridAxes, is_url, path_location as location
from .. import times as _times
from .concurrency import resolve_concurrency
from .layout import FORMAT, FORMAT_VERSION, RECORDED_GRID_KEYS, is_archive, open_group


class ArchiveReader:
    """A Zarr archive as a current source (see :mod:`.layout`). ``ArchiveReader(path)`` opens
    one (a directory, or a URL) for reading; the writer (:mod:`.writer`) is apart."""

    def __init__(self, path: str, *, budget: MemoryBudget | None = None,
                 concurrency: int | None = None) -> None:
        self.path = os.fspath(path)
        self.budget = budget or default_budget()
        self.concurrency = resolve_concurrency(concurrency)
        self.remote = is_url(self.path)
        if not self.remote and not is_archive(self.path):
            raise DatabaseError(f"{self.path}: not a Zarr archive (no zarr.json)")
        # The root's identity, taken BEFORE the root is read: a commit after it is then seen
        # as a change by :meth:`_check_slot`, never missed.
        self._root_seen = None if self.remote else self._root_stat()
        try:
            # zarr's own types are exact JSON unions; what this module reads is checked here.
            from .fetch import bounded_store  # its reads bounded to concurrency in flight
            self._group: Any = cast(Any, open_group(bounded_store(self.path, self.concurrency),
                                                    "r"))
            attrs: dict[str, Any] = dict(self._group.attrs)
        except (OSError, ValueError, KeyError) as exc:
            what = "cannot reach the Zarr archive" if self.remote and isinstance(exc, OSError) \
                else "not a readable Zarr archive"
            raise DatabaseError(f"{self.path}: {what} ({exc})") from None
        except Exception as exc:  # aiohttp/fsspec errors for an unreachable URL
            raise DatabaseError(f"{self.path}: cannot reach the Zarr archive "
                                f"({type(exc).__name__}: {exc})") from None
        if attrs.get("format") != FORMAT:
            raise DatabaseError(f"{self.path}: a Zarr store, but not an ocean current archive "
                                f"(format {attrs.get('format')!r})")
        if int(attrs.get("format_version", 0)) > FORMAT_VERSION:
            raise DatabaseError(f"{self.path}: archive format version "
                                f"{attrs['format_version']} is newer than this software's "
                                f"{FORMAT_VERSION}; upgrade ocean_current to read it")
        self._map: dict[str, int] = {t: int(s) for t, s in attrs.get("snapshots", {}).items()}
        self._compactions = int(attrs.get("compactions", 0))
        # Another archive written at the same path has another id: nothing cached from this
        # one is taken for it (archives from before the id: None, the slot alone).
        self._id = attrs.get("archive_id")
        self._catalog = attrs.get("catalog", {"sources": []})
        self._cells: dict[str, int] = dict(attrs.get("valid_cells", {}))
        self._depths: dict[str, list[float]] = dict(attrs.get("valid_depth_m", {}))
        # The arrays opened once (opening one reads its metadata: 0.4 ms a read on local
        # disk, a request over HTTP); slots appended later are beyond what this reader reads.
        self._arrays: dict[str, Any] = {n: self._group[n] for n in ("u", "v", "level_depth")
                                        if n in self._group}
        self.tile = tuple(self._arrays["u"].chunks[2:4])
        self._axes = GridAxes(*(np.asarray(self._group[n][:], dtype=np.float64)
                                for n in ("lon", "lat", "depth")))
        self.format_version = int(attrs.get("format_version", 1))
        # Chunks shared by regions are kept in the budget under this archive's identity (an
        # archive written again at the path has another id; a compaction is a new version).
        self._chunk_key = ("archive chunk", location(self.path), self._id, self._compactions)
        self.columns = attrs.get("levels") == "columns"
        self.held_above = bool(attrs.get("held_above", True))

    # ------------------------------------------------------------------ the source protocol
    @property
    def name(self) -> str:
        """The archive's path."""
        return self.path

    def times(self) -> list[str]:
        """Every snapshot time, ascending."""
        return sorted(self._map)

    def resolve_time(self, time: str | None) -> str:
        """The one snapshot that ``time`` names (None: the first)."""
        return _times.resolve_snapshot(self.times(), time, self.path)

    def bracket(self, instant: str) -> tuple[tuple[str, float], tuple[str, float]]:
        """The snapshots just before/at and just after ``instant``, with their epochs."""
        t = self.times()
        return _times.bracket(t, [_times.epoch_seconds(x) for x in t], instant, self.path)

    def change_token(self, time: str) -> Hashable:
        """The archive's id and the slot of snapshot ``time`` (a replacement gets a new slot,
        another archive at the same path another id)."""
        slot = self._map.get(time)
        return None if slot is None else (self._id, slot)

    def grid(self, time: str) -> GridAxes:
        """The archive's axes (one grid for every snapshot; with s-levels, that snapshot's
        level depths)."""
        if time not in self._map:
            raise TimeSelectionError(f"no snapshot {time} in {self.path}")
        if self.columns:
            depth = np.asarray(self._arrays["level_depth"][self._map[time]], dtype=np.float64)
            self._check_slot(time, self._map[time])
            return GridAxes(self._axes.lon, self._axes.lat, depth)
        return self._axes

    def _root_stat(self) -> tuple[int, ...]:
        try:
            st = os.stat(os.path.join(self.path, "zarr.json"))
        except OSError as exc:
            raise DatabaseError(f"{self.path}: the archive's root zarr.json is gone "
                                f"({exc.strerror or exc})") from None
        return (st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size)

    def _root_attrs(self) -> dict[str, Any]:
        try:
            if self.remote:
                import fsspec
                with fsspec.open(self.path.rstrip("/") + "/zarr.json", "rb") as fh:
                    return dict(json.load(fh).get("attributes", {}))
            with open(os.path.join(self.path, "zarr.json")) as fh:
                return dict(json.load(fh).get("attributes", {}))
        except Exception as exc:  # a root gone or half-served: nothing read is trusted
            raise DatabaseError(f"{self.path}: cannot read the archive's root zarr.json "
                                f"({type(exc).__name__}: {exc})") from None

    def _check_slot(self, time: str, slot: int) -> None:
        """After ``slot``'s chunks have been read: refuse them if a compaction committed since
        this archive was opened has dropped that slot (its chunks may be gone, read as the
        fill value). A root unchanged since it was last seen (local: one ``stat``) means
        nothing was dropped; a changed root is read again."""
        seen = None
        if not self.remote:
            seen = self._root_stat()
            if seen == self._root_seen:
                return
        attrs = self._root_attrs()
        if int(attrs.get("compactions", 0)) == self._compactions:
            if seen is not None:
                self._root_seen = seen  # appended to, or a snapshot deleted: nothing dropped
            return
        if slot in {int(x) for x in attrs.get("snapshots", {}).values()}:
            return  # still live: its chunks were not touched
        raise DatabaseError(f"{self.path}: snapshot {time} was replaced or deleted and the "
                            f"archive compacted since it was opened (slot {slot} dropped); "
                            "open the archive again")

    def read_region(self, time: str, region: Region) -> Snapshot:
        """The columns of ``region`` of snapshot ``time``: only the chunks they lie in are
        read."""
        return self._read_region(time, region, np.float64)

    def read_region_compact(self, time: str, region: Region) -> Snapshot:
        """:meth:`read_region` with u and v in float32 as stored, for the fits on demand that
        convert what they read (``tiles.COMPACT_METHODS``). Not masked: where one of u, v is
        invalid the other is kept, which those fits never take (they read a level only where
        both are valid). float64 and masked where u, v are not float32, on per-column levels,
        and where the data is not held above its first level (read as per-column levels)."""
        stored = {self._arrays[n].dtype for n in ("u", "v")}
        compact = not self.columns and self.held_above and stored == {np.dtype(np.float32)}
        return self._read_region(time, region, np.float32 if compact else np.float64)

    def _read_region(self, time: str, region: Region, dtype: Any) -> Snapshot:
        slot = self._map.get(time)
        if slot is None:
            raise TimeSelectionError(f"no snapshot {time} in {self.path}")
        region.check(*self._axes.shape[1:])
        if region != self._axes.whole:
            # A tile: its interpolator holds it (in the budget), so it is not kept twice.
            return _read_snapshot(self, time, slot, region, dtype)
        key = ("archive", self.path if self.remote else os.path.abspath(self.path), time, slot,
               region, np.dtype(dtype).name)
        return self.budget.get_or_make(key, lambda: _read_snapshot(self, time, slot, region,
                                                                   dtype, sized=True))

    def _reads(self, slot: int, region: Region) -> list[tuple[Any, int, slice, slice]]:
        """What :func:`.fetch.read_regions` reads for ``region`` of ``slot``."""
        rows, cols = slice(region.j0, region.j1), slice(region.i0, region.i1)
        names = ("u", "v", "level_depth") if self.columns else ("u", "v")
        return [(self._arrays[n], slot, rows, cols) for n in names]

    def read_ahead(self, time: str, region: Region) -> list[tuple]:
        """Start reading the chunks of ``region`` of snapshot ``time`` that a later
        :meth:`read_region` of it will take (:func:`.fetch.read_ahead`); their keys, for
        :func:`.fetch.discard_ahead`. Nothing for a time not in the archive (the read itself
        says so)."""
        slot = self._map.get(time)
        if slot is None:
            return []
        from .fetch import read_ahead
        return read_ahead(self._reads(slot, region), self.budget, self._chunk_key)

    def snapshot(self, time: str | None = None) -> Snapshot:
        """A whole snapshot."""
        key = self.resolve_time(time)
        return self.read_region(key, self._axes.whole)

    def _source_of(self, time: str) -> str:
        for s in self._catalog.get("sources", []):
            if time in s.get("times", []):
                return str(s.get("name", "?"))
        return "?"

    def catalog_sources(self) -> list[dict]:
        """The source files: name, global attributes (JSON text), synthetic flag."""
        return [{"name": s["name"], "attributes": json.dumps(s.get("attributes", {})),
                 "synthetic": bool(s.get("synthetic"))} for s in self._catalog["sources"]]

    def months(self) -> list[dict]:
        """One entry per snapshot: time, source file, grid shape (depth, lat, lon), cells."""
        ax = self._axes
        return [{"time": t, "source": self._source_of(t),
                 "shape": list(ax.shape),
                 "valid_cells": int(self._cells.get(t, 0)),
                 "synthetic": any(t in s["times"] and s.get("synthetic")
                                  for s in self._catalog["sources"])} for t in self.times()]

    def info(self) -> dict:
        """The catalog and the grid, in the SQLite store's keys."""
        return archive_info(self.path, self._axes, self._catalog, self._map, self._cells,
                            self._depths, columns=self.columns, remote=self.remote,
                            format_version=self.format_version)

    def close(self) -> None:
        """Nothing to close (kept for the source's context-manager use)."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read_snapshot(r: ArchiveReader, time: str, slot: int, region: Region, dtype: Any,
                   sized: bool = False) -> Any:
    """``region`` of snapshot ``time`` (in ``slot``) of ``r``, u and v in ``dtype`` (float32:
    compact, not masked; :meth:`ArchiveReader.read_region_compact`); with its bytes if
    ``sized`` (for the budget)."""
    from .fetch import read_regions
    ax = r._axes
    try:  # every array's chunks requested together, a chunk shared decoded once
        got = read_regions(r._reads(slot, region), r.budget, r._chunk_key, dtype)
    except (OSError, ValueError, RuntimeError) as exc:  # codecs raise RuntimeError
        raise DatabaseError(f"{r.path}: cannot read snapshot {time}: a chunk is "
                            f"damaged or missing ({exc})") from None
    except Exception as exc:  # over HTTP: the server's error (aiohttp's, fsspec's)
        if not r.remote:
            raise
        raise DatabaseError(f"{r.path}: cannot read snapshot {time}: a chunk "
                            f"request failed ({type(exc).__name__}: {exc})") from None
    u, v = got[:2]
    depth = np.asarray(got[2], dtype=np.float64) if r.columns else ax.depth
    if not r.remote or has_empty_chunk(u, region, r.tile):
        r._check_slot(time, slot)
    if dtype != np.float32:  # compact: its readers take both valid or neither
        bad = ~(np.isfinite(u) & np.isfinite(v))
        np.copyto(u, np.nan, where=bad)
        np.copyto(v, np.nan, where=bad)
    rows, cols = slice(region.j0, region.j1), slice(region.i0, region.i1)
    if ax.curvilinear:
        lon, lat = ax.lon[rows, cols], ax.lat[rows, cols]
    else:
        lon, lat = ax.lon[cols], ax.lat[rows]
    snap = Snapshot(time=time, lon=lon, lat=lat, depth=depth, u=u, v=v,
                    source=r._source_of(time), snapshot_id=slot,
                    region=None if region == ax.whole else region, held_above=r.held_above)
    return (snap, snap.nbytes) if sized else snap


def has_empty_chunk(u: np.ndarray, region: Region, tile: tuple[int, ...]) -> bool:
    """Whether a chunk (``tile``: rows, columns) of the region read holds no finite value (a
    chunk removed by a compaction reads as all fill; over HTTP only such reads are checked)."""
    ty, tx = (int(x) for x in tile)
    for j in range(region.j0 - region.j0 % ty, region.j1, ty):
        for i in range(region.i0 - region.i0 % tx, region.i1, tx):
            block = u[:, max(j, region.j0) - region.j0:min(j + ty, region.j1) - region.j0,
                      max(i, region.i0) - region.i0:min(i + tx, region.i1) - region.i0]
            if block.size and not np.isfinite(block).any():
                return True
    return False


def valid_depth_range(axes: GridAxes, snapshots: dict[str, int],
                      depths: dict[str, list[float]]) -> tuple[list[float], str]:
    """The depths of the valid cells (recorded at ingest) and 'valid cells'; for an archive
    written before they were recorded, the levels' and 'levels'."""
    found = [d for t, d in depths.items() if t in snapshots]
    if len(found) < len(snapshots) or not found:
        ax = axes
        return [float(np.min(ax.depth)), float(np.max(ax.depth))], "levels"
    return [min(d[0] for d in found), max(d[1] for d in found)], "valid cells"


def archive_info(path: str, axes: GridAxes, catalog: dict[str, Any], snapshots: dict[str, int],
                 cells: dict[str, int], depths: dict[str, list[float]], *, columns: bool,
                 remote: bool, format_version: int) -> dict:
    """An archive's catalog and grid (:meth:`ArchiveReader.info`), in the SQLite store's
    keys."""
    depth_range = valid_depth_range(axes, snapshots, depths)
    ax = axes
    sources = []
    for s in catalog.get("sources", []):
        nz, ny, nx = ax.shape
        grid: dict[str, Any] = {
            k: {"n": n, "min": float(np.min(a)), "max": float(np.max(a))}
            for k, a, n in (("lon", ax.lon, nx), ("lat", ax.lat, ny), ("depth", ax.depth, nz))}
        if ax.curvilinear:
            grid["layout"] = "curvilinear"
        if columns:
            grid["vertical"] = "s-levels"
        grid.update({k: s[k] for k in RECORDED_GRID_KEYS if k in s and k != "crs"})
        sources.append({"name": s["name"], "sha256": s["sha256"], "size_bytes": 0,
                        "ingested_at": "", "variables": s["variables"],
                        "units": s["units"], "synthetic": bool(s.get("synthetic")),
                        "snapshots": sum(t in snapshots for t in s["times"]),
                        "grid": grid})
    total = int(sum(cells.get(t, 0) for t in snapshots))
    times = sorted(snapshots)
    return {"database": path, "schema_version": f"zarr archive {format_version}",
            "size_bytes": 0 if remote else sum(
                os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path)
                for f in fs),
            "snapshots": len(times), "first": times[0] if times else None,
            "last": times[-1] if times else None, "rows": total, "valid_cells": total,
            "lon_range": [ax.bounds[2], ax.bounds[3]],
            "lat_range": [ax.bounds[0], ax.bounds[1]],
            "depth_range_m": depth_range[0],
            "depth_range_of": depth_range[1],
            "level_range_m": [float(np.min(ax.depth)), float(np.max(ax.depth))],
            "sources": sources}

