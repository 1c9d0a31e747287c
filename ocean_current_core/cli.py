"""``ocean-current``: the core's command line (ingest, catalog, query, validate, bench, ...)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

from .errors import OceanCurrentError

PROG = "ocean-current"


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _add_reader_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("variable mapping (when names and attributes do not tell)")
    g.add_argument("--u-var", help="eastward velocity variable")
    g.add_argument("--v-var", help="northward velocity variable")
    g.add_argument("--lon-var", help="longitude coordinate variable")
    g.add_argument("--lat-var", help="latitude coordinate variable")
    g.add_argument("--depth-var", help="depth coordinate variable")
    g.add_argument("--time-var", help="time coordinate variable")
    g.add_argument("--time", help="snapshot time (ISO 8601) of a file with no time coordinate")
    g.add_argument("--units", help="velocity unit, overriding the variables' units attribute")


def cmd_ingest(a: argparse.Namespace) -> int:
    from .store import CurrentDatabase

    opts = {k: getattr(a, k) for k in ("u_var", "v_var", "lon_var", "lat_var", "depth_var",
                                       "time_var", "time", "units")}
    new = not os.path.exists(a.db)
    try:
        with CurrentDatabase(a.db, create=True) as db:
            results = db.ingest(a.files, replace=a.replace,
                                progress=None if a.quiet else _progress, **opts)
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


def cmd_months(a: argparse.Namespace) -> int:
    from .store import CurrentDatabase

    with CurrentDatabase(a.db) as db:
        months = db.months()
    if a.json:
        print(json.dumps(months, indent=2))
    else:
        for m in months:
            tag = "  [synthetic]" if m["synthetic"] else ""
            print(f"{m['time']}  {m['valid_cells']:>9} cells  {'x'.join(map(str, m['shape']))}"
                  f"  {m['source']}{tag}")
    return 0


def cmd_info(a: argparse.Namespace) -> int:
    from .store import CurrentDatabase

    with CurrentDatabase(a.db) as db:
        info = db.info()
    if a.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"database        {info['database']} ({info['size_bytes'] / 1e6:.1f} MB, "
          f"schema {info['schema_version']})")
    print(f"snapshots       {info['snapshots']}  ({info['first']} .. {info['last']})")
    print(f"rows            {info['rows']}")
    if info["rows"]:
        print(f"longitude       {info['lon_range'][0]:.3f} .. {info['lon_range'][1]:.3f} deg E")
        print(f"latitude        {info['lat_range'][0]:.3f} .. {info['lat_range'][1]:.3f} deg N")
        print(f"depth           {info['depth_range_m'][0]:g} .. {info['depth_range_m'][1]:g} m")
    for s in info["sources"]:
        g = s["grid"]
        tag = "  SYNTHETIC" if s["synthetic"] else ""
        print(f"source          {s['name']}{tag}: {s['snapshots']} snapshot(s), "
              f"{'/'.join(s['variables'])} [{'/'.join(s['units'])}], grid "
              f"{g['lon']['n']}x{g['lat']['n']}x{g['depth']['n']}, sha256 {s['sha256'][:12]}")
    return 0


def _field(a):
    from .store import CurrentDatabase

    db = CurrentDatabase(a.db)
    return db, db.field(a.time, time_interpolation=a.time_interpolation)


def cmd_query(a: argparse.Namespace) -> int:
    from .geodesy import offset_to_geographic
    from .interpolation import check_method
    from .query import query_point, read_points

    check_method(a.method)
    db, field = _field(a)
    origin = (a.origin_lat, a.origin_lon) if a.origin_lat is not None else None
    if a.points:
        lat, lon, depth, east, north = read_points(a.points, origin, a.geodesy)
        records = []
        for k in range(lat.size):
            rec = query_point(field, float(lat[k]), float(lon[k]), float(depth[k]), a.method)
            if east is not None:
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
            if r["valid"]:
                print(f"{r['lat']:.5f} N {r['lon']:.5f} E {r['depth']:g} m  u {r['u']:+.4f} "
                      f"v {r['v']:+.4f} m/s  speed {r['speed']:.4f} m/s  towards "
                      f"{r['direction_deg']:.1f} deg  ({r['method']}, {r['time']})")
            else:
                print(f"{r['lat']:.5f} N {r['lon']:.5f} E {r['depth']:g} m  invalid: "
                      f"{r['reason']}")
    db.close()
    invalid = [r for r in records if not r["valid"]]
    if invalid:
        first = invalid[0]
        print(f"{PROG}: {len(invalid)} of {len(records)} point(s) invalid; first: "
              f"{first['reason']}", file=sys.stderr)
        return 3
    return 0


def raise_usage(message: str):
    from .errors import InvalidQueryError
    raise InvalidQueryError(message)


def cmd_validate(a: argparse.Namespace) -> int:
    from .store import CurrentDatabase
    from .validation import format_table, public, validate_snapshot, write_outputs

    with CurrentDatabase(a.db) as db:
        snap = db.snapshot(a.time)
    methods = a.methods.split(",") if a.methods else None
    from .interpolation import METHODS, check_method
    for m in methods or ():
        check_method(m)
    result = validate_snapshot(snap, methods or METHODS,
                               progress=None if a.json else _progress)
    if a.out:
        write_outputs(result, a.out)
    if a.json:
        print(json.dumps(public(result), indent=2))
    else:
        print(format_table(result))
    return 0


def cmd_float(a: argparse.Namespace) -> int:
    from .float_model import load_parameters, run_float
    from .interpolation import check_method
    from .store import CurrentDatabase

    methods = a.methods.split(",")
    for m in methods:
        check_method(m)
    if a.cycles < 1:
        raise_usage(f"--cycles must be at least 1 (got {a.cycles})")
    params = load_parameters(a.config)
    with CurrentDatabase(a.db) as db:
        s = run_float(db, a.time, (a.origin_lat, a.origin_lon), a.cycles, methods, a.out,
                      params, dt=a.dt, time_interpolation=a.time_interpolation,
                      geodesy=a.geodesy, progress=_progress)
    for note in s["parameter_notes"]:
        print(f"note: {note}; using {s['effective_mass_kg']:.3f} kg")
    for m, e in s["methods"].items():
        last = e["cycle_ends"][-1] if e["cycle_ends"] else None
        where = f"ends at {last[2]:.5f} N {last[3]:.5f} E after {last[1] / 3600:.2f} h" \
            if last else "no cycle completed"
        print(f"{m:10s} {where}{'; ' + e['stopped'] if e['stopped'] else ''}")
    if s["separations"]:
        print("separation between methods at the end of each cycle (m):")
        for sep in s["separations"]:
            print(f"  {sep['a']:>9s} - {sep['b']:<9s} cycle {sep['cycle']}: "
                  f"{sep['separation_m']:10.1f}")
    print(f"wrote {a.out}: float_<method>.csv, float_3d.png, float_plan.png, float_summary.json")
    return 0


def cmd_report(a: argparse.Namespace) -> int:
    from .report import write_report
    from .store import CurrentDatabase

    point = None
    if a.point:
        try:
            lat, lon = (float(x) for x in a.point.split(","))
        except ValueError:
            raise_usage(f"--point {a.point!r}: expected LAT,LON in degrees")
        point = (lat, lon)
    with CurrentDatabase(a.db) as db:
        r = write_report(db, a.time, a.out, point, bench_points=a.bench_points,
                         float_cycles=a.float_cycles, progress=_progress)
    print(f"report written to {r['index']} ({len(r['figures'])} figures, {r['seconds']:.0f} s)")
    return 0


def _add_time_options(s: argparse.ArgumentParser) -> None:
    s.add_argument("--db", required=True)
    s.add_argument("--time", help="snapshot (ISO 8601, YYYY-MM-DD or YYYY-MM); default: first")
    s.add_argument("--time-interpolation", choices=("none", "linear"), default="none",
                   help="linear: blend the two snapshots around --time")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="3-D ocean current field service: "
                                "database, interpolation, validation, benchmarks.")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("ingest", help="ingest gridded u/v NetCDF files into the database")
    s.add_argument("--db", required=True, help="SQLite database (created if missing)")
    s.add_argument("--replace", action="store_true", help="replace snapshots already there")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    s.add_argument("files", nargs="+", metavar="FILE")
    _add_reader_options(s)
    s.set_defaults(func=cmd_ingest)

    s = sub.add_parser("months", help="list the snapshots")
    s.add_argument("--db", required=True)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_months)

    s = sub.add_parser("info", help="sources, grid, depth range, row counts")
    s.add_argument("--db", required=True)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("bench-ingest", help="benchmark ingest and snapshot load")
    s.add_argument("--snapshots", type=int, default=24)
    s.add_argument("--json", action="store_true")
    s.add_argument("--workdir", help="where to write the benchmark files (default: a temp dir)")
    s.set_defaults(func=lambda a: __import__("ocean_current_core.bench_ingest",
                                             fromlist=["main"]).main(a))

    s = sub.add_parser("query", help="the current at a point, an offset, or a CSV of points")
    _add_time_options(s)
    s.add_argument("--lat", type=float, help="degrees north")
    s.add_argument("--lon", type=float, help="degrees east")
    s.add_argument("--origin-lat", type=float, help="deployment point latitude, degrees")
    s.add_argument("--origin-lon", type=float, help="deployment point longitude, degrees")
    s.add_argument("--east", type=float, help="metres east of the deployment point")
    s.add_argument("--north", type=float, help="metres north of the deployment point")
    s.add_argument("--depth", type=float, help="metres, positive down")
    s.add_argument("--points", help="CSV with lat,lon,depth or east,north,depth columns")
    s.add_argument("--method", default="spline",
                   help="nearest|trilinear|newton|spline|pchip (default spline)")
    s.add_argument("--geodesy", choices=("spherical", "wgs84"), default="spherical")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_query)

    s = sub.add_parser("validate", help="node reproduction and hold-out errors per method")
    s.add_argument("--db", required=True)
    s.add_argument("--time", help="snapshot; default: the first")
    s.add_argument("--methods", help="comma-separated subset of the methods")
    s.add_argument("--json", action="store_true")
    s.add_argument("--out", help="directory for validation.json and per-point CSVs")
    s.set_defaults(func=cmd_validate)

    s = sub.add_parser("bench", help="query latency and throughput against scipy and the paper")
    s.add_argument("--db", help="database with a CORA-shaped snapshot (default: the embedded)")
    s.add_argument("--time")
    s.add_argument("--points", type=int, default=1_000_000, help="batch size")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=lambda a: __import__("ocean_current_core.bench",
                                             fromlist=["main"]).main(a))
    s = sub.add_parser("float", help="profiling-float trajectories, one per method")
    s.add_argument("--db", required=True)
    s.add_argument("--time", help="start: a snapshot, or (with linear time interpolation) any "
                   "instant; default: the first snapshot")
    s.add_argument("--origin-lat", type=float, required=True)
    s.add_argument("--origin-lon", type=float, required=True)
    s.add_argument("--cycles", type=int, default=3)
    s.add_argument("--methods", default=",".join(("nearest", "trilinear", "newton", "spline",
                                                   "pchip")))
    s.add_argument("--config", help="YAML file overriding the float's parameters")
    s.add_argument("--dt", type=float, default=2.0, help="integration step, s")
    s.add_argument("--time-interpolation", choices=("none", "linear"), default="linear")
    s.add_argument("--geodesy", choices=("spherical", "wgs84"), default="spherical")
    s.add_argument("--out", required=True)
    s.set_defaults(func=cmd_float)

    s = sub.add_parser("report", help="all figures, validation and timing tables, index.html")
    s.add_argument("--db", required=True)
    s.add_argument("--time")
    s.add_argument("--point", help="LAT,LON of the profile and the float (default: a deep "
                   "column near the grid's centre)")
    s.add_argument("--out", default="report")
    s.add_argument("--bench-points", type=int, default=200_000)
    s.add_argument("--float-cycles", type=int, default=2)
    s.set_defaults(func=cmd_report)

    s = sub.add_parser("bag-summary", help="summarise a recorded bag (and plot it)")
    s.add_argument("bag")
    s.add_argument("--plot", help="write a PNG of the track and the current along it")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=lambda a: __import__("ocean_current_core.bag", fromlist=["main"]).main(a))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except OceanCurrentError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
