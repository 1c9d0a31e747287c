"""A chunked Zarr archive of currents: a second storage backend behind the source protocol.

The project's layout (Zarr v3, one group):

* ``lon``, ``lat``, ``depth``: the axes, float64, ascending (degrees east, north; metres down);
  on a curvilinear grid (format version 2) ``lon``/``lat`` are the 2-D positions, and with
  s-levels (``levels: columns``) ``level_depth`` holds each snapshot's level depths per column,
  ``(slot, depth, lat, lon)`` chunked like u and v (``depth`` then holds the first snapshot's);
* ``u``, ``v``: float32 (float64 where float32 would not hold the data exactly), shape
  ``(slot, depth, lat, lon)``, NaN where invalid, chunked by whole columns: ``(1, all levels,
  64, 64)`` by default, so that a tile's per-column fits are those of the whole grid;
* the group's attributes: the format version, the catalog (sources, sha256, units,
  attribution, synthetic flag) and the **snapshot map** ``time -> slot``.

The time dimension is append-only: a new or replaced snapshot is written into a new slot, and
only then does the snapshot map point at it. The commit point is the consolidated metadata in
the root ``zarr.json`` (replaced with one atomic rename by zarr's local store): readers open
through it, so they see the archive as it was before a write or as it is after, never half a
snapshot; a killed ingest leaves the archive as it was (its extra chunks are unreferenced).

Writers (ingest, delete, compact) take the archive's writer lock (``lock``: ``<archive>.lock``
beside it) before they read the committed state, so there is one writer at a time and none
loses another's snapshots; a new slot is always past every slot ever committed (the committed
shape of ``u``), so a slot's chunks, once committed, are never written again. Deleting a
snapshot is one commit of the root (its slot's chunks stay); a replaced or deleted snapshot's
slot is *dead* and its chunks stay on disk until :meth:`ZarrArchive.compact`, which commits
first (the root's ``compactions`` count goes up) and only then removes the dead slots' chunks.
A reader that opened before keeps its snapshot map; after each read it checks (a ``stat`` of
the root) whether the root changed, and if a compaction has since dropped the slot it read, it
refuses with one line instead of answering from chunks that are gone (live slots are never
moved, so every other read stays right).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Hashable, Sequence
from typing import Any, cast

import numpy as np

from ..errors import DatabaseError, InputFileError, SnapshotExistsError, TimeSelectionError
from .lock import DEFAULT_WAIT_S, writer_lock
from ..memory import MemoryBudget, default_budget
from ..readers import CurrentFile, open_current_files
from ..snapshot import Region, Snapshot
from ..source import GridAxes
from ..store.grids import GridSignature, HeldGrid, check_ingest, file_grids, s_coordinate_of
from .. import times as _times

FORMAT = "ocean_current_archive"
FORMAT_VERSION = 2  # 2: curvilinear grids and s-levels (a regular archive is still written 1)
DEFAULT_TILE = 64


def is_archive(path: str) -> bool:
    """Whether ``path`` holds a Zarr store (by content: ``zarr.json`` or ``.zmetadata``)."""
    return os.path.isdir(path) and any(os.path.exists(os.path.join(path, name))
                                       for name in ("zarr.json", ".zmetadata", ".zgroup"))


def _open(path: str, mode: str) -> Any:
    """The group, through its consolidated metadata (the commit point). zarr warns that
    consolidated metadata is not yet part of the Zarr v3 specification: it is this format's
    choice, made knowingly (the module docstring), so the warning is not repeated here."""
    import warnings

    import zarr
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part")
        return zarr.open_group(path, mode=mode, use_consolidated=True)  # type: ignore[arg-type]


def _lossless_f4(a: np.ndarray) -> bool:
    f = np.isfinite(a)
    return bool(np.array_equal(a[f].astype(np.float32).astype(np.float64), a[f]))


class ZarrArchive:
    """A Zarr archive as a current source (see the module docstring). ``ZarrArchive(path)``
    opens one for reading; :meth:`create` makes a new one; :meth:`ingest` writes files;
    :meth:`delete` and :meth:`compact` manage its snapshots (longer than 200 lines: the
    reader and the writer's entry points are one class until they are split apart, issue 22)."""

    def __init__(self, path: str, *, budget: MemoryBudget | None = None) -> None:

        self.path = os.fspath(path)
        self.budget = budget or default_budget()
        self.remote = "://" in self.path
        if not self.remote and not is_archive(self.path):
            raise DatabaseError(f"{self.path}: not a Zarr archive (no zarr.json)")
        # The root's identity, taken BEFORE the root is read: a commit after it is then seen
        # as a change by :meth:`_check_slot`, never missed.
        self._root_seen = None if self.remote else self._root_stat()
        try:
            # zarr's own types are exact JSON unions; what this module reads is checked here.
            self._group: Any = cast(Any, _open(self.path, "r"))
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
        self.tile = tuple(self._group["u"].chunks[2:4])
        self._axes = GridAxes(*(np.asarray(self._group[n][:], dtype=np.float64)
                                for n in ("lon", "lat", "depth")))
        self.format_version = int(attrs.get("format_version", 1))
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
            depth = np.asarray(self._group["level_depth"][self._map[time]], dtype=np.float64)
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
        import json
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

    def _has_empty_chunk(self, u: np.ndarray, region: Region) -> bool:
        """Whether a chunk of the region read holds no finite value (a chunk removed by a
        compaction reads as all fill; over HTTP only such reads are checked)."""
        ty, tx = (int(x) for x in self.tile)
        for j in range(region.j0 - region.j0 % ty, region.j1, ty):
            for i in range(region.i0 - region.i0 % tx, region.i1, tx):
                block = u[:, max(j, region.j0) - region.j0:min(j + ty, region.j1) - region.j0,
                          max(i, region.i0) - region.i0:min(i + tx, region.i1) - region.i0]
                if block.size and not np.isfinite(block).any():
                    return True
        return False

    def read_region(self, time: str, region: Region) -> Snapshot:
        """The columns of ``region`` of snapshot ``time``: only the chunks they lie in are
        read."""
        slot = self._map.get(time)
        if slot is None:
            raise TimeSelectionError(f"no snapshot {time} in {self.path}")
        ax = self._axes
        region.check(*ax.shape[1:])
        key = ("archive", self.path if self.remote else os.path.abspath(self.path), time, slot,
               region)

        def read() -> tuple[Snapshot, int]:
            rows, cols = slice(region.j0, region.j1), slice(region.i0, region.i1)
            try:
                u = np.asarray(self._group["u"][slot, :, rows, cols], dtype=np.float64)
                v = np.asarray(self._group["v"][slot, :, rows, cols], dtype=np.float64)
            except (OSError, ValueError, RuntimeError) as exc:  # codecs raise RuntimeError
                raise DatabaseError(f"{self.path}: cannot read snapshot {time}: a chunk is "
                                    f"damaged or missing ({exc})") from None
            depth = np.asarray(self._group["level_depth"][slot, :, rows, cols],
                               dtype=np.float64) if self.columns else ax.depth
            if not self.remote or self._has_empty_chunk(u, region):
                self._check_slot(time, slot)
            bad = ~(np.isfinite(u) & np.isfinite(v))
            u[bad] = np.nan
            v[bad] = np.nan
            whole = region == ax.whole
            if ax.curvilinear:
                lon, lat = ax.lon[rows, cols], ax.lat[rows, cols]
            else:
                lon, lat = ax.lon[cols], ax.lat[rows]
            snap = Snapshot(time=time, lon=lon, lat=lat, depth=depth,
                            u=u, v=v, source=self._source_of(time), snapshot_id=slot,
                            region=None if whole else region, held_above=self.held_above)
            return snap, snap.nbytes
        if region != ax.whole:
            # A tile: its interpolator holds it (in the budget), so it is not kept twice.
            return read()[0]
        return self.budget.get_or_make(key, read)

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
        import json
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
        ax = self._axes
        sources = []
        for s in self._catalog.get("sources", []):
            nz, ny, nx = ax.shape
            grid: dict[str, Any] = {
                k: {"n": n, "min": float(np.min(a)), "max": float(np.max(a))}
                for k, a, n in (("lon", ax.lon, nx), ("lat", ax.lat, ny), ("depth", ax.depth, nz))}
            if ax.curvilinear:
                grid["layout"] = "curvilinear"
            if self.columns:
                grid["vertical"] = "s-levels"
            grid.update({k: s[k] for k in RECORDED_GRID_KEYS if k in s and k != "crs"})
            sources.append({"name": s["name"], "sha256": s["sha256"], "size_bytes": 0,
                            "ingested_at": "", "variables": s["variables"],
                            "units": s["units"], "synthetic": bool(s.get("synthetic")),
                            "snapshots": sum(t in self._map for t in s["times"]),
                            "grid": grid})
        cells = int(sum(self._cells.get(t, 0) for t in self._map))
        times = self.times()
        return {"database": self.path, "schema_version": f"zarr archive {self.format_version}",
                "size_bytes": 0 if self.remote else sum(
                    os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(self.path)
                    for f in fs),
                "snapshots": len(times), "first": times[0] if times else None,
                "last": times[-1] if times else None, "rows": cells, "valid_cells": cells,
                "lon_range": [ax.bounds[2], ax.bounds[3]],
                "lat_range": [ax.bounds[0], ax.bounds[1]],
                "depth_range_m": self._valid_depth_range()[0],
                "depth_range_of": self._valid_depth_range()[1],
                "level_range_m": [float(np.min(ax.depth)), float(np.max(ax.depth))],
                "sources": sources}

    def _valid_depth_range(self) -> tuple[list[float], str]:
        """The depths of the valid cells (recorded at ingest) and 'valid cells'; for an archive
        written before they were recorded, the levels' and 'levels'."""
        found = [d for t, d in self._depths.items() if t in self._map]
        if len(found) < len(self._map) or not found:
            ax = self._axes
            return [float(np.min(ax.depth)), float(np.max(ax.depth))], "levels"
        return [min(d[0] for d in found), max(d[1] for d in found)], "valid cells"

    def close(self) -> None:
        """Nothing to close (kept for the source's context-manager use)."""

    def __enter__(self) -> ZarrArchive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ writing
    @staticmethod
    def ingest(path: str, paths: Sequence[str], *, replace: bool = False,
               tile: int = DEFAULT_TILE, progress: Callable[[str], None] | None = None,
               lock_wait: float = DEFAULT_WAIT_S, **reader_options: Any) -> list[str]:
        """Write NetCDF files into the archive at ``path`` (created if missing). Every file is
        validated first (the same readers and rules as the SQLite store); then the writer lock
        is taken (waiting at most ``lock_wait`` seconds for another writer) and a time already
        there is refused without ``replace``. Returns the times written."""
        _refuse_remote(path, "write to")
        files = open_current_files(paths, **reader_options)
        try:
            with writer_lock(path, lock_wait):  # before the committed state is read
                if is_archive(path):  # one grid per archive (``store.grids``)
                    group = _open(path, "r")
                    held = [archive_grid(group, dict(group.attrs))]
                    if check_ingest(file_grids(files), held, path, replace):
                        return _regrid(path, files, tile, progress)
                return _write(path, files, replace, tile, progress)
        finally:
            for f in files:
                f.close()

    @staticmethod
    def delete(path: str, time: str, *, lock_wait: float = DEFAULT_WAIT_S) -> str:
        """Remove snapshot ``time`` (a full timestamp, or a day or month naming one snapshot)
        from the archive at ``path``: one commit of the root under the writer lock, so readers
        see it there or gone, never half. Its slot's chunks stay until :meth:`compact`.
        Returns the time removed; a time not there is refused naming what is."""
        _refuse_remote(path, "delete from")
        if not is_archive(path):
            raise DatabaseError(f"{path}: not a Zarr archive (no zarr.json)")
        with writer_lock(path, lock_wait):
            doc = _root(path)
            attrs = doc["attributes"]
            snapshots = dict(attrs.get("snapshots", {}))
            key = _times.resolve_to_remove(sorted(snapshots), time, path)
            del snapshots[key]
            cells = dict(attrs.get("valid_cells", {}))
            cells.pop(key, None)
            sources = []
            for s in attrs.get("catalog", {}).get("sources", []):
                s = dict(s, times=[t for t in s.get("times", []) if t != key])
                if s["times"]:  # a source none of whose snapshots is left goes
                    sources.append(s)
            attrs.update(snapshots=snapshots, valid_cells=cells,
                         catalog=dict(attrs.get("catalog", {}), sources=sources))
            _replace_root(path, doc)
        return key

    @staticmethod
    def compact(path: str, *, lock_wait: float = DEFAULT_WAIT_S) -> dict[str, int]:
        """Remove the chunks of every slot no snapshot maps to (replaced, deleted, or left by
        a killed write), so the archive takes what its live snapshots need. Under the writer
        lock; the root is committed first (its ``compactions`` count one up, so readers that
        opened before know to check the slot they read), and only then are chunks removed;
        live slots are never moved. Returns the slots dropped and the sizes in bytes before
        and after."""
        import json
        import shutil

        _refuse_remote(path, "compact")
        if not is_archive(path):
            raise DatabaseError(f"{path}: not a Zarr archive (no zarr.json)")
        with writer_lock(path, lock_wait):
            before = _tree_bytes(path)
            doc = _root(path)
            live = {int(x) for x in doc["attributes"].get("snapshots", {}).values()}
            dead = {name: sorted(int(e) for e in os.listdir(os.path.join(path, name, "c"))
                                 if e.isdigit() and int(e) not in live)
                    for name in ARRAYS if os.path.isdir(os.path.join(path, name, "c"))}
            slots = set().union(*dead.values()) if dead else set()
            if slots:
                doc["attributes"]["compactions"] = int(
                    doc["attributes"].get("compactions", 0)) + 1
                _replace_root(path, doc)  # first: readers then check before trusting a read
                for name, found in dead.items():
                    for slot in found:
                        shutil.rmtree(os.path.join(path, name, "c", str(slot)))
            # A killed writer's resized array metadata and temporary files go too: the tree
            # is then what the root says.
            for name, meta in doc.get("consolidated_metadata", {}).get("metadata", {}).items():
                own = os.path.join(path, name, "zarr.json")
                if name in ARRAYS and os.path.isfile(own):
                    with open(own) as fh:
                        same = json.load(fh) == meta
                    if not same:
                        _write_aside(own, meta)
            for folder in (path, *(os.path.join(path, name) for name in ARRAYS)):
                for entry in os.listdir(folder) if os.path.isdir(folder) else ():
                    if entry.endswith(".partial"):
                        os.remove(os.path.join(folder, entry))
            return {"slots_dropped": len(slots), "live": len(live), "bytes_before": before,
                    "bytes_after": _tree_bytes(path)}


def _refuse_remote(path: str, what: str) -> None:
    if "://" in path:
        raise DatabaseError(f"{path}: an archive over HTTP is read-only; cannot {what} it "
                            "(write to a local archive and serve that)")


def _tree_bytes(path: str) -> int:
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path) for f in fs)


