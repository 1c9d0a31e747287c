"""Writing the project's Zarr archive (:mod:`.layout`: the layout and the commit protocol):
ingest, delete and compact, each under the archive's writer lock (:mod:`.lock`), each leaving
the archive as it was or as committed, never half written. The reader (:mod:`.reader`) is
apart."""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import DatabaseError, InputFileError, SnapshotExistsError
from ..readers.options import ReaderOptions
from ..store.grids import check_ingest, file_grids, s_coordinate_of
from .. import times as _times
from .layout import (ARRAYS, DEFAULT_TILE, FORMAT, FORMAT_VERSION, RECORDED_GRID_KEYS,
                     archive_grid, is_archive, open_group, refuse_remote)
from .lock import DEFAULT_WAIT_S, writer_lock

if TYPE_CHECKING:
    from ..readers import CurrentFile


# ------------------------------------------------------------------ writing
def ingest(path: str, paths: Sequence[str], *, replace: bool = False,
           tile: int = DEFAULT_TILE, progress: Callable[[str], None] | None = None,
           lock_wait: float = DEFAULT_WAIT_S, options: ReaderOptions | None = None
           ) -> list[str]:
    """Write NetCDF files into the archive at ``path`` (created if missing). Every file is
    validated first (the same readers and rules as the SQLite store); then the writer lock
    is taken (waiting at most ``lock_wait`` seconds for another writer) and a time already
    there is refused without ``replace``. Returns the times written."""
    refuse_remote(path, "write to")
    from ..readers import open_current_files  # here: the readers load netCDF4, reading needs not
    files = open_current_files(paths, options or ReaderOptions())
    try:
        with writer_lock(path, lock_wait):  # before the committed state is read
            if is_archive(path):  # one grid per archive (``store.grids``)
                group = open_group(path, "r")
                held = [archive_grid(group, dict(group.attrs))]
                if check_ingest(file_grids(files), held, path, replace):
                    return _regrid(path, files, tile, progress)
            return _write(path, files, replace, tile, progress)
    finally:
        for f in files:
            f.close()


def delete(path: str, time: str, *, lock_wait: float = DEFAULT_WAIT_S) -> str:
    """Remove snapshot ``time`` (a full timestamp, or a day or month naming one snapshot)
    from the archive at ``path``: one commit of the root under the writer lock, so readers
    see it there or gone, never half. Its slot's chunks stay until :func:`compact`.
    Returns the time removed; a time not there is refused naming what is."""
    refuse_remote(path, "delete from")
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


def compact(path: str, *, lock_wait: float = DEFAULT_WAIT_S) -> dict[str, int]:
    """Remove the chunks of every slot no snapshot maps to (replaced, deleted, or left by
    a killed write), so the archive takes what its live snapshots need. Under the writer
    lock; the root is committed first (its ``compactions`` count one up, so readers that
    opened before know to check the slot they read), and only then are chunks removed;
    live slots are never moved. Returns the slots dropped and the sizes in bytes before
    and after."""
    refuse_remote(path, "compact")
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



def _lossless_f4(a: np.ndarray) -> bool:
    f = np.isfinite(a)
    return bool(np.array_equal(a[f].astype(np.float32).astype(np.float64), a[f]))


def _tree_bytes(path: str) -> int:
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path) for f in fs)


def _root(path: str) -> dict[str, Any]:
    """The committed root document (attributes and consolidated metadata), checked to be
    this project's archive."""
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


def _regrid(path: str, files: list[CurrentFile], tile: int,
            progress: Callable[[str], None] | None) -> list[str]:
    """Every snapshot replaced by files on another grid: a new archive is written beside
    the old one and put in its place (two renames), so that the archive is the old one or
    the new one, never a mix; a failure before the swap leaves the old one as it was."""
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


def _roll_back(path: str, saved: dict[str, bytes], first_slot: int) -> None:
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
        commit(path, attrs)  # an empty archive, readable, before any data is written
        group = open_group(path, "r+")
    else:
        group = open_group(path, "r+")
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
    commit(path, attrs)
    return written


def _valid_depths(u: np.ndarray, depth: np.ndarray) -> list[float]:
    """[shallowest, deepest] depth (m) of the valid cells of one snapshot."""
    valid = np.isfinite(u)
    d = depth[valid] if depth.ndim == 3 else depth[valid.any(axis=(1, 2))]
    return [float(d.min()), float(d.max())]


def commit(path: str, attrs: dict[str, Any]) -> None:
    """The one commit point: a new root ``zarr.json`` holding the group's attributes (the
    snapshot map) and every array's metadata as it is now (consolidated), written to a
    temporary file and renamed over the old one. Until the rename, readers see the archive
    as it was; after it, as it is."""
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
