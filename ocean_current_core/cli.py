"""``ocean-current``: the command line of the core (ingest, catalog, query, validate, bench, ...)."""

from __future__ import annotations

import argparse
import json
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
    with CurrentDatabase(a.db, create=True) as db:
        results = db.ingest(a.files, replace=a.replace, progress=None if a.quiet else _progress,
                            **opts)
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

    for extra in _EXTENSIONS:
        extra(sub)
    return p


_EXTENSIONS: list = []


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
