"""Commands import only what they use (issue 23, part 3): the light commands' import sets are
held here (their time is the benchmarks'). Each command runs in a process of its own that
writes the top-level modules it has loaded when it exits."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from cli_helpers import ROOT

pytestmark = pytest.mark.slow

HARNESS = """
import atexit, runpy, sys
out = sys.argv[1]
sys.argv = ["ocean-current", *sys.argv[2:]]
atexit.register(lambda: open(out, "w").write("\\n".join(sorted({m.split(".")[0]
                                                             for m in sys.modules}))))
runpy.run_module("ocean_current_core.apps.cli", run_name="__main__")
"""

# What no light command may import: each costs from a tenth of a second to seconds at start.
HEAVY = {"scipy", "netCDF4", "cftime", "zarr", "numcodecs", "fsspec", "aiohttp", "pyarrow",
         "dask", "distributed", "matplotlib", "xarray", "pyproj", "yaml", "rclpy"}
DB = os.path.join(ROOT, "data", "default_cora_synthetic.db")
POINT = ["--lat", "20", "--lon", "120", "--depth", "10", "--method", "trilinear"]


def imported(tmp_path, *args: str) -> set[str]:
    out = tmp_path / "modules.txt"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", HARNESS, str(out), *args], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return set(out.read_text().split())


@pytest.mark.parametrize("flag", ["--version", "--help"])
def test_version_and_help_import_neither_numpy_nor_any_heavy_library(tmp_path, flag):
    loaded = imported(tmp_path, flag)
    assert not loaded & (HEAVY | {"numpy"}), sorted(loaded & (HEAVY | {"numpy"}))


def test_a_trilinear_point_on_sqlite_imports_numpy_and_sqlite_only(tmp_path):
    loaded = imported(tmp_path, "query", "--db", DB, *POINT)
    assert {"numpy", "sqlite3"} <= loaded
    assert not loaded & HEAVY, sorted(loaded & HEAVY)


def test_a_point_on_a_local_archive_imports_zarr_but_no_reader_or_http(tmp_path):
    archive = str(tmp_path / "a.zarr")
    proc = subprocess.run([sys.executable, "-m", "ocean_current_core.apps.cli", "ingest", "--db",
                           archive, os.path.join(ROOT, "data", "cora_synthetic_2020-01.nc")],
                          env=dict(os.environ, PYTHONPATH=ROOT), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    loaded = imported(tmp_path, "query", "--db", archive, *POINT)
    assert "zarr" in loaded
    allowed = {"zarr", "numcodecs", "fsspec", "yaml"}  # zarr imports these itself
    assert not loaded & (HEAVY - allowed), sorted(loaded & (HEAVY - allowed))


def test_a_spline_point_takes_scipy_where_it_fits_the_columns(tmp_path):
    loaded = imported(tmp_path, "query", "--db", DB, *POINT[:-1], "spline")
    assert "scipy" in loaded  # the spline's fit; the check above is not vacuous
    assert not loaded & (HEAVY - {"scipy"}), sorted(loaded & (HEAVY - {"scipy"}))
