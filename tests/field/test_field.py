"""The field: the paper's f_c, time interpolation, the CLI query/validate on the default data."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from nc_factory import write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.errors import InvalidQueryError, OutOfDomainError, TimeSelectionError
from ocean_current_core.geodesy import offset_to_geographic
from ocean_current_core.field import current_field

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]


@pytest.fixture
def two_months(tmp_path):
    u = np.stack([np.full((3, 3, 4), 0.2), np.full((3, 3, 4), 0.6)])
    p = write_grid(tmp_path / "m.nc", times=(14.0, 45.0), u=u, v=-u, dtype="f8")
    db = CurrentDatabase(tmp_path / "m.db", create=True)
    db.ingest([str(p)])
    yield db
    db.close()


def test_time_interpolation_is_linear_between_snapshots(two_months):
    db = two_months
    assert current_field(db, "2000-01").velocity(41.0, 11.5, 5.0) == pytest.approx((0.2, -0.2))
    mid = current_field(db, "2000-01-31T00:00:00Z", time_interpolation="linear")
    # 2000-01-15 .. 2000-02-15 is 31 days; the 31st is 16 days in.
    w = 16.0 / 31.0
    assert mid.velocity(41.0, 11.5, 5.0) == pytest.approx((0.2 + w * 0.4, -(0.2 + w * 0.4)))
    u, v = mid.velocity(np.array([41.0, 45.0]), np.array([11.5, 11.5]), np.array([5.0, 5.0]))
    assert u[0] == pytest.approx(0.2 + w * 0.4) and np.isnan(u[1])
    at = current_field(db, "2000-02-15T00:00:00Z", time_interpolation="linear")
    assert at.velocity(41.0, 11.5, 5.0)[0] == pytest.approx(0.6)
    # A month names its snapshot; a day without one is its first instant.
    assert current_field(db, "2000-02", time_interpolation="linear").time == "2000-02-15T00:00:00Z"
    day = current_field(db, "2000-01-31", time_interpolation="linear")
    assert day.time == "2000-01-31T00:00:00Z" and day.velocity(41.0, 11.5, 5.0)[0] == \
        pytest.approx(0.2 + w * 0.4)
    with pytest.raises(TimeSelectionError, match="outside the snapshots"):
        current_field(db, "2000-03-01", time_interpolation="linear")
    with pytest.raises(TimeSelectionError, match="unknown time_interpolation 'cubic'"):
        current_field(db, "2000-01", time_interpolation="cubic")


def test_velocity_at_offset_is_the_papers_fc(default_db_path):
    db = CurrentDatabase(default_db_path)
    field = current_field(db, "2020-01")
    lat, lon = offset_to_geographic(30.0, 131.0, 12000.0, -8000.0)
    for method in ("nearest", "trilinear", "newton", "spline", "pchip"):
        assert field.velocity_at_offset(30.0, 131.0, 12000.0, -8000.0, 80.0, method) == \
            field.velocity(lat, lon, 80.0, method)
    u, v = field.velocity_at_offset(30.0, 131.0, np.array([0.0, 1e3]), np.array([0.0, 0.0]),
                                    np.array([10.0, 10.0]))
    assert u.shape == (2,)
    with pytest.raises(InvalidQueryError, match="unknown interpolation method 'cubic'"):
        field.velocity(30.0, 131.0, 10.0, "cubic")
    with pytest.raises(OutOfDomainError, match="latitude 60.0 is outside the data"):
        field.velocity(60.0, 131.0, 10.0)
    db.close()


def test_default_data_is_synthetic_and_cora_shaped(default_db_path):
    db = CurrentDatabase(default_db_path)
    months = db.months()
    assert len(months) >= 2 and all(m["synthetic"] for m in months)
    snap = db.snapshot(months[0]["time"])
    assert snap.u.shape == (35, 123, 101)
    assert snap.lon[0] == 99.5 and snap.lon[-1] == 149.5
    assert snap.lat[0] == -9.5 and snap.lat[-1] == 51.5
    assert snap.depth[0] == 2.5 and snap.depth[-1] == 5500.0
    speed = np.hypot(snap.u, snap.v)
    assert 0.8 < np.nanmax(speed[0]) < 2.5          # a Kuroshio-like jet at the surface
    assert np.nanmax(speed[-10]) < 0.3 * np.nanmax(speed[0])  # decaying with depth
    valid = np.isfinite(snap.u)
    assert 0.05 < 1 - valid[0].mean() < 0.6          # a land mask
    assert valid[0].sum() > valid[-1].sum()          # and a seabed
    info = db.info()
    assert "SYNTHETIC" in db.connection.execute(
        "SELECT attributes FROM source_file LIMIT 1").fetchone()[0]
    assert info["sources"][0]["synthetic"]
    db.close()


def run(*args):
    return subprocess.run(CLI + list(args), capture_output=True, text=True, cwd=ROOT,
                          timeout=120)


@pytest.mark.slow
def test_cli_query(default_db_path, tmp_path):
    p = run("query", "--db", default_db_path, "--time", "2020-02", "--lat", "30.2", "--lon",
            "131.3", "--depth", "55", "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    db = CurrentDatabase(default_db_path)
    u, v = current_field(db, "2020-02").velocity(30.2, 131.3, 55.0, "spline")
    # the command's one point fits on demand, whose spline derivatives are one matrix product
    # (hermite.spline_operator): the table's answer to rounding, not to the bit
    assert abs(r["u"] - u) <= 1e-15 and abs(r["v"] - v) <= 1e-15
    assert r["valid"] and r["method"] == "spline"
    assert r["time"] == "2020-02-15T00:00:00Z"
    assert r["speed"] == pytest.approx(np.hypot(u, v))
    assert r["direction_deg"] == pytest.approx(np.degrees(np.arctan2(u, v)) % 360)
    p = run("query", "--db", default_db_path, "--origin-lat", "30", "--origin-lon", "131",
            "--east", "1000", "--north", "-500", "--depth", "20", "--method", "pchip",
            "--json")
    lat, lon = offset_to_geographic(30, 131, 1000, -500)
    assert json.loads(p.stdout)["u"] == current_field(db, None).velocity(lat, lon, 20.0, "pchip")[0]
    p = run("query", "--db", default_db_path, "--lat", "30.2", "--lon", "100.0", "--depth",
            "55")
    assert p.returncode == 3 and "no valid data around" in p.stderr
    csv = tmp_path / "p.csv"
    csv.write_text("lat,lon,depth\n30.2,131.3,55\n31,132,100\n30,100,5\n")
    p = run("query", "--db", default_db_path, "--points", str(csv), "--json")
    recs = json.loads(p.stdout)
    # Some points answered: exit 0, the invalid ones counted on stderr (batch's rule too).
    assert p.returncode == 0 and [r["valid"] for r in recs] == [True, True, False]
    assert "note: 1 of 3 point(s) invalid, 2 answered; first: " in p.stderr
    p = run("query", "--db", default_db_path, "--lat", "30", "--lon", "131", "--depth", "5",
            "--method", "magic")
    assert p.returncode == 2 and "unknown interpolation method 'magic'" in p.stderr
    db.close()


@pytest.mark.slow
def test_cli_validate(default_db_path, tmp_path):
    p = run("validate", "--db", default_db_path, "--time", "2020-01", "--json", "--out",
            str(tmp_path / "v"))
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    for m, e in r["methods"].items():
        assert e["node_max_error"] <= 1e-6, m
        assert e["horizontal"]["n_points"] > 1000 and e["vertical"]["n_points"] > 1000
        assert e["horizontal"]["rmse_u"] > 0
    # Smooth methods beat 'nearest' on the smooth synthetic profiles.
    assert r["methods"]["spline"]["vertical"]["rmse_u"] < r["methods"]["nearest"]["vertical"][
        "rmse_u"]
    assert os.path.exists(tmp_path / "v" / "validation.json")
    assert os.path.exists(tmp_path / "v" / "holdout_vertical_spline.csv")


@pytest.mark.slow
@pytest.mark.parametrize("name,opts", [
    pytest.param("cmems_glo12_profile_ship_uv.nc", [], id="profile"),
    pytest.param("GLORYS_coarse_test_data.nc", [], id="glorys"),
])
def test_validate_real_files(tmp_path, real, name, opts):
    db = str(tmp_path / "r.db")
    assert run("ingest", "--db", db, "--quiet", real(name), *opts).returncode == 0
    p = run("validate", "--db", db, "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    for e in r["methods"].values():
        assert e["node_max_error"] <= 1e-6
        assert e["vertical"]["n_points"] > 0
    if name.startswith("cmems_glo12_profile"):
        assert "skipped" in r["methods"]["spline"]["horizontal"]
        # Every other level dropped, the rest interpolated linearly: the same numbers from
        # netCDF4 and numpy alone (first snapshot; valid levels only; nothing below the
        # deepest kept valid level).
        import netCDF4
        with netCDF4.Dataset(real(name)) as ds:
            col = {c: np.ma.filled(ds[c][0, :, 0, 0].astype(float), np.nan) for c in ("uo", "vo")}
            z = np.asarray(ds["depth"][:], dtype=float)
        ok = np.isfinite(col["uo"])
        kept = np.zeros(z.size, bool)
        kept[::2] = True
        kz = z[kept & ok]
        drop = ~kept & ok & (z <= kz.max())
        for comp, key in (("uo", "rmse_u"), ("vo", "rmse_v")):
            pred = np.interp(z[drop], kz, col[comp][kept & ok])
            rmse = np.sqrt(np.mean((pred - col[comp][drop]) ** 2))
            assert r["methods"]["trilinear"]["vertical"][key] == pytest.approx(rmse, rel=1e-9)
        assert r["methods"]["trilinear"]["vertical"]["n_points"] == int(drop.sum())
