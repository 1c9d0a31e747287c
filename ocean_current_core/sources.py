"""Opening a source by what it is, not by its name: a Zarr archive (a directory holding
``zarr.json`` or ``.zmetadata``) or the SQLite store (a file starting with SQLite's magic)."""

from __future__ import annotations

import os

import json

from .archive import ZarrArchive, is_archive
from .archive.arco import ArcoArchive
from .archive.zarr_archive import FORMAT
from .errors import DatabaseError
from .memory import MemoryBudget
from .store import CurrentDatabase

Source = CurrentDatabase | ZarrArchive | ArcoArchive


def _ours(path: str) -> bool:
    try:
        with open(os.path.join(path, "zarr.json")) as fh:
            return json.load(fh).get("attributes", {}).get("format") == FORMAT
    except (OSError, ValueError):
        return False


def open_source(path: str, *, budget: MemoryBudget | None = None) -> Source:
    """The store at ``path`` (or ``http(s)://`` URL), for reading, by content: the project's
    archive (``zarr.json`` with its format attribute), another Zarr store (a published one:
    ``.zmetadata`` or ``zarr.json``), or the SQLite database."""
    if path.startswith(("http://", "https://")):
        try:
            return ZarrArchive(path, budget=budget)
        except DatabaseError as exc:
            if "not an ocean current archive" not in str(exc):
                raise
        return ArcoArchive(path, budget=budget)
    if is_archive(path):
        if _ours(path):
            return ZarrArchive(path, budget=budget)
        return ArcoArchive(path, budget=budget)
    if os.path.isdir(path):
        raise DatabaseError(f"{path}: a directory that is not a Zarr archive (no zarr.json "
                            "or .zmetadata)")
    return CurrentDatabase(path, budget=budget)


def is_tiled(source: object) -> bool:
    """Whether a source is served tile by tile (an archive) rather than whole."""
    return isinstance(source, (ZarrArchive, ArcoArchive))
