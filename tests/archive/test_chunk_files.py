"""A local archive's chunks decoded straight from their files (issue 23,
:mod:`ocean_current_core.archive.chunks`): for every plain layout (Zarr v3 with each
compressor or none, Zarr v2 with a compressor, chunks holding several times, edge chunks
partial on both horizontal axes) every chunk is zarr's own to the bit; a chunk missing (land,
never written) is the array's fill value, as zarr gives it (left to zarr where the metadata
names none); a damaged chunk is left to zarr, which says so; every layout this reader does
not know is left to zarr whole."""

from __future__ import annotations

import os

import numcodecs
import numpy as np
import pytest
import zarr
from zarr.codecs import BloscCodec, BytesCodec, GzipCodec, TransposeCodec, ZstdCodec

from ocean_current_core import MemoryBudget
from ocean_current_core.archive.chunks import chunk_files
from ocean_current_core.archive.fetch import read_regions

SHAPE = (3, 5, 13, 21)  # (time, level, row, column)


def _data() -> np.ndarray:
    rng = np.random.default_rng(11)
    data = rng.normal(size=SHAPE).astype(np.float32)
    data[0, 3:, 5:9, 2:11] = np.nan     # land and seabed, as stored
    data[:2, :, 0:4, 0:8] = np.nan      # a whole chunk of fill (of 1 or 2 times): never written
    data[2, 1, 2, 3] = -0.0
    return data


PLAIN = {
    "v3 zstd": dict(zarr_format=3, chunks=(1, 5, 4, 8), compressors=ZstdCodec(level=3)),
    "v3 gzip": dict(zarr_format=3, chunks=(1, 5, 4, 8), compressors=GzipCodec()),
    "v3 blosc": dict(zarr_format=3, chunks=(1, 5, 4, 8), compressors=BloscCodec()),
    "v3 none": dict(zarr_format=3, chunks=(1, 5, 4, 8), compressors=None),
    "v3 two times a chunk": dict(zarr_format=3, chunks=(2, 5, 4, 8)),
    "v2 zstd": dict(zarr_format=2, chunks=(1, 5, 4, 8), compressors=numcodecs.Zstd()),
    "v2 blosc": dict(zarr_format=2, chunks=(2, 5, 4, 8), compressors=numcodecs.Blosc()),
}
OTHER = {
    "levels cut": dict(zarr_format=3, chunks=(1, 2, 4, 8)),
    "sharded": dict(zarr_format=3, chunks=(1, 5, 4, 8), shards=(1, 5, 8, 16)),
    "big-endian": dict(zarr_format=3, chunks=(1, 5, 4, 8),
                       serializer=BytesCodec(endian="big")),
    "transposed": dict(zarr_format=3, chunks=(1, 5, 4, 8),
                       filters=[TransposeCodec(order=(0, 1, 3, 2))]),
    "v2 filtered": dict(zarr_format=2, chunks=(1, 5, 4, 8),
                        filters=[numcodecs.Delta(dtype="f4")]),
}


def _write(path, options: dict) -> zarr.Array:
    g = zarr.open_group(str(path), mode="w", zarr_format=options.pop("zarr_format"))
    a = g.create_array("u", shape=SHAPE, dtype="f4", fill_value=np.nan, **options)
    a[:] = _data()
    return zarr.open_group(str(path), mode="r")["u"]


def _chunk_selections(chunks):
    """Every chunk's selection as the read plan makes it: one time, every level, the chunk's
    rows and columns cut at the array's edge."""
    for t in range(SHAPE[0]):
        for j in range(0, SHAPE[2], chunks[2]):
            for i in range(0, SHAPE[3], chunks[3]):
                yield (t, slice(None), slice(j, min(j + chunks[2], SHAPE[2])),
                       slice(i, min(i + chunks[3], SHAPE[3])))


