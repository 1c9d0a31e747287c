"""One rule for mixed grids in both stores, and several stores combined on purpose (issue 20,
item 6), and info's depth bound on a profile whose bottom levels are masked; real files."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import netCDF4
import numpy as np
import pytest
from nc_factory import write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.errors import GridMismatchError
from ocean_current_core.field import current_field
from ocean_current_core.layered import layered_field
from ocean_current_core.store.grids import differences, file_signature
from ocean_current_core.readers import open_current_file

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]
NORDIC = (67.3, 14.0)
GLORYS = (60.0, -5.0)
BOTH_GRIDS = (r"Nordic_subset_day1\.nc: not on the grid of .*(g\.db|g\.zarr) \(curvilinear "
              r"against regular positions; s-levels against z-levels\): the file is "
              r"curvilinear 31 x 21 \(lon 12\.323\.\.15\.7392, lat 66\.7004\.\.68\.0069\), 35 "
              r"s-level\(s\) \(Vtransform 2, hc 30 m\); .* holds regular 18 x 12 \(lon "
              r"-14\.625\.\.-0\.458333, lat 55\.375\.\.64\.5417\), 5 z-level\(s\)")


def cli(*args, cwd=None):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd or ROOT,
                          timeout=120)


def cli_in(*args):
    """The command line in this process (no interpreter start: these tests make many calls);
    the same returncode/stdout/stderr as :func:`cli`."""
    import contextlib
    import io
    import types

    from ocean_current_core.apps.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return types.SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def tree(path) -> str:
    h = hashlib.sha256()
    for d, _, files in sorted(os.walk(path)):
        for f in sorted(files):
            p = os.path.join(d, f)
            h.update(p.encode() + open(p, "rb").read())
    return h.hexdigest()


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    from conftest import real_file
    d = tmp_path_factory.mktemp("mixed")
    n, g, c = str(d / "n.db"), str(d / "g.db"), str(d / "c.db")
    for path, name in ((n, "Nordic_subset_day1.nc"), (g, "GLORYS_NA_20120101.nc"),
                       (c, "GLORYS_coarse_test_data.nc")):
        with CurrentDatabase(path, create=True) as db:
            db.ingest([real_file(name)])
    return n, g, c


@pytest.mark.slow
def test_a_file_on_another_grid_is_refused_by_both_stores_and_nothing_written(tmp_path, real):
    glorys, nordic = real("GLORYS_NA_20120101.nc"), real("Nordic_subset_day1.nc")
    db = tmp_path / "g.db"
    with CurrentDatabase(db, create=True) as d:
        d.ingest([glorys])
    arc = tmp_path / "g.zarr"
    ZarrArchive.ingest(str(arc), [glorys])
    messages = []
    for store in (db, arc):
        before = tree(tmp_path)
        p = cli("ingest", "--quiet", "--db", str(store), nordic)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1, p.stderr
        assert __import__("re").search(BOTH_GRIDS, lines[0]), lines[0]
        assert tree(tmp_path) == before  # nothing written, no -wal left over
        messages.append(lines[0].replace(str(store), "STORE"))
    assert messages[0] == messages[1]  # the same wording: the same function
    with CurrentDatabase(db) as d:
        assert d.times() == ["2012-01-01T12:00:00Z"]
    # Two files of two grids in one ingest into a new store: refused, no store left behind.
    for name in ("new.db", "new.zarr"):
        p = cli_in("ingest", "--quiet", "--db", str(tmp_path / name), glorys, nordic)
        assert p.returncode == 2 and "given in the same ingest" in p.stderr
        assert not os.path.exists(tmp_path / name)
    with pytest.raises(GridMismatchError, match=BOTH_GRIDS):
        CurrentDatabase(db, create=True).ingest([nordic])
    with pytest.raises(GridMismatchError, match=BOTH_GRIDS):
        ZarrArchive.ingest(str(arc), [nordic])


def _glorys_grid_at(tmp_path, days):
    """A file on another regular grid with GLORYS_NA's snapshot time."""
    return str(write_grid(tmp_path / "other.nc", times=days,
                          time_units="hours since 1950-01-01"))


@pytest.mark.slow
def test_replace_covering_every_snapshot_changes_the_grid(tmp_path, real):
    glorys = real("GLORYS_NA_20120101.nc")
    with netCDF4.Dataset(glorys) as ds:
        hours = [float(ds.variables["time"][0])]
    other = _glorys_grid_at(tmp_path, hours)
    for name in ("r.db", "r.zarr"):
        store = str(tmp_path / name)
        if name.endswith(".db"):
            with CurrentDatabase(store, create=True) as db:
                db.ingest([glorys])
        else:
            ZarrArchive.ingest(store, [glorys])
        p = cli("ingest", "--quiet", "--replace", "--db", store, other)
        assert p.returncode == 0, p.stderr
        with (CurrentDatabase(store) if name.endswith(".db") else ZarrArchive(store)) as src:
            info = src.info()
        assert info["snapshots"] == 1 and [s["name"] for s in info["sources"]] == ["other.nc"]
        assert info["lon_range"] == [10.0, 13.0]
        # Now the store's grid is the other one: GLORYS is refused in its turn.
        with pytest.raises(GridMismatchError, match="not on the grid of"):
            if name.endswith(".db"):
                CurrentDatabase(store, create=True).ingest([real("GLORYS_coarse_test_data.nc")])
            else:
                ZarrArchive.ingest(store, [real("GLORYS_coarse_test_data.nc")])
    assert not [f for f in os.listdir(tmp_path) if ".regrid-" in f or ".old-" in f]


