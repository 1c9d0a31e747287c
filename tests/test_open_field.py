"""One door in (issue 22, part 1): ``open_field`` serves every store (SQLite, the project's
Zarr archive locally and over a loopback HTTP server, a published ARCO store) and grid
(regular, a model's curvilinear s-level one) with one query API; whole and tiled give the same
answers; the method is a type parsed once; "path or URL" and "which store" decided once."""

from __future__ import annotations

import ast
import os

import numpy as np
import pytest
from http_helpers import serving
from nc_factory import write_grid

import ocean_current_core as oc
from ocean_current_core import sources
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.archive.arco import ArcoArchive
from ocean_current_core.errors import DatabaseError, InvalidQueryError, OutOfDomainError
from ocean_current_core.geodesy import offset_to_geographic
from ocean_current_core.source import is_url, path_location
from ocean_current_core.times import epoch_seconds

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
T = "2020-01-15T00:00:00Z"
LON = np.arange(120.0, 144.0, 0.5)                      # 48 columns
LAT = np.arange(10.0, 30.0, 0.5)                        # 40 rows
DEPTH = np.array([0.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0])


def month_file(path: str) -> str:
    """A smooth current with land (a corner) and a seabed (deep levels missing to the east),
    2020-01-15."""
    z, y, x = np.meshgrid(DEPTH, LAT, LON, indexing="ij")
    u = 0.4 * np.sin(np.radians(20 * x)) * np.cos(np.radians(15 * y)) * np.exp(-z / 400)
    v = 0.3 * np.cos(np.radians(12 * x)) * np.exp(-z / 600)
    for a in (u, v):
        a[(x > 139.0) & (y > 26.0)] = np.nan
        a[(z > 600.0) & (x > 134.0)] = np.nan
    return str(write_grid(path, lon=LON, lat=LAT, depth=DEPTH, times=(14.0,),
                          time_units="days since 2020-01-01", u=u[None], v=v[None], dtype="f8"))


def write_arco_copy(path: str, db: oc.CurrentDatabase) -> str:
    """The SQLite store's snapshot as a published (CMEMS ARCO-like) Zarr v2 store: xarray's
    ``_ARRAY_DIMENSIONS``, CF names, consolidated metadata; float64, so exactly the same
    numbers."""
    import zarr
    snap = db.snapshot(T)
    hours = (epoch_seconds(T) - epoch_seconds("1950-01-01T00:00:00Z")) / 3600.0
    g = zarr.open_group(path, mode="w", zarr_format=2)
    for name, values, attrs in (
            ("time", np.array([hours]), {"units": "hours since 1950-01-01",
                                         "calendar": "gregorian", "standard_name": "time"}),
            ("depth", snap.depth, {"units": "m", "positive": "down"}),
            ("latitude", snap.lat, {"units": "degrees_north", "standard_name": "latitude"}),
            ("longitude", snap.lon, {"units": "degrees_east", "standard_name": "longitude"})):
        a = g.create_array(name, shape=values.shape, dtype="f8", chunks=values.shape,
                           attributes={**attrs, "_ARRAY_DIMENSIONS": [name]})
        a[:] = values
    for name, values, std in (("uo", snap.u, "eastward_sea_water_velocity"),
                              ("vo", snap.v, "northward_sea_water_velocity")):
        a = g.create_array(name, shape=(1, *values.shape), dtype="f8",
                           chunks=(1, values.shape[0], 16, 16), fill_value=np.nan,
                           attributes={"_ARRAY_DIMENSIONS": ["time", "depth", "latitude",
                                                             "longitude"],
                                       "standard_name": std, "units": "m s-1"})
        a[:] = values[None]
    zarr.consolidate_metadata(path)
    return path


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """One snapshot in every kind of store: SQLite, the project's archive (tiles of 16 x 16),
    and an ARCO copy; served over HTTP from 127.0.0.1 for the block."""
    d = tmp_path_factory.mktemp("door")
    january = month_file(str(d / "jan.nc"))
    db_path = str(d / "jan.db")
    with oc.CurrentDatabase(db_path, create=True) as db:
        db.ingest([january])
        write_arco_copy(str(d / "arco.zarr"), db)
    ZarrArchive.ingest(str(d / "jan.zarr"), [january], tile=16)
    with serving(str(d)) as url:
        yield {"sqlite": db_path, "archive": str(d / "jan.zarr"),
               "archive over http": f"{url}/jan.zarr", "arco": str(d / "arco.zarr"),
               "arco over http": f"{url}/arco.zarr", "url": url, "dir": str(d)}


