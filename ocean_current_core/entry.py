"""The one way in: :func:`open_field` (the current at one instant) and :func:`open_current`
(the current at any instant, for a float or a node following its poses' stamps).

Both take a store's path, its URL or an opened source, and serve every store and grid alike;
how a source is read is its own to say (the source protocol's ``tile``): whole (the SQLite
store) or tile by tile (an archive, a published Zarr store, in its chunks' tiles), so that a
global archive is served within the memory budget. The answers are the same either way.

    import ocean_current_core as oc
    with oc.open_field("data/default_cora_synthetic.db", time="2024-01-15") as field:
        u, v = field.velocity(30.0, 125.0, 10.0)     # floats, m/s; OutOfDomainError if invalid
        u, v = field.velocity(lats, lons, depths)    # arrays; NaN where invalid
"""

from __future__ import annotations

from collections.abc import Hashable
from types import TracebackType
from typing import Any

from numpy.typing import ArrayLike

from .field import CurrentField, TimeVaryingCurrent, current_field
from .geodesy import offset_to_geographic
from .interpolation import Method, parse_method
from .memory import MemoryBudget
from .snapshot import Snapshot
from .source import CurrentSource
from .sources import open_source
from .tiles import TiledField, TileSet, tiled_field, time_varying
from .times import check_time_interpolation


def _opened(source: str | CurrentSource, budget: MemoryBudget | None
            ) -> tuple[CurrentSource, bool]:
    """The source, and whether it was opened here (then the field closes it)."""
    if isinstance(source, str):
        return open_source(source, budget=budget), True
    return source, False


def whole_or_tiled(source: CurrentSource, time: str | None, time_interpolation: str = "none",
                   budget: MemoryBudget | None = None, on_demand: bool = False
                   ) -> CurrentField | TiledField:
    """The field's inside: whole, or tile by tile where the source is served by tiles;
    ``on_demand``: fitting only the columns queried (see :func:`open_field`)."""
    if source.tile is not None:
        return tiled_field(source, time, time_interpolation=time_interpolation,
                           tile=source.tile, budget=budget, on_demand=on_demand)
    return current_field(source, time, time_interpolation=time_interpolation, budget=budget,
                         on_demand=on_demand)


class Field:
    """The current at one instant of one source, with one query API whatever the store and
    the grid (see the module docstring). ``method`` is the field's; a query may name another
    (a name is parsed at its first use)."""

    def __init__(self, inner: CurrentField | TiledField, method: Method,
                 owned: CurrentSource | None = None) -> None:
        self.inner = inner
        self.method = method
        self._owned = owned

    @property
    def time(self) -> str:
        """The instant served (a snapshot's time, or the instant blended)."""
        return self.inner.time

    @property
    def source(self) -> CurrentSource:
        """The source read."""
        return self.inner.tiles.source if isinstance(self.inner, TiledField) else \
            self.inner.tables.source

    @property
    def parts(self) -> list[tuple[float, str, Hashable]]:
        """``(weight, snapshot time, change token)`` of each snapshot blended."""
        return self.inner.parts

    @property
    def tiles(self) -> TileSet | None:
        """The tiles read (None: the field is read whole)."""
        return self.inner.tiles if isinstance(self.inner, TiledField) else None

    @property
    def snapshots(self) -> list[Snapshot]:
        """The snapshots blended, whole (a field read whole only)."""
        if isinstance(self.inner, TiledField):
            raise TypeError("a field read tile by tile holds no whole snapshot")
        return self.inner.snapshots

    def prepare(self, method: Method | str | None = None) -> None:
        """Precompute ``method`` (default: the field's) now, not at the first query; a
        damaged snapshot is then an error of the opening, not of a point. Tiles are
        precomputed at their first query."""
        self.inner.prepare(self.method if method is None else method)

    def velocity(self, lat: ArrayLike, lon: ArrayLike, depth: ArrayLike,
                 method: Method | str | None = None) -> tuple[Any, Any]:
        """The current (u east, v north) in m/s at ``lat``/``lon`` (degrees) and ``depth``
        (metres, positive down). Scalars give a pair of floats and raise
        :class:`~ocean_current_core.errors.OutOfDomainError` (naming the bound crossed)
        where the point is invalid; arrays give two arrays with NaN in both there."""
        return self.inner.velocity(lat, lon, depth, self.method if method is None else method)

    def velocity_at_offset(self, lat0: float, lon0: float, east: ArrayLike, north: ArrayLike,
                           depth: ArrayLike, method: Method | str | None = None,
                           geodesy: str = "spherical") -> tuple[Any, Any]:
        """The paper's ``f_c``: the current at ``east``/``north`` metres from the deployment
        point (``lat0``, ``lon0``) and ``depth`` metres down."""
        lat, lon = offset_to_geographic(lat0, lon0, east, north, geodesy)
        return self.velocity(lat, lon, depth, method)

    def close(self) -> None:
        """Close the source if :func:`open_field` opened it (one given opened stays open)."""
        if self._owned is not None:
            self._owned.close()  # type: ignore[attr-defined]
            self._owned = None

    def __enter__(self) -> Field:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def open_field(source: str | CurrentSource, time: str | None = None, *,
               time_interpolation: str = "none", method: Method | str = Method.SPLINE,
               budget: MemoryBudget | None = None, on_demand: bool = False) -> Field:
    """The :class:`Field` of ``source`` (a path, a URL or an opened source) at ``time``.

    ``time_interpolation="none"``: ``time`` names one snapshot (a full timestamp, a day or a
    month; None: the first). ``"linear"``: any instant between the first and the last
    snapshot, the two snapshots around it blended. ``method`` is parsed here (refused in one
    line when it names none). ``budget``: the memory budget of the tables and tiles (None: the
    source's, or the process's). A source opened here is closed with the field.
    ``on_demand``: each snapshot (or tile) fits only the columns its queries touch, as they
    come, instead of all of them at its first query: faster for a few points (the command
    line's ``query``), slower per point for a stream over the whole of it; the same answers.
    """
    check_time_interpolation(time_interpolation)
    chosen = parse_method(method)
    opened, owned = _opened(source, budget)
    try:
        return Field(whole_or_tiled(opened, time, time_interpolation, budget, on_demand), chosen,
                     opened if owned else None)
    except BaseException:
        if owned:
            opened.close()  # type: ignore[attr-defined]
        raise


def open_current(source: CurrentSource, time_interpolation: str = "linear",
                 time: str | None = None, budget: MemoryBudget | None = None
                 ) -> TimeVaryingCurrent:
    """The current at any instant of an opened ``source`` (see
    :class:`~ocean_current_core.field.TimeVaryingCurrent`): the two snapshots around each
    instant blended (``"linear"``), or the one that ``time`` names held (``"none"``); read
    tile by tile where the source is served by tiles. Queries name their method."""
    return time_varying(source, check_time_interpolation(time_interpolation), time, budget)


__all__ = ["Field", "open_current", "open_field", "whole_or_tiled"]