@pytest.mark.slow
def test_replace_that_leaves_a_snapshot_of_the_old_grid_is_refused(tmp_path, real):
    db = str(tmp_path / "d.db")
    with CurrentDatabase(db, create=True) as d:
        d.ingest([real("GLORYS_NA_20120101.nc")])
    before = tree(tmp_path)
    p = cli("ingest", "--quiet", "--replace", "--db", db, real("Nordic_subset_day1.nc"))
    assert p.returncode == 2 and "replace every one of the 1 snapshot(s)" in p.stderr
    assert tree(tmp_path) == before


def test_same_grid_means_within_a_thousandth_of_a_cell(tmp_path):
    a = open_current_file(str(write_grid(tmp_path / "a.nc", times=(0.0,))))
    b = open_current_file(str(write_grid(tmp_path / "b.nc", times=(1.0,),
                                         lon=[10.0, 11.0, 12.0, 13.0 + 5e-4])))
    c = open_current_file(str(write_grid(tmp_path / "c.nc", times=(2.0,),
                                         lon=[10.0, 11.0, 12.0, 13.002])))
    d = open_current_file(str(write_grid(tmp_path / "d.nc", times=(3.0,),
                                         depth=[0.0, 10.0, 50.5])))
    try:
        sa = file_signature(a)
        assert differences(file_signature(b), sa) == []
        assert differences(file_signature(c), sa) == [
            "longitudes differ by up to 0.002 deg (tolerance 0.001)"]
        assert differences(file_signature(d), sa) == ["level depths differ by up to 0.5 m"]
    finally:
        for f in (a, b, c, d):
            f.close()


def test_nordic_days_share_a_grid_and_go_into_one_store(tmp_path, real):
    # Three daily files of one model grid (s-levels: the same s-coordinate description).
    files = [real(f"Nordic_subset_day{k}.nc") for k in (1, 2, 3)]
    with CurrentDatabase(tmp_path / "n.db", create=True) as d:
        d.ingest(files[:2])
        d.ingest(files[2:])
        assert len(d.times()) == 3
    ZarrArchive.ingest(str(tmp_path / "n.zarr"), files[:1])
    ZarrArchive.ingest(str(tmp_path / "n.zarr"), files[1:])
    assert len(ZarrArchive(str(tmp_path / "n.zarr")).times()) == 3


def test_query_answers_from_the_first_store_with_data(stores):
    n, g, c = stores
    for (lat, lon), path in ((NORDIC, n), (GLORYS, g)):
        p = cli_in("query", "--db", n, "--db", g, "--lat", str(lat), "--lon", str(lon),
                "--depth", "10", "--json")
        assert p.returncode == 0, p.stderr
        r = json.loads(p.stdout)
        with CurrentDatabase(path) as db:
            field = current_field(db)
            u, v = field.velocity(lat, lon, 10.0, "spline")
        assert r["source"] == path and (r["u"], r["v"], r["time"]) == (u, v, field.time)
    # Priority: where two stores both have data, the first given answers.
    for order in ((g, c), (c, g)):
        r = json.loads(cli_in("query", "--db", order[0], "--db", order[1], "--lat", "60",
                           "--lon", "-5", "--depth", "10", "--json").stdout)
        assert r["source"] == order[0]
    # A point in neither: invalid, exit 3, each store's reason; nothing invented.
    p = cli_in("query", "--db", n, "--db", g, "--lat", "0", "--lon", "0", "--depth", "10",
            "--json")
    r = json.loads(p.stdout)
    assert p.returncode == 3 and not r["valid"] and r["u"] is None and r["source"] is None
    assert "n.db: position (0.0, 0.0) is outside" in r["reason"] and "g.db: longitude 0.0" in \
        r["reason"]


