"""A chunk that tiles' regions share is decoded once (issue 23): a tile's region is the tile
plus a halo of one row north and one column east, so it crosses up to four chunks; the chunks
it needs only a strip of are kept in the memory budget for the tiles they belong to
(:func:`ocean_current_core.archive.fetch.read_regions`). Checked: the answers are zarr's own to
the bit, a shared chunk is requested once (the HTTP server's own log), a kept chunk is never
taken for another archive written at the same path, and a batch's finished tiles leave the
budget before the chunks the next tiles need."""

from __future__ import annotations

import glob
import os
import shutil
from collections import Counter

import numpy as np
import pytest
import zarr
from hypothesis import given, settings
from hypothesis import strategies as st
from http_helpers import delaying
from test_concurrent_reads import write_geo

from ocean_current_core import MemoryBudget
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.archive.arco import ArcoArchive
from ocean_current_core.archive.fetch import read_regions, read_selections
from ocean_current_core.snapshot import Region
from ocean_current_core.tiles import TileSet

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# (time, level, row, column): edge chunks partial on both horizontal axes; the second layout
# cuts the levels too (as the CMEMS geoChunked layout does)
SHAPE = (2, 5, 13, 21)
LAYOUTS = {"own": (1, 5, 4, 8), "levels cut": (2, 2, 4, 8)}


@pytest.fixture(scope="module")
def arrays(tmp_path_factory):
    d = tmp_path_factory.mktemp("chunks")
    rng = np.random.default_rng(7)
    data = rng.normal(size=SHAPE).astype(np.float32)
    data[0, 3:, 5:9, 2:11] = np.nan  # land and seabed, as stored
    out = {}
    for name, chunks in LAYOUTS.items():
        g = zarr.open_group(str(d / name.replace(" ", "_")), mode="w", zarr_format=3)
        a = g.create_array("u", shape=SHAPE, dtype="f4", chunks=chunks, fill_value=np.nan)
        a[:] = data
        out[name] = zarr.open_group(str(d / name.replace(" ", "_")), mode="r")["u"]
    return out


def _axis(n: int):
    return st.tuples(st.integers(0, n - 1), st.integers(1, n)).filter(lambda p: p[0] < p[1])


@settings(max_examples=60, deadline=None)
@given(layout=st.sampled_from(sorted(LAYOUTS)), index=st.integers(0, 1),
       regions=st.lists(st.tuples(_axis(SHAPE[2]), _axis(SHAPE[3])), min_size=1, max_size=4))
def test_regions_read_through_kept_chunks_are_zarrs_own_to_the_bit(arrays, layout, index,
                                                                   regions):
    a = arrays[layout]
    budget = MemoryBudget(2 ** 24)  # shared by the regions: later ones take kept chunks
    for (j0, j1), (i0, i1) in regions:
        rows, cols = slice(j0, j1), slice(i0, i1)
        (got,) = read_regions([(a, index, rows, cols)], budget, ("test",))
        (want,) = read_selections([(a, (index, slice(None), rows, cols))])
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)  # NaN where NaN, every bit else


def test_neighbouring_tiles_request_each_chunk_once(tmp_path):
    write_geo(tmp_path / "g.zarr")
    with delaying(str(tmp_path), 0.0) as (url, log):
        arc = ArcoArchive(f"{url}/g.zarr", budget=MemoryBudget(2 ** 26))
        t = arc.times()[0]
        tiles = TileSet(arc, t, arc.tile, arc.budget)
        alone = ArcoArchive(f"{url}/g.zarr", budget=MemoryBudget(2 ** 26))
        log.clear()
        # tile (1, 1), then its east, north and north-east neighbours: their regions share
        # chunks (the first one's halo lies in the other three tiles)
        snaps = {tj_ti: tiles.read(t, *tj_ti) for tj_ti in ((1, 1), (1, 2), (2, 1), (2, 2))}
        seen = Counter(p for p, _, _ in log.of("/uo/")) + Counter(p for p, _, _ in
                                                                   log.of("/vo/"))
        assert seen and max(seen.values()) == 1, [p for p, n in seen.items() if n > 1]
        # 4 tiles of 4 x 8 columns in chunks of 4 x 8 (levels in fours: 4 chunks a column),
        # their halo one chunk row and one chunk column more: 3 x 3 chunk columns a variable
        assert len(seen) == 2 * 9 * 4
        for (tj, ti), snap in snaps.items():  # what a reader of its own reads
            np.testing.assert_array_equal(snap.u, alone.read_region(t, tiles.region(tj, ti)).u)
            np.testing.assert_array_equal(snap.v, alone.read_region(t, tiles.region(tj, ti)).v)


def test_a_kept_chunk_is_never_taken_for_another_archive_at_the_same_path(tmp_path):
    files = sorted(glob.glob(os.path.join(ROOT, "data", "cora_synthetic_*.nc")))
    path = str(tmp_path / "a.zarr")
    budget = MemoryBudget(2 ** 28)
    ZarrArchive.ingest(path, files[:1], tile=16)
    region = Region(40, 57, 60, 77)  # crosses four chunks of 16 x 16, all four in part
    before = ZarrArchive(path, budget=budget)
    old = before.read_region(before.times()[0], region)
    shutil.rmtree(path)
    ZarrArchive.ingest(path, files[1:2], tile=16)  # the next month, in slot 0 too
    after = ZarrArchive(path, budget=budget)
    new = after.read_region(after.times()[0], region)
    fresh = ZarrArchive(path, budget=MemoryBudget(2 ** 28))
    want = fresh.read_region(fresh.times()[0], region)
    np.testing.assert_array_equal(new.u, want.u)
    np.testing.assert_array_equal(new.v, want.v)
    assert not np.array_equal(np.nan_to_num(new.u), np.nan_to_num(old.u))  # it did change


def test_a_demoted_entry_leaves_the_budget_first():
    b = MemoryBudget(300)
    for key in "abc":
        b.put(key, key, 100)
    b.demote("c")  # the newest, made the first to go
    b.demote("missing")  # nothing held: nothing done
    b.put("d", "d", 100)
    assert b.keys() == ["a", "b", "d"]
    assert b.get("c") is None
