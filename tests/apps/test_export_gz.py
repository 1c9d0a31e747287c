"""``ocean-current export-gz`` (issue 21, part 5): the CSV and SDF read back by a parser written
from gz-sim's loader as its sources say, not from the exporter:

* gz-common ``CSVStreams.cc`` (Unix dialect: ``,`` and ``\\n``, nothing trimmed),
  ``DataFrame.hh`` (the header's first row, columns found by exact name, every other column a
  data field), ``IOBase.hh`` (``istream >> double``: ``nan``/``inf`` are not numbers);
* gz-math ``detail/AxisIndex.hh`` (an axis is a map over exact doubles),
  ``VolumetricGridLookupField.hh`` (one time's grid is the tensor product of its axes; a
  missing node is a hole read as 0), ``TimeVaryingVolumetricGridLookupField.hh`` (one slice
  without ``<ignore_time>`` gives nothing);
* gz-sim ``EnvironmentPreload.cc`` (``<dimensions>``, ``<space reference units>``),
  ``Util.cc`` (spherical needs ``<spherical_coordinates>``), ``Hydrodynamics.cc``
  (``lookup_current_x/y/z`` name data columns).

Then the written grid, interpolated trilinearly (scipy) at random points, against the field's
own current there, within the interpolation error bound of the grid's steps.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from cli_helpers import one_line, run_cli
from scipy.interpolate import RegularGridInterpolator

import ocean_current_core as oc
from ocean_current_core.apps import cli
from ocean_current_core.geodesy import offset_to_geographic
from ocean_current_core.times import epoch_seconds, iso_from_epoch

# Inside one 0.5-degree cell of the default grid (nodes at .0 and .5), in open water: the field
# is C2 there (bilinear in lat/lon within a cell, a cubic spline in depth), so the trilinear
# error bound below holds without a kink inside the box.
ORIGIN = (30.25, 125.25)
BOX = "--box=-4000,4000,-3000,3000,10,90"
# C++ istream >> double reads these; the exporter must write nothing else (no nan, inf, space).
NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class Parsed:
    """The CSV as gz-sim's loader would take it, with the SDF that names its columns."""

    def __init__(self, csv_path: str) -> None:
        self.sdf_path = csv_path[:-4] + ".sdf"
        root = ET.parse(self.sdf_path).getroot()
        world = root.find("world")
        assert root.tag == "sdf" and world is not None
        self.world = world
        preload = [p for p in world.iter("plugin")
                   if p.get("name") == "gz::sim::systems::EnvironmentPreload"]
        hydro = [p for p in world.iter("plugin")
                 if p.get("name") == "gz::sim::systems::Hydrodynamics"]
        assert len(preload) == 1 and len(hydro) == 1
        assert preload[0].get("filename") == "gz-sim-environment-preload-system"
        assert hydro[0].get("filename") == "gz-sim-hydrodynamics-system"
        data = preload[0].findtext("data")
        # A relative <data> is taken from the world file's folder (EnvironmentPreload.cc).
        assert data and os.path.join(os.path.dirname(self.sdf_path), data) == csv_path
        dims = preload[0].find("dimensions")
        assert dims is not None
        self.ignore_time = (dims.findtext("ignore_time") or "false").strip() == "true"
        self.time_name = dims.findtext("time") or "t"
        space = dims.find("space")
        assert space is not None
        self.reference = space.get("reference", "global")
        self.units = space.get("units", "radians")
        self.space_names = [space.findtext(k) or k for k in ("x", "y", "z")]
        self.current_names = [hydro[0].findtext(f"lookup_current_{k}") for k in "xyz"]
        sc = world.find("spherical_coordinates")
        self.origin = None if sc is None else (float(sc.findtext("latitude_deg") or "nan"),
                                               float(sc.findtext("longitude_deg") or "nan"))
        self.heading = None if sc is None else float(sc.findtext("heading_deg") or "0")
        self.orientation = None if sc is None else sc.findtext("world_frame_orientation")
        with open(csv_path, "rb") as f:
            raw = f.read()
        # CSVStreams.cc: rows end at '\n' only; a '\r' would stay in the last field's text,
        # a blank line is a row of one empty field.
        assert b"\r" not in raw and raw.endswith(b"\n") and b"\n\n" not in raw
        lines = raw.decode("ascii").split("\n")[:-1]
        assert '"' not in raw.decode("ascii"), "no quoting: gz's dialect would unquote"
        self.header = lines[0].split(",")
        assert len(set(self.header)) == len(self.header)
        # DataFrame.hh: the time and space columns by exact name; every other one is data.
        index = {name: self.header.index(name) for name in (self.time_name, *self.space_names)}
        data_columns = [n for n in self.header if n not in index]
        assert set(data_columns) == set(self.current_names), (data_columns, self.current_names)
        # The order: t, then the space columns, then the current columns.
        assert self.header == [self.time_name, *self.space_names, *self.current_names]
        rows = [ln.split(",") for ln in lines[1:]]
        assert rows and all(len(r) == len(self.header) for r in rows)
        for r in rows:
            for text in r:
                assert NUMBER.match(text), f"not a number to istream >> double: {text!r}"
        self.texts = [[r[k] for r in rows] for k in range(len(self.header))]
        self.values = np.array([[float(x) for x in r] for r in rows])

    def axis(self, k: int) -> np.ndarray:
        """Column ``k``'s distinct values, ascending; each written with one text only (an
        AxisIndex is a map over exact doubles: two texts of one value would be two nodes,
        and two values must not share one)."""
        by_text = {t: float(t) for t in self.texts[k]}
        assert len(set(by_text.values())) == len(by_text), f"column {k}: a value with 2 texts"
        return np.array(sorted(set(by_text.values())))

    def grid(self) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
        """(t slices, [x, y, z] axes, values (t, x, y, z, current)): checking that each time's
        nodes are the full tensor product of the axes, each node once."""
        ts = self.axis(0)
        axes = [self.axis(k) for k in (1, 2, 3)]
        n = [a.size for a in axes]
        out = np.full((ts.size, *n, 3), np.nan)
        seen = np.zeros((ts.size, *n), dtype=int)
        it = np.searchsorted(ts, self.values[:, 0])
        ix = [np.searchsorted(axes[k], self.values[:, k + 1]) for k in range(3)]
        np.add.at(seen, (it, *ix), 1)
        assert (seen == 1).all(), "a hole or a node twice: gz reads a hole as 0"
        out[(it, *ix)] = self.values[:, 4:7]
        return ts, axes, out


