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
import contextlib
import os
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import zarr
from zarr.core.sync import sync
from zarr.storage import FsspecStore, LocalStore, WrapperStore

from ..source import is_url, path_location
from .chunks import ChunkFiles, chunk_files, submit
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


MERGE_CHUNKS = 8  # at most this many chunks side by side in one read started ahead


class _Ahead:
    """Chunk reads started ahead of the regions that will want them (:func:`read_ahead`):
    futures of zarr's own I/O loop, each chunk under the key the budget would keep it by,
    taken once by the :func:`read_regions` that wants it. The decode then runs on zarr's codec
    threads while this thread does other work: no thread of ours, none holding the interpreter
    lock for a whole tile's preparation. Chunks of one array side by side in a row (the next
    tiles' along a batch's row) are read in one selection: zarr's own work for a read,
    with the lock held, is then paid once for several chunks. At most ``limit`` bytes wait
    (the oldest read is cancelled first)."""

    def __init__(self, limit: int = 512 * 2**20) -> None:
        self.limit = limit
        self.reset()

    def reset(self) -> None:
        """Forget everything (also in a forked child: its parent's loop is not its own)."""
        self._lock = threading.Lock()
        # key -> (future, columns of the future's answer that are this chunk, bytes)
        self._chunks: dict[tuple, tuple[Any, slice, int]] = {}
        self._users: dict[Any, int] = {}  # future -> chunks still to take from it
        self.bytes = 0

    def start(self, jobs: list[tuple[tuple, Any, tuple]]) -> list[tuple]:
        """Start reading ``array[selection]`` under each ``(key, array, selection)`` (whole
        chunks, :func:`_plan`'s) not started already; the keys started."""
        from zarr.core.sync import _get_loop
        groups: dict[tuple, list[tuple[tuple, Any, tuple, int]]] = {}
        with self._lock:
            started: list[tuple] = []
            for k, array, sel in jobs:
                if k in self._chunks:
                    continue
                size = (sel[2].stop - sel[2].start) * (sel[3].stop - sel[3].start) * \
                    array.shape[1] * array.dtype.itemsize
                files = chunk_files(array)
                if files is not None:  # a local chunk: decoded on our threads (.chunks)
                    if self._make_room(size):
                        started += self._track(submit(files, sel), [(k, slice(None), size)])
                    continue
                groups.setdefault((id(array), sel[0], sel[2].start, sel[2].stop), []).append(
                    (k, array, sel, size))
            loop = _get_loop()
            for members in groups.values():
                members.sort(key=lambda m: m[2][3].start)
                run: list[tuple[tuple, Any, tuple, int]] = []
                seen: set[tuple] = set()
                for m in members:
                    if m[0] in seen:
                        continue
                    seen.add(m[0])
                    if run and (m[2][3].start != run[-1][2][3].stop or
                                len(run) == MERGE_CHUNKS):
                        started += self._submit(run, loop)
                        run = []
                    run.append(m)
                if run:
                    started += self._submit(run, loop)
            return started

    def _submit(self, run: list[tuple[tuple, Any, tuple, int]], loop: Any) -> list[tuple]:
        """(Under the lock.) One read of the chunks of ``run``, side by side in one row."""
        total = sum(m[3] for m in run)
        if not self._make_room(total):
            return []
        _, array, first, _ = run[0]
        c0 = first[3].start
        selection = (first[0], slice(None), first[2], slice(c0, run[-1][2][3].stop))
        future = asyncio.run_coroutine_threadsafe(array.async_array.getitem(selection), loop)
        return self._track(future, [(k, slice(sel[3].start - c0, sel[3].stop - c0), size)
                                    for k, _, sel, size in run])

    def _track(self, future: Any, chunks: list[tuple[tuple, slice, int]]) -> list[tuple]:
        """(Under the lock.) ``future`` reads ``chunks`` (key, its columns in the answer,
        bytes), waiting to be taken; their keys."""
        self._users[future] = len(chunks)
        for k, cols, size in chunks:
            self._chunks[k] = (future, cols, size)
            self.bytes += size
        return [k for k, _, _ in chunks]

    def _make_room(self, size: int) -> bool:
        """(Under the lock.) Whether ``size`` more bytes may wait, the oldest reads
        cancelled to make room."""
        if size > self.limit:
            return False
        while self._chunks and self.bytes + size > self.limit:
            self._drop(next(iter(self._chunks)))
        return True

    def take(self, k: tuple) -> np.ndarray | None:
        """The chunk started under ``k`` once it is read (None: not started, or its read
        failed or was cancelled: the caller reads it itself, and gets its own error). A chunk
        read with others beside it is a view of that one read's answer."""
        with self._lock:
            found = self._chunks.pop(k, None)
            if found is None:
                return None
            future, cols, size = found
            self._release(future)
            self.bytes -= size
        try:
            got = future.result()
        except Exception:  # noqa: BLE001 - read again by the caller, who reports it
            return None
        return None if got is None else np.asarray(got)[..., cols]

    def discard(self, keys: list[tuple]) -> None:
        """Forget what was started under ``keys`` and not taken (cancelled where no other
        chunk waits on the same read)."""
        with self._lock:
            for k in keys:
                if k in self._chunks:
                    self._drop(k)

    def _drop(self, k: tuple) -> None:
        future, _, size = self._chunks.pop(k)
        self.bytes -= size
        if self._release(future) == 0:
            future.cancel()

    def _release(self, future: Any) -> int:
        left = self._users[future] - 1
        if left:
            self._users[future] = left
        else:
            del self._users[future]
        return left


