"""Reading chunks concurrently: a store's requests in flight, bounded by one setting
(:mod:`.concurrency`).

A Zarr store is a key-value store of chunks; over HTTP every chunk is one request, and a tile of
a published ``geoChunked`` store is about a hundred of them per variable. Read one after the
other, a tile costs ``requests x delay``; read concurrently, about ``requests / concurrency x
delay``. Here:

* every read of an archive goes through :class:`BoundedStore`, which lets at most
  ``concurrency`` requests be in flight to that store's location at once from this process,
  whoever issues them (the chunks of one region, the arrays of one tile, several tiles read by
  several threads, each with its own open store): zarr runs them all on its one I/O event
  loop, so a slow or failed request holds one slot and the others go on;
* :func:`read_selections` reads several arrays' regions (a tile's ``u`` and ``v``) in one
  call, all their chunks requested together (zarr fetches one ``array[...]``'s chunks
  concurrently; two arrays read one after the other would wait for each other);
* zarr caps the chunks one ``array[...]`` fetches at once by its process-wide
  ``async.concurrency`` (10 by default): opening a store with a larger concurrency raises that
  cap to it (never lowers it), so that each store's own bound is the one that holds;
* :func:`read_regions` does the same for regions of columns (every level, rows x columns of a
  leading index) and decodes a chunk once for every region that crosses it: a tile's region is
  the tile plus a halo of one row north and one column east, so it crosses up to four chunks
  of which it needs all of one and a strip of the others. A chunk a region needs only part of
  is decoded whole and kept in the memory budget (as stored, under the caller's key), and a
  region that crosses a chunk already kept takes it from there: a batch that reads its tiles in
  order then decodes each chunk once, not up to four times (and over HTTP requests it once).
"""

from __future__ import annotations

import asyncio
import os
import threading
from typing import Any

import numpy as np
import zarr
from zarr.core.sync import sync
from zarr.storage import FsspecStore, LocalStore, WrapperStore

from ..source import is_url, path_location
from .concurrency import resolve_concurrency


_slots: dict[tuple[str, int], asyncio.Semaphore] = {}
_slots_lock = threading.Lock()
if hasattr(os, "register_at_fork"):  # a forked child has a loop of its own (zarr's too)
    os.register_at_fork(after_in_child=_slots.clear)


def _slots_of(location: str, concurrency: int) -> asyncio.Semaphore:
    """The one semaphore of ``location`` (with that concurrency) in this process: every store
    opened on it (one per thread in a batch) shares its slots."""
    with _slots_lock:
        found = _slots.get((location, concurrency))
        if found is None:  # bound to zarr's I/O loop at its first wait (Python >= 3.10)
            found = _slots[location, concurrency] = asyncio.Semaphore(concurrency)
        return found


class BoundedStore(WrapperStore):
    """A read-only store whose ``get`` requests are at most ``concurrency`` in flight at
    once, with every other store this process opened on the same location; ``requests``
    counts this one's."""

    def __init__(self, store: Any, concurrency: int, location: str = "") -> None:
        super().__init__(store)
        self.concurrency = concurrency
        self.location = location
        self.requests = 0
        self._slots = _slots_of(location, concurrency)

    def _with_store(self, store: Any) -> Any:
        return type(self)(store, self.concurrency, self.location)

    async def get(self, key: str, prototype: Any, byte_range: Any = None) -> Any:
        """The value under ``key``, once a slot is free."""
        async with self._slots:
            self.requests += 1
            return await self._store.get(key, prototype, byte_range)


_cap_lock = threading.Lock()


def _raise_zarr_cap(concurrency: int) -> None:
    with _cap_lock:
        if int(zarr.config.get("async.concurrency") or 0) < concurrency:
            zarr.config.set({"async.concurrency": concurrency})


def bounded_store(location: str, concurrency: int | None = None) -> BoundedStore:
    """The read-only store at ``location`` (a path, or a URL through fsspec) behind a
    :class:`BoundedStore` (``concurrency`` None: the process's default)."""
    n = resolve_concurrency(concurrency)
    inner: Any = FsspecStore.from_url(location, read_only=True) if is_url(location) else \
        LocalStore(location, read_only=True)
    _raise_zarr_cap(n)
    return BoundedStore(inner, n, path_location(location))