@pytest.mark.slow
def test_no_time_blend_across_stores(stores):
    n, g, _ = stores
    # Each store resolves the time by itself: a day only Nordic has skips GLORYS (said once).
    p = cli("query", "--db", n, "--db", g, "--lat", "60", "--lon", "-5", "--depth", "10",
            "--time", "2016-02-02", "--json")
    assert p.returncode == 3 and "g.db is skipped: no snapshot at '2016-02-02'" in p.stderr
    assert "g.db: skipped" in json.loads(p.stdout)["reason"]
    # Linear in time: each blends its own snapshots (one each: held steady), never the other's.
    with CurrentDatabase(n) as dn, CurrentDatabase(g) as dg:
        field = layered_field([dn, dg], "2014-01-01T00:00:00Z", time_interpolation="linear")
        u, v, k = field.velocity_from(np.array([NORDIC[0], GLORYS[0]]),
                                      np.array([NORDIC[1], GLORYS[1]]), np.array([10.0, 10.0]))
        assert k.tolist() == [0, 1]
        assert u[0] == pytest.approx(current_field(dn).velocity(*NORDIC, 10.0)[0], abs=1e-14)
        assert u[1] == pytest.approx(current_field(dg).velocity(*GLORYS, 10.0)[0], abs=1e-14)
    p = cli("query", "--db", n, "--db", g, "--time", "1999-01", "--lat", "60", "--lon", "-5",
            "--depth", "10")
    assert p.returncode == 2 and "no source has a snapshot for that time" in p.stderr


def test_batch_across_both_stores(stores, tmp_path):
    import pyarrow.parquet as pq
    n, g, _ = stores
    pts = tmp_path / "p.csv"
    lat = [NORDIC[0], GLORYS[0], 0.0, NORDIC[0], 67.0, 58.0]
    lon = [NORDIC[1], GLORYS[1], 0.0, NORDIC[1], 13.5, -10.0]
    depth = [10.0, 10.0, 10.0, 5000.0, 50.0, 100.0]
    pts.write_text("lat,lon,depth\n" + "".join(f"{a},{b},{c}\n" for a, b, c in
                                                zip(lat, lon, depth)))
    out = tmp_path / "o.parquet"
    p = cli_in("batch", "--db", n, "--db", g, "--points", str(pts), "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    t = pq.read_table(out).to_pydict()
    assert t["source"] == [n, g, None, None, n, g]
    assert t["valid"] == [True, True, False, False, True, True]
    assert "no source has a value: " in t["reason"][2] and "g.db: longitude outside" in \
        t["reason"][3]
    # The answers are each store's alone.
    for k, path in ((0, n), (1, g), (4, n), (5, g)):
        with CurrentDatabase(path) as db:
            u, v = current_field(db).velocity(lat[k], lon[k], depth[k], "spline")
        assert abs(t["u"][k] - u) < 1e-12 and abs(t["v"][k] - v) < 1e-12
    pts.write_text("lat,lon,depth,source\n1,2,3,x\n")
    p = cli_in("batch", "--db", n, "--db", g, "--points", str(pts), "--out", str(out))
    assert p.returncode == 2 and "has a column 'source'" in p.stderr


def test_commands_that_read_one_store_refuse_two(stores, tmp_path):
    n, g, _ = stores
    for args in (["validate"], ["report", "--out", str(tmp_path / "r")],
                 ["float", "--origin-lat", "67.3", "--origin-lon", "14", "--out",
                  str(tmp_path / "f")]):
        p = cli_in(*args, "--db", n, "--db", g)
        assert p.returncode == 2 and p.stderr.strip().splitlines() == [
            f"ocean-current: error: {args[0]} reads one store: --db is given 2 times "
            f"({n}, {g}); several stores are read together by query, batch, info, months"]
    assert not os.path.exists(tmp_path / "r") and not os.path.exists(tmp_path / "f")
    p = cli_in("query", "--db", n, "--db", n, "--lat", "1", "--lon", "1", "--depth", "1")
    assert p.returncode == 2 and "is given twice" in p.stderr
    p = cli_in("info", "--db", n, "--db", g, "--json")
    assert [i["database"] for i in json.loads(p.stdout)] == [n, g]
    p = cli_in("months", "--db", n, "--db", g)
    assert p.returncode == 0 and p.stdout.count("--db ") == 2


def test_info_gives_the_deepest_valid_level_of_a_profile(tmp_path, real):
    path = real("cmems_glo12_profile_ship_uv.nc")
    with netCDF4.Dataset(path) as ds:  # independently of the reader
        depth = np.asarray(ds.variables["depth"][:], dtype=np.float64)
        uo = np.ma.filled(np.ma.masked_invalid(ds.variables["uo"][:]).astype(float), np.nan)
        valid = np.isfinite(uo).reshape(uo.shape[0], uo.shape[1], -1).any(axis=(0, 2))
    deepest, bottom = float(depth[valid].max()), float(depth.max())
    assert deepest < bottom
    for name in ("p.db", "p.zarr"):
        store = str(tmp_path / name)
        if name.endswith(".db"):
            with CurrentDatabase(store, create=True) as db:
                db.ingest([path])
                info = db.info()
        else:
            ZarrArchive.ingest(store, [path])
            info = ZarrArchive(store).info()
        assert info["depth_range_m"][1] == pytest.approx(deepest, abs=1e-4)
        assert info["level_range_m"][1] == pytest.approx(bottom, abs=1e-4)
        text = cli_in("info", "--db", store).stdout
        assert "m (shallowest .. deepest valid level)" in text
        assert f"{deepest:.6f}"[:7] in text and "the deeper ones hold no valid data" in text
