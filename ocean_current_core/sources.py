"""Opening a source by what it is, not by its name: a small registry of openers, each saying
"mine" or "not mine" of one look at the source (:class:`Probe`), taken once.

A local path is looked at once: a directory's Zarr metadata (``zarr.json``, parsed, or
``.zmetadata`` / ``.zgroup``), a file's first 16 bytes (SQLite's magic). A URL likewise: its
``zarr.json`` is read once (else its ``.zmetadata``) and decided by its content. The openers,
first claim wins:

* ``archive``: the project's Zarr archive (``zarr.json`` with its ``format`` attribute);
* ``zarr``: another Zarr store (a published ARCO store: ``zarr.json`` or ``.zmetadata``);
* ``sqlite``: the SQLite store (a file starting with SQLite's magic).

What no opener claims is refused in one line saying what it is: a directory that is not a
Zarr archive, what a URL serves instead (an SQLite file, a web page, nothing), a server that
cannot be reached; any other local file or a missing path is the SQLite store's to refuse
(``no such database``, ``not an SQLite database``), as it always was.
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from .archive import FORMAT, ZarrArchive
from .archive.arco import ArcoArchive
from .archive.concurrency import check_concurrency
from .errors import DatabaseError
from .memory import MemoryBudget
from .source import is_url
from .store import CurrentDatabase
from .store.schema import SQLITE_MAGIC

Source = CurrentDatabase | ZarrArchive | ArcoArchive

_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class Probe:
    """One look at a store's name: what an opener decides by (no opener reads it again).

    ``kind``: ``missing``, ``file``, ``directory`` (local); ``served`` (a URL that answered),
    ``unreachable`` (a URL whose server did not). ``root`` is the parsed ``zarr.json`` (None
    where there is none or it is not JSON); ``zarr`` whether any Zarr metadata is there;
    ``head`` a local file's first 16 bytes; ``refusal`` what a URL serves instead of a Zarr
    store, or why it cannot be reached (the message when no opener claims it)."""

    location: str
    kind: Literal["missing", "file", "directory", "served", "unreachable"]
    root: dict[str, Any] | None = None
    zarr: bool = False
    head: bytes = b""
    refusal: str = ""

    @property
    def format(self) -> object:
        """The ``format`` attribute of the root document (None without one)."""
        attrs = (self.root or {}).get("attributes")
        return attrs.get("format") if isinstance(attrs, dict) else None


@dataclass(frozen=True)
class Opener:
    """A kind of store: ``claims(probe)`` says "mine"; ``open(location, budget)`` opens it
    (and ``open(location, budget, concurrency=N)`` with a request concurrency, for a store
    read by requests: an opener that takes none is called without it)."""

    name: str
    claims: Callable[[Probe], bool]
    open: Callable[..., Source]
    description: str = field(default="", compare=False)


def _parse(text: bytes) -> dict[str, Any] | None:
    try:
        doc = json.loads(text)
    except ValueError:
        return None
    return doc if isinstance(doc, dict) else None


def _probe_path(path: str) -> Probe:
    if os.path.isdir(path):
        root = None
        try:
            with open(os.path.join(path, "zarr.json"), "rb") as fh:
                root = _parse(fh.read())
            has_root = True
        except OSError:
            has_root = False
        zarr = has_root or any(os.path.exists(os.path.join(path, name))
                               for name in (".zmetadata", ".zgroup"))
        return Probe(path, "directory", root=root, zarr=zarr)
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except FileNotFoundError:
        return Probe(path, "missing")
    except OSError:
        return Probe(path, "file")  # unreadable: the SQLite store says why
    return Probe(path, "file", head=head)


def _get(url: str, headers: dict[str, str] | None = None
         ) -> tuple[int, str, bytes] | OSError | ValueError:
    """(HTTP status, content type, body) of one GET; the error when there is no answer (an
    HTTP error status is an answer)."""
    request = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=_TIMEOUT_S) as response:  # noqa: S310
            return response.status, response.headers.get("Content-Type", "?"), response.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.headers.get("Content-Type", "?") if exc.headers else "?", b""
    except (OSError, ValueError) as exc:
        return exc


def _what_is_served(url: str, status: int) -> str:
    """What a URL that has no Zarr metadata serves, for the message (its first bytes, by one
    ranged GET)."""
    got = _get(url, {"Range": "bytes=0-15"})
    if not isinstance(got, tuple) or got[0] >= 400:
        code = got[0] if isinstance(got, tuple) else status
        return (f"not a Zarr archive: the server answers HTTP {code} there and has no "
                "zarr.json or .zmetadata under it")
    _, kind, head = got
    if head.startswith(SQLITE_MAGIC[:15]):
        return ("an SQLite database served over HTTP; SQLite databases are read from a local "
                "path only (download it, or ingest its files into a Zarr archive and serve "
                "that)")
    return (f"not a Zarr archive: no zarr.json or .zmetadata under it (the URL serves "
            f"{kind}, starting {head[:8]!r})")


def _probe_url(url: str) -> Probe:
    base = url.rstrip("/")
    got = _get(f"{base}/zarr.json")
    if not isinstance(got, tuple):
        return Probe(url, "unreachable", refusal=f"cannot reach the Zarr archive "
                                                 f"({type(got).__name__}: {got})")
    if got[0] < 400:
        return Probe(url, "served", root=_parse(got[2]), zarr=True)
    consolidated = _get(f"{base}/.zmetadata")
    if isinstance(consolidated, tuple) and consolidated[0] < 400:
        return Probe(url, "served", zarr=True)
    return Probe(url, "served", refusal=_what_is_served(url, got[0]))


def probe(location: str) -> Probe:
    """One look at ``location`` (a path or a URL): see the module docstring."""
    return _probe_url(location) if is_url(location) else _probe_path(location)


def is_project_archive(found: Probe) -> bool:
    """Whether a probe found this project's Zarr archive (its root's ``format``)."""
    return found.format == FORMAT


OPENERS: list[Opener] = [
    Opener("archive", is_project_archive,
           lambda where, budget, concurrency=None: ZarrArchive(where, budget=budget,
                                                               concurrency=concurrency),
           "the project's Zarr archive (zarr.json with its format attribute)"),
    Opener("zarr", lambda found: found.zarr,
           lambda where, budget, concurrency=None: ArcoArchive(where, budget=budget,
                                                               concurrency=concurrency),
           "another Zarr store, e.g. a published ARCO one (zarr.json or .zmetadata)"),
    Opener("sqlite", lambda found: found.kind == "file" and found.head == SQLITE_MAGIC,
           lambda where, budget, concurrency=None: CurrentDatabase(where, budget=budget),
           "the SQLite store (a file starting with SQLite's magic)"),
]


def register_opener(opener: Opener) -> None:
    """Add a kind of store, asked before those already there (a more specific claim first)."""
    OPENERS.insert(0, opener)


def opener_for(found: Probe) -> Opener | None:
    """The first opener that claims what was found (None: no opener does)."""
    return next((o for o in OPENERS if o.claims(found)), None)


def open_source(path: str, *, budget: MemoryBudget | None = None,
                concurrency: int | None = None) -> Source:
    """The store at ``path`` (or URL), for reading, by content (see the module docstring);
    ``concurrency``: a Zarr store's chunk requests in flight at once (None: the process's
    default, :func:`~ocean_current_core.archive.concurrency.default_concurrency`)."""
    if concurrency is not None:
        check_concurrency(concurrency)
    found = probe(path)
    opener = opener_for(found)
    if opener is not None:
        if concurrency is None:
            return opener.open(path, budget)
        return opener.open(path, budget, concurrency=concurrency)
    if found.refusal:
        raise DatabaseError(f"{path}: {found.refusal}")
    if found.kind == "directory":
        raise DatabaseError(f"{path}: a directory that is not a Zarr archive (no zarr.json "
                            "or .zmetadata)")
    # Any other file, or nothing there: the SQLite store's own refusal says which.
    return CurrentDatabase(path, budget=budget)