def open_read_group(location: str, concurrency: int | None = None, **kwargs: Any) -> Any:
    """The Zarr group at ``location`` opened for reading through a :class:`BoundedStore`;
    ``kwargs`` go to ``zarr.open_group``."""
    return zarr.open_group(store=bounded_store(location, concurrency), mode="r", **kwargs)


def read_selections(reads: list[tuple[Any, tuple]]) -> list[np.ndarray]:
    """``[array[selection] for array, selection in reads]``, every chunk of every read
    requested together (the store's bound applies); the first error is raised once the other
    reads have ended (none is left running behind the caller)."""
    async def all_of() -> list[Any]:
        got = await asyncio.gather(*(a.async_array.getitem(sel) for a, sel in reads),
                                   return_exceptions=True)
        for g in got:
            if isinstance(g, BaseException):
                raise g
        return list(got)
    return [np.asarray(x) for x in sync(all_of())]


def _spans(start: int, stop: int, size: int, extent: int) -> list[tuple[int, int, int, bool]]:
    """The chunks (index, first, last + 1 of the part taken, whether that is the whole chunk)
    that ``[start, stop)`` of an axis of ``extent`` cut in chunks of ``size`` crosses."""
    out = []
    for c in range(start // size, (stop - 1) // size + 1):
        lo, hi = c * size, min((c + 1) * size, extent)
        a, b = max(start, lo), min(stop, hi)
        out.append((c, a, b, a == lo and b == hi))
    return out


def read_regions(reads: list[tuple[Any, int, slice, slice]], budget: Any,
                 key: tuple, dtype: Any = None) -> list[np.ndarray]:
    """``[array[index, :, rows, cols] for array, index, rows, cols in reads]`` (the module
    docstring): every chunk not already in ``budget`` requested together, as
    :func:`read_selections`; a chunk the region needs only part of is read whole and kept in
    ``budget`` under ``key + (array's name, index, chunk row, chunk column)`` (``key`` names
    the store and its version: two stores never share one). The answers are those of
    :func:`read_selections`, to the bit (as ``dtype`` if given: put together in it, not
    converted after)."""
    parts: list[tuple[int, tuple[int, int], tuple, tuple[Any, ...] | None]] = []
    jobs: list[tuple[Any, tuple]] = []  # (array, selection) still to read
    found: dict[int, np.ndarray] = {}  # part number -> a kept chunk it takes from
    shapes = []
    for n, (array, index, rows, cols) in enumerate(reads):
        *_, ny, nx = array.shape
        *_, cy, cx = array.chunks
        r0, r1, _ = rows.indices(ny)
        c0, c1, _ = cols.indices(nx)
        shapes.append((array.shape[1], r1 - r0, c1 - c0))
        for cj, a, b, whole_j in _spans(r0, r1, cy, ny):
            for ci, c, d, whole_i in _spans(c0, c1, cx, nx):
                where = (a - r0, b - r0, c - c0, d - c0)
                k = key + (array.path, index, cj, ci)
                kept = budget.get(k)
                if kept is not None:
                    found[len(parts)] = kept
                    parts.append((n, (a - cj * cy, c - ci * cx), where, None))
                elif whole_j and whole_i:  # wholly in the region: read, not kept
                    parts.append((n, (0, 0), where, None))
                    jobs.append((array, (index, slice(None), slice(a, b), slice(c, d))))
                else:  # a strip of it: the whole chunk read and kept for the others
                    parts.append((n, (a - cj * cy, c - ci * cx), where, k))
                    jobs.append((array, (index, slice(None), slice(cj * cy, min((cj + 1) * cy,
                                                                                ny)),
                                         slice(ci * cx, min((ci + 1) * cx, nx)))))
    got = iter(read_selections(jobs) if jobs else [])
    out = [np.empty(shape, dtype=dtype or array.dtype) for shape, (array, *_) in
           zip(shapes, reads)]
    for p, (n, (oj, oi), (j0, j1, i0, i1), keep) in enumerate(parts):
        block = found[p] if p in found else next(got)
        if keep is not None:
            budget.put(keep, block, block.nbytes)
        out[n][:, j0:j1, i0:i1] = block[:, oj:oj + j1 - j0, oi:oi + i1 - i0]
    return out


__all__ = ["BoundedStore", "bounded_store", "open_read_group", "read_regions",
           "read_selections"]
