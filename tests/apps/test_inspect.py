"""``ocean-current inspect`` (issue 20, item 8): what ingest would take from each file, or the
refusal ingest would print, without writing anything."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from nc_factory import month_file
from test_model_grids import projected_file

from ocean_current_core.readers import ReaderOptions
from ocean_current_core import CurrentDatabase
from ocean_current_core.apps.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]


def run(capsys, *args) -> tuple[int, str, str]:
    """main() in this process; its note handler is bound anew to this test's stderr."""
    import logging
    log = logging.getLogger("ocean_current")
    for h in [h for h in log.handlers if getattr(h, "_ocean_current", False)]:
        log.removeHandler(h)
    capsys.readouterr()
    rc = main([*map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err


def inspect_json(capsys, *args) -> tuple[int, list[dict], str]:
    rc, out, err = run(capsys, "inspect", "--json", *args)
    return rc, json.loads(out), err


def listing(*folders) -> dict:
    """Every file under the folders: (size, mtime_ns); a write anywhere changes it."""
    out = {}
    for folder in folders:
        for d, _, files in os.walk(folder):
            for f in files:
                st = os.stat(os.path.join(d, f))
                out[os.path.join(d, f)] = (st.st_size, st.st_mtime_ns)
    return out


# (files, options, reader class, snapshot count, levels, east unit factor)
REAL = [
    pytest.param(["GLORYS_NA_20120101.nc"], [], "CurrentFile", 1, 5, 1.0, id="glorys-packed"),
    pytest.param(["GLORYS_coarse_test_data.nc"], [], "CurrentFile", 1, 6, 1.0, id="glorys"),
    pytest.param(["cmems_glo12_anfc_daily_french_coast_uovo.nc"], [], "CurrentFile", 9, 22, 1.0,
                 id="cmems"),
    pytest.param(["gt4d011.cdf"], ["--u-var", "U", "--v-var", "V"], "CurrentFile", 25, 10, 0.01,
                 id="gfdl"),
    pytest.param(["Nordic_subset_day1.nc", "Nordic_subset_day2.nc"], [], "ModelFile", 1, 35,
                 1.0, id="nordic"),
    pytest.param(["croco_his.nc"], ["--grid", "@croco_grd.nc", "--time-origin", "2000-01-01"],
                 "ModelFile", 2, 3, 1.0, id="croco"),
]


@pytest.mark.parametrize("names,options,kind,steps,levels,factor", REAL)
def test_real_files_are_described_as_ingest_takes_them(real, capsys, names, options, kind,
                                                       steps, levels, factor):
    paths = [real(n) for n in names]
    options = [real(o[1:]) if o.startswith("@") else o for o in options]
    rc, records, err = inspect_json(capsys, *paths, *options)
    assert rc == 0 and "error" not in err and "Traceback" not in err, err
    assert [r["file"] for r in records] == paths
    for r in records:
        assert r["taken"] and "refused" not in r
        assert r["reader_class"] == kind
        assert r["times"]["count"] == steps == len(r["times"]["snapshots"])
        assert r["times"]["first"] == r["times"]["snapshots"][0]
        assert r["levels"]["count"] == levels
        assert r["components"]["east"]["factor_to_m_s"] == factor
        assert r["components"]["north"]["factor_to_m_s"] == factor
        for role in ("lon", "lat"):
            a = r["axes"][role]
            assert a["size"] >= 1 and a["min"] <= a["max"]
        v = r["validity"]
        assert len(v["per_snapshot"]) == steps
        assert 0 < v["min_fraction"] <= v["max_fraction"] <= 1
    if kind == "ModelFile":
        assert records[0]["levels"]["kind"] == "s-levels"
        assert records[0]["grid"]["type"] == "curvilinear C-grid"
        assert records[0]["axes"]["lon"]["variable"] == "lon_rho"
    else:
        assert records[0]["grid"]["crs"] == "geographic (degrees)"
    rc, text, _ = run(capsys, "inspect", *paths, *options)  # the text form too
    assert rc == 0
    assert text.count("would be taken") == len(paths) and "REFUSED" not in text


@pytest.mark.parametrize("name,options", [
    ("GLORYS_NA_20120101.nc", {}),
    ("gt4d011.cdf", {"u_var": "U", "v_var": "V"}),
    ("croco_his.nc", {"grid": "croco_grd.nc", "time_origin": "2000-01-01"}),
])
def test_the_valid_cells_reported_are_the_ones_ingest_writes(real, capsys, tmp_path, name,
                                                             options):
    path = real(name)
    opts = {k: real(v) if k == "grid" else v for k, v in options.items()}
    args = [x for k, v in opts.items() for x in (f"--{k.replace('_', '-')}", v)]
    rc, [record], _ = inspect_json(capsys, path, *args)
    assert rc == 0
    with CurrentDatabase(tmp_path / "c.db", create=True) as db:
        [result] = db.ingest([path], options=ReaderOptions(**opts))
    assert result.times == record["times"]["snapshots"]
    assert result.rows == sum(s["valid_cells"] for s in record["validity"]["per_snapshot"])


def test_hycom_without_a_northward_component_is_reported_refused(real, capsys):
    path = real("hycom_glby_test_water_u.nc")
    rc, [record], err = inspect_json(capsys, path)
    assert rc == 2 and not record["taken"]
    assert record["refused"].startswith(f"{path}: no northward velocity component")
    lines = err.splitlines()
    assert lines == [f"ocean-current: error: 1 of 1 file(s) would be refused; first: "
                     f"{record['refused']}"]
    rc, out, _ = run(capsys, "inspect", path, real("GLORYS_NA_20120101.nc"))
    assert rc == 2  # one bad: non-zero
    assert f"{path}: would be REFUSED" in out and "GLORYS_NA_20120101.nc: would be taken" in out


def test_a_truncated_file_is_reported_with_the_truncation(real, capsys, tmp_path):
    cut = tmp_path / "gt_cut.cdf"
    cut.write_bytes(open(real("gt4d011.cdf"), "rb").read()[:2_000_000])
    rc, [record], _ = inspect_json(capsys, cut, "--u-var", "U", "--v-var", "V")
    assert rc == 2
    assert record["refused"] == (
        f"{cut}: truncated: 2000000 bytes, but its classic (CDF-1) header requires 2019040; "
        "variable 'V' is cut in record 25 of 25 (24 complete); the file is incomplete: "
        "download or copy it again")


def test_files_refused_together_as_ingest_would(capsys, tmp_path):
    """Each fine alone; the second holds a snapshot the first holds: ingest refuses it."""
    a = month_file(tmp_path, "a.nc", (0.0, 31.0))
    b = month_file(tmp_path, "b.nc", (31.0,))
    rc, records, _ = inspect_json(capsys, a, b)
    assert rc == 2
    assert records[0]["taken"] and not records[1]["taken"]
    assert records[1]["refused"] == f"{b}: snapshot 2000-02-01T00:00:00Z is also in {a}"


def test_a_snapshot_ingest_would_refuse_for_having_no_valid_cell(capsys, tmp_path):
    import numpy as np
    from nc_factory import write_grid
    nan = np.full((1, 3, 3, 4), np.nan)
    path = write_grid(tmp_path / "nan.nc", u=nan, v=nan, times=(100.0,))
    rc, [record], _ = inspect_json(capsys, path)
    assert rc == 2 and record["refused"].startswith(f"{path}: every velocity of snapshot ")


def test_reader_options_are_those_of_ingest(real, capsys, tmp_path):
    path = month_file(tmp_path, "a.nc", (0.0,))
    rc, [record], _ = inspect_json(capsys, path, "--units", "cm/s")
    assert rc == 0 and record["components"]["east"]["units"] == "cm/s"
    assert record["components"]["east"]["factor_to_m_s"] == 0.01
    rc, [record], _ = inspect_json(capsys, path, "--grid", real("croco_grd.nc"))
    assert rc == 2 and "--grid and --time-origin are for ROMS/CROCO" in record["refused"]
    rc, [record], _ = inspect_json(capsys, real("croco_his.nc"), "--grid", real("croco_grd.nc"))
    assert rc == 2 and "give the model's start with --time-origin" in record["refused"]


def test_a_projected_file_says_its_grid_and_crs(capsys, tmp_path):
    path = projected_file(tmp_path / "ps.nc")
    rc, [record], _ = inspect_json(capsys, path)
    assert rc == 0 and record["reader_class"] == "GridFile"
    assert record["grid"]["type"] == "projected"
    assert record["grid"]["crs"] == "crs: polar_stereographic"
    assert record["grid"]["components"].startswith("grid-relative")
    assert record["axes"]["lon"]["dimension"] == "x" and record["axes"]["lon"]["size"] == 13


@pytest.mark.slow
def test_inspect_writes_nothing(real, tmp_path):
    """A real process in an empty folder, text and JSON, taken and refused files: no file
    appears or changes, there or beside the data."""
    data = os.path.dirname(real("gt4d011.cdf"))
    local = month_file(tmp_path, "a.nc", (0.0,))
    work = tmp_path / "cwd"
    work.mkdir()
    before = listing(tmp_path, data)
    for extra in ([], ["--json"]):
        proc = subprocess.run(
            [*CLI, "inspect", *extra, local, real("gt4d011.cdf"), "--u-var", "U", "--v-var", "V"],
            capture_output=True, text=True, cwd=work, timeout=300,
            env={**os.environ, "PYTHONPATH": ROOT})
        assert proc.returncode == 2, proc.stderr  # a.nc has no U: refused, named
        assert "Traceback" not in proc.stderr
        assert proc.stderr.splitlines()[-1].startswith(
            f"ocean-current: error: 1 of 2 file(s) would be refused; first: {local}: ")
        proc = subprocess.run(
            [*CLI, "inspect", *extra, real("croco_his.nc"), "--grid", real("croco_grd.nc"),
             "--time-origin", "2000-01-01"],
            capture_output=True, text=True, cwd=work, timeout=300,
            env={**os.environ, "PYTHONPATH": ROOT})
        assert proc.returncode == 0, proc.stderr
    assert listing(tmp_path, data) == before
    assert os.listdir(work) == []


# -- u and v in two files: paired as ingest pairs them ---------------------------------------
def test_a_water_u_and_water_v_pair_is_one_source_naming_both_files(real, capsys, tmp_path):
    from test_paired_components import hycom_pair
    u_path, v_path, both, _, _ = hycom_pair(tmp_path, real)
    rc, records, err = inspect_json(capsys, u_path, v_path)
    assert rc == 0 and err == "", err
    [record] = records
    assert record["taken"] and "refused" not in record
    assert record["file"] == f"{u_path} + {v_path}"
    assert record["files"] == {"east": u_path, "north": v_path}
    east, north = record["components"]["east"], record["components"]["north"]
    assert (east["variable"], east["file"]) == ("water_u", u_path)
    assert (north["variable"], north["file"]) == ("water_v", v_path)
    assert record["reader_class"] == "CurrentFile"
    # what ingest takes from the pair, and from the one file holding both
    with CurrentDatabase(tmp_path / "c.db", create=True) as db:
        [result] = db.ingest([u_path, v_path])
    assert result.times == record["times"]["snapshots"]
    assert result.rows == sum(s["valid_cells"] for s in record["validity"]["per_snapshot"])
    rc, [whole], _ = inspect_json(capsys, both)
    assert rc == 0 and whole["validity"] == record["validity"]
    assert whole["times"] == record["times"] and whole["axes"] == record["axes"]
    # beside a file holding the same time: the later source is refused, as ingest refuses it
    rc, records, _ = inspect_json(capsys, u_path, v_path, both)
    assert rc == 2 and records[0]["taken"] and not records[1]["taken"]
    assert records[1]["refused"] == (f"{both}: snapshot {record['times']['first']} is also in "
                                     f"{u_path} + {v_path}")
    rc, records, _ = inspect_json(capsys, both, "--u-file", u_path, "--v-file", v_path)
    assert rc == 2 and records[0]["taken"] and not records[1]["taken"]
    assert records[1]["refused"] == (f"{u_path} + {v_path}: snapshot "
                                     f"{record['times']['first']} is also in {both}")
    rc, text, _ = run(capsys, "inspect", v_path, u_path)  # either order: the same pair
    assert rc == 0
    assert text.splitlines()[:2] == [f"{u_path} + {v_path}: would be taken",
                                     f"  files       east from {u_path}; north from {v_path}"]


def test_pairs_named_with_u_file_and_v_file(capsys, tmp_path):
    from test_paired_components import archv_file
    u1, _ = archv_file(tmp_path / "d1_3zu.nc", "u", days=(0.0,), seed=3)
    other, _ = archv_file(tmp_path / "x1_3zu.nc", "u", days=(0.0,), seed=7)
    v1, _ = archv_file(tmp_path / "d1_3zv.nc", "v", days=(0.0,), seed=5)
    # two eastward files fit the one northward file: ingest refuses the lot; inspect says why
    # on the file the refusal names and describes the others alone
    rc, records, err = inspect_json(capsys, u1, other, v1)
    assert rc == 2 and [r["file"] for r in records] == [u1, other, v1]
    assert not any(r["taken"] for r in records)
    assert records[2]["refused"] == (
        f"{v1}: holds only the northward component and could pair with {u1}, {other} (same "
        "grid, levels and times); name the pairs with --u-file F --v-file G")
    assert err.splitlines() == [f"ocean-current: error: 3 of 3 file(s) would be refused; "
                                f"first: {records[0]['refused']}"]
    # by hand, as ingest takes them
    rc, [record], err = inspect_json(capsys, "--u-file", other, "--v-file", v1)
    assert rc == 0 and err == ""
    assert record["taken"] and record["files"] == {"east": other, "north": v1}
    assert record["components"]["east"]["file"] == other
    assert record["components"]["north"]["file"] == v1
    assert record["times"]["snapshots"] == ["2020-03-01T06:00:00Z"]
    for args, message in (
            ([u1, "--u-file", u1, "--v-file", v1],
             f"{u1}: given both as a FILE and with --u-file/--v-file"),
            (["--u-file", v1, "--v-file", u1], f"{v1}: no eastward velocity component to pair")):
        rc, records, _ = inspect_json(capsys, *args)
        assert rc == 2 and records[0]["refused"].startswith(message)
    rc, out, err = run(capsys, "inspect", "--u-file", u1)
    assert rc == 2 and out == "" and err.splitlines() == [
        "ocean-current: error: --u-file given 1 time(s) but --v-file 0: give them in pairs "
        "(--u-file F --v-file G)"]
    rc, out, err = run(capsys, "inspect")
    assert rc == 2 and out == "" and err.splitlines() == [
        "ocean-current: error: give the files to inspect (FILE ..., or --u-file F --v-file G)"]


def test_a_lone_one_component_file_keeps_its_refusal(real, capsys, tmp_path):
    from test_paired_components import hycom_pair
    _, v_path, _, _, _ = hycom_pair(tmp_path, real)
    rc, [record], err = inspect_json(capsys, v_path)
    assert rc == 2 and not record["taken"] and "files" not in record
    assert record["refused"].startswith(f"{v_path}: no eastward velocity component")
    assert record["refused"].endswith("; or give the file holding the other component with it "
                                      "(or as --u-file F --v-file G)")
    assert err.splitlines() == [f"ocean-current: error: 1 of 1 file(s) would be refused; first: "
                                f"{record['refused']}"]
    # beside a file holding both components it is still alone, and still refused
    rc, records, _ = inspect_json(capsys, v_path, real("GLORYS_NA_20120101.nc"))
    assert rc == 2 and [r["taken"] for r in records] == [False, True]
    assert records[0]["refused"] == record["refused"]


# -- every reader option ingest passes: --crs, --time-source ---------------------------------
def test_crs_given_to_inspect_is_the_crs_it_reports(capsys, tmp_path):
    from test_crs_from_file import PS_CF, PS_X, PS_Y, SPHERE
    from test_crs_from_file import projected_file as crs_file
    bare = crs_file(tmp_path / "bare.nc", PS_X, PS_Y, {}, mapping=False)
    rc, [record], _ = inspect_json(capsys, bare)
    assert rc == 2 and "names no grid_mapping saying which projection; give it with --crs" \
        in record["refused"]
    rc, [record], err = inspect_json(capsys, bare, "--crs", "EPSG:3413")
    assert rc == 0, err
    assert record["grid"]["type"] == "projected" and record["grid"]["crs"] == "--crs EPSG:3413"
    assert record["catalog_grid"]["crs_given"] == "EPSG:3413"
    # over what the file says, a PROJ string (no "EPSG:" in it): still a projected grid
    said = crs_file(tmp_path / "said.nc", PS_X, PS_Y, PS_CF, latlon=SPHERE, proj4=SPHERE)
    rc, text, _ = run(capsys, "inspect", said, "--crs", SPHERE)
    assert rc == 0
    assert f"  grid        projected; CRS --crs {SPHERE}; components " in text
    rc, [record], _ = inspect_json(capsys, said)
    assert record["grid"]["crs"].startswith("projection_stere: polar_stereographic")


def test_time_source_given_to_inspect_chooses_the_times(capsys, tmp_path):
    from test_paired_components import archv_file
    # the second Date a day after its MT: refused unless told which one gives the times
    u_path, _ = archv_file(tmp_path / "s_3zu.nc", "u", date_shift=(0.0, 1.0))
    v_path, _ = archv_file(tmp_path / "s_3zv.nc", "v", date_shift=(0.0, 1.0))
    rc, [record], _ = inspect_json(capsys, u_path, v_path)
    assert rc == 2 and record["refused"].endswith(
        "86400 s apart; choose one with --time-source axis or --time-source date")
    rc, [axis], _ = inspect_json(capsys, u_path, v_path, "--time-source", "axis")
    rc2, [date], _ = inspect_json(capsys, u_path, v_path, "--time-source", "date")
    assert rc == rc2 == 0
    assert axis["times"]["snapshots"] == ["2020-03-01T06:00:00Z", "2020-03-02T06:00:00Z"]
    assert date["times"]["snapshots"] == ["2020-03-01T06:00:00Z", "2020-03-03T06:00:00Z"]


@pytest.mark.slow
def test_inspecting_a_pair_writes_nothing(real, tmp_path):
    """A real process in an empty folder, the pair found (text) and named by hand (JSON)."""
    from test_paired_components import hycom_pair
    u_path, v_path, _, _, _ = hycom_pair(tmp_path, real)
    work = tmp_path / "cwd"
    work.mkdir()
    data = os.path.dirname(u_path)
    before = listing(tmp_path, data)
    for args in ([u_path, v_path], ["--json", "--u-file", u_path, "--v-file", v_path]):
        proc = subprocess.run([*CLI, "inspect", *args], capture_output=True, text=True,
                              cwd=work, timeout=300, env={**os.environ, "PYTHONPATH": ROOT})
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr
        assert f"{u_path} + {v_path}" in proc.stdout
    assert listing(tmp_path, data) == before
    assert os.listdir(work) == []