_ahead = _Ahead()
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_ahead.reset)
_together = threading.local()  # the jobs of :func:`started_together`, per thread


@contextlib.contextmanager
def started_together() -> Iterator[None]:
    """Within it, :func:`read_ahead` collects what to start, and it all starts at the end:
    the next tiles' chunks that lie side by side are then read in one selection."""
    jobs: list[tuple[tuple, Any, tuple]] = []
    _together.jobs = jobs
    try:
        yield
    finally:
        _together.jobs = None
        _ahead.start(jobs)


def _plan(reads: list[tuple[Any, int, slice, slice]], budget: Any, key: tuple,
          ahead: bool = False) -> tuple[
        list[tuple[int, tuple[int, int], tuple, tuple | None]], list[tuple[tuple, Any, tuple]],
        dict[int, np.ndarray], list[tuple[int, int, int]]]:
    """What :func:`read_regions` does for ``reads``: the parts of the regions (which region,
    where in the chunk, where in the region, the budget key to keep the chunk under or None),
    the chunk reads still to do (key, array, selection), the parts found in ``budget``, the
    regions' shapes. ``ahead``: only the reads, for :func:`read_ahead` (the budget looked at,
    not used: no hit or miss counted, nothing made recent; nothing found is returned)."""
    parts: list[tuple[int, tuple[int, int], tuple, tuple | None]] = []
    jobs: list[tuple[tuple, Any, tuple]] = []  # (key, array, selection) still to read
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
                # the whole chunk (a part wholly in the region is the whole chunk too)
                chunk = (index, slice(None), slice(cj * cy, min((cj + 1) * cy, ny)),
                         slice(ci * cx, min((ci + 1) * cx, nx)))
                if ahead:
                    if not budget.contains(k):
                        jobs.append((k, array, chunk))
                    continue
                kept = budget.get(k)
                if kept is not None:
                    if _ahead.bytes:  # kept meanwhile: a read of it started is not wanted
                        _ahead.discard([k])
                    found[len(parts)] = kept
                    parts.append((n, (a - cj * cy, c - ci * cx), where, None))
                elif whole_j and whole_i:  # wholly in the region: read, not kept
                    parts.append((n, (0, 0), where, None))
                    jobs.append((k, array, chunk))
                else:  # a strip of it: the whole chunk read and kept for the others
                    parts.append((n, (a - cj * cy, c - ci * cx), where, k))
                    jobs.append((k, array, chunk))
    return parts, jobs, found, shapes


def read_ahead(reads: list[tuple[Any, int, slice, slice]], budget: Any,
               key: tuple) -> list[tuple]:
    """Start reading the chunks that ``read_regions(reads, budget, key)`` would read (those
    not in ``budget`` nor started already), on zarr's I/O loop, and return at once with their
    keys (for :func:`discard_ahead` if they may not be wanted; within
    :func:`started_together`, they start at its end). That ``read_regions`` then takes them:
    its answers are the same, to the bit."""
    _, jobs, _, _ = _plan(reads, budget, key, ahead=True)
    collecting = getattr(_together, "jobs", None)
    if collecting is not None:
        collecting += jobs
        return [k for k, _, _ in jobs]
    return _ahead.start(jobs)


def discard_ahead(keys: list[tuple]) -> None:
    """Forget the reads :func:`read_ahead` started under ``keys`` that were not taken."""
    _ahead.discard(keys)


def _decoded_here(files: ChunkFiles, sel: tuple) -> np.ndarray | None:
    """A local chunk decoded in this thread (None: zarr reads it, and raises its own error
    where it is damaged)."""
    try:
        return files.decode(sel)
    except Exception:  # noqa: BLE001 - read again by zarr, which reports it
        return None


def read_regions(reads: list[tuple[Any, int, slice, slice]], budget: Any,
                 key: tuple, dtype: Any = None) -> list[np.ndarray]:
    """``[array[index, :, rows, cols] for array, index, rows, cols in reads]`` (the module
    docstring): every chunk not already in ``budget`` (nor started by :func:`read_ahead`)
    requested together, as :func:`read_selections`; a chunk the region needs only part of is
    read whole and kept in ``budget`` under ``key + (array's name, index, chunk row, chunk
    column)`` (``key`` names the store and its version: two stores never share one). The
    answers are those of :func:`read_selections`, to the bit (as ``dtype`` if given: put
    together in it, not converted after)."""
    parts, jobs, found, shapes = _plan(reads, budget, key)
    early = [_ahead.take(k) for k, _, _ in jobs]
    for n, (_, array, sel) in enumerate(jobs):  # a local chunk not read ahead: decoded here
        if early[n] is None and (files := chunk_files(array)) is not None:
            early[n] = _decoded_here(files, sel)
    rest = [(array, sel) for (_, array, sel), e in zip(jobs, early) if e is None]
    got = iter(read_selections(rest) if rest else [])
    blocks = iter([e if e is not None else next(got) for e in early])
    out = [np.empty(shape, dtype=dtype or array.dtype) for shape, (array, *_) in
           zip(shapes, reads)]
    for p, (n, (oj, oi), (j0, j1, i0, i1), keep) in enumerate(parts):
        block = found[p] if p in found else next(blocks)
        if keep is not None:
            budget.put(keep, block, block.nbytes)
        out[n][:, j0:j1, i0:i1] = block[:, oj:oj + j1 - j0, oi:oi + i1 - i0]
    return out


__all__ = ["BoundedStore", "bounded_store", "discard_ahead", "open_read_group", "read_ahead",
           "read_regions", "read_selections", "started_together"]
