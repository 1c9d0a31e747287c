"""The report's default point (issue 20, item 7): a water column inside the grid with the most
valid levels, nearest the middle, so that the report's floats run; and a report whose floats
did not run does not exit 0 as if it had succeeded."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from nc_factory import write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.apps.figures import default_point, surface_valid

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# -W error: a Python warning (matplotlib's among them) is a failure, not a line on stderr.
CLI = [sys.executable, "-W", "error", "-m", "ocean_current_core.apps.cli"]


def cli(*args, timeout=300):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


def no_leaks(proc) -> None:
    """Nothing on stderr but the command's own lines (progress, notes, its one-line verdict)."""
    assert "Traceback" not in proc.stderr, proc.stderr
    for line in proc.stderr.splitlines():
        assert "Warning" not in line and "Ignoring fixed" not in line, proc.stderr


LON = 120.0 + 0.25 * np.arange(10)
LAT = 20.0 + 0.25 * np.arange(8)
DEPTH = np.array([0.0, 10.0, 30.0, 50.0, 100.0])


@pytest.fixture
def edge_db(tmp_path):
    """Water up to every edge, a westward current strongest along the west edge (where the
    old rule, "the strongest surface current", put the point, and the floats left the grid
    with their first step), a shelf 30 m deep everywhere but a deep basin (100 m) in rows 0..3,
    columns 2..7, and land in the north-east corner."""
    u = np.full((1, DEPTH.size, LAT.size, LON.size), -0.3)
    u[:, :, :, 0] = -1.0
    u[:, 3:, 4:, :] = np.nan  # the shelf: data down to 30 m
    u[:, 3:, :, :2] = np.nan
    u[:, 3:, :, 8:] = np.nan
    u[:, 3:, :, 0] = -1.0  # ... but the west edge column is deep too
    u[:, :, 6:, 8:] = np.nan  # land
    nc = write_grid(tmp_path / "edge.nc", lon=LON, lat=LAT, depth=DEPTH, u=u, v=0.0 * u,
                    dtype="f8")
    path = tmp_path / "edge.db"
    with CurrentDatabase(path, create=True) as db:
        db.ingest([str(nc)])
    return path


def test_the_default_point_is_a_deep_interior_column_nearest_the_middle(edge_db):
    with CurrentDatabase(edge_db) as db:
        snap = db.snapshot(None)
    lat, lon = default_point(snap)
    # Deep (all 5 levels) with deep neighbours: rows 1..2, columns 3..6; the middle of the grid
    # is row 3.5, column 4.5: row 2, column 4 (column 5 is as near; the first is taken).
    assert (lat, lon) == (float(LAT[2]), float(LON[4]))
    # Not the west edge, although the edge column is deep and its current the strongest.
    assert lon > LON[0]


def test_on_an_all_water_grid_the_default_point_is_the_middle(tmp_path):
    u = np.full((1, 3, 5, 7), 0.2)
    u[:, :, :, 0] = 2.0  # strongest at the edge
    nc = write_grid(tmp_path / "w.nc", lon=np.arange(7.0), lat=np.arange(5.0),
                    depth=[0.0, 10.0, 20.0], u=u, v=u, dtype="f8")
    with CurrentDatabase(tmp_path / "w.db", create=True) as db:
        db.ingest([str(nc)])
        assert default_point(db.snapshot(None)) == (2.0, 3.0)


@pytest.mark.slow
def test_the_report_floats_run_from_the_default_point(edge_db, tmp_path):
    out = tmp_path / "rep"
    proc = cli("report", "--db", edge_db, "--out", out, "--bench-points", 2000,
               "--float-cycles", 1)
    no_leaks(proc)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "float_summary.json").read_text())
    assert summary["origin"] == [float(LAT[2]), float(LON[4])]
    for m, e in summary["methods"].items():
        assert not e["stopped"] and len(e["cycle_ends"]) == 1, (m, e["stopped"])
        assert e["deepest_target_m"] == 90.0  # 90 % of the basin's 100 m
    page = (out / "index.html").read_text()
    assert "at most 90.0 m" in page and "at most 0.0 m" not in page
    assert "20.500 N 121.000 E" in page and "the default: a water column inside" in page


