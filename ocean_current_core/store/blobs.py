"""A snapshot's arrays as blobs: packing (float32 where lossless, zlib), the checksum stored
beside them, and decoding with the checksum checked, so that damage is named, not decoded."""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from ..errors import DatabaseError
from ..snapshot import Snapshot

BLOB_NAMES = ("lon", "lat", "depth", "u", "v")


def pack(a: np.ndarray, dtype: str) -> bytes:
    """The bytes of ``a`` as ``dtype`` (C order)."""
    return np.ascontiguousarray(a, dtype=np.dtype(dtype)).tobytes()


def lossless_dtype(u: np.ndarray, v: np.ndarray) -> str:
    """'<f4' when float32 holds every value exactly, else '<f8'."""
    for a in (u, v):
        f = np.isfinite(a)
        if not np.array_equal(a[f].astype(np.float32).astype(np.float64), a[f]):
            return "<f8"
    return "<f4"


def encode(lon: np.ndarray, lat: np.ndarray, depth: np.ndarray, u: np.ndarray,
           v: np.ndarray) -> tuple[tuple[bytes, ...], str]:
    """The five blobs of a snapshot (axes '<f8'; u, v zlib level 1) and their value dtype."""
    dtype = lossless_dtype(u, v)
    blobs = (pack(lon, "<f8"), pack(lat, "<f8"), pack(depth, "<f8"),
             zlib.compress(pack(u, dtype), 1), zlib.compress(pack(v, dtype), 1))
    return blobs, dtype


def checksum(blobs: Sequence[bytes]) -> str:
    """The stored checksum of a snapshot's blobs (lon, lat, depth, u, v): CRC-32 of each."""
    return "crc32:" + ",".join(f"{zlib.crc32(b):08x}" for b in blobs)


def decode(path: str, time: str, snapshot_id: int, shape: tuple[int, int, int], dtype: str,
           codec: str, blobs: Sequence[bytes], source: str, stored: str | None,
           layout: tuple[str, str, bool] = ("regular", "shared", True)) -> Snapshot:
    """The snapshot of a row; ``stored`` None (schema 1) skips the checksum; ``layout``
    (schema 3: positions, levels, held_above) gives the blobs' shapes."""
    nz, ny, nx = shape
    damaged = f"{path}: snapshot {time} is damaged ({{}}); re-ingest it from {source} with " \
        "--replace"
    if stored is not None:
        found = checksum(blobs)
        if found != stored:
            bad = [n for n, a, b in zip(BLOB_NAMES, found[6:].split(","), stored[6:].split(","))
                   if a != b]
            raise DatabaseError(damaged.format(
                f"the checksum of its {'/'.join(bad) or 'data'} does not match"))
    positions, levels, held = layout
    if positions not in ("regular", "curvilinear") or levels not in ("shared", "columns"):
        raise DatabaseError(damaged.format(f"unknown layout {positions!r}/{levels!r}"))
    flat = positions == "regular"
    shapes = ((nx,) if flat else (ny, nx), (ny,) if flat else (ny, nx),
              (nz,) if levels == "shared" else (nz, ny, nx), (nz, ny, nx), (nz, ny, nx))
    arrays = []
    for name, blob, shp in zip(BLOB_NAMES, blobs, shapes):
        packed = name in ("u", "v")
        try:
            if packed and codec == "zlib":
                blob = zlib.decompress(blob)
            a = np.frombuffer(blob, dtype=np.dtype(dtype if packed else "<f8"))
            a = a.astype(np.float64).reshape(shp)
        except (zlib.error, ValueError) as exc:
            raise DatabaseError(damaged.format(f"{name}: {exc}")) from None
        a.flags.writeable = False
        arrays.append(a)
    return Snapshot(time=time, lon=arrays[0], lat=arrays[1], depth=arrays[2], u=arrays[3],
                    v=arrays[4], source=source, snapshot_id=snapshot_id, held_above=held)