def _root(path: str) -> dict[str, Any]:
    """The committed root document (attributes and consolidated metadata), checked to be
    this project's archive."""
    import json
    try:
        with open(os.path.join(path, "zarr.json")) as fh:
            doc = json.load(fh)
    except (OSError, ValueError) as exc:
        raise DatabaseError(f"{path}: not a readable Zarr archive ({exc})") from None
    if doc.get("attributes", {}).get("format") != FORMAT:
        raise DatabaseError(f"{path}: a Zarr store, but not an ocean current archive")
    if int(doc["attributes"].get("format_version", 0)) > FORMAT_VERSION:
        raise DatabaseError(f"{path}: archive format version "
                            f"{doc['attributes']['format_version']} is newer than this "
                            f"software's {FORMAT_VERSION}; upgrade ocean_current to write it")
    return dict(doc)


def _first_free_slot(path: str) -> int:
    """The first slot past every slot ever committed: the committed shape of ``u`` (which
    never shrinks), or past the highest mapped slot; 0 for a new archive. Slots beyond it are
    leftovers of a killed write, referenced by nothing, and are overwritten."""
    import json
    try:
        with open(os.path.join(path, "zarr.json")) as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return 0
    mapped = doc.get("attributes", {}).get("snapshots", {})
    shape = doc.get("consolidated_metadata", {}).get("metadata", {}).get("u", {}).get(
        "shape", [0])
    return max(int(shape[0]), max((int(x) for x in mapped.values()), default=-1) + 1)


