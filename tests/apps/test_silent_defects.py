"""Issue 8's defects of the commands and the model: each test failed before its fix (a wrong
answer accepted, a traceback, or a command that did nothing and exited 0)."""

from __future__ import annotations

import csv
import json
import logging
import os
import subprocess
import sys

import numpy as np
import pytest
from nc_factory import month_file, write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.errors import ConfigError, OutOfDomainError
from ocean_current_core.field import TimeVaryingCurrent
from ocean_current_core.floatsim import FloatParameters, check_dt, simulate
from ocean_current_core.interpolation import METHODS, Interpolator
from ocean_current_core.field import current_field

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]


def cli(*args):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


def error_line(proc) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [x for x in proc.stderr.splitlines() if "error:" in x]
    assert len(lines) == 1, proc.stderr
    return lines[0]


# ---------------------------------------------------------------------------- the float
@pytest.fixture
def one_snapshot_db(tmp_path):
    """One snapshot, a uniform current 0.1 m/s east, data down to 50 m under half the grid
    and 200 m under the other (a seabed that rises towards the west)."""
    lon = 120.0 + 0.1 * np.arange(12)
    lat = 20.0 + 0.1 * np.arange(8)
    depth = np.array([0.0, 20.0, 50.0, 100.0, 150.0, 200.0])
    u = np.full((1, depth.size, lat.size, lon.size), 0.1)
    u[:, 3:, :, :6] = np.nan  # west half: data end at 50 m
    nc = write_grid(tmp_path / "one.nc", lon=lon, lat=lat, depth=depth, u=u, v=0 * u,
                    dtype="f8")
    path = tmp_path / "one.db"
    with CurrentDatabase(path, create=True) as db:
        db.ingest([str(nc)])
    return path


@pytest.mark.slow
def test_a_single_snapshot_is_a_steady_field_for_the_float(one_snapshot_db, tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="ocean_current")
    with CurrentDatabase(one_snapshot_db) as db:
        current = TimeVaryingCurrent(db, "linear")
        assert current.steady
        u, v = current.velocity(20.3, 120.9, 30.0, 1e9, "spline")  # any time: held
        assert (u, v) == pytest.approx((0.1, 0.0))
        field = current_field(db, "2031-05-01T00:00:00Z", time_interpolation="linear")
        assert field.velocity(20.3, 120.9, 30.0, "spline") == pytest.approx((0.1, 0.0))
    assert sum("held as a steady field" in r.message for r in caplog.records) == 1
    proc = cli("float", "--db", one_snapshot_db, "--origin-lat", 20.35, "--origin-lon", 120.8,
               "--cycles", 1, "--methods", "trilinear", "--out", tmp_path / "f")
    assert proc.returncode == 0, proc.stderr
    assert "held as a steady field" in proc.stderr
    rows = list(csv.DictReader(open(tmp_path / "f" / "float_trilinear.csv")))
    assert float(rows[-1]["t_s"]) > 3600.0  # it ran, it did not stop at t = 0


def test_the_float_never_passes_the_bottom_of_the_data_and_rises_with_it(one_snapshot_db):
    with CurrentDatabase(one_snapshot_db) as db:
        current = TimeVaryingCurrent(db, "none")
        # Starts over 200 m of data, drifts east -> stays deep; starts over the 50 m half and
        # drifts east into the deep half: its dive target is 90 % of the data's bottom there.
        params = FloatParameters(drift_s=2 * 3600.0, surface_s=60.0)
        t = simulate(current, params, (20.35, 120.05), 0.0, 1, "trilinear", dt=5.0,
                     record_every=5.0)
        assert not t.stopped
        depths = np.array([r[5] for r in t.rows])
        assert depths.max() <= 0.9 * 50.0 + 1e-9  # never below 45 m while over 50 m of data
        west = np.array([r[2] for r in t.rows]) < 120.5
        assert depths[west].max() <= 45.0


