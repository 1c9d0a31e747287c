"""A local archive's chunks read and decoded straight from their files (issue 23).

Zarr reads a chunk through its asynchronous machinery (its event loop, codec pipeline and
indexers): on this machine that is about 4 ms a chunk of 50 x 64 x 64 float32 with zstd, of
which the decompression is 1 ms; the rest is Python, with the interpreter lock held, which a
batch evaluating beside it waits for. For a chunk of a local store whose codecs are plain (the
bytes codec in this machine's order and one compressor, or a Zarr v2 compressor with no
filters, C order) the same bytes are decompressed here by the same codec (numcodecs', which
zarr's own codecs call) on a thread of this module, which holds the lock only to open the file
and make the array; the answers are zarr's, to the bit. A chunk never written is the array's
fill value, as zarr gives it (one read-only chunk of it, shared). Anything else (a remote
store, a sharded or transposed array, a chunk damaged or of another size, a missing chunk of an
array with no fill value) is left to zarr, which reads it as ever and raises its own error.
"""

from __future__ import annotations

import os
import sys
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numcodecs
import numpy as np

DECODE_THREADS = 2  # at most (and at most this machine's cores): the batch evaluates beside

# Zarr v3's compressors by name -> numcodecs' (which they wrap): decoding needs no parameter
# (each frame says how it was made).
_V3_COMPRESSORS = {"zstd": numcodecs.Zstd, "gzip": numcodecs.GZip, "blosc": numcodecs.Blosc}


class ChunkFiles:
    """How the chunks of one local array are decoded without zarr (:func:`chunk_files`)."""

    def __init__(self, root: str, array: Any, codec: Any) -> None:
        self.root = root
        self.metadata = array.metadata
        self.chunks = tuple(self.metadata.chunks)
        self.dtype = np.dtype(array.dtype)
        self.codec = codec
        # a chunk never written reads as the array's fill value (zarr's rule; land, on a
        # global grid a fifth of the chunks): one read-only chunk of it, shared (None: zarr
        # reads those, where the metadata names no fill value)
        fill = self.metadata.fill_value
        self._fill_value = None if fill is None else np.asarray(fill, dtype=self.dtype)
        self._fill: np.ndarray | None = None

    def decode(self, selection: tuple) -> np.ndarray | None:
        """``array[selection]`` for a selection ``(index, :, rows, cols)`` within one chunk
        (:func:`~.fetch._plan`'s jobs), or None where zarr must read it (a size that is not
        the chunk's; the file missing where the metadata names no fill value). A chunk never
        written is a read-only view of one chunk of the fill value, as zarr gives it."""
        index, _, rows, cols = selection
        c0, c2, c3 = index // self.chunks[0], rows.start // self.chunks[2], \
            cols.start // self.chunks[3]
        key = self.metadata.encode_chunk_key((c0, 0, c2, c3))
        try:
            with open(os.path.join(self.root, key), "rb") as f:
                data = f.read()
        except FileNotFoundError:
            if self._fill_value is None:
                return None
            block = self._fill_block()
        else:
            raw = self.codec.decode(data) if self.codec is not None else data
            if memoryview(raw).nbytes != int(np.prod(self.chunks)) * self.dtype.itemsize:
                return None
            block = np.frombuffer(raw, dtype=self.dtype).reshape(self.chunks)
        r0, q0 = rows.start - c2 * self.chunks[2], cols.start - c3 * self.chunks[3]
        return block[index - c0 * self.chunks[0], :, r0:r0 + rows.stop - rows.start,
                     q0:q0 + cols.stop - cols.start]

    def _fill_block(self) -> np.ndarray:
        """The chunk of the fill value (made once; read-only, as decoded chunks are)."""
        if self._fill is None:
            assert self._fill_value is not None
            fill = np.full(self.chunks, self._fill_value, dtype=self.dtype)
            fill.flags.writeable = False
            self._fill = fill
        return self._fill


# (root, path, id of the array's metadata) -> its decoder; each entry holds the metadata it
# was made from (so the id is not reused): an archive written again at the same path is opened
# with metadata of its own and gets a decoder of its own.
_found: dict[tuple[str, str, int], tuple[Any, ChunkFiles | None]] = {}
_found_lock = threading.Lock()
_FOUND_MAX = 256  # arrays opened (a process that opens archives again and again forgets)


def _local_root(store: Any) -> str | None:
    from zarr.storage import LocalStore, WrapperStore
    while isinstance(store, WrapperStore):
        store = store._store
    return str(store.root) if isinstance(store, LocalStore) else None


def _codec(array: Any) -> tuple[bool, Any]:
    """(whether the array's chunks can be decoded here, the compressor or None)."""
    meta = array.metadata
    order_ok = np.dtype(array.dtype).isnative
    if meta.zarr_format == 2:
        return (order_ok and not meta.filters and meta.order == "C"), meta.compressor
    codecs = [c.to_dict() for c in meta.codecs]
    if not codecs or codecs[0]["name"] != "bytes" or len(codecs) > 2:
        return False, None
    endian = codecs[0].get("configuration", {}).get("endian", sys.byteorder)
    if endian != sys.byteorder or not order_ok:
        return False, None
    if len(codecs) == 1:
        return True, None
    make = _V3_COMPRESSORS.get(codecs[1]["name"])
    return (make is not None), (make() if make is not None else None)


def chunk_files(array: Any) -> ChunkFiles | None:
    """The direct decoder of a zarr array's chunks, where the array is in a local store, holds
    every level in one chunk (the selections of :func:`~.fetch._plan` are then one chunk each)
    and its codecs are plain; else None (zarr reads it)."""
    root = _local_root(array.store)
    if root is None:
        return None
    meta = array.metadata
    key = (root, array.path, id(meta))
    with _found_lock:
        if key in _found:
            return _found[key][1]
    found = None
    if len(array.shape) == 4 and meta.chunks[1] == array.shape[1]:
        ok, codec = _codec(array)
        if ok:
            found = ChunkFiles(os.path.join(root, array.path), array, codec)
    with _found_lock:
        if len(_found) >= _FOUND_MAX:
            _found.clear()
        _found[key] = (meta, found)
    return found


_pool: ThreadPoolExecutor | None = None
_pool_lock = threading.Lock()


def _reset() -> None:
    global _pool
    _pool = None
    _found.clear()


if hasattr(os, "register_at_fork"):  # a forked child starts threads of its own
    os.register_at_fork(after_in_child=_reset)


def submit(files: ChunkFiles, selection: tuple) -> Future:
    """Decode ``selection`` on this module's threads: a future of :meth:`ChunkFiles.decode`'s
    answer (None: zarr must read it)."""
    global _pool
    with _pool_lock:
        if _pool is None:
            _pool = ThreadPoolExecutor(max(1, min(DECODE_THREADS, os.cpu_count() or 1)),
                                       thread_name_prefix="ocean-current-decode")
        return _pool.submit(files.decode, selection)
