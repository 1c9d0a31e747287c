"""Reads that hide latency (issue 23, part 2): a tile's chunk requests in flight together,
bounded by the request concurrency; several tiles in flight; a failed or slow request holding
up only its own tile. Against a real HTTP server on 127.0.0.1 that answers every request late
(:func:`http_helpers.delaying`): what is asserted is what the server's own log saw (requests
overlapping, at most so many at once), never a time."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from http_helpers import delaying, most_at_once

from ocean_current_core import MemoryBudget
from ocean_current_core.archive.arco import ArcoArchive
from ocean_current_core.errors import ConfigError, DatabaseError
from ocean_current_core.prefetch import Prefetcher
from ocean_current_core.sources import open_source
from ocean_current_core.tiles import TileSet

DELAY_S = 0.05
FILL = np.float32(9.969209968386869e36)
# 8 levels, 16 rows, 32 columns in chunks of 2 x 4 x 8 (the geoChunked layout's shape, small):
# a tile is 4 x 8 columns, its region with the halo 2 x 2 chunks across and 4 down, so 16
# chunk requests per variable and 32 a tile; tile (0, 0) alone holds chunk 0.0.0.0.
NZ, NY, NX = 8, 16, 32
CHUNKS = (2, 2, 4, 8)


def write_geo(path) -> str:
    """A SYNTHETIC Zarr v2 store in the CMEMS geoChunked layout (time chunked by 2)."""
    import zarr
    g = zarr.open_group(str(path), mode="w", zarr_format=2)
    axes = (("time", np.array([659_016.0, 659_040.0]),
             {"units": "hours since 1950-01-01", "calendar": "gregorian"}),
            ("elevation", -np.linspace(100.0, 0.5, NZ), {"units": "m", "positive": "up"}),
            ("latitude", 40.0 + 0.25 * np.arange(NY), {"units": "degrees_north"}),
            ("longitude", -5.0 + 0.25 * np.arange(NX), {"units": "degrees_east"}))
    for name, values, attrs in axes:
        a = g.create_array(name, shape=values.shape, dtype="f8", chunks=values.shape,
                           attributes={**attrs, "_ARRAY_DIMENSIONS": [name]})
        a[:] = values
    t, z, y, x = np.meshgrid(np.arange(2), np.arange(NZ), np.arange(NY), np.arange(NX),
                             indexing="ij")
    for name, values in (("uo", 0.01 * x + 0.001 * z + 0.1 * t), ("vo", 0.02 * y - 0.1 * t)):
        a = g.create_array(name, shape=values.shape, dtype="f4", chunks=CHUNKS,
                           fill_value=FILL, attributes={
                               "_ARRAY_DIMENSIONS": ["time", "elevation", "latitude",
                                                     "longitude"], "units": "m s-1"})
        a[:] = values.astype(np.float32)
    zarr.consolidate_metadata(str(path))
    return str(path)


def wait_for(condition, timeout_s: float = 30.0) -> bool:
    """Whether ``condition()`` became true within ``timeout_s`` (polled)."""
    end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


@pytest.mark.parametrize("concurrency", [1, 6])
def test_a_tiles_chunk_requests_are_in_flight_together_and_bounded(tmp_path, concurrency):
    write_geo(tmp_path / "g.zarr")
    with delaying(str(tmp_path), DELAY_S) as (url, log):
        arc = ArcoArchive(f"{url}/g.zarr", concurrency=concurrency, budget=MemoryBudget(2**26))
        assert arc.tile == (4, 8)
        t = arc.times()[0]
        tiles = TileSet(arc, t, arc.tile, arc.budget)
        log.clear()
        snap = tiles.read(t, 1, 1)
        assert np.isfinite(snap.u).all()
        # (the server logs a request once its answer is sent: the last may come just after)
        assert wait_for(lambda: len(log.of("/uo/")) == len(log.of("/vo/")) == 16)
        u, v = log.of("/uo/"), log.of("/vo/")
        # The server's own count of the requests it answered at once: never more than the
        # concurrency; with more than one allowed, more than one (not one after the other).
        most = log.most_at_once("/g.zarr/")
        if concurrency == 1:
            assert most == 1
        else:
            assert 2 <= most <= concurrency
            # u's and v's chunks were requested together, not u's then v's.
            assert min(s for _, s, _ in v) < max(e for _, _, e in u)


def test_the_projects_archive_requests_its_chunks_together(tmp_path):
    from nc_factory import month_file

    from ocean_current_core.archive import ZarrArchive
    ZarrArchive.ingest(str(tmp_path / "own.zarr"),
                       [month_file(tmp_path, "m.nc", (0.0,), shape=(6, 20, 30))], tile=8)
    with delaying(str(tmp_path), DELAY_S) as (url, log):
        arc = open_source(f"{url}/own.zarr", concurrency=8)
        assert isinstance(arc, ZarrArchive) and arc.concurrency == 8
        t = arc.times()[0]
        log.clear()
        TileSet(arc, t, arc.tile, arc.budget).read(t, 0, 0)
        assert wait_for(lambda: len(log.of("/own.zarr/u/")) == len(log.of("/own.zarr/v/")) == 4)
        assert 2 <= log.most_at_once("/own.zarr/") <= 8


def test_a_failing_chunk_request_fails_its_tile_only(tmp_path):
    write_geo(tmp_path / "g.zarr")
    with delaying(str(tmp_path), DELAY_S, fail=("/g.zarr/uo/0.0.0.0",)) as (url, log):
        arc = open_source(f"{url}/g.zarr", budget=MemoryBudget(2 ** 26))
        t = arc.times()[0]
        tok = arc.change_token(t)
        tiles = TileSet(arc, t, arc.tile, arc.budget)
        pre = Prefetcher(tiles, in_flight=3)
        try:
            keys = [(t, tok, "trilinear", 0, 0), (t, tok, "trilinear", 0, 1),
                    (t, tok, "trilinear", 1, 0)]
            futures = [pre.request(k) for k in keys]
            with pytest.raises(DatabaseError, match=r"g\.zarr: cannot read uo/vo at "
                               r"2025-03-07T00:00:00Z \(ClientResponseError: 500"):
                futures[0].result(timeout=30)
            assert all(f.result(timeout=30) for f in futures[1:])
            assert [tiles.is_loaded(*k) for k in keys] == [False, True, True]
            assert pre.stats()["prefetch_failures"] == 1 and pre.stats()["prefetched"] == 2
            assert log.of("/g.zarr/uo/0.0.0.0")  # the failing request was made
        finally:
            pre.close()


def test_a_failing_chunk_of_the_projects_archive_is_a_clear_error(tmp_path):
    from nc_factory import month_file

    from ocean_current_core.archive import ZarrArchive
    ZarrArchive.ingest(str(tmp_path / "own.zarr"),
                       [month_file(tmp_path, "m.nc", (0.0,), shape=(6, 20, 30))], tile=8)
    with delaying(str(tmp_path), 0.0, fail=("/own.zarr/v/c/0/0/0/0",)) as (url, _):
        arc = open_source(f"{url}/own.zarr")
        t = arc.times()[0]
        tiles = TileSet(arc, t, arc.tile, arc.budget)
        with pytest.raises(DatabaseError, match=r"own\.zarr: cannot read snapshot .*: a "
                           r"chunk request failed \(ClientResponseError: 500"):
            tiles.read(t, 0, 0)
        assert np.isfinite(tiles.read(t, 1, 1).u).any()  # another tile still reads


def test_a_slow_request_holds_up_its_own_tile_only(tmp_path):
    write_geo(tmp_path / "g.zarr")
    with delaying(str(tmp_path), DELAY_S, hold=("/g.zarr/uo/0.0.0.0",)) as (url, log):
        arc = open_source(f"{url}/g.zarr", budget=MemoryBudget(2 ** 26), concurrency=4)
        t = arc.times()[0]
        tok = arc.change_token(t)
        tiles = TileSet(arc, t, arc.tile, arc.budget)
        pre = Prefetcher(tiles, in_flight=2)
        try:
            slow = pre.request((t, tok, "trilinear", 0, 0))
            assert wait_for(lambda: log.holding == 1)  # its request is held by the server
            others = [(t, tok, "trilinear", 2, 2), (t, tok, "trilinear", 3, 1)]
            for k in others:
                pre.request(k)
            # The other tiles load while the held request still waits (the server's count).
            assert wait_for(lambda: all(tiles.is_loaded(*k) for k in others))
            assert log.holding == 1 and not slow.done()
            log.release.set()
            assert slow.result(timeout=30) and tiles.is_loaded(t, tok, "trilinear", 0, 0)
        finally:
            log.release.set()
            pre.close()


def test_reading_ahead_is_bounded_by_the_memory_budget(tmp_path):
    store = write_geo(tmp_path / "g.zarr")
    arc = open_source(store)
    t = arc.times()[0]
    tok = arc.change_token(t)
    probe = TileSet(arc, t, arc.tile, MemoryBudget(2 ** 26))
    probe.interpolator(t, tok, "trilinear", 0, 0)
    size = probe.tile_bytes
    assert size > 0
    # A budget of five tiles: at most two read ahead (half of it), however far the lead.
    tiles = TileSet(arc, t, arc.tile, MemoryBudget(5 * size))
    tiles.interpolator(t, tok, "trilinear", 0, 0)
    pre = Prefetcher(tiles, lead_m=1_000_000.0, in_flight=1)
    try:
        lat, lon = float(tiles.axes.lat[1]), float(tiles.axes.lon[1])
        assert pre.ahead([t], [tok], "trilinear", lat, lon, 0.0, 0.0, 1.0, 0.0) == 2
    finally:
        pre.close()


def test_a_bad_concurrency_is_refused_by_name(tmp_path, monkeypatch):
    store = write_geo(tmp_path / "g.zarr")
    with pytest.raises(ConfigError, match="read concurrency 0 is not a whole number of "
                       "requests in flight from 1 to 1024"):
        open_source(store, concurrency=0)
    monkeypatch.setenv("OCEAN_CURRENT_READ_CONCURRENCY", "many")
    with pytest.raises(ConfigError, match="OCEAN_CURRENT_READ_CONCURRENCY 'many' is not"):
        open_source(store)
    monkeypatch.setenv("OCEAN_CURRENT_READ_CONCURRENCY", "3")
    assert open_source(store).concurrency == 3


def test_the_command_lines_read_concurrency_reaches_the_reads(tmp_path, capsys):
    from ocean_current_core.apps.cli import main
    write_geo(tmp_path / "g.zarr")
    with delaying(str(tmp_path), DELAY_S) as (url, log):
        args = ["query", "--db", f"{url}/g.zarr", "--lat", "41.1", "--lon", "-3.9",
                "--depth", "10", "--method", "trilinear"]
        assert main([*args, "--read-concurrency", "0"]) == 2
        assert capsys.readouterr().err.strip() == (
            "ocean-current: error: --read-concurrency 0 is not a whole number of requests in "
            "flight from 1 to 1024")
        log.clear()
        assert main([*args, "--read-concurrency", "3"]) == 0
        assert wait_for(lambda: len(log.of("/vo/")) == 16)
        # at most the 3 asked for (the default is 32), and more than one: the option reached
        # the reads (exactly 3 at once would hang on the scheduling of a busy machine)
        assert log.most_at_once("/g.zarr/vo/") <= log.most_at_once("/g.zarr/")
        assert 2 <= log.most_at_once("/g.zarr/") <= 3


def chunks_of(log, rows: set[int], cols: set[int]) -> list:
    """The requests of uo/vo chunks in those chunk rows and columns."""
    out = []
    for r in log.of("/g.zarr/"):
        name = r[0].rsplit("/", 2)
        if name[-2] in ("uo", "vo") and name[-1][0].isdigit():
            _, _, row, col = (int(x) for x in name[-1].split("."))
            if row in rows and col in cols:
                out.append(r)
    return out


def test_a_batch_over_http_reads_the_next_tiles_while_it_evaluates(tmp_path, monkeypatch):
    from ocean_current_core.batch import run_batch
    from ocean_current_core.batch.points import Points
    from ocean_current_core.batch.tasks import close_all
    write_geo(tmp_path / "g.zarr")
    arc0 = open_source(str(tmp_path / "g.zarr"))
    ax = arc0.grid(arc0.times()[0])
    # Points in tiles (0, 0), (0, 2), (2, 0) and (2, 2): no chunk in common, one task each.
    cells = [(1, 2), (1, 18), (9, 2), (9, 18)]
    lat = np.array([ax.lat[j] + 0.1 for j, _ in cells])
    lon = np.array([ax.lon[i] + 0.1 for _, i in cells])
    points = Points(table=None, lat=lat, lon=lon, depth=np.full(4, 10.0), times=None,
                    computed_latlon=False)
    # The tasks open the store by its name on their threads: with the process's concurrency
    # (what --read-concurrency sets).
    monkeypatch.setenv("OCEAN_CURRENT_READ_CONCURRENCY", "4")
    answers = {}
    for ahead in (False, True):  # a server each (another URL: nothing of the first kept)
        # Reading ahead, one chunk of the first tile is held at the server until a request
        # of the second tile has been answered (bounded): the two tiles are then in flight
        # together whatever the timing (without the hold, the reads of four tiles in lockstep
        # batches of four could leave the first tile done just as the second began).
        hold = ("/g.zarr/uo/0.0.0.0",) if ahead else ()
        with delaying(str(tmp_path), DELAY_S, hold=hold) as (url, log):
            def release_once_the_second_tile_is_read() -> None:
                end = time.monotonic() + 60
                while not chunks_of(log, {0, 1}, {2, 3}) and time.monotonic() < end:
                    time.sleep(0.01)
                log.release.set()
            watcher = threading.Thread(target=release_once_the_second_tile_is_read,
                                       daemon=True)
            arc = open_source(f"{url}/g.zarr")
            log.clear()
            if ahead:
                watcher.start()
            try:
                answers[ahead] = run_batch(arc, points, "trilinear", read_ahead=ahead)
            finally:
                log.release.set()
                close_all()
            first, second = chunks_of(log, {0, 1}, {0, 1}), chunks_of(log, {0, 1}, {2, 3})
            assert len(first) == len(second) == 32  # tiles (0, 0) and (0, 2): all their chunks
            overlap = min(s for _, s, _ in second) < max(e for _, _, e in first)
            assert overlap == ahead  # read ahead: the second tile in flight with the first
            # The one bound of the location, for every thread's open store together.
            assert most_at_once(chunks_of(log, set(range(4)), set(range(4)))) <= 4
    assert answers[True].stats["tasks"] == 4
    np.testing.assert_array_equal(answers[True].u, answers[False].u)
    assert np.isfinite(answers[True].u).all()


def test_the_look_ahead_reaches_as_far_as_the_vehicle_goes_while_tiles_load(tmp_path):
    arc = open_source(write_geo(tmp_path / "g.zarr"))
    t = arc.times()[0]
    tiles = TileSet(arc, t, arc.tile, MemoryBudget(2 ** 26))
    pre = Prefetcher(tiles, lead_m=5000.0, in_flight=1)
    off = Prefetcher(tiles, lead_m=0.0, in_flight=1)
    try:
        assert pre.horizon_m(10_000.0) == 5000.0  # nothing loaded yet: the lead
        tiles.reads, tiles.timings = 2, {"read_s": 3.0, "precompute_s": 1.0}  # 2 s a tile
        assert pre.horizon_m(100.0) == 5000.0  # slow vehicle: the lead covers it
        assert pre.horizon_m(10_000.0) == 40_000.0  # fast: twice its way in a tile's load
        assert off.horizon_m(10_000.0) == 0.0  # a lead of 0: no look-ahead
    finally:
        pre.close()
        off.close()
