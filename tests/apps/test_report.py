"""The report: every figure a valid PNG of the stated size, all linked from index.html; and
the float command's outputs."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys

import pytest

from ocean_current_core import CurrentDatabase
from ocean_current_core.floatsim import FloatParameters
from ocean_current_core.geodesy import R_PAPER
from ocean_current_core.apps.figures import DPI, FIGSIZE
from ocean_current_core.apps.report import write_report

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def png_size(path) -> tuple[int, int]:
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


@pytest.mark.slow
def test_report_writes_every_figure_and_links_them(tmp_path, default_db_path):
    out = tmp_path / "report"
    with CurrentDatabase(default_db_path) as db:
        r = write_report(db, "2020-02", str(out), bench_points=5000, float_cycles=1)
    page = (out / "index.html").read_text()
    expected = {"profile.png", "quiver.png", "holdout.png", "timing.png", "float_3d.png",
                "float_plan.png"}
    assert {os.path.basename(p) for p in r["figures"]} == expected
    for name in expected:
        path = out / name
        assert path.stat().st_size > 10_000, name
        assert png_size(path) == (FIGSIZE[0] * DPI, FIGSIZE[1] * DPI), name
        assert f"src='{name}'" in page, name
    assert "SYNTHETIC" in page and "<h2>Validation</h2>" in page and "spline" in page
    v = json.loads((out / "validation.json").read_text())
    assert all(e["node_max_error"] <= 1e-6 for e in v["methods"].values())


@pytest.mark.slow
def test_float_command(tmp_path, default_db_path):
    out = tmp_path / "float"
    p = subprocess.run([sys.executable, "-m", "ocean_current_core.apps.cli", "float", "--db",
                        default_db_path, "--time", "2020-01", "--origin-lat", "29.0",
                        "--origin-lon", "118.0", "--cycles", "1", "--methods",
                        "trilinear,spline", "--out", str(out)], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "trilinear - spline    cycle 1" in p.stdout
    lo, hi = FloatParameters().mass_window()
    assert f"using {0.5 * (lo + hi):.3f} kg" in p.stdout
    header = (out / "float_spline.csv").read_text().splitlines()[0]
    assert header == "time,t_s,lat,lon,east_m,north_m,depth_m,u_m_s,v_m_s,phase"
    summary = json.loads((out / "float_summary.json").read_text())
    # The separation is the great-circle distance of the two floats' surfacing positions,
    # computed here independently with pyproj's geodesic on the project's sphere.
    from pyproj import Geod
    (_, _, la, lo_a), = summary["methods"]["trilinear"]["cycle_ends"]
    (_, _, lb, lo_b), = summary["methods"]["spline"]["cycle_ends"]
    expected = Geod(a=R_PAPER, b=R_PAPER).inv(lo_a, la, lo_b, lb)[2]
    assert summary["separations"][0]["separation_m"] == pytest.approx(expected, abs=1e-6)
    assert expected > 1e-3  # the two methods' floats really ended apart (5.6 cm here)
    for name in ("float_3d.png", "float_plan.png"):
        assert png_size(out / name) == (1200, 700)


@pytest.mark.slow
def test_report_on_a_small_shallow_database(tmp_path):
    import numpy as np
    from nc_factory import write_grid

    rng = np.random.default_rng(2)
    u = rng.normal(0.2, 0.05, (1, 4, 6, 8))
    nc = write_grid(tmp_path / "small.nc", lon=120 + 0.25 * np.arange(8),
                    lat=20 + 0.25 * np.arange(6), depth=[0.0, 10.0, 30.0, 50.0], u=u,
                    v=-u, dtype="f8")
    with CurrentDatabase(tmp_path / "small.db", create=True) as db:
        db.ingest([str(nc)])
        r = write_report(db, None, str(tmp_path / "rep"), bench_points=2000, float_cycles=1)
    assert len(r["figures"]) == 6
    for p in r["figures"]:
        assert png_size(p) == (1200, 700)
    summary = json.loads((tmp_path / "rep" / "float_summary.json").read_text())
    # The data end at 50 m: the float dives to 90 % of the column instead of 100 m (the float
    # command's own rule, applied as it drifts).
    assert summary["parameters"]["dive_depth_m"] == 100.0
    assert {m["deepest_target_m"] for m in summary["methods"].values()} == {45.0}
    assert all(not m["stopped"] for m in summary["methods"].values())
    for m in summary["methods"]:
        depths = np.loadtxt(tmp_path / "rep" / f"float_{m}.csv", delimiter=",", skiprows=1,
                            usecols=6)
        assert depths.max() == 45.0
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "Attribution:</b> Data: small.nc" in page and "Data: Data:" not in page
