"""Files shorter than they say are refused (issue 20, item 1). netCDF-C reads the values of a
NetCDF-3 file that ends early as zeros, so a cut classic file used to be ingested with invented
zeros (``gt4d011.cdf`` cut to 2 000 000 bytes: 25 snapshots, exit 0). Property, for every
format and layout, at every cut: refused, or (only where the cut falls after every byte that
is read) the snapshots equal those of the intact file."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import netCDF4
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocean_current_core.readers import ReaderOptions
from ocean_current_core import CurrentDatabase
from ocean_current_core.errors import InputFileError
from ocean_current_core.readers import open_current_file, open_current_files
from ocean_current_core.readers.classic import (HeaderError, check_length, parse_header,
                                                read_header)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]
CLASSIC = ("NETCDF3_CLASSIC", "NETCDF3_64BIT_OFFSET", "NETCDF3_64BIT_DATA")
HDF5 = ("NETCDF4", "NETCDF4_CLASSIC")
LAYOUTS = ("fixed", "records", "one-record-variable")
GFDL = {"u_var": "U", "v_var": "V"}


def write_file(path, fmt: str, layout: str) -> str:
    """A small current file: ``fixed`` (no record dimension, 2 time steps), ``records`` (time
    unlimited, 3 records of time, u and v: int16 packed, 30 bytes a record, padded to 32),
    ``one-record-variable`` (u/v without time, a scalar time, and one int16 record variable,
    unpadded). No value is 0, so a value netCDF reads as zero from a missing byte shows."""
    rng = np.random.default_rng(len(fmt) * 7 + len(layout))
    nz, ny, nx = (1, 3, 5) if layout == "records" else (2, 3, 5)
    nt = 3 if layout == "records" else 2
    with netCDF4.Dataset(path, "w", format=fmt) as ds:
        ds.title = "truncation test"
        if layout == "records":
            ds.createDimension("time", None)
        elif layout == "fixed":
            ds.createDimension("time", nt)
        else:
            ds.createDimension("rec", None)
        ds.createDimension("depth", nz)
        ds.createDimension("lat", ny)
        ds.createDimension("lon", nx)
        for name, units, values in (("lon", "degrees_east", 10.0 + np.arange(nx)),
                                    ("lat", "degrees_north", 40.0 + np.arange(ny)),
                                    ("depth", "m", 5.0 + 10 * np.arange(nz))):
            var = ds.createVariable(name, "f8", (name,))
            var.units = units
            var[:] = values
        if layout == "one-record-variable":
            t = ds.createVariable("time", "f8", ())
            dims: tuple[str, ...] = ("depth", "lat", "lon")
            shape: tuple[int, ...] = (nz, ny, nx)
            count = ds.createVariable("count", "i2", ("rec",))
            count[:] = np.arange(1, 4, dtype="i2")
        else:
            t = ds.createVariable("time", "f8", ("time",))
            dims = ("time", "depth", "lat", "lon")
            shape = (nt, nz, ny, nx)
        t.units = "days since 2000-01-01"
        t[...] = 1.0 + np.arange(nt) if t.ndim else 1.0
        for name, std in (("u", "eastward_sea_water_velocity"),
                          ("v", "northward_sea_water_velocity")):
            values = rng.uniform(0.05, 0.9, shape) * rng.choice([-1.0, 1.0], shape)
            if layout == "records":
                var = ds.createVariable(name, "i2", dims)
                var.scale_factor = 0.001
            else:
                var = ds.createVariable(name, "f4", dims)
            var.standard_name = std
            var.units = "m s-1"
            var[:] = _low_byte_not_zero(values, layout == "records")
    return str(path)


def _low_byte_not_zero(values: np.ndarray, packed: bool) -> np.ndarray:
    """The values moved by a unit in the last place where their stored last byte would be 0
    (float32, or int16 of thousandths), so that a byte read as zero changes a value."""
    if packed:
        ints = np.round(values * 1000).astype(np.int16)
        ints[(ints.view(np.uint16) & 0xFF) == 0] += 1
        return ints / 1000.0
    f = values.astype(np.float32)
    bits = f.view(np.uint32)
    bits[(bits & 0xFF) == 0] += 1
    return bits.view(np.float32)


def snapshots(path: str) -> tuple:
    """What ingest takes from a file: times, axes, and every step's u and v."""
    with open_current_file(path) as f:
        steps = [f.read_step(i) for i in range(len(f.times))]
        return f.times, f.lon.copy(), f.lat.copy(), f.depth.copy(), steps


