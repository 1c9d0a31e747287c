"""ocean_current_core: the ocean current library (no ROS, no applications).

Data flows in layers, each knowing only those below it: readers (NetCDF in) -> store (SQLite)
-> snapshot (arrays) -> grid, geodesy, interpolation -> field (read through the source
protocol, tables in one memory budget, blended in time). The way in is :func:`open_field` (a
path, a URL or an opened store; whole or by tiles, as the source says) and
:func:`open_current` (the current at any instant). The applications (the command line,
validation, figures, the report, the float runs) are ``ocean_current_core.apps``;
the float's dynamics are ``ocean_current_core.floatsim``; the ROS node is ``ocean_current_ros``.
"""

from typing import TYPE_CHECKING

from .lazy import lazy_names

if TYPE_CHECKING:
    from .errors import (ConfigError, DatabaseError, GeodesyError, GridError, InputFileError,
                         InvalidQueryError, OceanCurrentError, OutOfDomainError,
                         SnapshotExistsError, TimeSelectionError)
    from .entry import Field, open_current, open_field
    from .field import CurrentField, TimeVaryingCurrent, current_field
    from .interpolation import METHODS, Method, parse_method
    from .memory import MemoryBudget, default_budget
    from .snapshot import Region, Snapshot
    from .source import CurrentSource, GridAxes
    from .store import CurrentDatabase

__version__ = "0.1.0"

__all__ = ["METHODS", "ConfigError", "CurrentDatabase", "CurrentField", "CurrentSource",
           "DatabaseError", "Field", "GeodesyError", "GridAxes", "GridError", "InputFileError",
           "InvalidQueryError", "MemoryBudget", "Method", "OceanCurrentError",
           "OutOfDomainError", "Region", "Snapshot", "SnapshotExistsError",
           "TimeSelectionError", "TimeVaryingCurrent", "__version__", "current_field",
           "default_budget", "open_current", "open_field", "parse_method"]

# Each name is imported from its module when first used (ocean_current_core.lazy): a command
# that needs one part of the library does not load the rest.
__getattr__, __dir__ = lazy_names(__name__, {
    **dict.fromkeys(["ConfigError", "DatabaseError", "GeodesyError", "GridError",
                     "InputFileError", "InvalidQueryError", "OceanCurrentError",
                     "OutOfDomainError", "SnapshotExistsError", "TimeSelectionError"], ".errors"),
    **dict.fromkeys(["Field", "open_current", "open_field"], ".entry"),
    **dict.fromkeys(["CurrentField", "TimeVaryingCurrent", "current_field"], ".field"),
    **dict.fromkeys(["METHODS", "Method", "parse_method"], ".interpolation"),
    **dict.fromkeys(["MemoryBudget", "default_budget"], ".memory"),
    **dict.fromkeys(["Region", "Snapshot"], ".snapshot"),
    **dict.fromkeys(["CurrentSource", "GridAxes"], ".source"),
    "CurrentDatabase": ".store",
})