@pytest.mark.slow
def test_a_report_whose_floats_do_not_start_exits_3(edge_db, tmp_path):
    out = tmp_path / "rep"
    # On land (inside the grid's box, so not refused as outside the data).
    proc = cli("report", "--db", edge_db, "--out", out, "--point", "21.75,122.25",
               "--bench-points", 2000, "--float-cycles", 1)
    no_leaks(proc)
    assert proc.returncode == 3, proc.stderr
    verdict = [x for x in proc.stderr.splitlines() if x.startswith("ocean-current:")]
    assert len(verdict) == 1 and "5 of the report's float(s) did not complete 1 cycle(s)" \
        in verdict[0] and "stopped at t = 0 s" in verdict[0], proc.stderr
    page = (out / "index.html").read_text()  # the rest of the report is there
    assert "at most 0.0 m" not in page and "float_3d.png" not in page
    assert "no float started at 21.750 N 122.250 E" in page


@pytest.mark.slow
def test_gfdl_west_bound_is_not_the_default_point(real, tmp_path):
    """On 1982-08-23 the strongest surface current of gt4d011.cdf is on its west bound (221 E,
    139 W), where the old rule put the point and all five floats stopped at t = 0."""
    db = tmp_path / "g.db"
    assert cli("ingest", "--quiet", "--db", db, real("gt4d011.cdf"), "--u-var", "U",
               "--v-var", "V").returncode == 0
    with CurrentDatabase(db) as d:
        snap = d.snapshot("1982-08-23")
    lat, lon = default_point(snap)
    i, j = int(np.argmin(np.abs(snap.lon - lon))), int(np.argmin(np.abs(snap.lat - lat)))
    assert 1 <= i <= snap.lon.size - 2 and 1 <= j <= snap.lat.size - 2
    assert (np.isfinite(snap.u[:, j, i])).all()  # every level: the deepest column
    # The report's float, as the report runs it (the report itself: the tests above and below).
    from ocean_current_core.apps.float_run import run_float
    from ocean_current_core.floatsim import FloatParameters
    with CurrentDatabase(db) as d:
        s = run_float(d, snap.time, (lat, lon), 1, ["trilinear"], str(tmp_path / "f"),
                      FloatParameters(), time_interpolation="none")
    e = s["methods"]["trilinear"]
    assert not e["stopped"] and len(e["cycle_ends"]) == 1, e["stopped"]
    assert e["deepest_target_m"] == pytest.approx(85.5)  # 90 % of the 95 m level


@pytest.mark.slow
def test_croco_default_point_and_its_float_left_out(real, tmp_path):
    """CROCO's east bound (2000-01-04) and south-west corner (2000-01-01) were the old points.
    The file kept only the bottom three s-levels, so no column has a current at the surface,
    where a float starts: the float is left out, saying so, not run to stop at t = 0."""
    db = tmp_path / "c.db"
    assert cli("ingest", "--quiet", "--db", db, real("croco_his.nc"), "--grid",
               real("croco_grd.nc"), "--time-origin", "2000-01-01").returncode == 0
    with CurrentDatabase(db) as d:
        for t in d.times():
            snap = d.snapshot(t)
            lat, lon = default_point(snap)
            far = np.hypot(snap.lat - lat, snap.lon - lon)
            j, i = np.unravel_index(int(np.argmin(far)), far.shape)
            assert far[j, i] == 0.0  # a node
            ny, nx = snap.lat.shape
            assert 1 <= j <= ny - 2 and 1 <= i <= nx - 2, (t, j, i)
            assert np.isfinite(snap.u[:, j, i]).all()
            assert not surface_valid(snap).any()
    out = tmp_path / "rep"
    proc = cli("report", "--db", db, "--time", "2000-01-04", "--out", out, "--float-cycles", 1)
    no_leaks(proc)
    assert proc.returncode == 0, proc.stderr
    assert "float: no column of the snapshot has a current at the surface (0 m)" in proc.stdout
    page = (out / "index.html").read_text()
    assert "at most 0.0 m" not in page and "stopped at t = 0" not in page
    assert "S " in page and "-3" not in page.split("point ")[1][:20]  # 32.290 S 15.000 E