def same(a: tuple, b: tuple) -> bool:
    if a[0] != b[0]:
        return False
    arrays = list(a[1:4]) + [x for s in a[4] for x in s]
    others = list(b[1:4]) + [x for s in b[4] for x in s]
    return len(arrays) == len(others) and all(
        x.shape == y.shape and np.array_equal(x, y, equal_nan=True)
        for x, y in zip(arrays, others))


def raw(path: str) -> dict | None:
    """Every variable's stored values as netCDF4 reads them (no masking, no scaling), or None
    when netCDF4 cannot read the file."""
    try:
        with netCDF4.Dataset(path) as ds:
            ds.set_auto_maskandscale(False)
            return {n: np.asarray(v[...]).tobytes() for n, v in ds.variables.items()}
    except (OSError, RuntimeError, ValueError, IndexError):
        return None


def outcome(path: str) -> tuple | None:
    """The snapshots of a file, or None when it is refused (in one line naming it)."""
    try:
        return snapshots(path)
    except InputFileError as exc:
        assert str(exc).startswith(path) and "\n" not in str(exc), str(exc)
        return None


def cut(data: bytes, n: int, path) -> str:
    with open(path, "wb") as fh:
        fh.write(data[:n])
    return str(path)


# ---------------------------------------------------------------------------- the header
@pytest.mark.parametrize("fmt", CLASSIC)
@pytest.mark.parametrize("layout", LAYOUTS)
def test_header_says_where_every_variable_is(tmp_path, fmt, layout):
    """The parsed header against netCDF4's own reading: each variable's values are at the
    offsets computed from it (the bytes there are the values netCDF4 returns)."""
    path = write_file(tmp_path / "f.nc", fmt, layout)
    header = read_header(path)
    data = open(path, "rb").read()
    assert header.version == {"NETCDF3_CLASSIC": 1, "NETCDF3_64BIT_OFFSET": 2,
                              "NETCDF3_64BIT_DATA": 5}[fmt]
    assert header.required_length() <= len(data)
    with netCDF4.Dataset(path) as ds:
        ds.set_auto_maskandscale(False)
        assert [v.name for v in header.variables] == list(ds.variables)
        assert header.numrecs == max((len(d) for d in ds.dimensions.values()
                                      if d.isunlimited()), default=0)
        for v in header.variables:
            values = np.asarray(ds[v.name][...])
            stored = values.astype(values.dtype.newbyteorder(">")).tobytes()
            if v.is_record:
                per = v.data_bytes
                got = b"".join(data[v.begin + r * header.recsize:][:per]
                               for r in range(header.numrecs))
            else:
                got = data[v.begin:v.begin + v.data_bytes]
            assert got == stored, v.name
    if layout == "one-record-variable":  # one record variable: its records are not padded
        assert header.recsize == 2


# ------------------------------------------------------------- every cut, every format
def cut_offsets(header, size: int) -> list[int]:
    """Where to cut: every byte with OCEAN_CURRENT_TRUNCATION_DENSE=1 (about 10 000 cuts,
    a minute), else every 7th, the header's end, and every byte within 4 of where a
    variable's values (each record's) begin or end, and the last 8 (a few seconds)."""
    if os.environ.get("OCEAN_CURRENT_TRUNCATION_DENSE") == "1":
        return list(range(size + 1))
    marks = {header.header_bytes, size}
    for v in header.variables:
        for r in range(header.numrecs or 1 if v.is_record else 1):
            start = v.begin + r * header.recsize * v.is_record
            marks |= {start, start + v.data_bytes}
    near = {m + d for m in marks for d in range(-4, 5)}
    return sorted(n for n in set(range(0, size, 7)) | near | set(range(size - 8, size + 1))
                  if 0 <= n <= size)


@pytest.mark.parametrize("fmt", CLASSIC)
@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_classic_file_cut_anywhere_is_refused_or_read_whole(tmp_path, fmt, layout):
    """Every cut from 0 to the full length: refused exactly below the end of the last value
    (where netCDF4 itself would return different values: the refusal is needed), and read
    identical to the intact file from there on."""
    path = write_file(tmp_path / "f.nc", fmt, layout)
    data = open(path, "rb").read()
    intact = snapshots(path)
    intact_raw = raw(path)
    header = read_header(path)
    offsets = cut_offsets(header, len(data))
    accepted = []
    for n in offsets:
        got = outcome(cut(data, n, tmp_path / "cut.nc"))
        if got is not None:
            assert same(got, intact), n
            accepted.append(n)
    first = accepted[0]
    assert accepted == [n for n in offsets if n >= first]  # refused below, taken from there on
    assert len(data) - first < 4  # at most the padding of the last value may be missing
    assert first == header.required_length()
    # One byte less and netCDF4 reads something else (zeros) or nothing: not an over-refusal.
    assert raw(cut(data, first - 1, tmp_path / "cut.nc")) != intact_raw


