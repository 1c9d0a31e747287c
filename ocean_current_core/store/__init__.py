"""The SQLite store: :class:`CurrentDatabase` and what it is made of (``schema``, ``ingest``,
``catalog``, ``blobs``)."""

from typing import TYPE_CHECKING

from ..lazy import lazy_names

if TYPE_CHECKING:
    from .blobs import checksum
    from .database import CurrentDatabase
    from .ingest import IngestResult
    from .schema import APPLICATION_ID, SCHEMA, SCHEMA_VERSION, check_database_path

__all__ = ["APPLICATION_ID", "SCHEMA", "SCHEMA_VERSION", "CurrentDatabase", "IngestResult",
           "check_database_path", "checksum"]

# Each name imported from its module when first used (ocean_current_core.lazy).
__getattr__, __dir__ = lazy_names(__name__, {
    "checksum": ".blobs",
    "CurrentDatabase": ".database",
    "IngestResult": ".ingest",
    "APPLICATION_ID": ".schema",
    "SCHEMA": ".schema",
    "SCHEMA_VERSION": ".schema",
    "check_database_path": ".schema",
})