@pytest.mark.parametrize("layout", sorted(PLAIN))
def test_every_chunk_of_a_plain_layout_is_zarrs_own_to_the_bit(tmp_path, layout):
    a = _write(tmp_path / "a.zarr", dict(PLAIN[layout]))
    files = chunk_files(a)
    assert files is not None
    missing = 0
    for sel in _chunk_selections(a.metadata.chunks):
        got = files.decode(sel)
        want = a[sel]
        key = a.metadata.encode_chunk_key((sel[0] // a.metadata.chunks[0], 0,
                                           sel[2].start // a.metadata.chunks[2],
                                           sel[3].start // a.metadata.chunks[3]))
        if not os.path.exists(os.path.join(str(tmp_path / "a.zarr"), "u", key)):
            missing += 1  # never written: the fill value, read-only (a chunk shared)
            assert not got.flags.writeable
        assert got.dtype == want.dtype and got.shape == want.shape, sel
        np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    assert missing >= 1  # the chunk of fill was not written


def test_a_missing_chunk_of_an_array_without_a_fill_value_is_left_to_zarr(tmp_path):
    g = zarr.open_group(str(tmp_path / "a.zarr"), mode="w", zarr_format=2)
    a = g.create_array("u", shape=SHAPE, dtype="f4", fill_value=None, chunks=(1, 5, 4, 8),
                       compressors=numcodecs.Zstd())
    a[1] = _data()[1]
    a = zarr.open_group(str(tmp_path / "a.zarr"), mode="r")["u"]
    files = chunk_files(a)
    assert files is not None
    assert files.decode((0, slice(None), slice(0, 4), slice(0, 8))) is None  # zarr's to fill
    got = read_regions([(a, 0, slice(1, 12), slice(3, 20))], MemoryBudget(2**26), ("k",))[0]
    np.testing.assert_array_equal(got, a[0, :, 1:12, 3:20])
    assert files.decode((1, slice(None), slice(4, 8), slice(8, 16))) is not None


@pytest.mark.parametrize("layout", sorted(OTHER))
def test_a_layout_this_reader_does_not_know_is_left_to_zarr(tmp_path, layout):
    a = _write(tmp_path / "a.zarr", dict(OTHER[layout]))
    assert chunk_files(a) is None
    # and zarr reads it, through the same call
    got = read_regions([(a, 2, slice(1, 12), slice(3, 20))], MemoryBudget(2**26), ("k",))[0]
    np.testing.assert_array_equal(got, a[2, :, 1:12, 3:20])


def test_regions_of_a_plain_layout_with_a_missing_chunk_are_zarrs_own(tmp_path):
    a = _write(tmp_path / "a.zarr", dict(PLAIN["v3 zstd"]))
    budget = MemoryBudget(2**26)
    for rows, cols in ((slice(0, 5), slice(0, 9)), (slice(3, 13), slice(7, 21)),
                       (slice(0, 13), slice(0, 21))):
        got = read_regions([(a, 1, rows, cols)], budget, ("k",))[0]
        np.testing.assert_array_equal(got.view(np.uint32), a[1, :, rows, cols].view(np.uint32))


def test_a_damaged_chunk_is_left_to_zarr_which_says_so(tmp_path):
    a = _write(tmp_path / "a.zarr", dict(PLAIN["v3 zstd"]))
    chunk = os.path.join(str(tmp_path / "a.zarr"), "u", a.metadata.encode_chunk_key((2, 0, 1, 1)))
    with open(chunk, "rb") as f:
        data = f.read()
    with open(chunk, "wb") as f:
        f.write(data[: len(data) // 2])
    files = chunk_files(a)
    assert files is not None
    with pytest.raises(Exception) as direct:
        files.decode((2, slice(None), slice(4, 8), slice(8, 16)))
    with pytest.raises(Exception) as via_zarr:
        read_regions([(a, 2, slice(4, 8), slice(8, 16))], MemoryBudget(2**26), ("k",))
    # what the read raises is zarr's own error for the chunk, not ours, nor an answer
    assert type(via_zarr.value) is type(direct.value) or "zstd" in str(via_zarr.value).lower() \
        or "decompress" in str(via_zarr.value).lower(), via_zarr.value


def test_an_array_written_again_at_the_same_path_gets_a_decoder_of_its_own(tmp_path):
    """The decoder of an array is kept for the array's metadata as opened: an archive written
    again at the same path with chunks of another shape but the same size (what a decoder
    kept by path alone would have cut wrongly) is read as it now is."""
    first = _write(tmp_path / "a.zarr", dict(zarr_format=3, chunks=(1, 5, 4, 8)))
    files = chunk_files(first)
    assert files is not None and files.chunks == (1, 5, 4, 8)
    again = _write(tmp_path / "a.zarr", dict(zarr_format=3, chunks=(1, 5, 8, 4)))
    files = chunk_files(again)
    assert files is not None and files.chunks == (1, 5, 8, 4)
    got = read_regions([(again, 2, slice(0, 13), slice(0, 21))], MemoryBudget(2**26), ("k2",))
    np.testing.assert_array_equal(got[0], _data()[2])
