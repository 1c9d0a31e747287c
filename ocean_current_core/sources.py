"""Opening a source by what it is, not by its name: a Zarr archive (a directory holding
``zarr.json`` or ``.zmetadata``) or the SQLite store (a file starting with SQLite's magic)."""

from __future__ import annotations

import os

from .archive import ZarrArchive, is_archive
from .errors import DatabaseError
from .memory import MemoryBudget
from .store import CurrentDatabase


def open_source(path: str, *, budget: MemoryBudget | None = None
                ) -> CurrentDatabase | ZarrArchive:
    """The store at ``path``, for reading: an archive or a database, by content."""
    if is_archive(path):
        return ZarrArchive(path, budget=budget)
    if os.path.isdir(path):
        raise DatabaseError(f"{path}: a directory that is not a Zarr archive (no zarr.json "
                            "or .zmetadata)")
    return CurrentDatabase(path, budget=budget)


def is_tiled(source: object) -> bool:
    """Whether a source is served tile by tile (an archive) rather than whole."""
    return isinstance(source, ZarrArchive)