def test_the_drifting_float_rises_with_a_rising_seabed(tmp_path):
    lon = 120.0 + 0.1 * np.arange(12)
    lat = 20.0 + 0.1 * np.arange(8)
    depth = np.array([0.0, 20.0, 50.0, 100.0, 150.0, 200.0])
    u = np.full((1, 6, 8, 12), -0.3)   # flows west, towards the shallow half
    u[:, 3:, :, :6] = np.nan
    nc = write_grid(tmp_path / "w.nc", lon=lon, lat=lat, depth=depth, u=u, v=0 * u, dtype="f8")
    with CurrentDatabase(tmp_path / "w.db", create=True) as db:
        db.ingest([str(nc)])
        current = TimeVaryingCurrent(db, "none")
        params = FloatParameters(drift_s=6 * 3600.0, surface_s=60.0)
        # Over 200 m of data east of 120.5 E (a corner there has data), 50 m west of it.
        t = simulate(current, params, (20.35, 120.53), 0.0, 1, "trilinear", dt=5.0,
                     record_every=5.0)
    assert not t.stopped
    drift = [(r[2], r[5]) for r in t.rows if r[8] == "drift"]
    assert drift[0][1] == params.dive_depth_m  # 100 m over 200 m of data
    assert drift[-1][1] == pytest.approx(45.0)  # risen with the seabed to 90 % of 50 m
    assert all(b <= a for (_, a), (_, b) in zip(drift, drift[1:]))  # only ever up


@pytest.mark.slow
def test_the_float_on_the_gfdl_file_stops_above_its_95_m_bottom(real, tmp_path):
    db = tmp_path / "g.db"
    assert cli("ingest", "--quiet", "--db", db, "--u-var", "U", "--v-var", "V",
               real("gt4d011.cdf")).returncode == 0
    proc = cli("float", "--db", db, "--origin-lat", 0.0, "--origin-lon", 230.0, "--cycles", 1,
               "--methods", "spline", "--out", tmp_path / "f")
    assert proc.returncode == 0, proc.stderr
    depths = [float(r["depth_m"]) for r in csv.DictReader(open(tmp_path / "f" /
                                                               "float_spline.csv"))]
    assert max(depths) == pytest.approx(0.9 * 95.0)  # was 95.0005 m: out of the data


@pytest.mark.slow
@pytest.mark.parametrize("dt", [0.0, -1.0, float("nan"), float("inf"), 601.0])
def test_bad_steps_are_refused_not_run(dt, tmp_path, one_snapshot_db):
    with pytest.raises(ConfigError, match=r"the integration step must be a finite number of "
                                          r"seconds in \(0, 600\]"):
        check_dt(dt)
    proc = cli("float", "--db", one_snapshot_db, "--origin-lat", 20.35, "--origin-lon", 120.8,
               "--dt", dt, "--out", tmp_path / "f")
    assert proc.returncode == 2
    assert "--dt" in error_line(proc)
    assert not (tmp_path / "f").exists()


@pytest.mark.slow
def test_a_float_run_that_cannot_start_exits_non_zero(one_snapshot_db, tmp_path):
    proc = cli("float", "--db", one_snapshot_db, "--origin-lat", 50.0, "--origin-lon", 120.8,
               "--cycles", 1, "--methods", "spline", "--out", tmp_path / "f")
    assert proc.returncode == 3
    assert "1 of 1 float(s) did not complete 1 cycle(s) (spline); first: stopped at t = 0 s" \
        in proc.stderr


