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
  cap to it (never lowers it), so that each store's own bound is the one that holds.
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


__all__ = ["BoundedStore", "bounded_store", "open_read_group", "read_selections"]