def export(tmp_path, *args: str, name: str = "currents.csv") -> tuple[str, str, Parsed]:
    out = str(tmp_path / name)
    code = cli.main(["export-gz", "--db", DB[0], "--origin-lat", repr(ORIGIN[0]),
                     "--origin-lon", repr(ORIGIN[1]), "--out", out, *args])
    assert code == 0
    return out, out[:-4] + ".sdf", Parsed(out)


DB: list[str] = []


@pytest.fixture(autouse=True)
def _db(default_db_path: str) -> None:
    DB[:] = [default_db_path]


def field_at(parsed: Parsed, instant: str, mode: str, x: np.ndarray, y: np.ndarray,
             z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The field's own current at the CSV's coordinates, placed as the node places a
    vehicle's offset (global) or read at the latitude/longitude itself (spherical)."""
    with oc.open_field(DB[0], instant, time_interpolation=mode) as field:
        if parsed.reference == "global":
            lat, lon = offset_to_geographic(ORIGIN[0], ORIGIN[1], x, y, "spherical")
        else:
            lat, lon = x, y
        return field.velocity(lat, lon, -z)


def check_rules(p: Parsed, reference: str, one_time: bool) -> None:
    assert p.reference == reference
    assert p.origin == ORIGIN and p.heading == 0.0 and p.orientation == "ENU"
    if reference == "spherical":
        assert p.units == "degrees"  # without it, gz reads radians
    # One slice needs <ignore_time> (StepTo gives nothing without a next slice); several don't.
    ts = p.axis(0)
    assert ts[0] == 0.0 and (ts.size == 1) == one_time and p.ignore_time == one_time
    z = p.axis(3)
    assert (z < 0).all(), "z/altitude up: negative under water"
    if reference == "global":
        x, y = p.axis(1), p.axis(2)
        assert (x[0], x[-1], y[0], y[-1]) == (-4000.0, 4000.0, -3000.0, 3000.0)
    else:
        lat, lon = p.axis(1), p.axis(2)
        assert abs(lat.mean() - ORIGIN[0]) < 0.01 and abs(lon.mean() - ORIGIN[1]) < 0.01
    assert (z[0], z[-1]) == (-90.0, -10.0)
    assert (p.values[:, 6] == 0.0).all()  # no vertical current in the data


def trilinear_bound(p: Parsed, axes: list[np.ndarray], instant: str, mode: str) -> np.ndarray:
    """The interpolation error bound of the grid's steps, per component: for f in C2 over a
    cell, |f - I f| <= sum_i h_i^2 / 8 * max |d2f/dx_i2| (trilinear = linear along each axis
    in turn; each step adds at most h^2/8 max|f''|). The curvature's max is measured as the
    field's second differences on a grid 4 times finer than the export's (a second difference
    is f'' at a point between, so never above the max), doubled for what sampling can miss."""
    h = [float(a[1] - a[0]) for a in axes]
    fine = [np.linspace(a[0], a[-1], 4 * (a.size - 1) + 1) for a in axes]
    g = np.meshgrid(*fine, indexing="ij")
    u, v = field_at(p, instant, mode, g[0].ravel(), g[1].ravel(), g[2].ravel())
    bound = np.zeros(2)
    for c, comp in enumerate((u, v)):
        f = comp.reshape(g[0].shape)
        for k in range(3):
            d = (fine[k][1] - fine[k][0])
            second = np.diff(f, 2, axis=k) / d ** 2
            bound[c] += h[k] ** 2 / 8.0 * 2.0 * float(np.max(np.abs(second)))
    return bound


@pytest.mark.parametrize("reference", ["global", "spherical"])
def test_one_time_follows_the_loader_and_interpolates_to_the_field(tmp_path, reference,
                                                                   capsys):
    _, _, p = export(tmp_path, BOX, "--step-m", "1000", "--step-z-m", "10", "--reference",
                     reference, "--time", "2020-02-15")
    printed = capsys.readouterr().out
    check_rules(p, reference, one_time=True)
    ts, axes, values = p.grid()
    rows = int(np.prod([a.size for a in axes]))
    assert f"{rows} rows" in printed and f"invalid nodes (land or below the seabed): 0 of " \
        f"{rows}" in printed
    instant = "2020-02-15T00:00:00Z"
    # At the nodes: the field's own values, exactly (each written as its repr).
    g = np.meshgrid(*axes, indexing="ij")
    u, v = field_at(p, instant, "none", g[0].ravel(), g[1].ravel(), g[2].ravel())
    np.testing.assert_array_equal(values[0, ..., 0].ravel(), u)
    np.testing.assert_array_equal(values[0, ..., 1].ravel(), v)
    # Between them: trilinear on the parsed axes against the field, within the bound.
    rng = np.random.default_rng(21)
    pts = np.column_stack([rng.uniform(a[0], a[-1], 400) for a in axes])
    fu, fv = field_at(p, instant, "none", pts[:, 0], pts[:, 1], pts[:, 2])
    bound = trilinear_bound(p, axes, instant, "none")
    for c, f in enumerate((fu, fv)):
        lin = RegularGridInterpolator(axes, values[0, ..., c])(pts)
        err = np.max(np.abs(lin - f))
        assert err <= bound[c] + 1e-12, (reference, c, err, bound[c])
        assert bound[c] < 0.01 * np.max(np.abs(f))  # the bound means something here


def test_a_time_range_with_a_step(tmp_path):
    _, _, p = export(tmp_path, BOX, "--step-m", "2000", "--step-z-m", "20", "--time",
                     "2020-01-20", "--end", "2020-01-21T06:00:00Z", "--time-step-s", "36000")
    check_rules(p, "global", one_time=False)
    ts, axes, values = p.grid()
    # Every 10 h from 0, the last slice at the range's end (30 h).
    assert ts.tolist() == [0.0, 36000.0, 72000.0, 108000.0]
    g = np.meshgrid(*axes, indexing="ij")
    start = epoch_seconds("2020-01-20T00:00:00Z")
    for k, t in enumerate(ts):
        u, v = field_at(p, iso_from_epoch(start + t), "linear", g[0].ravel(), g[1].ravel(),
                        g[2].ravel())
        np.testing.assert_array_equal(values[k, ..., 0].ravel(), u)
        np.testing.assert_array_equal(values[k, ..., 1].ravel(), v)
    assert not np.array_equal(values[0], values[-1])  # the current moves with time


def test_invalid_nodes_are_counted_and_filled(tmp_path, capsys):
    """A shelf column 20 m deep (lat 1 S, lon 141 E): nodes below the seabed are written as 0
    or as the nearest water node's value, and counted."""
    args = ["--db", DB[0], "--origin-lat", "-1.0", "--origin-lon", "141.0",
            "--box=-2000,2000,-2000,2000,0,60", "--step-m", "1000", "--step-z-m", "10"]
    outs = {}
    for fill in ("zero", "nearest"):
        out = str(tmp_path / f"{fill}.csv")
        assert cli.main(["export-gz", *args, "--fill", fill, "--out", out]) == 0
        printed = capsys.readouterr().out
        outs[fill] = Parsed(out).grid()[2][0]
        with oc.open_field(DB[0]) as field:
            ax = Parsed(out).grid()[1]
            g = np.meshgrid(*ax, indexing="ij")
            lat, lon = offset_to_geographic(-1.0, 141.0, g[0], g[1], "spherical")
            u, _ = field.velocity(lat.ravel(), lon.ravel(), -g[2].ravel())
        bad = ~np.isfinite(u.reshape(g[0].shape))
        assert 0 < bad.sum() < bad.size
        assert f"invalid nodes (land or below the seabed): {int(bad.sum())} of {bad.size}" \
            in printed
    zero, nearest = outs["zero"], outs["nearest"]
    assert (zero[bad] == 0.0).all() and (nearest[~bad] == zero[~bad]).all()
    # Each filled node holds a value of a valid node (the nearest), never 0 or invented.
    water = set(map(tuple, nearest[~bad][:, :2].tolist()))
    assert all(tuple(x) in water for x in nearest[bad][:, :2].tolist())


BAD = [
    (["--box=-2000,2000,-2000,2000,0,60", "--origin-lat", "60"], r"--box reaches latitudes .*"
     r"outside the data .*9\.5 S \.\. 51\.5 N"),
    (["--box=-2000,2000,-2000,2000,0,6000"], r"--box reaches depth 6000 m, outside the data"),
    (["--max-rows", "100"], r"the export would be \d+ rows .* over --max-rows 100"),
    # Refused from the axes' lengths, before any node is made (4e6 x 4e6 x 9e4 here).
    (["--step-m", "0.001"], r"the export would be \d+ rows .* over --max-rows 1000000"),
    (["--end", "2020-04-01", "--time-step-s", "3600"], r"--end 2020-04-01 is after the last "
     r"snapshot \(2020-03-15T00:00:00Z\)"),
    (["--end", "2020-03-15", "--time-step-s", "1"], r"5184001 time slices alone"),
    (["--step-m", "0"], r"--step-m must be a positive number of metres \(got 0\.0\)"),
    (["--step-z-m", "0"], r"--step-z-m must be a positive number of metres"),
    (["--end", "2020-01-20", "--time-step-s", "0"], r"--time-step-s must be a positive"),
    (["--reference", "ecef"], r"--reference 'ecef' is not known: give global or spherical"),
    (["--fill", "mean"], r"--fill 'mean' is not known: give zero or nearest"),
    (["--end", "2020-01-20"], r"a time range needs both --end and --time-step-s"),
    (["--box=1,2,3"], r"--box '1,2,3': give six numbers"),
]


@pytest.mark.parametrize("extra,pattern", BAD, ids=[b[1][:30] for b in BAD])
def test_bad_input_is_refused_in_one_line_and_nothing_is_written(tmp_path, capsys, extra,
                                                                 pattern):
    out = tmp_path / "currents.csv"
    base = {"--origin-lat": "30.25", "--box": "--box=-5000,5000,-5000,5000,10,100",
            "--step-m": "1000"}
    args = ["export-gz", "--db", DB[0], "--origin-lon", "125.25", "--out", str(out)]
    given = {a.split("=")[0] for a in extra}
    for k, v in base.items():
        if k not in given:
            args += [v] if k == "--box" else [k, v]
    code = cli.main(args + extra)
    err = capsys.readouterr().err
    assert code == 2
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and re.search(pattern, lines[0]), err
    assert os.listdir(tmp_path) == [], "nothing written"


@pytest.mark.slow  # a real process, as a user runs it
def test_the_command_as_a_user_runs_it(tmp_path):
    out = tmp_path / "currents.csv"
    proc = run_cli("export-gz", "--db", DB[0], "--origin-lat", "30.25", "--origin-lon",
                   "125.25", "--box", BOX.split("=", 1)[1],  # a leading minus, as typed
                   "--step-m", "2000", "--step-z-m", "20", "--reference", "spherical",
                   "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"wrote {out}: ") and "written as 0 (--fill zero)" in \
        proc.stdout
    p = Parsed(str(out))
    check_rules(p, "spherical", one_time=True)
    p.grid()
    refused = run_cli("export-gz", "--db", DB[0], "--origin-lat", "30.25", "--origin-lon",
                      "125.25", BOX, "--step-m", "0", "--out", str(tmp_path / "x.csv"))
    one_line(refused, r"--step-m must be a positive number of metres")
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "x.sdf").exists()
    assert math.isfinite(p.values[:, 4:6].sum())