def _write_aside(target: str, doc: dict[str, Any]) -> None:
    """``doc`` as JSON at ``target``: written aside, synced, renamed into place (the
    temporary file is removed however this ends, a Ctrl-C included)."""
    import json
    tmp = f"{target}.{os.getpid()}.partial"
    try:
        with open(tmp, "w") as fh:
            json.dump(doc, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _replace_root(path: str, doc: dict[str, Any]) -> None:
    """The commit point, for a change of the attributes only (the arrays as committed)."""
    _write_aside(os.path.join(path, "zarr.json"), doc)


def archive_grid(group: Any, attrs: dict[str, Any]) -> HeldGrid:
    """The one grid an archive holds (for ``store.grids``): its axes, levels and times."""
    columns = attrs.get("levels") == "columns"
    lon, lat, depth = (np.asarray(group[n][:], dtype=np.float64) for n in ("lon", "lat", "depth"))
    names = [str(s.get("name", "?")) for s in attrs.get("catalog", {}).get("sources", [])]
    name = names[0] if len(names) == 1 else \
        f"{names[0]} and {len(names) - 1} more file(s)" if names else "no file"
    grid = GridSignature(lon, lat, "columns" if columns else "shared", int(group["u"].shape[1]),
                         None if columns else depth, bool(attrs.get("held_above", True)),
                         attrs.get("s_coordinate"))
    return HeldGrid(name, grid, tuple(attrs.get("snapshots", {})))


def _regrid(path: str, files: list[CurrentFile], tile: int,
            progress: Callable[[str], None] | None) -> list[str]:
    """Every snapshot replaced by files on another grid: a new archive is written beside
    the old one and put in its place (two renames), so that the archive is the old one or
    the new one, never a mix; a failure before the swap leaves the old one as it was."""
    import shutil

    tmp = f"{path}.regrid-{os.getpid()}"
    old = f"{path}.old-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    written = _write(tmp, files, False, tile, progress)  # a failed new archive is removed
    os.rename(path, old)
    try:
        os.rename(tmp, path)
    except BaseException:
        os.rename(old, path)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)
    return written


