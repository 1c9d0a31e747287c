"""The side-by-side benchmark measures what it says (issue 23 part 4): its floor reads exactly
the chunks the batch reads, each once; xarray's store is the archive's chunks with the
dimension names added, nothing written beside the archive; an xarray run past its bound is
killed and said so. On a small global archive written by scripts/make_big_archive.py's own
code (2.5 degrees, 5 levels, SYNTHETIC), in tmp_path."""

from __future__ import annotations

import importlib.util
import json
import os
import stat
import subprocess
import sys

import numpy as np
import pytest
import zarr
from cli_helpers import ROOT

from benchmarks.bench_side import agreement, planned_chunks, read_chunks, xarray_overlay, \
    xarray_run
from ocean_current_core.archive.chunks import ChunkFiles
from ocean_current_core.batch import Points, run_batch
from ocean_current_core.interpolation import Method
from ocean_current_core.sources import open_source


@pytest.fixture
def small_global(tmp_path_factory) -> str:
    """A global 2.5 degree archive in the big one's layout: 144 x 65 columns (3 x 2 chunks of
    64 x 64, the last ones partial), 5 levels, one day; no dimension names, as the big one.
    A new one (a new path) for each test: the tiles a batch read stay in the process's memory
    budget, and a later batch on the same path would not read them again."""
    spec = importlib.util.spec_from_file_location(
        "make_big_archive", os.path.join(ROOT, "scripts", "make_big_archive.py"))
    assert spec is not None and spec.loader is not None
    big = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(big)
    big.NX, big.NY, big.NZ = 144, 65, 5
    big.LON = -180.0 + 2.5 * np.arange(big.NX)
    big.LAT = -80.0 + 2.5 * np.arange(big.NY)
    big.DEPTH = np.array([0.5, 50.0, 300.0, 1000.0, 2500.0])
    path = str(tmp_path_factory.mktemp("side") / "own.zarr")
    big.own(path, 1)
    return path


def _points(lat: np.ndarray, lon: np.ndarray, depth: np.ndarray) -> Points:
    return Points(None, np.asarray(lat, float), np.asarray(lon, float),
                  np.asarray(depth, float), None, False)


