"""Data management in the SQLite store: removing one snapshot, and giving back the space of
removed and replaced ones (``VACUUM``)."""

from __future__ import annotations

import os
import sqlite3

from ..errors import TimeSelectionError
from ..times import resolve_to_remove
from . import catalog
from .schema import rollback


def delete_snapshot(conn: sqlite3.Connection, path: str, time: str) -> str:
    """Remove snapshot ``time`` (resolved as elsewhere; it must be there) in ONE transaction:
    its rows, its blobs, and its source file when no other snapshot came from it. Returns the
    time removed. An interrupted or failed delete is rolled back whole."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        key = resolve_to_remove([t for t, _ in catalog.times(conn)], time, path)
        sid = catalog.snapshot_id(conn, key)
        if sid is None:  # cannot happen inside the transaction; kept as a guard
            raise TimeSelectionError(f"{path}: snapshot {key} vanished; nothing changed")
        conn.execute("DELETE FROM current WHERE snapshot_id = ?", (sid,))
        conn.execute("DELETE FROM snapshot WHERE id = ?", (sid,))
        conn.execute("DELETE FROM source_file WHERE id NOT IN "
                     "(SELECT DISTINCT source_id FROM snapshot)")
        conn.execute("COMMIT")
    except BaseException:
        rollback(conn)  # not after the COMMIT (a Ctrl-C just after it: done)
        raise
    return key


def file_bytes(path: str) -> int:
    """The database's size on disk: the file and its write-ahead log."""
    return sum(os.path.getsize(p) for p in (path, path + "-wal") if os.path.exists(p))


def vacuum(conn: sqlite3.Connection, path: str) -> dict[str, int]:
    """SQLite's ``VACUUM`` (one transaction: the file rebuilt without the free pages that
    deleted and replaced snapshots left; row ids, and so change tokens, kept), then a
    checkpoint that truncates the write-ahead log. Readers keep reading throughout (WAL);
    another writer waits for it (busy timeout). Returns the sizes in bytes and the free
    pages before."""
    before = file_bytes(path)
    free = int(conn.execute("PRAGMA freelist_count").fetchone()[0])
    conn.execute("VACUUM")
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()
    return {"bytes_before": before, "bytes_after": file_bytes(path), "free_pages": free}
