"""One error hierarchy for the whole core.

Every message names the file, variable, value or bound that is wrong and, where it can,
what would be right. The CLI prints ``str(error)`` on one line and exits non-zero.
"""

from __future__ import annotations


class OceanCurrentError(Exception):
    """Base class of every error this package raises on purpose."""

    exit_code = 2


class InputFileError(OceanCurrentError):
    """A NetCDF input file is missing, unreadable or not usable (names the file)."""


class DatabaseError(OceanCurrentError):
    """The SQLite database is not ours, is too new, or cannot be used."""


class GridMismatchError(InputFileError):
    """A file on another grid than the store's (or than the other files of one ingest): one
    store holds one horizontal grid and one depth convention; names both grids."""


class SnapshotExistsError(DatabaseError):
    """A snapshot with that time is already in the database (use ``--replace``)."""


class TimeSelectionError(OceanCurrentError):
    """A ``time`` argument matches no snapshot, or several where one is needed."""


class GeodesyError(OceanCurrentError):
    """A position or offset that cannot be converted (a pole, an invalid latitude...)."""


class OutOfDomainError(OceanCurrentError):
    """A query point outside the data; the message names the bound crossed."""

    exit_code = 3


class InvalidQueryError(OceanCurrentError):
    """A query argument that is not a finite number, an unknown method, ..."""


class ConfigError(OceanCurrentError):
    """A configuration file or option value that is wrong."""


class GridError(OceanCurrentError):
    """A grid that cannot be interpolated on: axes not strictly ascending, not finite, shapes
    that do not match the data. Raised when a grid is built, never at query time."""