def _recording(monkeypatch) -> list[tuple[str, tuple[int, ...]]]:
    """Every chunk key of u and v read from now on: asked of the local store by zarr, or
    decoded from its file by the library's own decoder (``archive.chunks``; a chunk it leaves
    to zarr, never written, is zarr's to ask for)."""
    seen: list[tuple[str, tuple[int, ...]]] = []
    original = zarr.storage.LocalStore.get

    async def get(self, key, *args, **kwargs):
        parts = key.split("/")
        if parts[0] in ("u", "v") and len(parts) == 6 and parts[1] == "c":
            seen.append((parts[0], tuple(int(x) for x in parts[2:])))
        return await original(self, key, *args, **kwargs)
    monkeypatch.setattr(zarr.storage.LocalStore, "get", get)
    decode = ChunkFiles.decode

    def decoded(self, selection):
        got = decode(self, selection)
        if got is not None:
            index, _, rows, cols = selection
            seen.append((os.path.basename(self.root), (index // self.chunks[0], 0,
                         rows.start // self.chunks[2], cols.start // self.chunks[3])))
        return got
    monkeypatch.setattr(ChunkFiles, "decode", decoded)
    return seen


CASES = {
    # a box in the tiles of the first chunk column (their halo reaches into the second)
    "box": _points(np.linspace(-8, 12, 40), np.linspace(-170, -110, 40),
                   np.linspace(0, 400, 40)),
    # the seam cell between the last longitude (177.5) and the first (-180 = 180)
    "seam": _points(np.linspace(-30, 30, 10), np.full(10, 179.0), np.full(10, 10.0)),
    "uniform": _points(np.random.default_rng(3).uniform(-80, 80, 300),
                       np.random.default_rng(4).uniform(-180, 177.5, 300),
                       np.random.default_rng(5).uniform(0, 2000, 300)),
}


@pytest.mark.parametrize("name", list(CASES))
def test_the_floor_reads_the_chunks_the_batch_reads_each_once(small_global, monkeypatch, name):
    pts = CASES[name]
    planned = planned_chunks(small_global, pts)
    (snap,) = planned["snapshots"].values()
    chunks = {(snap["slot"], 0, cj, ci) for cj, ci in snap["chunks"]}
    seen = _recording(monkeypatch)
    with open_source(small_global) as src:
        res = run_batch(src, pts, Method.TRILINEAR)
    assert np.isfinite(res.u).any()
    batch_u = [k for var, k in seen if var == "u"]
    assert set(batch_u) == chunks  # the chunks the batch asked for, as the plan says
    # each once: a chunk that tiles' regions share is decoded once (fetch.read_regions),
    # where the regions cross it more often
    assert len(batch_u) == len(chunks) <= planned["chunk_reads"]
    assert {k for var, k in seen if var == "v"} == chunks
    seen.clear()
    r = read_chunks(small_global, planned)
    assert sorted(seen) == sorted((var, k) for var in ("u", "v") for k in chunks)  # once each
    assert r["chunks_decoded"] == 2 * len(chunks)
    seen.clear()  # and through the library's decoder: the same chunks, once each
    d = read_chunks(small_global, planned, direct=True)
    assert sorted(seen) == sorted((var, k) for var in ("u", "v") for k in chunks)
    assert d["chunks_decoded"] == 2 * len(chunks) and d["bytes_decoded"] == r["bytes_decoded"]
    columns = {ci for _, _, _, ci in chunks}
    if name == "box":  # one tile, its halo a row and a column into three more chunks
        assert planned["tiles"] == 1 and columns == {0, 1} and len(chunks) == 4
    if name == "seam":  # its last chunk column and its first
        assert planned["tiles"] == 1 and columns == {0, 2} and len(chunks) == 4


def test_xarray_opens_the_archives_chunks_with_dimension_names(small_global, tmp_path):
    before = sorted(os.listdir(small_global))
    store = xarray_overlay(small_global, str(tmp_path))
    assert store != small_global and os.path.dirname(store) == str(tmp_path)
    g, h = zarr.open_group(small_global, mode="r"), zarr.open_group(store, mode="r")
    assert h["u"].metadata.dimension_names == ("slot", "depth", "lat", "lon")
    assert h["lon"].metadata.dimension_names == ("lon",)
    assert g["u"].metadata.dimension_names is None  # the archive itself is left as it was
    for name in ("u", "v", "lon", "lat", "depth"):
        np.testing.assert_array_equal(h[name][:], g[name][:])
    with open(os.path.join(store, "zarr.json")) as fh:  # what a consolidated open sees
        meta = json.load(fh)["consolidated_metadata"]["metadata"]
    assert meta["v"]["dimension_names"] == ["slot", "depth", "lat", "lon"]
    assert os.path.islink(os.path.join(store, "u", "c"))
    assert sorted(os.listdir(small_global)) == before


def test_agreement_compares_where_both_answer():
    ours_u, ours_v = np.array([0.1, np.nan, 0.3, 0.4]), np.array([0.0, 0.0, 0.2, np.nan])
    theirs = np.array([[0.1, 0.5, 0.25, 0.4], [0.0, 0.1, np.nan, 0.7]])
    g = agreement(ours_u, ours_v, theirs)
    assert g == {"sample": 4, "both_valid": 1, "only_ours": 1, "only_xarray": 2,
                 "max_abs_diff_m_s": 0.0}
    theirs[1, 0] = 0.125
    assert agreement(ours_u, ours_v, theirs)["max_abs_diff_m_s"] == 0.125


@pytest.mark.slow  # starts a process
def test_an_xarray_run_past_its_bound_is_killed_and_said_so(tmp_path):
    slow = tmp_path / "python"
    slow.write_text("#!/bin/sh\nexec sleep 60\n")
    slow.chmod(slow.stat().st_mode | stat.S_IXUSR)
    r = xarray_run(str(slow), str(tmp_path), _points([0.0], [0.0], [1.0]), 0,
                   str(tmp_path / "x.npy"), 0.5, 4.0)
    assert r == {"points": 1, "finished": False, "why": "did not finish in 0.5 s (killed)"}
    assert not (tmp_path / "x.npy.points.npy").exists()


@pytest.mark.slow  # runs the benchmark in a process of its own (and it starts more)
def test_the_side_benchmark_runs_a_small_slice(small_global, tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))

    def side(*args: object) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "benchmarks.bench_side", small_global,
                               "--work", str(tmp_path), *map(str, args)], capture_output=True,
                              text=True, cwd=ROOT, env=env, timeout=280)
    p = side("--sizes", 500, "--methods", "trilinear,spline", "--start-repeats", 0, "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert [(b["points"], b["method"]) for b in r["batch"]] == [(500, "trilinear"),
                                                              (500, "spline")]
    (f,) = r["floor"]
    assert f["points"] == 500 and f["chunks_decoded"] == 2 * f["distinct_chunks"] > 0
    assert r["xarray"] == [] and r["start"] is None
    with open(tmp_path / "bench_side.json") as fh:
        assert json.load(fh)["batch"] == r["batch"]
    p = side("--methods", "trilinear,cubic")
    assert p.returncode == 2 and "unknown method 'cubic'" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
