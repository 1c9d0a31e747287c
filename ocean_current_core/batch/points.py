"""Points in, results out: Parquet or CSV tables (read and written with pyarrow).

Input columns: ``lat, lon, depth`` (degrees north, degrees east, metres down), or ``east, north,
depth`` (metres from a deployment point given on the command line), and optionally ``time``
(ISO 8601 strings, or a Parquet timestamp column). Other columns are carried through to the
output unchanged. A malformed table (a column missing, a value that is not a number, empty, NaN
or infinite, a time that is not a time) is refused whole, naming the column and the first row
(rows count from 1, the header not counted), before anything is computed.

Output: the input's columns in the input's order and rows, then ``lat``/``lon`` where they were
computed from east/north, then ``u``, ``v`` (m/s, null where invalid), ``valid`` and ``reason``
(null where valid). A Parquet output also carries the run's settings in its metadata.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InvalidQueryError
from ..geodesy import offset_to_geographic

FORMATS = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv"}


def table_format(path: str, what: str) -> str:
    """``parquet`` or ``csv``, from the file name; anything else refused."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise InvalidQueryError(f"{what} {path}: expected a .parquet, .pq or .csv file name")
    return FORMATS[ext]


@dataclass
class Points:
    """The points of a table: positions (always lat/lon), depth, times (or None), and the
    table itself (to carry its columns through)."""

    table: Any  # pyarrow.Table
    lat: np.ndarray
    lon: np.ndarray
    depth: np.ndarray
    times: np.ndarray | None  # object array of ISO 8601 strings, one per point
    computed_latlon: bool     # lat/lon were computed from east/north

    @property
    def size(self) -> int:
        """The number of points."""
        return int(self.lat.size)


def _read_table(path: str) -> Any:
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    fmt = table_format(path, "--points")
    if not os.path.isfile(path):
        raise InvalidQueryError(f"--points {path}: no such file")
    try:
        if fmt == "parquet":
            return pq.read_table(path)
        return pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
            column_types={"time": pa.string()}, null_values=[""], strings_can_be_null=True))
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InvalidQueryError(f"--points {path}: not a readable {fmt} table ({first})"
                                ) from None


