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


# ------------------------------------------------------------------------- reads ahead
def _nothing_waits() -> bool:
    from ocean_current_core.archive import fetch
    return fetch._ahead.bytes == 0 and not fetch._ahead._chunks and not fetch._ahead._users


@settings(max_examples=40, deadline=None)
@given(layout=st.sampled_from(sorted(LAYOUTS)), index=st.integers(0, 1), together=st.booleans(),
       regions=st.lists(st.tuples(_axis(SHAPE[2]), _axis(SHAPE[3])), min_size=1, max_size=5))
def test_regions_read_ahead_are_zarrs_own_to_the_bit_and_nothing_is_left_waiting(
        arrays, layout, index, together, regions):
    """Every region's chunks started ahead (one by one, or together: chunks side by side
    then read in one selection), then the regions read in turn: each is zarr's own, and every
    chunk started was taken (or dropped, where a region before had kept it)."""
    from contextlib import nullcontext

    from ocean_current_core.archive.fetch import (discard_ahead, read_ahead,
                                                  started_together)
    a = arrays[layout]
    budget = MemoryBudget(2 ** 24)
    reads = [[(a, index, slice(j0, j1), slice(i0, i1))] for (j0, j1), (i0, i1) in regions]
    with started_together() if together else nullcontext():
        started = [k for r in reads for k in read_ahead(r, budget, ("ahead", layout))]
    assert started or not regions
    for r in reads:
        (got,) = read_regions(r, budget, ("ahead", layout))
        (want,) = read_selections([(a, (index, slice(None), r[0][2], r[0][3]))])
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
    assert _nothing_waits()
    # Reading ahead again, with chunks now kept: the budget is looked at, not used (no hit or
    # miss counted, nothing made recent).
    before = (budget.hits, budget.misses, budget.keys())
    again = [k for r in reads for k in read_ahead(r, budget, ("ahead", layout))]
    assert (budget.hits, budget.misses, budget.keys()) == before
    discard_ahead(again)
    assert _nothing_waits()


def test_a_batch_reading_ahead_gives_the_same_answers_and_asks_each_chunk_once(tmp_path):
    """Over a loopback server, a batch of points in every tile: with its next tiles' chunks
    read ahead (together, side by side in one selection) its answers are those without, to
    the bit, each chunk is requested once, and nothing is left waiting at the end."""
    from ocean_current_core.batch import run_batch
    from ocean_current_core.batch.points import Points
    from ocean_current_core.batch.tasks import close_all
    write_geo(tmp_path / "g.zarr")
    rng = np.random.default_rng(5)
    n = 3000
    local = ArcoArchive(str(tmp_path / "g.zarr"))
    ax = local.grid(local.times()[0])
    points = Points(table=None, lat=rng.uniform(ax.lat[0], ax.lat[-1], n),
                    lon=rng.uniform(ax.lon[0], ax.lon[-1], n), depth=rng.uniform(0, 100, n),
                    times=None, computed_latlon=False)
    answers = {}
    for ahead in (False, True):
        with delaying(str(tmp_path), 0.0) as (url, log):  # another URL: nothing kept
            arc = ArcoArchive(f"{url}/g.zarr")
            log.clear()
            try:
                answers[ahead] = run_batch(arc, points, "spline", task_points=100,
                                           read_ahead=ahead)
            finally:
                close_all()
            seen = Counter(p for p, _, _ in log.of("/uo/")) + \
                Counter(p for p, _, _ in log.of("/vo/"))
            assert seen and max(seen.values()) == 1, [p for p, k in seen.items() if k > 1]
    assert answers[True].stats["tasks"] > 16  # 16 tiles, several tasks in some
    np.testing.assert_array_equal(answers[True].u, answers[False].u)
    np.testing.assert_array_equal(answers[True].v, answers[False].v)
    assert np.isfinite(answers[True].u).sum() > n // 2
    assert _nothing_waits()


def test_a_chunk_read_ahead_that_fails_is_read_again_by_its_task_which_says_so(tmp_path):
    """A chunk whose request fails (HTTP 500) while it is read ahead: the task of its tile
    reads it again, and the batch stops with the archive's one-line error naming the failed
    request; nothing read ahead is left waiting."""
    from ocean_current_core.batch import run_batch
    from ocean_current_core.batch.points import Points
    from ocean_current_core.batch.tasks import close_all
    from ocean_current_core.errors import DatabaseError
    write_geo(tmp_path / "g.zarr")
    local = ArcoArchive(str(tmp_path / "g.zarr"))
    ax = local.grid(local.times()[0])
    # one point in each tile of the first two tile rows: the failing chunk is tile (1, 2)'s
    # and in tile (1, 1)'s halo, both read ahead with the first tiles
    cells = [(j, i) for j in (1, 5) for i in (2, 10, 18, 26)]
    points = Points(table=None, lat=np.array([ax.lat[j] + 0.1 for j, _ in cells]),
                    lon=np.array([ax.lon[i] + 0.1 for _, i in cells]),
                    depth=np.full(len(cells), 10.0), times=None, computed_latlon=False)
    with delaying(str(tmp_path), 0.0, fail=("/g.zarr/uo/0.0.1.2",)) as (url, log):
        arc = ArcoArchive(f"{url}/g.zarr")
        log.clear()
        try:
            with pytest.raises(DatabaseError, match="cannot read uo/vo at .*500") as err:
                run_batch(arc, points, "trilinear")
        finally:
            close_all()
        assert "\n" not in str(err.value)
        # read ahead (with the first tiles), then once more by its own task
        assert len(log.of("/g.zarr/uo/0.0.1.2")) == 2
    assert _nothing_waits()
