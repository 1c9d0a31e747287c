"""ocean_current_core: the ocean current library (no ROS, no applications).

Data flows in layers, each knowing only those below it: readers (NetCDF in) -> store (SQLite)
-> snapshot (arrays) -> grid, geodesy, interpolation -> field (read through the source
protocol, tables in one memory budget, blended in time). The way in is :func:`open_field` (a
path, a URL or an opened store; whole or by tiles, as the source says) and
:func:`open_current` (the current at any instant). The applications (the command line,
validation, figures, the report, the float runs) are ``ocean_current_core.apps``;
the float's dynamics are ``ocean_current_core.floatsim``; the ROS node is ``ocean_current_ros``.
"""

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