@pytest.mark.parametrize("fmt", HDF5)
@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_netcdf4_file_cut_anywhere_is_refused(tmp_path, fmt, layout):
    """NetCDF-4/HDF5 keeps its own refusal (HDF5 checks the file's end against the length its
    superblock records): every cut tried (every 397th byte and the last 16) is refused."""
    path = write_file(tmp_path / "f.nc", fmt, layout)
    data = open(path, "rb").read()
    intact = snapshots(path)
    offsets = sorted(set(range(0, len(data), 397)) | set(range(len(data) - 16, len(data))))
    for n in offsets:
        assert outcome(cut(data, n, tmp_path / "cut.nc")) is None, n
    assert same(outcome(cut(data, len(data), tmp_path / "cut.nc")), intact)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(fmt=st.sampled_from(CLASSIC), extra=st.integers(1, 5), keep=st.floats(0.0, 1.0))
def test_a_record_count_above_what_was_written_is_refused(tmp_path, fmt, extra, keep):
    """A writer that updated the record count but died before the data (or a file cut and
    then given another's header): the count says more than the length holds."""
    path = write_file(tmp_path / f"h-{fmt}.nc", fmt, "records")
    data = bytearray(open(path, "rb").read())
    width = 8 if fmt == "NETCDF3_64BIT_DATA" else 4
    numrecs = int.from_bytes(data[4:4 + width], "big")
    data[4:4 + width] = (numrecs + extra).to_bytes(width, "big")
    header = parse_header(bytes(data))
    n = header.required_length(numrecs) + int(keep * extra * header.recsize) - 1
    bad = cut(bytes(data) + bytes(extra * header.recsize), n, tmp_path / "more.nc")
    message = check_length(bad)
    assert message is not None and f"of {numrecs + extra} " in message, message
    with pytest.raises(InputFileError, match=r"more\.nc: truncated: .* header requires"):
        open_current_file(bad)


@pytest.mark.parametrize("fmt,width", [("NETCDF3_CLASSIC", 4), ("NETCDF3_64BIT_DATA", 8)])
def test_a_streaming_record_count_is_refused_saying_what_the_length_holds(tmp_path, fmt,
                                                                        width):
    """STREAMING (all bits set): netCDF-C takes it as 2**32 - 1 records (it tried to allocate
    24 GiB): refused, saying how many records the length holds."""
    path = write_file(tmp_path / "s.nc", fmt, "records")
    data = bytearray(open(path, "rb").read())
    data[4:4 + width] = b"\xff" * width
    open(path, "wb").write(data)
    with pytest.raises(InputFileError, match=r"s\.nc: the .* record count is STREAMING .* "
                       r"hold 3 complete record\(s\) of 72 bytes;"):
        open_current_file(path)
    open(path, "wb").write(data[:-40])
    with pytest.raises(InputFileError, match=r"hold 2 complete record\(s\) of 72 bytes and "
                       "part of another"):
        open_current_file(path)


def test_a_malformed_or_cut_header_is_refused(tmp_path):
    path = write_file(tmp_path / "m.nc", "NETCDF3_CLASSIC", "fixed")
    data = bytearray(open(path, "rb").read())
    with pytest.raises(HeaderError, match="ends inside"):
        parse_header(bytes(data[:30]))
    data[8:12] = (0x0B).to_bytes(4, "big")  # the dimension list's tag made a variable's
    open(path, "wb").write(data)
    with pytest.raises(InputFileError, match=r"m\.nc: not a readable NetCDF-3 header \(the "
                       "dimension list has tag 0xb, expected 0xa\\)"):
        open_current_file(path)


# --------------------------------------------------------------------------- real files
GT_CUTS = [2_000_000, 2_019_039, 1_900_000, 1_000_000, 93_857, 13_641, 13_640, 9_000, 5_000,
           100, 4]