# ---------------------------------------------------------------------------- grid edges
@pytest.mark.parametrize("method", METHODS)
def test_points_within_a_micro_degree_of_an_edge_are_on_it(method, tmp_path):
    lon = np.array([-5.4583333, -5.375, -5.2916667], dtype=np.float32).astype(np.float64)
    lat = np.array([41.0, 41.5], dtype=np.float64)
    nc = write_grid(tmp_path / "e.nc", lon=lon, lat=lat, depth=[0.0, 10.0, 20.0],
                    u=np.full((1, 3, 2, 3), 0.3), v=np.full((1, 3, 2, 3), -0.1))
    with CurrentDatabase(tmp_path / "e.db", create=True) as db:
        db.ingest([str(nc)])
        field = current_field(db)
        west, east = field.snapshots[0].lon[[0, -1]]
        assert west != -5.4583333  # float32 on disk: the typed bound is just outside
        for lo_, la_, z in ((-5.4583333, 41.2, 5.0), (-5.2916667, 41.2, 5.0),
                            (-5.4583333, 41.0000005, 20.0000005), (-5.3, 41.5, -5e-7)):
            u, v = field.velocity(la_, lo_, z, method)
            assert (u, v) == pytest.approx((0.3, -0.1))
            ua, va = field.velocity(np.array([la_]), np.array([lo_]), np.array([z]), method)
            assert (ua[0], va[0]) == pytest.approx((0.3, -0.1))
        with pytest.raises(OutOfDomainError, match="outside the data"):
            field.velocity(41.2, west - 2e-6, 5.0, method)
        assert np.isnan(field.velocity(np.array([41.2]), np.array([east + 2e-6]),
                                       np.array([5.0]), method)[0][0])
        with pytest.raises(OutOfDomainError, match="below the deepest level"):
            field.velocity(41.2, -5.3, 20.00001, method)


@pytest.mark.slow
def test_info_prints_bounds_rounded_inwards_and_they_are_inside(real, tmp_path):
    db = tmp_path / "na.db"
    assert cli("ingest", "--quiet", "--db", db, real("GLORYS_NA_20120101.nc")).returncode == 0
    out = cli("info", "--db", db).stdout
    lon_line = next(x for x in out.splitlines() if x.startswith("longitude"))
    lat_line = next(x for x in out.splitlines() if x.startswith("latitude"))
    def degrees(value: str, hemisphere: str) -> float:  # "14.625 W" (issue 20: no "-14.6 E")
        assert hemisphere in "NSEW", hemisphere
        return -float(value) if hemisphere in "SW" else float(value)
    lon0, lon1 = (degrees(*p) for p in (lon_line.split()[1:3], lon_line.split()[4:6]))
    lat0, lat1 = (degrees(*p) for p in (lat_line.split()[1:3], lat_line.split()[4:6]))
    with CurrentDatabase(db) as d:
        snap = d.snapshot()
        assert snap.lon[0] <= lon0 < lon1 <= snap.lon[-1]
        assert snap.lat[0] <= lat0 < lat1 <= snap.lat[-1]
    for lat, lon in ((lat0, lon0), (lat1, lon1), (lat0, lon1), (lat1, lon0)):
        proc = cli("query", "--db", db, "--lat", lat, "--lon", lon, "--depth", 6.24)
        assert "outside the data" not in proc.stdout + proc.stderr, (lat, lon, proc.stdout)


def test_column_bottom_is_the_deepest_level_the_point_can_use():
    from test_interpolation import make_snapshot
    snap = make_snapshot(lambda x, y, z: 0.1 + 0 * x)
    it = Interpolator(snap, "spline")
    j, i = 2, 3
    assert it.column_bottom(float(snap.lat[j]), float(snap.lon[i])) == pytest.approx(
        float(snap.depth[np.isfinite(snap.u[:, j, i])][-1]))


# ---------------------------------------------------------------------------- the commands
@pytest.mark.slow
def test_query_refuses_options_that_would_be_ignored(tmp_path, default_db_path):
    pts = tmp_path / "p.csv"
    pts.write_text("lat,lon,depth\n30.2,131.3,55\n")
    for args, pattern in (
            (("--points", pts, "--lat", 30), "--points takes its positions .*--lat would be "
                                             "ignored"),
            (("--points", pts, "--depth", 5), "--depth would be ignored"),
            (("--lat", 30, "--lon", 131, "--east", 5, "--depth", 5), "either --lat/--lon or "
                                                                     "--east/--north"),
            (("--east", 5, "--north", 5, "--depth", 5), "give --origin-lat and --origin-lon"),
            (("--lat", 30, "--lon", 131, "--origin-lat", 30, "--origin-lon", 131, "--depth", 5),
             "--origin-lat/--origin-lon go with --east/--north"),
            (("--origin-lat", 30, "--east", 5, "--north", 5, "--depth", 5),
             "give both --origin-lat and --origin-lon")):
        proc = cli("query", "--db", default_db_path, *args)
        assert proc.returncode == 2
        assert pytest.importorskip("re").search(pattern, error_line(proc)), proc.stderr