def points(n: int = 400, seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points over the nine tiles (some invalid: land, seabed) and a few outside."""
    rng = np.random.default_rng(seed)
    lat, lon = rng.uniform(10.0, 29.5, n), rng.uniform(120.0, 143.5, n)
    lat[:3], lon[:3] = (60.0, 20.0, -20.0), (125.0, 170.0, 125.0)  # outside the grid
    return lat, lon, rng.uniform(0.0, 1500.0, n)


@pytest.mark.parametrize("kind", ["archive", "archive over http", "arco", "arco over http"])
def test_every_store_gives_the_sqlite_stores_answers_through_one_call(stores, kind):
    q = points()
    with oc.open_field(stores["sqlite"], T, method="spline") as whole, \
            oc.open_field(stores[kind], T, method="spline") as other:
        assert whole.tiles is None and other.tiles is not None  # chosen by the source
        assert (other.tiles.ty, other.tiles.tx) == (16, 16)
        assert whole.time == other.time == T
        assert other.source.name == stores[kind]
        assert other.tiles.stats()["tiles_read"] == 0  # nothing read before a query
        for m in oc.METHODS if kind == "archive" else (oc.Method.TRILINEAR, oc.Method.PCHIP):
            a, b = whole.velocity(*q, m), other.velocity(*q, m)
            assert np.array_equal(np.isnan(a[0]), np.isnan(b[0]))
            assert 100 < np.isfinite(a[0]).sum() < q[0].size and np.isnan(a[0][:3]).all()
            np.testing.assert_allclose(b[0], a[0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(b[1], a[1], rtol=0, atol=1e-12)
        u, v = other.velocity(20.0, 130.0, 10.0)  # the field's own method: spline
        assert isinstance(u, float) and (u, v) == pytest.approx(
            whole.velocity(20.0, 130.0, 10.0, oc.Method.SPLINE), abs=1e-12)
        with pytest.raises(OutOfDomainError, match="latitude 60.0 is outside the data"):
            other.velocity(60.0, 125.0, 10.0)
        lat, lon = offset_to_geographic(20.0, 130.0, 12000.0, -8000.0)
        assert other.velocity_at_offset(20.0, 130.0, 12000.0, -8000.0, 80.0) == \
            other.velocity(lat, lon, 80.0)


def test_an_opened_store_stays_open_and_a_path_opened_here_is_closed(stores):
    with oc.CurrentDatabase(stores["sqlite"]) as db:
        field = oc.open_field(db, "2020-01", method="pchip")
        field.prepare()
        field.close()  # given opened: left open
        assert db.times() == [T] and field.source is db
    field = oc.open_field(stores["archive"], None, method=oc.Method.NEAREST)
    assert isinstance(field.source, ZarrArchive) and field.method is oc.Method.NEAREST
    field.close()


def test_a_model_grid_is_served_whole_and_tiled_with_the_same_answers(real, tmp_path):
    files = [real("Nordic_subset_day1.nc")]
    db_path = str(tmp_path / "n.db")
    with oc.CurrentDatabase(db_path, create=True) as db:
        db.ingest(files)
    ZarrArchive.ingest(str(tmp_path / "n.zarr"), files, tile=8)
    rng = np.random.default_rng(5)
    n = 1000
    q = (rng.uniform(66.6, 68.1, n), rng.uniform(12.2, 15.8, n), rng.uniform(0.0, 300.0, n))
    with oc.open_field(db_path) as whole, oc.open_field(str(tmp_path / "n.zarr")) as tiled:
        assert whole.tiles is None and tiled.tiles is not None
        assert tiled.tiles.axes.curvilinear and (tiled.tiles.ty, tiled.tiles.tx) == (8, 8)
        for m in ("trilinear", "spline"):
            a, b = whole.velocity(*q, m), tiled.velocity(*q, m)
            assert np.array_equal(np.isnan(a[0]), np.isnan(b[0])) and np.isfinite(a[0]).sum() > 100
            np.testing.assert_allclose(b[0], a[0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(b[1], a[1], rtol=0, atol=1e-12)


def test_the_current_over_time_is_tiled_where_the_source_is(stores):
    with oc.CurrentDatabase(stores["sqlite"]) as db, ZarrArchive(stores["archive"]) as arc:
        whole = oc.open_current(db, "none", T)
        tiled = oc.open_current(arc, "none", T)
        assert not hasattr(whole, "tiles") and tiled.tiles.ty == 16
        assert whole.steady and tiled.steady
        assert tiled.tokens == {T: arc.change_token(T)}  # public: the node reads them
        e = epoch_seconds(T)
        for m in oc.METHODS:
            assert tiled.velocity(20.0, 130.0, 10.0, e, m) == pytest.approx(
                whole.velocity(20.0, 130.0, 10.0, e, m), abs=1e-12)
        with pytest.raises(oc.TimeSelectionError, match="unknown time_interpolation 'cubic'"):
            oc.open_current(db, "cubic")


def test_the_method_is_a_type_parsed_once_with_the_one_line_refusal(stores, capsys):
    from ocean_current_core.apps.cli import main

    assert [str(m) for m in oc.Method] == ["nearest", "trilinear", "newton", "spline", "pchip"]
    assert oc.parse_method("pchip") is oc.Method.PCHIP and oc.Method.PCHIP == "pchip"
    refusal = (r"unknown interpolation method 'cubic' \(choose one of nearest, trilinear, "
               r"newton, spline, pchip\)")
    with pytest.raises(InvalidQueryError, match=refusal):
        oc.parse_method("cubic")
    with pytest.raises(InvalidQueryError, match=refusal):
        oc.open_field(stores["sqlite"], method="cubic")
    with oc.open_field(stores["archive"]) as field:
        with pytest.raises(InvalidQueryError, match=refusal):
            field.velocity(20.0, 130.0, 10.0, "cubic")
    code = main(["query", "--db", stores["sqlite"], "--lat", "20", "--lon", "130", "--depth",
                 "10", "--method", "cubic"])  # refused by the option's type, at parsing
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("ocean-current: error: unknown interpolation method 'cubic'")
    code = main(["query", "--db", stores["archive"], "--lat", "20", "--lon", "130", "--depth",
                 "10", "--method", "pchip", "--json"])
    out = capsys.readouterr().out
    assert code == 0 and '"method": "pchip"' in out and stores["archive"] in out
    # Below the edge nothing checks it again: no check_method call is left in the library.
    pkg = os.path.join(ROOT, "ocean_current_core")
    callers = []
    for dirpath, _, files in os.walk(pkg):
        for f in files:
            if f.endswith(".py"):
                tree = ast.parse(open(os.path.join(dirpath, f)).read())
                callers += [f for node in ast.walk(tree) if isinstance(node, ast.Call)
                            and getattr(node.func, "id", getattr(node.func, "attr", None))
                            == "check_method"]
    assert callers == []


def test_path_or_url_is_decided_in_one_place():
    assert is_url("http://127.0.0.1:8000/a.zarr") and is_url("https://x.org/a.zarr")
    assert is_url("s3://bucket/a.zarr")
    assert not is_url("data/a.zarr") and not is_url("/abs/c.db") and not is_url("")
    assert path_location("http://h/a.zarr") == "http://h/a.zarr"
    assert path_location("a.db") == os.path.abspath("a.db")
    pkg = os.path.join(ROOT, "ocean_current_core")
    deciders = []
    for dirpath, _, files in os.walk(pkg):
        for f in files:
            text = open(os.path.join(dirpath, f)).read() if f.endswith(".py") else ""
            for needle in ('"://" in', '"://" not in', 'startswith(("http://"'):
                if needle in text:
                    deciders.append(os.path.relpath(os.path.join(dirpath, f), ROOT))
    # The archive module is split by another part of issue 22; its own test goes with it.
    assert sorted(set(deciders)) in (["ocean_current_core/source.py"],
                                     ["ocean_current_core/archive/zarr_archive.py",
                                      "ocean_current_core/source.py"])


def test_each_opener_claims_by_content_and_the_refusals_stay(stores, tmp_path):
    assert [o.name for o in sources.OPENERS] == ["archive", "zarr", "sqlite"]
    found = {k: sources.probe(stores[k]) for k in
             ("sqlite", "archive", "archive over http", "arco", "arco over http")}
    assert {k: sources.opener_for(p).name for k, p in found.items()} == {
        "sqlite": "sqlite", "archive": "archive", "archive over http": "archive",
        "arco": "zarr", "arco over http": "zarr"}
    assert found["sqlite"].kind == "file" and found["archive"].kind == "directory"
    assert found["archive over http"].kind == "served" and found["archive over http"].root
    assert isinstance(sources.open_source(stores["arco over http"]), ArcoArchive)
    # What no opener claims, in one line saying what it is.
    (tmp_path / "plain").mkdir()
    with pytest.raises(DatabaseError, match=r"plain: a directory that is not a Zarr archive"):
        sources.open_source(str(tmp_path / "plain"))
    (tmp_path / "notes.txt").write_text("not a store")
    with pytest.raises(DatabaseError, match=r"notes\.txt: not an SQLite database"):
        sources.open_source(str(tmp_path / "notes.txt"))
    with pytest.raises(DatabaseError, match=r"none\.db: no such database"):
        sources.open_source(str(tmp_path / "none.db"))
    url = stores["url"]
    with pytest.raises(DatabaseError, match=r"jan\.db: an SQLite database served over HTTP"):
        sources.open_source(f"{url}/jan.db")
    with pytest.raises(DatabaseError, match=r"none\.zarr: not a Zarr archive: the server "
                                            r"answers HTTP 404"):
        oc.open_field(f"{url}/none.zarr")
    with pytest.raises(DatabaseError, match="cannot reach the Zarr archive"):
        sources.open_source("http://127.0.0.1:9/none.zarr")  # the discard port: refused
    assert sources.probe("http://127.0.0.1:9/none.zarr").kind == "unreachable"


def test_no_caller_asks_which_store_it_has():
    assert not hasattr(sources, "is_tiled")
    tree = ast.parse(open(os.path.join(ROOT, "ocean_current_core", "tiles.py")).read())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert "sources" not in imported and "archive" not in imported
    for path in ("ocean_current_core/apps/cli.py", "ocean_current_ros/serving.py",
                 "ocean_current_core/batch/run.py", "ocean_current_core/layered.py"):
        text = open(os.path.join(ROOT, path)).read()
        assert "is_tiled" not in text and "_tokens" not in text, path