def _write(path: str, files: list[CurrentFile], replace: bool, tile: int,
           progress: Callable[[str], None] | None) -> list[str]:
    """Write, or leave the archive as it was: on any failure (a read-only filesystem, a full
    disk, a bad file found late) the chunks of the new slots are removed and the arrays'
    own metadata restored, so the archive is byte for byte what it was; a new one is removed."""
    import shutil

    # Called under the writer lock: what is read here is what no other writer changes.
    existed = is_archive(path)
    was_dir = os.path.isdir(path)  # an empty directory given as a new archive stays
    saved: dict[str, bytes] = {}
    first_slot = _first_free_slot(path) if existed else 0
    if existed:
        for name in ARRAYS:
            meta = os.path.join(path, name, "zarr.json")
            if os.path.isfile(meta):
                with open(meta, "rb") as fh:
                    saved[meta] = fh.read()
    try:
        return _write_unsafe(path, files, replace, tile, progress, first_slot)
    except BaseException as exc:
        if not existed:
            shutil.rmtree(path, ignore_errors=True)
            if was_dir:
                os.makedirs(path, exist_ok=True)
        else:
            _roll_back(path, saved, first_slot)
        if isinstance(exc, OSError):
            raise DatabaseError(f"{path}: cannot write the archive "
                                f"({exc.strerror or exc}); it is as it was") from None
        raise


