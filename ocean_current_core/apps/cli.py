"""``ocean-current``: the core's command line (ingest, catalog, query, validate, report, ...);
the benchmarks are ``benchmarks/`` of the checkout (``make bench``), not sub-commands."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import sys
from typing import TYPE_CHECKING, Any, NoReturn
from collections.abc import Callable, Iterator, Sequence

from ..errors import InvalidQueryError
from ..interpolation import Method, parse_method
from .status import PROG, invalid_points_status, run_main
from .status import count as _count

if TYPE_CHECKING:
    from ..archive import ZarrArchive
    from ..entry import Field
    from ..layered import LayeredField
    from ..readers import ReaderOptions
    from ..sources import Source
    from ..store import CurrentDatabase


def _method(text: str) -> Method:
    """An argparse type: the method named (refused in one line naming the methods; an
    OceanCurrentError, which argparse passes on, so the message is the library's own)."""
    return parse_method(text)


def _gz_reference(text: str) -> str:
    """An argparse type: an export-gz reference (refused in one line naming the known)."""
    from .export_gz import parse_reference
    return parse_reference(text)


def _gz_fill(text: str) -> str:
    """An argparse type: an export-gz fill (refused in one line naming the known)."""
    from .export_gz import parse_fill
    return parse_fill(text)


def _geodesy(text: str) -> str:
    """An argparse type: a geodesy model (refused in one line naming the known)."""
    from ..geodesy import GEODESY_MODELS
    if text not in GEODESY_MODELS:
        raise InvalidQueryError(f"--geodesy {text!r} is not known: give "
                                f"{' or '.join(GEODESY_MODELS)}")
    return text


def _time_interpolation(text: str) -> str:
    """An argparse type: none or linear (refused in one line)."""
    if text not in ("none", "linear"):
        raise InvalidQueryError(f"--time-interpolation {text!r} is not known: give none or "
                                "linear")
    return text


def _methods(text: str, option: str) -> list[Method]:
    """A comma-separated list of methods, each known and none twice."""
    methods = [parse_method(m.strip()) for m in text.split(",")]
    twice = sorted({m for m in methods if methods.count(m) > 1})
    if twice:
        raise_usage(f"{option} names {', '.join(twice)} more than once")
    return methods


def _inward(x: float, up: bool, decimals: int = 6) -> str:
    """A bound rounded inwards to ``decimals``, so that the printed bound is inside the data."""
    scale = 10 ** decimals
    y = (math.ceil(x * scale - 1e-9) if up else math.floor(x * scale + 1e-9)) / scale
    text = f"{y:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _add_reader_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("variable mapping (when names and attributes do not tell)")
    g.add_argument("--u-var", help="eastward velocity variable (default: by CF standard_name, "
                   "then product names)")
    g.add_argument("--v-var", help="northward velocity variable (default: as --u-var)")
    g.add_argument("--lon-var", help="longitude coordinate variable, 1-D or a regular 2-D one "
                   "(default: from the velocity's dimensions)")
    g.add_argument("--lat-var", help="latitude coordinate variable (default: as --lon-var)")
    g.add_argument("--depth-var", help="depth coordinate variable (default: as --lon-var)")
    g.add_argument("--time-var", help="time coordinate variable (default: as --lon-var)")
    g.add_argument("--time", help="snapshot time (ISO 8601) of a file with no usable time "
                   "coordinate (default: the file's own times; refused when it has them)")
    g.add_argument("--units", help="velocity unit, overriding the variables' units attribute "
                   "(default: the attribute)")
    g.add_argument("--u-file", action="append", metavar="F", help="a file holding the eastward "
                   "component, paired with the --v-file given with it (repeatable, in order; "
                   "default: files holding one component each are paired by grid, levels and "
                   "times)")
    g.add_argument("--v-file", action="append", metavar="G", help="the file holding the "
                   "northward component that goes with the --u-file before it (default: "
                   "none; required with each --u-file)")
    g.add_argument("--time-source", choices=("axis", "date"), help="where a HYCOM time axis "
                   "(MT) and its Date variable disagree: which one gives the times (default: "
                   "refused when they disagree by more than a second)")
    g.add_argument("--crs", help="the CRS of a projected grid, over what the file says: an "
                   "EPSG code, PROJ string or WKT (default: the file's grid_mapping, its earth "
                   "figure completed from crs_wkt or a proj4 attribute)")
    g = p.add_argument_group("ROMS/CROCO native output (C-grid, s-levels)")
    g.add_argument("--grid", help="the model's grid file, where the history file lacks the "
                   "positions, masks, angle or h (CROCO); it must describe the same grid "
                   "(default: none, the history file's own)")
    g.add_argument("--time-origin", help="the date (ISO 8601) a model time without a reference "
                   "date counts from (CROCO's 'second since initialization'; default: "
                   "none, refused without it)")


# The reader options of _add_reader_options, as the fields of the readers' ReaderOptions: what
# ingest and inspect both pass on (one list, so that inspect reads a file as ingest does).
READER_OPTIONS = ("u_var", "v_var", "lon_var", "lat_var", "depth_var", "time_var", "time",
                  "units", "grid", "time_origin", "u_file", "v_file", "time_source", "crs")


def _reader_options(a: argparse.Namespace) -> ReaderOptions:
    """The reader options given on the command line, as the readers take them."""
    from ..readers import ReaderOptions  # here: the readers load netCDF4, which query needs not

    return ReaderOptions(**{k: getattr(a, k) for k in READER_OPTIONS})


def cmd_ingest(a: argparse.Namespace) -> int:
    from ..archive import is_archive
    from ..store import CurrentDatabase, check_database_path

    opts = _reader_options(a)
    _refuse_url(a.db, "ingest into")
    if not a.files and not a.u_file:
        raise_usage("give the files to ingest (FILE ..., or --u-file F --v-file G)")
    if not os.path.isdir(a.db):
        check_database_path(a.db)
    new = not os.path.exists(a.db)
    archive = is_archive(a.db) or (new and (a.format == "zarr" or
                                           (a.format is None and a.db.endswith(".zarr"))))
    if a.format == "sqlite" and is_archive(a.db):
        raise_usage(f"--format sqlite, but {a.db} is a Zarr archive")
    if archive:
        return _ingest_archive(a, opts, new)
    if a.format == "zarr" and not new:
        raise_usage(f"--format zarr, but {a.db} is not a Zarr archive")
    try:
        with CurrentDatabase(a.db, create=True) as db:
            results = db.ingest(a.files, replace=a.replace,
                                progress=None if a.quiet else _progress, options=opts)
    except BaseException:
        if new:  # a failed first ingest leaves no empty database behind
            for suffix in ("", "-wal", "-shm"):
                if os.path.exists(a.db + suffix):
                    os.remove(a.db + suffix)
        raise
    for r in results:
        extra = f", replaced {len(r.replaced)}" if r.replaced else ""
        print(f"ingested {r.file}: {len(r.times)} snapshot(s), {r.rows} rows{extra}")
    return 0


def cmd_inspect(a: argparse.Namespace) -> int:
    from .inspect import format_text, inspect_files

    opts = _reader_options(a)
    if not a.files and not a.u_file:
        raise_usage("give the files to inspect (FILE ..., or --u-file F --v-file G)")
    records = inspect_files(a.files, opts)
    print(json.dumps(records, indent=2) if a.json else format_text(records))
    refused = [r for r in records if not r["taken"]]
    if refused:
        what = "source(s)" if any("files" in r for r in records) else "file(s)"  # pairs
        print(f"{PROG}: error: {len(refused)} of {len(records)} {what} would be refused; "
              f"first: {refused[0]['refused']}", file=sys.stderr)
        return 2
    return 0


def _ingest_archive(a: argparse.Namespace, opts: ReaderOptions, new: bool) -> int:
    from ..archive import ZarrArchive

    if a.tile < 1:
        raise_usage(f"--tile must be at least 1 (got {a.tile})")
    # A failed first ingest leaves no archive behind: the writer removes what it made, under
    # the writer lock (not here: another writer may have made the archive meanwhile).
    written = ZarrArchive.ingest(a.db, a.files, replace=a.replace, tile=a.tile,
                                 progress=None if a.quiet else _progress,
                                 lock_wait=_lock_wait(a), options=opts)
    print(f"ingested {len(a.files) + 2 * len(a.u_file or [])} file(s) into the archive "
          f"{a.db}: {len(written)} "
          "snapshot(s)")
    return 0


def _refuse_url(path: str, what: str) -> None:
    from ..source import is_url

    if is_url(path):
        raise_usage(f"--db {path}: a database or archive over HTTP is read-only; cannot "
                    f"{what} it (give a local path)")


def _lock_wait(a: argparse.Namespace) -> float:
    wait = getattr(a, "lock_wait", None)
    if wait is None:
        from ..archive.lock import DEFAULT_WAIT_S
        return DEFAULT_WAIT_S
    if not (math.isfinite(wait) and wait >= 0):
        raise_usage(f"--lock-wait must be a number of seconds, 0 or more (got {wait})")
    return float(wait)


def _writable_store(a: argparse.Namespace, what: str) -> str:
    """The store at --db for a data-management command: an archive (by content) or the SQLite
    database (it must exist)."""
    from ..sources import is_project_archive, probe

    _refuse_url(a.db, what)
    found = probe(a.db)
    if found.zarr:
        if not is_project_archive(found):
            raise_usage(f"--db {a.db}: a published Zarr store, read-only here; cannot {what} it")
        return "archive"
    if found.kind == "directory":
        raise_usage(f"--db {a.db}: a directory that is not a Zarr archive (no zarr.json)")
    return "sqlite"


def cmd_delete(a: argparse.Namespace) -> int:
    from ..archive import ZarrArchive
    from ..store import CurrentDatabase

    if _writable_store(a, "delete from") == "archive":
        removed = ZarrArchive.delete(a.db, a.time, lock_wait=_lock_wait(a))
        print(f"deleted snapshot {removed} from the archive {a.db} (its space is given back "
              f"by 'ocean-current compact --db {a.db}')")
        return 0
    with CurrentDatabase(a.db) as db:
        removed = db.delete(a.time)
    print(f"deleted snapshot {removed} from {a.db} (its space is given back by "
          f"'ocean-current compact --db {a.db}')")
    return 0


def cmd_compact(a: argparse.Namespace) -> int:
    from ..archive import ZarrArchive
    from ..store import CurrentDatabase

    if _writable_store(a, "compact") == "archive":
        r = ZarrArchive.compact(a.db, lock_wait=_lock_wait(a))
        what = f"{r['slots_dropped']} dead slot(s) dropped" if r["slots_dropped"] else \
            "nothing to drop, already compact"
    else:
        with CurrentDatabase(a.db) as db:
            r = db.compact()
        what = f"VACUUM, {r['free_pages']} free page(s) before"
    print(f"compacted {a.db}: {what}; {r['bytes_before']} -> {r['bytes_after']} bytes")
    return 0


def _source(path: str) -> Source:
    from ..sources import open_source
    return open_source(path)


def _each_db(a: argparse.Namespace, command: Callable[[argparse.Namespace], int]) -> int:
    """A listing command on each of several stores in turn (JSON: a list, one per store)."""
    import contextlib
    import io

    outputs = []
    for path in a.dbs:
        one = argparse.Namespace(**{**vars(a), "db": path, "dbs": [path]})
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            command(one)
        outputs.append(buf.getvalue())
    if a.json:
        print(json.dumps([json.loads(o) for o in outputs], indent=2))
    else:
        for k, (path, o) in enumerate(zip(a.dbs, outputs)):
            print(f"--db {path} (source {k + 1} of {len(a.dbs)})")
            print(o, end="")
    return 0


def _listed(db: Source, command: str) -> CurrentDatabase | ZarrArchive:
    """The store of a listing command: the SQLite database or the project's archive; a
    published Zarr store (no catalog of its own) is refused in one line."""
    from ..archive.arco import ArcoArchive

    if isinstance(db, ArcoArchive):
        raise_usage(f"--db {db.name}: a published Zarr store; {command} lists the project's "
                    "stores only (an SQLite database or its Zarr archive), query it directly")
    return db


def cmd_months(a: argparse.Namespace) -> int:
    from .positions import axes_label

    if len(getattr(a, "dbs", [a.db])) > 1:
        return _each_db(a, cmd_months)
    with _source(a.db) as db:
        db = _listed(db, "months")
        months = db.months()
        grids = {s["name"]: s.get("grid") for s in db.info()["sources"]} if months and \
            not a.json else {}
    if a.json:
        print(json.dumps(months, indent=2))
    else:
        if not months:
            print(f"{a.db}: no snapshots")
        for m in months:
            tag = "  [synthetic]" if m["synthetic"] else ""
            nz, ny, nx = m["shape"]
            print(f"{m['time']}  {m['valid_cells']:>9} cells  grid {nx}x{ny}x{nz} "
                  f"({axes_label(grids.get(m['source']))})  {m['source']}{tag}")
    return 0


def cmd_info(a: argparse.Namespace) -> int:
    if len(getattr(a, "dbs", [a.db])) > 1:
        return _each_db(a, cmd_info)
    with _source(a.db) as db:
        info = _listed(db, "info").info()
    if a.json:
        print(json.dumps(info, indent=2))
        return 0
    from .positions import axes_label, labelled
    print(f"database        {info['database']} ({info['size_bytes'] / 1e6:.1f} MB, "
          f"schema {info['schema_version']})")
    print(f"snapshots       {info['snapshots']}  ({info['first']} .. {info['last']})")
    print(f"rows            {info['rows']}")
    if info["rows"]:
        # Rounded inwards: a bound typed back as printed is inside the data.
        of = info.get("depth_range_of", "levels")
        for label, key, axis in (("longitude", "lon_range", "lon"),
                                 ("latitude", "lat_range", "lat"), ("depth", "depth_range_m", "")):
            lo, hi = info[key]
            if axis:  # 35.87 S, 139 W: the hemisphere, not a sign
                print(f"{label:<16}{labelled(_inward(lo, True), axis)} .. "
                      f"{labelled(_inward(hi, False), axis)}")
            else:
                unit = "m (shallowest .. deepest valid level)" if of == "valid cells" \
                    else "m (the grid's levels)"
                print(f"{label:<16}{_inward(lo, True)} .. {_inward(hi, False)} {unit}")
        levels = info.get("level_range_m")
        if of == "valid cells" and levels and levels[1] is not None and \
                levels[1] > info["depth_range_m"][1]:
            print(f"{'levels':<16}{_inward(levels[0], True)} .. {_inward(levels[1], False)} m "
                  "(the grid's; the deeper ones hold no valid data)")
    for s in info["sources"]:
        g = s["grid"]
        tag = "  SYNTHETIC" if s["synthetic"] else ""
        print(f"source          {s['name']}{tag}: {s['snapshots']} snapshot(s), "
              f"{'/'.join(s['variables'])} [{'/'.join(s['units'])}], grid "
              f"{g['lon']['n']}x{g['lat']['n']}x{g['depth']['n']} ({axes_label(g)}), "
              f"sha256 {s['sha256'][:12]}")
    return 0


class _Sources:
    """Several open stores, closed together."""

    def __init__(self, paths: list[str]) -> None:
        self.items: list = []
        try:
            for p in paths:
                self.items.append(_source(p))
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for s in self.items:
            s.close()


def _field(a: argparse.Namespace) -> tuple[Field | _Sources, Field | LayeredField]:
    from ..entry import open_field

    dbs = getattr(a, "dbs", [a.db])
    if len(dbs) > 1:  # several products on purpose: the first with valid data answers
        from ..layered import check_distinct, layered_field
        check_distinct(dbs)
        sources = _Sources(dbs)
        try:
            layered = layered_field(sources.items, a.time,
                                    time_interpolation=a.time_interpolation)
            layered.prepare(a.method)
        except BaseException:
            sources.close()
            raise
        return sources, layered
    # The one door: whole on the SQLite store, on an archive only the tiles the points need.
    # One point fits only its cell's columns (on demand: 0.2 s less on the regional grid); a
    # file of points is a stream, which the precomputed table serves fastest (docs/batch.md).
    field = open_field(a.db, a.time, time_interpolation=a.time_interpolation, method=a.method,
                       on_demand=getattr(a, "points", None) is None)
    try:
        field.prepare()  # a damaged snapshot is an error of the command, not of a point
    except BaseException:
        field.close()
        raise
    return field, field


def cmd_query(a: argparse.Namespace) -> int:
    from ..geodesy import offset_to_geographic
    from .positions import position
    from .query import query_point, read_points

    origin = _query_origin(a)
    db, field = _field(a)
    if a.points:
        lat, lon, depth, east, north = read_points(a.points, origin, a.geodesy)
        records = []
        for k in range(lat.size):
            rec = query_point(field, float(lat[k]), float(lon[k]), float(depth[k]), a.method)
            if east is not None and north is not None:
                rec["east"], rec["north"] = float(east[k]), float(north[k])
            records.append(rec)
    else:
        if a.depth is None:
            raise_usage("--depth is required")
        if a.lat is not None and a.lon is not None:
            lat, lon = a.lat, a.lon
        elif origin is not None and a.east is not None and a.north is not None:
            lat, lon = offset_to_geographic(origin[0], origin[1], a.east, a.north, a.geodesy)
        else:
            raise_usage("give --lat and --lon, or --origin-lat --origin-lon --east --north, "
                        "or --points FILE.csv")
        records = [query_point(field, lat, lon, a.depth, a.method)]
        if origin is not None and a.east is not None:
            records[0]["east"], records[0]["north"] = a.east, a.north
    if a.json:
        print(json.dumps(records if a.points else records[0], indent=2))
    else:
        for r in records:
            where = f"{position(r['lat'], r['lon'])} {r['depth']:.6g} m"
            if r["valid"]:
                answered = f", from {r['source']}" if len(getattr(a, "dbs", ())) > 1 else ""
                print(f"{where}  u {r['u']:+.4f} v {r['v']:+.4f} m/s  speed {r['speed']:.4f} "
                      f"m/s  towards {r['direction_deg']:.1f} deg  ({r['method']}, "
                      f"{r['time']}{answered})")
            else:
                print(f"{where}  invalid: {r['reason']}")
    db.close()
    invalid = [r for r in records if not r["valid"]]
    return invalid_points_status(len(records), len(invalid),
                                 invalid[0]["reason"] if invalid else None)


def raise_usage(message: str) -> NoReturn:
    raise InvalidQueryError(message)


def _query_origin(a: argparse.Namespace) -> tuple[float, float] | None:
    """The deployment point, after refusing combinations of options of which one would be
    silently ignored."""
    given = {name: getattr(a, name.replace("-", "_")) is not None
             for name in ("lat", "lon", "origin-lat", "origin-lon", "east", "north", "depth")}
    if a.points:
        ignored = [n for n in ("lat", "lon", "east", "north", "depth") if given[n]]
        if ignored:
            raise_usage(f"--points takes its positions and depths from the file; "
                        f"--{', --'.join(ignored)} would be ignored: leave them out")
    elif (given["lat"] or given["lon"]) and (given["east"] or given["north"]):
        raise_usage("give either --lat/--lon or --east/--north (with --origin-lat/--origin-lon),"
                    " not both")
    elif given["lat"] or given["lon"]:
        if given["origin-lat"] or given["origin-lon"]:
            raise_usage("--origin-lat/--origin-lon go with --east/--north, not with --lat/--lon")
    if given["origin-lat"] != given["origin-lon"]:
        raise_usage("give both --origin-lat and --origin-lon")
    if (given["east"] or given["north"]) and not given["origin-lat"]:
        raise_usage("--east/--north are metres from the deployment point: give --origin-lat "
                    "and --origin-lon")
    return (a.origin_lat, a.origin_lon) if given["origin-lat"] else None


def cmd_validate(a: argparse.Namespace) -> int:
    from .validation import format_table, public, validate_snapshot, write_outputs

    from ..interpolation import METHODS
    from .regions import load
    methods = _methods(a.methods, "--methods") if a.methods else METHODS
    with _source(a.db) as db:
        snap = load(db, a.time, a.box, a.cache_mb * 2 ** 20)
    result = validate_snapshot(snap, methods,
                               progress=None if a.json else _progress)
    if a.out:
        from .outputs import staged_dir
        with staged_dir(a.out) as stage:  # written aside, renamed: never half there
            write_outputs(result, stage)
    if a.json:
        print(json.dumps(public(result), indent=2))
    else:
        print(format_table(result))
    return 0


def cmd_float(a: argparse.Namespace) -> int:
    from ..floatsim import check_dt, load_parameters
    from ..interpolation import METHODS
    from .float_run import run_float
    from .positions import position

    if a.ensemble is not None:
        from .batch_cmd import cmd_ensemble
        return cmd_ensemble(a, _methods(a.methods, "--methods") if a.methods else [Method.SPLINE])
    lone = [f"--{n.replace('_', '-')}" for n in ("spread_m", "seed", "workers", "scheduler")
            if getattr(a, n) is not None]
    if lone:
        raise_usage(f"{', '.join(lone)} go(es) with --ensemble N")
    methods = _methods(a.methods, "--methods") if a.methods else list(METHODS)
    check_dt(a.dt)
    params = load_parameters(a.config)
    from .outputs import staged_dir
    with _source(a.db) as db, staged_dir(a.out) as stage:  # written aside, renamed
        s = run_float(db, a.time, (a.origin_lat, a.origin_lon), a.cycles, methods, stage,
                      params, dt=a.dt, time_interpolation=a.time_interpolation,
                      geodesy=a.geodesy, progress=_progress)
    for note in s["parameter_notes"]:
        print(f"note: {note}; using {s['effective_mass_kg']:.3f} kg")
    print(f"dive depth: {s['dive_depth_rule']}")
    unfinished = []
    for m, e in s["methods"].items():
        last = e["cycle_ends"][-1] if e["cycle_ends"] else None
        where = f"ends at {position(last[2], last[3])} after {last[1] / 3600:.2f} h" \
            if last else "no cycle completed"
        print(f"{m:10s} {where}{'; ' + e['stopped'] if e['stopped'] else ''}")
        if e["stopped"] or len(e["cycle_ends"]) < a.cycles:
            unfinished.append(m)
    if s["separations"]:
        print("separation between methods at the end of each cycle (m):")
        for sep in s["separations"]:
            print(f"  {sep['a']:>9s} - {sep['b']:<9s} cycle {sep['cycle']}: "
                  f"{sep['separation_m']:10.1f}")
    print(f"wrote {a.out}: float_<method>.csv, float_3d.png, float_plan.png, float_summary.json")
    if unfinished:
        first = s["methods"][unfinished[0]]["stopped"] or "no cycle completed"
        print(f"{PROG}: {len(unfinished)} of {len(methods)} float(s) did not complete "
              f"{a.cycles} cycle(s) ({', '.join(unfinished)}); first: {first}", file=sys.stderr)
        return 3
    return 0


def cmd_report(a: argparse.Namespace) -> int:
    from .report import write_report

    point = None
    if a.point:
        try:
            lat, lon = (float(x) for x in a.point.split(","))
        except ValueError:
            raise_usage(f"--point {a.point!r}: expected LAT,LON in degrees")
        point = (lat, lon)
    from .outputs import staged_dir
    from .regions import load
    with _source(a.db) as db:
        snap = load(db, a.time, a.box, a.cache_mb * 2 ** 20)
        with staged_dir(a.out) as stage:  # written aside, renamed: never half a report
            r = write_report(db, a.time, stage, point, bench_points=a.bench_points,
                             float_cycles=a.float_cycles, progress=_progress, snapshot=snap)
    index = os.path.join(a.out, "index.html")
    print(f"report written to {index} ({len(r['figures'])} figures, {r['seconds']:.0f} s)")
    for what in r["left_out"]:
        print(f"  left out or incomplete: {what}")
    if r["incomplete_floats"]:  # the report is there, but its floats did not run: not a success
        names = ", ".join(m for m, _ in r["incomplete_floats"])
        print(f"{PROG}: {len(r['incomplete_floats'])} of the report's float(s) did not complete "
              f"{a.float_cycles} cycle(s) ({names}); first: {r['incomplete_floats'][0][1]}",
              file=sys.stderr)
        return 3
    return 0


# The commands that read several stores at once (--db A --db B: in priority order).
SEVERAL_DBS = ("query", "batch", "info", "months")


def _add_db(s: argparse.ArgumentParser, what: str = "the current database",
            kinds: str = "an SQLite file, a Zarr archive directory, or an http(s):// URL of "
            "an archive", several: bool = False) -> None:
    more = "; give --db again for more stores, in priority order: the first with valid " \
        "data at a point answers" if several else ""
    s.add_argument("--db", required=True, metavar="DB", action=_Stores,
                   help=f"{what} ({kinds}; required{more})")


class _Stores(argparse.Action):
    """``--db``, repeatable: ``dbs`` every store given, in order; ``db`` the first (so that a
    command reading one store takes ``db`` as it always did)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        namespace.dbs = [*(getattr(namespace, "dbs", None) or []), values]
        setattr(namespace, self.dest, namespace.dbs[0])


def _add_lock_wait(s: argparse.ArgumentParser) -> None:
    from ..archive.lock import DEFAULT_WAIT_S
    s.add_argument("--lock-wait", type=float, metavar="S", help="on an archive: seconds to "
                   "wait for another writer's lock before refusing (default: "
                   f"{DEFAULT_WAIT_S:g})")


def _add_box(s: argparse.ArgumentParser) -> None:
    from ..memory import DEFAULT_CACHE_MB
    s.add_argument("--box", metavar="LAT0,LAT1,LON0,LON1",
                   help="work on this box of the grid only (default: the whole grid, if it "
                   "fits the memory budget)")
    s.add_argument("--cache-mb", type=_count, default=DEFAULT_CACHE_MB,
                   help=f"memory budget in MB for the data worked on (default: "
                   f"{DEFAULT_CACHE_MB})")


def _add_engine(s: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    s.add_argument("--workers", type=_count, help="run the tasks on a local dask cluster of N "
                   "worker processes on 127.0.0.1 (default: this process, no dask)")
    s.add_argument("--scheduler", metavar="ADDRESS", help="run the tasks on the dask cluster "
                   "at ADDRESS, e.g. tcp://host:8786 (default: this process)")


def _add_json(s: argparse.ArgumentParser) -> None:
    s.add_argument("--json", action="store_true",
                   help="print JSON instead of text (default: text)")


def _add_time_options(s: argparse.ArgumentParser) -> None:
    _add_db(s, several=True)
    s.add_argument("--time", help="snapshot (ISO 8601, YYYY-MM-DD or YYYY-MM), or with "
                   "--time-interpolation linear any instant; default: the first snapshot")
    s.add_argument("--time-interpolation", choices=("none", "linear"), default="none",
                   help="linear: blend the two snapshots around --time (default: none)")
    from ..archive.concurrency import DEFAULT_CONCURRENCY, ENV
    s.add_argument("--read-concurrency", type=int, metavar="N", help="on a Zarr archive: "
                   "chunk requests in flight at once, this process's and its local workers' "
                   f"(default: {ENV} or {DEFAULT_CONCURRENCY})")


@contextlib.contextmanager
def _read_concurrency(a: argparse.Namespace) -> Iterator[None]:
    """``--read-concurrency``, checked, as the process's default (:mod:`..archive.concurrency`)
    while the command runs: every store it opens, and the local dask workers it starts, read
    with it (the default before is restored after)."""
    n = getattr(a, "read_concurrency", None)
    if n is None:
        yield
        return
    from ..archive.concurrency import ENV, check_concurrency
    before = os.environ.get(ENV)
    os.environ[ENV] = str(check_concurrency(n, "--read-concurrency"))
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(ENV, None)
        else:
            os.environ[ENV] = before


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__
    from ..interpolation import METHODS as METHOD_NAMES

    p = argparse.ArgumentParser(prog=PROG, description="3-D ocean current field service: "
                                "database, interpolation, validation, report.")
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("ingest", help="ingest gridded u/v NetCDF files into the database")
    _add_db(s, "the database or Zarr archive to write (created if missing)",
            "an SQLite file or a local Zarr archive directory")
    _add_lock_wait(s)
    s.add_argument("--replace", action="store_true",
                   help="replace snapshots already there (default: refuse them)")
    s.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (default: progress)")
    s.add_argument("--format", choices=("sqlite", "zarr"),
                   help="for a new --db: an SQLite file or a Zarr archive (default: zarr for a "
                   "name ending in .zarr, else sqlite); an existing one is known by its content")
    s.add_argument("--tile", type=int, default=64,
                   help="archive tiles: columns per tile along lat and lon, every level "
                   "(default: 64)")
    s.add_argument("files", nargs="*", metavar="FILE", help="NetCDF files (all are validated "
                   "before any is written; files holding one component each are paired)")
    _add_reader_options(s)
    s.set_defaults(func=cmd_ingest)

    s = sub.add_parser("inspect", help="what ingest would take from NetCDF files (reader, "
                       "components, axes, grid, levels, times, validity) or why it would "
                       "refuse them; writes nothing")
    s.add_argument("files", nargs="*", metavar="FILE", help="NetCDF files (files holding one "
                   "component each are paired, as ingest pairs them)")
    _add_json(s)
    _add_reader_options(s)
    s.set_defaults(func=cmd_inspect)

    s = sub.add_parser("months", help="list the snapshots")
    _add_db(s, several=True)
    _add_json(s)
    s.set_defaults(func=cmd_months)

    s = sub.add_parser("info", help="sources, grid, depth range, row counts")
    _add_db(s, several=True)
    _add_json(s)
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("delete", help="remove one snapshot (atomically) from the database or "
                       "archive")
    _add_db(s, "the database or Zarr archive", "an SQLite file or a local Zarr archive "
            "directory")
    s.add_argument("--time", required=True, help="the snapshot (ISO 8601, or a YYYY-MM-DD or "
                   "YYYY-MM that names one snapshot; required)")
    _add_lock_wait(s)
    s.set_defaults(func=cmd_delete)

    s = sub.add_parser("compact", help="give back the space of deleted and replaced "
                       "snapshots (archive: their slots' chunks; SQLite: VACUUM)")
    _add_db(s, "the database or Zarr archive", "an SQLite file or a local Zarr archive "
            "directory")
    _add_lock_wait(s)
    s.set_defaults(func=cmd_compact)

    s = sub.add_parser("query", help="the current at a point, an offset, or a CSV of points")
    _add_time_options(s)
    s.add_argument("--lat", type=float, help="degrees north, with --lon (no default)")
    s.add_argument("--lon", type=float,
                   help="degrees east, -180..180 or 0..360, with --lat (no default)")
    s.add_argument("--origin-lat", type=float,
                   help="deployment point latitude, degrees, with --east/--north (no default)")
    s.add_argument("--origin-lon", type=float,
                   help="deployment point longitude, degrees, with --east/--north (no default)")
    s.add_argument("--east", type=float, help="metres east of the deployment point (no default)")
    s.add_argument("--north", type=float,
                   help="metres north of the deployment point (no default)")
    s.add_argument("--depth", type=float,
                   help="metres, positive down; no default: required unless --points")
    s.add_argument("--points", help="CSV with lat,lon,depth or east,north,depth columns "
                   "(instead of --lat/--lon/--depth; no default)")
    s.add_argument("--method", default="spline", type=_method,
                   help=f"{'|'.join(METHOD_NAMES)} (default: spline)")
    s.add_argument("--geodesy", choices=("spherical", "wgs84"), default="spherical",
                   help="offset -> latitude/longitude (default: spherical, the paper's Eq. 3)")
    _add_json(s)
    s.set_defaults(func=cmd_query)

    s = sub.add_parser("batch", help="the current at millions of points (Parquet or CSV), in "
                       "this process or on dask")
    _add_time_options(s)
    s.add_argument("--points", required=True, help="Parquet (.parquet/.pq) or CSV file: "
                   "lat,lon,depth or east,north,depth columns, optional time (required)")
    s.add_argument("--out", required=True, help="results, .parquet/.pq or .csv: the input's "
                   "columns and rows, then u, v, valid, reason (required)")
    s.add_argument("--method", default="spline", type=_method,
                   help=f"{'|'.join(METHOD_NAMES)} (default: spline)")
    s.add_argument("--origin-lat", type=float,
                   help="deployment point latitude for east/north columns (no default)")
    s.add_argument("--origin-lon", type=float,
                   help="deployment point longitude for east/north columns (no default)")
    s.add_argument("--geodesy", choices=("spherical", "wgs84"), default="spherical",
                   help="offset -> latitude/longitude (default: spherical)")
    s.add_argument("--task-points", type=int, default=200_000,
                   help="most points per task (default: 200000)")
    s.add_argument("--quiet", action="store_true", help="no progress bar (default: a bar on "
                   "runs longer than 2 s)")
    _add_engine(s)
    s.set_defaults(func=lambda a: __import__("ocean_current_core.apps.batch_cmd",
                                             fromlist=["cmd_batch"]).cmd_batch(a))

    s = sub.add_parser("validate", help="node reproduction and hold-out errors per method")
    _add_db(s)
    s.add_argument("--time", help="snapshot; default: the first")
    s.add_argument("--methods", help="comma-separated subset of the methods (default: all five)")
    _add_json(s)
    s.add_argument("--out", help="directory for validation.json and per-point CSVs "
                   "(default: none written)")
    _add_box(s)
    s.set_defaults(func=cmd_validate)

    s = sub.add_parser("float", help="profiling-float trajectories, one per method")
    _add_db(s)
    s.add_argument("--time", help="start: a snapshot, or (with linear time interpolation) any "
                   "instant; default: the first snapshot")
    s.add_argument("--origin-lat", type=float, required=True,
                   help="deployment latitude, degrees (required)")
    s.add_argument("--origin-lon", type=float, required=True,
                   help="deployment longitude, degrees (required)")
    s.add_argument("--cycles", type=_count, default=3, help="dive cycles per float (default: 3)")
    s.add_argument("--methods", help="comma-separated methods, one float each (default: all "
                   "five; with --ensemble, spline)")
    s.add_argument("--config", help="YAML file overriding the float's parameters "
                   "(default: Table 6 of the paper)")
    s.add_argument("--dt", type=float, default=2.0,
                   help="integration step, s, in (0, 600] (default: 2)")
    s.add_argument("--time-interpolation", choices=("none", "linear"), default="linear",
                   help="linear: the current moves between snapshots with the float's time; "
                   "none: the --time snapshot throughout (default: linear)")
    s.add_argument("--geodesy", choices=("spherical", "wgs84"), default="spherical",
                   help="offset -> latitude/longitude (default: spherical)")
    s.add_argument("--out", required=True,
                   help="directory for the CSVs, plots and summary (required)")
    g = s.add_argument_group("ensemble (one method, N floats from perturbed starts)")
    g.add_argument("--ensemble", type=_count, metavar="N",
                   help="run N floats from starts perturbed by --spread-m (default: one float "
                   "per method, unperturbed)")
    g.add_argument("--spread-m", type=float, metavar="M", help="1-sigma spread of the starts, "
                   "metres per axis (required with --ensemble)")
    g.add_argument("--seed", type=int, help="seed of the perturbations (default: 0)")
    _add_engine(g)
    s.set_defaults(func=cmd_float)

    s = sub.add_parser("report", help="all figures, validation and timing tables, index.html")
    _add_db(s)
    s.add_argument("--time", help="snapshot; default: the first")
    s.add_argument("--point", help="LAT,LON of the profile and the float (default: a water "
                   "column inside the grid with the most valid levels, nearest its middle)")
    s.add_argument("--out", default="report", help="output directory (default: report)")
    s.add_argument("--bench-points", type=_count, default=200_000,
                   help="batch size of the timing step (default: 200000)")
    s.add_argument("--float-cycles", type=_count, default=2,
                   help="dive cycles of the report's floats (default: 2)")
    _add_box(s)
    s.set_defaults(func=cmd_report)

    s = sub.add_parser("export-gz", help="the current on a grid around an origin, as the CSV "
                       "that gz-sim's EnvironmentPreload loads, with its SDF beside it")
    _add_db(s)
    s.add_argument("--time", help="the time exported (a snapshot; with --time-interpolation "
                   "linear or a range, any instant), or a range's start; default: the first "
                   "snapshot")
    s.add_argument("--end", help="a range's end (ISO 8601), with --time-step-s (default: one "
                   "time)")
    s.add_argument("--time-step-s", type=float, metavar="S", help="seconds between a range's "
                   "slices, a whole number (required with --end)")
    s.add_argument("--time-interpolation", type=_time_interpolation, metavar="none|linear",
                   help="none: --time names a snapshot; linear: the snapshots around each "
                   "instant blended (default: none for one time, linear for a range)")
    s.add_argument("--origin-lat", type=float, required=True,
                   help="the world origin's latitude, degrees (required)")
    s.add_argument("--origin-lon", type=float, required=True,
                   help="the world origin's longitude, degrees (required)")
    s.add_argument("--box", required=True, metavar="E0,E1,N0,N1,D0,D1",
                   help="metres east and north of the origin, metres of depth (required)")
    s.add_argument("--step-m", type=float, required=True, metavar="M",
                   help="horizontal node spacing, metres, at most (required)")
    s.add_argument("--step-z-m", type=float, metavar="M",
                   help="vertical node spacing, metres, at most (default: --step-m)")
    s.add_argument("--reference", type=_gz_reference, default="global",
                   metavar="global|spherical",
                   help="global (x, y, z metres east, north, up of the origin) or spherical "
                   "(latitude, longitude degrees, altitude metres) (default: global)")
    s.add_argument("--fill", type=_gz_fill, default="zero", metavar="zero|nearest",
                   help="invalid nodes (land, below the seabed): zero (what gz-sim does with a "
                   "hole) or nearest (the nearest water node's value) (default: zero)")
    s.add_argument("--method", default="spline", type=_method,
                   help=f"{'|'.join(METHOD_NAMES)} (default: spline)")
    s.add_argument("--geodesy", type=_geodesy, default="spherical", metavar="spherical|wgs84",
                   help="east/north -> latitude/longitude: spherical or wgs84 (default: "
                   "spherical, as the node's default)")
    s.add_argument("--max-rows", type=int, default=1_000_000,
                   help="refuse an export of more rows (default: 1000000; gz-sim holds the "
                   "whole file in memory)")
    s.add_argument("--out", required=True, help="the CSV to write (.csv); the SDF is written "
                   "beside it with .sdf (required)")
    s.set_defaults(func=lambda a: __import__("ocean_current_core.apps.export_gz",
                                             fromlist=["cmd_export_gz"]).cmd_export_gz(a))

    s = sub.add_parser("bag-summary", help="summarise a recorded bag (and plot it)")
    s.add_argument("bag", help="a rosbag2 directory (metadata.yaml + .mcap/.db3 files)")
    s.add_argument("--plot", help="write a PNG of the track and the current along it "
                   "(default: no plot)")
    _add_json(s)
    s.set_defaults(func=lambda a: __import__("ocean_current_core.apps.bag",
                                             fromlist=["main"]).main(a))

    s = sub.add_parser("bag-repair", help="rebuild a killed recording's metadata.yaml from its "
                       "closed splits")
    s.add_argument("bag", help="a bag directory written by current_recorder")
    s.set_defaults(func=cmd_bag_repair)
    return p


def cmd_bag_repair(a: argparse.Namespace) -> int:
    from ..bag_split import repair

    r = repair(a.bag)
    print(f"repaired {a.bag}: {r['splits']} closed split(s), {r['messages']} message(s) "
          "readable")
    if r["unfinished_splits"]:
        print(f"  left out: {r['unfinished_splits']} unfinished split(s), "
              f"{r['unfinished_bytes']} bytes (the messages after the last split)")
    return 0


class _NoteFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"{PROG}: note: {record.getMessage()}"


def _notes_to_stderr() -> None:
    """The library's notes (an old schema read, an upgrade, a steady field held) go to stderr,
    one line each."""
    log = logging.getLogger("ocean_current")
    if not any(getattr(h, "_ocean_current", False) for h in log.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(_NoteFormatter())
        handler._ocean_current = True  # type: ignore[attr-defined]
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False


def _one_or_several_dbs(args: argparse.Namespace) -> None:
    """More than one ``--db`` is refused by a command that reads one store."""
    dbs = getattr(args, "dbs", None) or []
    if len(dbs) > 1 and args.command not in SEVERAL_DBS:
        raise_usage(f"{args.command} reads one store: --db is given {len(dbs)} times "
                    f"({', '.join(dbs)}); several stores are read together by "
                    f"{', '.join(SEVERAL_DBS)}")


def _negative_box(argv: list[str]) -> list[str]:
    """``export-gz --box -2000,2000,...``: the box's text taken as the option's value (argparse
    would take a leading minus for an option; ``--box=-2000,...`` is what it wants)."""
    if "export-gz" not in argv:
        return argv
    out = list(argv)
    for k in range(out.index("export-gz"), len(out) - 1):
        if out[k] == "--box" and out[k + 1][:2] in {f"-{d}" for d in "0123456789."}:
            out[k:k + 2] = [f"--box={out[k + 1]}"]
            break
    return out


def main(argv: Sequence[str] | None = None) -> int:
    # Refusals as one line and their status; Ctrl-C as "interrupted", 130 (``status``).
    return run_main(PROG, lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(_negative_box(list(sys.argv[1:] if argv is None else argv)))
    _notes_to_stderr()
    _one_or_several_dbs(args)
    with _read_concurrency(args):
        return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
