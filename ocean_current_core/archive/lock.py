"""One writer at a time per archive: an advisory lock (``flock``) on ``<archive>.lock``.

The lock file lies *beside* the archive (``currents.zarr`` -> ``currents.zarr.lock``), not in
it, so that it exists before the archive does: two writers creating a new archive at once
take the same lock, and a failed first ingest can remove the archive it made without removing
the lock another writer waits on. It is taken before the committed state is read and released
when the writer ends (the kernel releases it when the process dies, however it dies, so a
killed writer never leaves a lock held: its file stays, unlocked, until the next writer). The
holder removes the file before it lets go (so none is left beside the archive) and a waiter
checks that the file it locked is still the one at the path (see :func:`writer_lock`); it
holds the holder's pid and host, for messages.

A second writer waits for the lock a bounded time (``wait_s``, default
:data:`DEFAULT_WAIT_S`), then writes on top of what the first committed (both snapshots are
kept), or, when the wait runs out, is refused in one line naming the archive and the holder.
Readers never take the lock: they read through the archive's one commit point (the root
``zarr.json``) and are never blocked by a writer. On NFS, Linux maps ``flock`` to POSIX
record locks, which work across clients; a filesystem without locks refuses the write.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager

from ..errors import DatabaseError

DEFAULT_WAIT_S = 60.0


def lock_path(path: str) -> str:
    """The lock file of the archive at ``path`` (symlinks and trailing slashes resolved, so
    that every name of one archive takes one lock)."""
    return os.path.realpath(path) + ".lock"


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").split()
    except OSError:
        text = []
    if len(text) >= 2 and text[0].isdigit():
        return f"pid {text[0]} on {text[1]}"
    return "pid unknown"


def _open(path: str, where: str) -> tuple[int, bool]:
    """The lock file, opened (made if missing); and whether it can be written."""
    try:
        return os.open(where, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666), True
    except OSError as exc:
        if not os.path.isfile(where):
            raise DatabaseError(f"{path}: cannot write the archive (cannot make its writer "
                                f"lock {where}: {exc.strerror or exc}); it is as it was"
                                ) from None
    return os.open(where, os.O_RDONLY | os.O_CLOEXEC), False  # flock works on it too


def _same_file(fd: int, where: str) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(where)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


@contextmanager
def writer_lock(path: str, wait_s: float = DEFAULT_WAIT_S) -> Iterator[None]:
    """Hold the writer lock of the archive at ``path`` for the ``with`` block (see the module
    docstring); a :class:`DatabaseError` when it cannot be had within ``wait_s`` seconds.

    The lock file exists while a writer holds it: the holder removes it before it lets go, and
    a waiter that then gets the lock on the removed file sees that it is no longer the one at
    the path and tries again (the usual protocol: exactly one holder at any time)."""
    if not wait_s >= 0:
        raise DatabaseError(f"{path}: the writer lock wait must be 0 s or more (got {wait_s})")
    where = lock_path(path)
    deadline = time.monotonic() + wait_s
    pause = 0.01
    while True:
        fd, writable = _open(path, where)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                os.close(fd)
                raise DatabaseError(f"{path}: cannot write the archive (cannot lock "
                                    f"{where}: {exc.strerror or exc}); it is as it was"
                                    ) from None
            left = deadline - time.monotonic()
            if left <= 0:
                holder = _holder(fd)
                os.close(fd)
                raise DatabaseError(f"{path}: another writer ({holder}) has held its lock "
                                    f"{where} for the {wait_s:g} s waited; nothing written "
                                    "(wait longer with --lock-wait, or stop it)") from None
            os.close(fd)
            time.sleep(min(pause, left))
            pause = min(2 * pause, 0.2)
            continue
        if _same_file(fd, where):
            break
        os.close(fd)  # the file its last holder removed: take the one at the path now
    try:
        if writable:
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
            except OSError:
                pass  # a full disk: the message then says "pid unknown"
        yield
    finally:
        if writable:
            try:
                os.remove(where)
            except OSError:
                pass
        os.close(fd)  # releases the lock
