"""The readers' options: one typed, frozen value from the command line (``apps.cli`` builds it
from the arguments) through the stores' ingest to the readers, instead of keyword arguments
passed on through every layer."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ReaderOptions:
    """How to read current files where their names and attributes do not tell. Every field
    is optional (None: the file's own); each is the CLI option of the same name
    (``u_var`` is ``--u-var``).

    * ``u_var``, ``v_var``: the eastward and northward velocity variables;
    * ``lon_var``, ``lat_var``, ``depth_var``, ``time_var``: the coordinate variables;
    * ``time``: the snapshot time (ISO 8601) of a file with no usable time coordinate;
    * ``units``: the velocity unit, over the variables' ``units`` attribute;
    * ``grid``, ``time_origin``: a ROMS/CROCO model's grid file, and the date its time counts
      from where the units name none;
    * ``crs``: the CRS of a projected grid (any pyproj input), over what the file says;
    * ``time_source``: ``axis`` or ``date``, where a HYCOM time axis and its ``Date`` disagree;
    * ``u_file``, ``v_file``: explicit pairs of one-component files (equal lengths, in order).
    """

    u_var: str | None = None
    v_var: str | None = None
    lon_var: str | None = None
    lat_var: str | None = None
    depth_var: str | None = None
    time_var: str | None = None
    time: str | None = None
    units: str | None = None
    grid: str | None = None
    time_origin: str | None = None
    crs: str | None = None
    time_source: str | None = None
    u_file: tuple[str, ...] = ()
    v_file: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        # Lists as argparse gives them (``action="append"``, None when absent) kept as tuples,
        # so that the value stays frozen and hashable.
        for name in ("u_file", "v_file"):
            object.__setattr__(self, name, tuple(getattr(self, name) or ()))