def test_the_issue_case_gt4d011_cut_to_2_000_000_bytes_is_refused(real, tmp_path):
    data = open(real("gt4d011.cdf"), "rb").read()
    path = cut(data, 2_000_000, tmp_path / "gt4d011_cut.cdf")
    with pytest.raises(InputFileError) as exc:
        open_current_file(path, options=ReaderOptions(**GFDL))
    assert str(exc.value) == (
        f"{path}: truncated: 2000000 bytes, but its classic (CDF-1) header requires 2019040; "
        "variable 'V' is cut in record 25 of 25 (24 complete); the file is incomplete: "
        "download or copy it again")
    assert not os.path.exists(tmp_path / "c.db")
    with pytest.raises(InputFileError, match="truncated"):
        CurrentDatabase(tmp_path / "c.db", create=True).ingest([path],
                                                               options=ReaderOptions(**GFDL))


@pytest.mark.parametrize("n", GT_CUTS)
def test_gt4d011_cut_at_many_offsets_is_refused(real, tmp_path, n):
    data = open(real("gt4d011.cdf"), "rb").read()
    path = cut(data, n, tmp_path / "gt.cdf")
    with pytest.raises(InputFileError, match=r"gt\.cdf: (truncated|.*ends inside)"):
        open_current_file(path, options=ReaderOptions(**GFDL))


def test_gt4d011_intact_is_taken_whole(real):
    assert check_length(real("gt4d011.cdf")) is None
    with open_current_file(real("gt4d011.cdf"), options=ReaderOptions(**GFDL)) as f:
        assert len(f.times) == 25


@pytest.mark.parametrize("n", [209_923, 150_000, 60_000, 2_000])
def test_croco_history_cdf2_cut_is_refused(real, tmp_path, n):
    """The ROMS/CROCO reader goes through the same open: a cut 64-bit-offset history file."""
    data = open(real("croco_his.nc"), "rb").read()
    path = cut(data, n, tmp_path / "croco_his.nc")
    with pytest.raises(InputFileError, match=r"croco_his\.nc: (truncated|.*ends inside)"):
        open_current_file(path, options=ReaderOptions(grid=real("croco_grd.nc"),
                                                      time_origin="2000-01-01"))


@pytest.mark.parametrize("n", [371_000, 200_000, 30_000])
def test_nordic_netcdf4_cut_is_refused(real, tmp_path, n):
    data = open(real("Nordic_subset_day1.nc"), "rb").read()
    path = cut(data, n, tmp_path / "nordic.nc")
    with pytest.raises(InputFileError, match=r"nordic\.nc: "):
        open_current_file(path)


def test_a_cut_grid_file_is_refused_naming_both(real, tmp_path):
    """A classic grid file given with --grid is checked as the history file is."""
    grid = str(tmp_path / "grd3.nc")
    with netCDF4.Dataset(real("croco_grd.nc")) as src, \
            netCDF4.Dataset(grid, "w", format="NETCDF3_64BIT_OFFSET") as dst:
        for name, d in src.dimensions.items():
            dst.createDimension(name, len(d))
        for name, var in src.variables.items():
            out = dst.createVariable(name, var.dtype if var.dtype != str else "S1",
                                     var.dimensions)
            out[...] = var[...]
    with open_current_file(real("croco_his.nc"),
                           options=ReaderOptions(grid=grid, time_origin="2000-01-01")) as f:
        assert len(f.times) == 2
    data = open(grid, "rb").read()
    cut(data, len(data) - 1000, grid)
    with pytest.raises(InputFileError, match=r"croco_his\.nc: --grid .*grd3\.nc: truncated: "):
        open_current_file(real("croco_his.nc"),
                          options=ReaderOptions(grid=grid, time_origin="2000-01-01"))


# ---------------------------------------------------------------------------------- CLI
def cli(*args):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


def tree_digest(path: str) -> str:
    h = hashlib.sha256()
    if os.path.isfile(path):
        h.update(open(path, "rb").read())
        return h.hexdigest()
    for d, dirs, files in sorted(os.walk(path)):
        dirs.sort()
        for f in sorted(files):
            p = os.path.join(d, f)
            h.update(os.path.relpath(p, path).encode())
            h.update(open(p, "rb").read())
    return h.hexdigest()