ARRAYS = ("u", "v", "level_depth")  # the arrays with a slot dimension
RECORDED_GRID_KEYS = ("crs", "crs_source", "crs_given", "component_files")


def _roll_back(path: str, saved: dict[str, bytes], first_slot: int) -> None:
    import shutil

    for name in ARRAYS:
        chunks = os.path.join(path, name, "c")
        if os.path.isdir(chunks):
            for entry in os.listdir(chunks):
                if entry.isdigit() and int(entry) >= first_slot:
                    shutil.rmtree(os.path.join(chunks, entry), ignore_errors=True)
    for meta, data in saved.items():
        try:
            with open(meta, "rb") as fh:
                if fh.read() == data:
                    continue
            with open(meta, "wb") as fh:
                fh.write(data)
        except OSError:
            pass
    for folder in (path, *(os.path.join(path, name) for name in ARRAYS)):
        for entry in os.listdir(folder) if os.path.isdir(folder) else ():
            if entry.endswith(".partial"):
                os.remove(os.path.join(folder, entry))


def _write_unsafe(path: str, files: list[CurrentFile], replace: bool, tile: int,
                  progress: Callable[[str], None] | None, first_slot: int) -> list[str]:
    import zarr

    new = not is_archive(path)
    first = files[0]
    if new:
        if os.path.exists(path) and os.listdir(path):
            raise DatabaseError(f"{path}: exists and is not a Zarr archive; refusing to write")
        group: Any = zarr.open_group(path, mode="w", zarr_format=3)
        dtype = "f4"
        for f in files:
            for k in range(len(f.times)):
                uu, vv = f.read_step(k)
                if not (_lossless_f4(uu) and _lossless_f4(vv)):
                    dtype = "f8"
        depth0 = first.step_depth(0)
        for name, values in (("lon", first.lon), ("lat", first.lat), ("depth", depth0)):
            a = group.create_array(name, shape=values.shape, dtype="f8")
            a[:] = values
        nz, ny, nx = first.read_step(0)[0].shape
        columns = depth0.ndim == 3
        for name in ("u", "v") + (("level_depth",) if columns else ()):
            group.create_array(name, shape=(0, nz, ny, nx),
                               dtype="f8" if name == "level_depth" else dtype,
                               chunks=(1, nz, min(tile, ny), min(tile, nx)),
                               fill_value=np.nan, attributes={"units": "m" if name ==
                                                              "level_depth" else "m s-1"},
                               dimension_names=("slot", "depth", "lat", "lon"))
        model = first.lon.ndim == 2 or columns
        attrs: dict[str, Any] = {"format": FORMAT, "format_version": 2 if model else 1,
                                 "archive_id": uuid.uuid4().hex,
                                 "layout": "curvilinear" if first.lon.ndim == 2 else "regular",
                                 "levels": "columns" if columns else "shared",
                                 "held_above": bool(getattr(first, "held_above", True)),
                                 "snapshots": {}, "catalog": {"sources": []}}
        s_coordinate = s_coordinate_of(first)
        if s_coordinate is not None:
            attrs["s_coordinate"] = s_coordinate
        _commit(path, attrs)  # an empty archive, readable, before any data is written
        group = _open(path, "r+")
    else:
        group = _open(path, "r+")
        attrs = dict(group.attrs)
        if attrs.get("format") != FORMAT:
            raise DatabaseError(f"{path}: a Zarr store, but not an ocean current archive")
    snapshots = dict(attrs["snapshots"])
    cells = dict(attrs.get("valid_cells", {}))
    depths = dict(attrs.get("valid_depth_m", {}))
    columns = attrs.get("levels") == "columns"
    # One grid per archive: the same rule, and the same function, as the SQLite store's.
    held = [] if new else [archive_grid(group, attrs)]
    if check_ingest(file_grids(files), held, path, replace):
        raise DatabaseError(f"{path}: its snapshots changed during the ingest; run it again")
    for f in files:
        if not replace:
            there = [t for t in f.times if t in snapshots]
            if there:
                raise SnapshotExistsError(f"{f.path}: snapshot {there[0]} is already in "
                                          f"{path}; use --replace to replace it")
    u_arr, v_arr = group["u"], group["v"]
    d_arr = group["level_depth"] if columns else None
    # Past every slot ever committed (a reader that opened before may still read a deleted
    # or replaced snapshot's slot); a killed write's leftovers beyond it are overwritten.
    slot = first_slot
    written = []
    sources = list(attrs["catalog"]["sources"])
    for f in files:
        for k, t in enumerate(f.times):
            uu, vv = f.read_step(k)
            if not np.isfinite(uu).any():
                raise InputFileError(f"{f.path}: every velocity of snapshot {t} is invalid")
            shape = (slot + 1, *uu.shape)
            u_arr.resize(shape)
            v_arr.resize(shape)
            dd = f.step_depth(k) if d_arr is not None else None
            if d_arr is not None:
                d_arr.resize(shape)
            # One chunk per call: a failed write (a full disk) leaves nothing pending that
            # could land after the roll-back.
            ty, tx = u_arr.chunks[2:4]
            for j0 in range(0, uu.shape[1], ty):
                for i0 in range(0, uu.shape[2], tx):
                    block = (slot, slice(None), slice(j0, j0 + ty), slice(i0, i0 + tx))
                    u_arr[block] = uu[:, j0:j0 + ty, i0:i0 + tx]
                    v_arr[block] = vv[:, j0:j0 + ty, i0:i0 + tx]
                    if d_arr is not None and dd is not None:
                        d_arr[block] = dd[:, j0:j0 + ty, i0:i0 + tx]
            snapshots[t] = slot
            cells[t] = int(np.isfinite(uu).sum())
            depths[t] = _valid_depths(uu, dd if dd is not None else f.step_depth(k))
            written.append(t)
            slot += 1
            if progress:
                progress(f"{f.name}: {t}")
        sources = [s for s in sources if not set(s["times"]) <= set(f.times)] + [{
            "name": f.name, "path": f.path, "sha256": f.sha256(), "times": list(f.times),
            "variables": [f.u_name, f.v_name], "units": [f.u_units, f.v_units],
            "synthetic": f.synthetic, "attributes": f.attributes,
            # the CRS of a projected grid (WKT, where it came from, --crs), a pair's two files
            **{k: v for k, v in f.grid_description().items() if k in RECORDED_GRID_KEYS}}]
    attrs["snapshots"] = snapshots
    attrs["valid_cells"] = cells
    attrs["valid_depth_m"] = {t: d for t, d in depths.items() if t in snapshots}
    attrs["catalog"] = {"sources": sources}
    _commit(path, attrs)
    return written


def _valid_depths(u: np.ndarray, depth: np.ndarray) -> list[float]:
    """[shallowest, deepest] depth (m) of the valid cells of one snapshot."""
    valid = np.isfinite(u)
    d = depth[valid] if depth.ndim == 3 else depth[valid.any(axis=(1, 2))]
    return [float(d.min()), float(d.max())]


def _commit(path: str, attrs: dict[str, Any]) -> None:
    """The one commit point: a new root ``zarr.json`` holding the group's attributes (the
    snapshot map) and every array's metadata as it is now (consolidated), written to a
    temporary file and renamed over the old one. Until the rename, readers see the archive
    as it was; after it, as it is."""
    import json

    root = os.path.join(path, "zarr.json")
    with open(root) as fh:
        doc = json.load(fh)
    arrays = {}
    for name in sorted(os.listdir(path)):
        meta = os.path.join(path, name, "zarr.json")
        if os.path.isfile(meta):
            with open(meta) as fh:
                arrays[name] = json.load(fh)
    doc["attributes"] = attrs
    doc["consolidated_metadata"] = {"kind": "inline", "must_understand": False,
                                    "metadata": arrays}
    _write_aside(root, doc)
