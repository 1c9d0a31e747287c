"""The project's Zarr archive format, shared by its reader (``reader``) and its writer
(``writer``): the layout, its version, the commit protocol, recognising and opening an archive.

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
from typing import Any

import numpy as np

from ..errors import DatabaseError
from ..source import is_url
from ..store.grids import GridSignature, HeldGrid

FORMAT = "ocean_current_archive"
FORMAT_VERSION = 2  # 2: curvilinear grids and s-levels (a regular archive is still written 1)
DEFAULT_TILE = 64
ARRAYS = ("u", "v", "level_depth")  # the arrays with a slot dimension
RECORDED_GRID_KEYS = ("crs", "crs_source", "crs_given", "component_files")


def is_archive(path: str) -> bool:
    """Whether ``path`` holds a Zarr store (by content: ``zarr.json`` or ``.zmetadata``)."""
    return os.path.isdir(path) and any(os.path.exists(os.path.join(path, name))
                                       for name in ("zarr.json", ".zmetadata", ".zgroup"))


def open_group(path: Any, mode: str) -> Any:
    """An archive's group (``path``: a path, or a zarr store such as the reader's bounded
    one), through its consolidated metadata (the commit point). zarr warns that
    consolidated metadata is not yet part of the Zarr v3 specification: it is this format's
    choice, made knowingly (the module docstring), so the warning is not repeated here."""
    import warnings

    import zarr
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part")
        return zarr.open_group(path, mode=mode, use_consolidated=True)  # type: ignore[arg-type]


def refuse_remote(path: str, what: str) -> None:
    """Refuse writing ``what`` to an archive given by URL (it is read-only over HTTP)."""
    if is_url(path):
        raise DatabaseError(f"{path}: an archive over HTTP is read-only; cannot {what} it "
                            "(write to a local archive and serve that)")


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