@pytest.mark.slow
@pytest.mark.parametrize("store", ["sqlite", "zarr"])
def test_cli_ingest_of_a_cut_file_exits_2_in_one_line_and_writes_nothing(real, tmp_path,
                                                                         store, capsys):
    data = open(real("gt4d011.cdf"), "rb").read()
    bad = cut(data, 2_000_000, tmp_path / "CUT.cdf")
    db = tmp_path / ("X.zarr" if store == "zarr" else "X.db")
    fmt = ["--format", store]
    proc = cli("ingest", "--db", db, *fmt, bad, "--u-var", "U", "--v-var", "V")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.splitlines() == [
        f"ocean-current: error: {bad}: truncated: 2000000 bytes, but its classic (CDF-1) "
        "header requires 2019040; variable 'V' is cut in record 25 of 25 (24 complete); the "
        "file is incomplete: download or copy it again"]
    assert sorted(os.listdir(tmp_path)) == ["CUT.cdf"]  # no database, no archive
    # An existing store is left byte for byte as it was (in this process: the same main()).
    import logging

    from ocean_current_core.apps.cli import main
    log = logging.getLogger("ocean_current")  # its note handler: bound to this test's stderr
    for h in [h for h in log.handlers if getattr(h, "_ocean_current", False)]:
        log.removeHandler(h)
    assert main(["ingest", "--quiet", "--db", str(db), *fmt,
                 real("GLORYS_NA_20120101.nc")]) == 0
    before = tree_digest(str(db))
    capsys.readouterr()
    assert main(["ingest", "--db", str(db), bad, "--u-var", "U", "--v-var", "V"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"ocean-current: error: {bad}: truncated: ")
    assert tree_digest(str(db)) == before


def test_a_header_larger_than_the_first_block_and_a_name_past_the_end(tmp_path):
    """The header is read on past its first 64 KiB when it is longer; a length in it that
    points past the file's end is a cut header, found without reading the whole file."""
    path = write_file(tmp_path / "big.nc", "NETCDF3_64BIT_OFFSET", "records")
    with netCDF4.Dataset(path, "a") as ds:
        ds.history = "x" * 150_000
    header = read_header(path)
    assert header.header_bytes > 150_000 and check_length(path) is None
    data = open(path, "rb").read()
    with pytest.raises(InputFileError, match=r"cut\.nc: truncated NetCDF-3 file \(100000 "
                       r"bytes\): the header ends inside the values of attribute 'history'"):
        open_current_file(cut(data, 100_000, tmp_path / "cut.nc"))
    odd = bytearray(data[:40_000])
    odd[16:20] = (2 ** 30).to_bytes(4, "big")  # the first dimension's name: 1 GiB long
    open(tmp_path / "odd.nc", "wb").write(odd)
    with pytest.raises(InputFileError, match=r"odd\.nc: truncated NetCDF-3 file \(40000 "
                       r"bytes\): the header ends inside a dimension's name \(it needs bytes "
                       r"20\.\.1073741844\)"):
        open_current_file(str(tmp_path / "odd.nc"))


def write_component(path, name: str, std: str) -> str:
    """A classic file holding one velocity component (u or v of a pair), 2 time steps."""
    with netCDF4.Dataset(path, "w", format="NETCDF3_CLASSIC") as ds:
        for dim, n in (("time", 2), ("depth", 2), ("lat", 3), ("lon", 4)):
            ds.createDimension(dim, n)
        for axis, units, values in (("lon", "degrees_east", 10.0 + np.arange(4)),
                                    ("lat", "degrees_north", 40.0 + np.arange(3)),
                                    ("depth", "m", 5.0 + 10 * np.arange(2)),
                                    ("time", "days since 2000-01-01", 1.0 + np.arange(2))):
            var = ds.createVariable(axis, "f8", (axis,))
            var.units = units
            var[:] = values
        var = ds.createVariable(name, "f4", ("time", "depth", "lat", "lon"))
        var.standard_name = std
        var.units = "m s-1"
        var[:] = np.full((2, 2, 3, 4), 0.25 if name == "u" else -0.5, dtype=np.float32)
    return str(path)


@pytest.mark.parametrize("which", ["u", "v"])
def test_a_cut_file_of_a_pair_is_refused_as_truncated(tmp_path, which):
    """u and v in two files: the pair's files get the same length check as a single file
    (a cut one is refused as truncated, not paired with zeros nor refused as unpaired)."""
    u = write_component(tmp_path / "u.nc", "u", "eastward_sea_water_velocity")
    v = write_component(tmp_path / "v.nc", "v", "northward_sea_water_velocity")
    target = u if which == "u" else v
    with open(target, "rb") as fh:
        data = fh.read()
    with open(target, "wb") as fh:
        fh.write(data[:-40])
    with pytest.raises(InputFileError, match=rf"{which}\.nc: truncated: \d+ bytes, but its "
                                             r"classic \(CDF-1\) header requires \d+"):
        open_current_files([u, v])
    with pytest.raises(InputFileError, match=r"truncated"):
        open_current_files([], options=ReaderOptions(u_file=[u], v_file=[v]))
