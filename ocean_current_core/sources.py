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
from .store.schema import SQLITE_MAGIC

Source = CurrentDatabase | ZarrArchive | ArcoArchive


def _ours(path: str) -> bool:
    try:
        with open(os.path.join(path, "zarr.json")) as fh:
            return json.load(fh).get("attributes", {}).get("format") == FORMAT
    except (OSError, ValueError):
        return False


def _what_is_served(url: str) -> str | None:
    """What a URL that opened as no Zarr store serves, for the message (its first bytes, by
    one ranged GET); None when the server cannot be reached (the caller's message stands)."""
    import urllib.error
    import urllib.request

    request = urllib.request.Request(url, headers={"Range": "bytes=0-15"})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:  # noqa: S310 (http(s))
            head = response.read(16)
            kind = response.headers.get("Content-Type", "?")
    except urllib.error.HTTPError as exc:
        return (f"not a Zarr archive: the server answers HTTP {exc.code} there and has no "
                "zarr.json or .zmetadata under it")
    except (OSError, ValueError):
        return None
    if head.startswith(SQLITE_MAGIC[:15]):
        return ("an SQLite database served over HTTP; SQLite databases are read from a local "
                "path only (download it, or ingest its files into a Zarr archive and serve "
                "that)")
    return (f"not a Zarr archive: no zarr.json or .zmetadata under it (the URL serves "
            f"{kind}, starting {head[:8]!r})")


def open_source(path: str, *, budget: MemoryBudget | None = None) -> Source:
    """The store at ``path`` (or ``http(s)://`` URL), for reading, by content: the project's
    archive (``zarr.json`` with its format attribute), another Zarr store (a published one:
    ``.zmetadata`` or ``zarr.json``), or the SQLite database."""
    if path.startswith(("http://", "https://")):
        try:
            return ZarrArchive(path, budget=budget)
        except DatabaseError as exc:
            if "not an ocean current archive" not in str(exc):
                what = _what_is_served(path)
                if what is None:
                    raise
                raise DatabaseError(f"{path}: {what}") from None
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