@pytest.mark.slow
def test_huge_numbers_print_in_short_form(default_db_path):
    proc = cli("query", "--db", default_db_path, "--lat", 1e300, "--lon", 130, "--depth", 5)
    assert proc.returncode == 3
    assert "1e+300" in proc.stdout and len(proc.stdout.splitlines()[0]) < 150
    assert "not a position on the Earth" in proc.stdout


@pytest.mark.slow
def test_months_and_info_print_one_labelled_shape_order(default_db_path):
    months = cli("months", "--db", default_db_path).stdout
    info = cli("info", "--db", default_db_path).stdout
    assert "grid 101x123x35 (lon x lat x depth)" in months
    assert "grid 101x123x35 (lon x lat x depth)" in info


@pytest.mark.slow
def test_bag_summary_on_a_file_says_what_a_bag_is(tmp_path):
    f = tmp_path / "run.mcap"
    f.write_bytes(b"not a bag")
    proc = cli("bag-summary", f)
    assert proc.returncode == 2
    assert "is a file; a rosbag2 bag is a directory" in error_line(proc)


@pytest.mark.slow
def test_version_and_every_option_has_help_with_its_default():
    from ocean_current_core import __version__
    from ocean_current_core.apps.cli import build_parser
    proc = cli("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"ocean-current {__version__}"
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    missing = []
    for name, p in sub.choices.items():
        for action in p._actions:
            if action.dest in ("help",):
                continue
            text = action.help or ""
            if not text:
                missing.append(f"{name} {action.option_strings or action.dest}: no help")
            elif action.option_strings and not (action.required or "default" in text
                                                  or "required" in text):
                missing.append(f"{name} {action.option_strings[0]}: no default stated")
    assert missing == []


@pytest.mark.slow
def test_report_on_the_one_column_profile_file(real, tmp_path):
    db = tmp_path / "p.db"
    assert cli("ingest", "--quiet", "--db", db, real("cmems_glo12_profile_ship_uv.nc")
               ).returncode == 0
    proc = cli("report", "--db", db, "--out", tmp_path / "rep", "--bench-points", 2000,
               "--float-cycles", 1)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "left out or incomplete: quiver maps: the grid is 1 x 1 columns" in proc.stdout
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "Left out or incomplete:" in page
    assert (tmp_path / "rep" / "profile.png").exists()
    bench = json.loads((tmp_path / "rep" / "bench.json").read_text())
    assert "skipped" in bench["scipy_rgi"]["cubic"]


def test_profile_figure_labels_the_columns_it_shows(default_db_path, tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ocean_current_core.apps import figures
    with CurrentDatabase(default_db_path) as db:
        snap = db.snapshot()
    lat, lon = figures.default_point(snap)
    assert lat in snap.lat and lon in snap.lon  # the default is a data column
    assert len(figures.surrounding_columns(snap, lat, lon)) == 1
    off = figures.surrounding_columns(snap, lat + 0.25, lon + 0.25)
    assert len(off) == 4 and sum(w for *_, w in off) == pytest.approx(1.0)
    captured = {}
    real_savefig = plt.Figure.savefig

    def keep(fig, *a, **k):
        captured["labels"] = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        captured["styles"] = {ln.get_label(): (ln.get_linestyle(), ln.get_linewidth())
                              for ln in fig.axes[0].get_lines()}
        return real_savefig(fig, *a, **k)
    plt.Figure.savefig = keep
    try:
        figures.profile_figure(snap, lat + 0.25, lon + 0.25, str(tmp_path / "p.png"), "")
    finally:
        plt.Figure.savefig = real_savefig
    data = [x for x in captured["labels"] if x.startswith("data")]
    assert len(data) == 4 and all("bilinear weight 0.25" in x for x in data)
    assert not any("nearest column" in x for x in captured["labels"])
    styles = captured["styles"]
    assert styles["newton"] != styles["spline"]  # newton is no longer hidden under spline


def test_quiver_figure_tells_outside_from_water(default_db_path, tmp_path):
    from ocean_current_core.apps import figures
    with CurrentDatabase(default_db_path) as db:
        snap = db.snapshot()
    path = figures.quiver_figure(snap, 0, 30.0, 130.0, str(tmp_path / "q.png"), "")
    import matplotlib.image as mpimg
    img = mpimg.imread(path)
    assert img.shape[:2] == (700, 1200)
    outside = np.array(matplotlib_rgb(figures.OUTSIDE_COLOR))
    assert not np.allclose(outside, 1.0)  # not white: white is water


def matplotlib_rgb(color):
    from matplotlib.colors import to_rgb
    return to_rgb(color)


@pytest.mark.slow
def test_replace_leaves_no_orphan_source_in_info(tmp_path):
    db = tmp_path / "r.db"
    a = month_file(tmp_path, "a.nc", (0.0,))
    b = month_file(tmp_path, "b.nc", (0.0,), value=0.5)
    assert cli("ingest", "--quiet", "--db", db, a).returncode == 0
    for _ in range(3):
        assert cli("ingest", "--quiet", "--db", db, "--replace", b).returncode == 0
    info = json.loads(cli("info", "--db", db, "--json").stdout)
    assert [(s["name"], s["snapshots"]) for s in info["sources"]] == [("b.nc", 1)]
    assert "0 snapshot(s)" not in cli("info", "--db", db).stdout


@pytest.mark.slow
def test_counts_of_zero_and_repeated_methods_are_refused(default_db_path, tmp_path):
    # (the benchmarks' own counts: tests/test_bench.py, as `make bench` runs them)
    for args in (("report", "--db", default_db_path, "--bench-points", 0, "--out", tmp_path),
                 ("report", "--db", default_db_path, "--float-cycles", 0, "--out", tmp_path),
                 ("float", "--db", default_db_path, "--origin-lat", 29, "--origin-lon", 118,
                  "--cycles", 0, "--out", tmp_path / "f")):
        proc = cli(*args)
        assert proc.returncode == 2 and "must be at least 1" in proc.stderr, (args, proc.stderr)
        assert "Traceback" not in proc.stderr
    for args in (("float", "--db", default_db_path, "--origin-lat", 29, "--origin-lon", 118,
                  "--methods", "spline,spline", "--out", tmp_path / "f"),
                 ("validate", "--db", default_db_path, "--methods", "spline,spline")):
        proc = cli(*args)
        assert proc.returncode == 2
        assert "--methods names spline more than once" in error_line(proc)
    assert not (tmp_path / "f").exists() and not (tmp_path / "b").exists()


@pytest.mark.slow
def test_report_refuses_a_point_outside_the_data(default_db_path, tmp_path):
    proc = cli("report", "--db", default_db_path, "--point", "0,0", "--out", tmp_path / "r")
    assert proc.returncode == 2
    assert "--point 0,0 is outside the data" in error_line(proc)
    assert not (tmp_path / "r").exists()


def test_the_default_data_of_a_checkout_is_its_data_folder(monkeypatch):
    """The node's embedded default in a source checkout is data/ beside ocean_current_core/
    (it was ~/.local/share/ocean_current once apps/ moved a level down: a second copy made
    on first use, slowly, where nobody looked)."""
    from ocean_current_core.default_data import data_dir
    monkeypatch.delenv("OCEAN_CURRENT_DATA_DIR", raising=False)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert data_dir() == os.path.join(root, "data")
