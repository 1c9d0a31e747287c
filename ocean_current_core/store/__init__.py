"""The SQLite store: :class:`CurrentDatabase` and what it is made of (``schema``, ``ingest``,
``catalog``, ``blobs``)."""

from .blobs import checksum
from .database import CurrentDatabase
from .ingest import IngestResult
from .schema import APPLICATION_ID, SCHEMA, SCHEMA_VERSION, check_database_path

__all__ = ["APPLICATION_ID", "SCHEMA", "SCHEMA_VERSION", "CurrentDatabase", "IngestResult",
           "check_database_path", "checksum"]
