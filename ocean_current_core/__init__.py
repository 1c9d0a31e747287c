"""ocean_current_core: the pure-Python core of the ocean current field service.

Data flows readers (NetCDF in) -> store (SQLite) -> snapshot (arrays) -> field (geodesy +
interpolation) -> users (CLI, ROS node, float, report). Nothing here imports ROS.
"""

from .errors import (ConfigError, DatabaseError, GeodesyError, InputFileError,
                     InvalidQueryError, OceanCurrentError, OutOfDomainError,
                     SnapshotExistsError, TimeSelectionError)
from .snapshot import Snapshot
from .store import CurrentDatabase

__version__ = "0.1.0"

__all__ = ["ConfigError", "CurrentDatabase", "DatabaseError", "GeodesyError", "InputFileError",
           "InvalidQueryError", "OceanCurrentError", "OutOfDomainError", "Snapshot",
           "SnapshotExistsError", "TimeSelectionError", "__version__"]