def _numbers(table: Any, name: str, path: str) -> np.ndarray:
    import pyarrow as pa
    import pyarrow.compute as pc

    col = table.column(name)
    t = col.type
    if table.num_rows == 0:
        return np.zeros(0)
    if not (pa.types.is_integer(t) or pa.types.is_floating(t)):
        raise InvalidQueryError(f"{path}: column {name!r} holds {t}, not numbers")
    if col.null_count:
        row = int(pc.index(pc.is_null(col), True).as_py()) + 1
        raise InvalidQueryError(f"{path}: column {name!r} is empty in row {row} "
                                f"({col.null_count} empty value(s))")
    values = col.to_numpy().astype(np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        row = int(np.argmax(bad)) + 1
        raise InvalidQueryError(f"{path}: column {name!r} is {float(values[row - 1])} in row {row} "
                                f"({int(bad.sum())} value(s) not finite)")
    return values


def _times(table: Any, path: str) -> np.ndarray:
    import pyarrow as pa
    import pyarrow.compute as pc

    col = table.column("time")
    if col.null_count:
        row = int(pc.index(pc.is_null(col), True).as_py()) + 1
        raise InvalidQueryError(f"{path}: column 'time' is empty in row {row}")
    t = col.type
    if pa.types.is_timestamp(t):
        if t.tz is None:
            raise InvalidQueryError(f"{path}: column 'time' is a timestamp without a time zone:"
                                    " write it in UTC (timestamp with tz='UTC')")
        utc = pc.cast(col, pa.timestamp("s", tz="UTC"), safe=False)
        return np.array([v.strftime("%Y-%m-%dT%H:%M:%SZ") for v in utc.to_pylist()],
                        dtype=object)
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return np.array(col.to_pylist(), dtype=object)
    if table.num_rows == 0:
        return np.zeros(0, dtype=object)
    raise InvalidQueryError(f"{path}: column 'time' holds {t}, not ISO 8601 strings or "
                            "timestamps")


def read_points(path: str, origin: tuple[float, float] | None = None,
                geodesy: str = "spherical") -> Points:
    """The points of ``path`` (see the module docstring); east/north need ``origin``."""
    table = _read_table(path)
    cols = set(table.column_names)
    if {"lat", "lon", "depth"} <= cols:
        if origin is not None:
            raise InvalidQueryError(f"{path}: the points are lat/lon: --origin-lat/--origin-lon "
                                    "would be ignored; leave them out")
        lat, lon = _numbers(table, "lat", path), _numbers(table, "lon", path)
        computed = False
    elif {"east", "north", "depth"} <= cols:
        if origin is None:
            raise InvalidQueryError(f"{path}: east/north columns need --origin-lat and "
                                    "--origin-lon")
        both = "/".join(sorted(cols & {"lat", "lon"}))
        if both:
            raise InvalidQueryError(f"{path}: has east/north and {both}: give positions one way")
        e, n = _numbers(table, "east", path), _numbers(table, "north", path)
        if e.size:
            lat, lon = (np.atleast_1d(x) for x in offset_to_geographic(origin[0], origin[1], e,
                                                                       n, geodesy))
        else:
            lat, lon = np.zeros(0), np.zeros(0)
        computed = True
    else:
        missing = sorted({"lat", "lon", "depth"} - cols) if not cols & {"east", "north"} \
            else sorted({"east", "north", "depth"} - cols)
        raise InvalidQueryError(f"{path}: column(s) {', '.join(missing)} missing (expected "
                                f"lat,lon,depth or east,north,depth; found "
                                f"{','.join(table.column_names) or 'none'})")
    depth = _numbers(table, "depth", path)
    taken = {"u", "v", "valid", "reason"} & cols
    if taken:
        raise InvalidQueryError(f"{path}: has column(s) {', '.join(sorted(taken))}, which the "
                                "output writes: rename them")
    times = _times(table, path) if "time" in cols else None
    return Points(table, lat, lon, depth, times, computed)


def write_results(path: str, points: Points, u: np.ndarray, v: np.ndarray,
                  reason_code: np.ndarray, reason_texts: list[str],
                  metadata: dict[str, str],
                  source: tuple[np.ndarray, list[str]] | None = None) -> None:
    """The output table (see the module docstring), written to a temporary file beside
    ``path`` and renamed, so that a failed run leaves no partial output. ``reason_code`` is an
    index into ``reason_texts`` per point (-1 where valid); ``source`` (several sources: the
    index of the one that answered each point, -1 none, and their names) adds a ``source``
    column, null where invalid."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    fmt = table_format(path, "--out")
    valid = np.isfinite(u) & np.isfinite(v)
    table = points.table
    if points.computed_latlon:
        table = table.append_column("lat", pa.array(points.lat, pa.float64()))
        table = table.append_column("lon", pa.array(points.lon, pa.float64()))
    texts = list(reason_texts) + ["invalid"]
    code = np.where(valid, -1, np.where(reason_code >= 0, reason_code, len(texts) - 1))
    reason = pa.DictionaryArray.from_arrays(pa.array(code.astype(np.int32), mask=code < 0),
                                            pa.array(texts, pa.string()))
    if fmt == "csv":
        reason = reason.cast(pa.string())
    table = table.append_column("u", pa.array(u, pa.float64(), mask=~valid))
    table = table.append_column("v", pa.array(v, pa.float64(), mask=~valid))
    table = table.append_column("valid", pa.array(valid, pa.bool_()))
    table = table.append_column("reason", reason)
    if source is not None:
        index, names = source
        column = pa.DictionaryArray.from_arrays(
            pa.array(index.astype(np.int32), mask=index < 0), pa.array(names, pa.string()))
        table = table.append_column("source", column.cast(pa.string()) if fmt == "csv"
                                    else column)
    table = table.replace_schema_metadata({f"ocean_current.{k}": str(x)
                                           for k, x in metadata.items()})
    tmp = f"{path}.partial-{os.getpid()}"
    try:
        if fmt == "parquet":
            pq.write_table(table, tmp)
        else:
            pacsv.write_csv(table, tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise InvalidQueryError(f"--out {path}: cannot write ({exc.strerror or exc})") from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
