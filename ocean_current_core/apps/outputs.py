"""Outputs written aside and renamed: a command that fails or is interrupted (Ctrl-C) leaves
its output folder or file as it was, never half-written.

``staged_dir(out)`` gives a command a hidden folder next to ``out`` to write into; when the
command finishes, the folder becomes ``out`` (one rename, where ``out`` did not exist), or its
files replace their namesakes in ``out`` (one rename each, other files of ``out`` kept); the
renames run with SIGINT held back, so that Ctrl-C during them takes effect after the last
one. On an error or an interrupt the hidden folder is removed and ``out`` is untouched.
``staged_file(path)`` is the same for one file.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator

from ..errors import InvalidQueryError


@contextlib.contextmanager
def sigint_held() -> Iterator[None]:
    """SIGINT held back while the block runs (a few renames), then delivered: the block is
    never cut in the middle. Outside the main thread (where Python cannot take signals) the
    block just runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if pending:
            raise KeyboardInterrupt


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _check_out_dir(out: str, option: str) -> str:
    if not out:
        raise InvalidQueryError(f"{option} is empty: give a directory for the outputs")
    if os.path.exists(out) and not os.path.isdir(out):
        raise InvalidQueryError(f"{option} {out} is a file, not a directory: give a directory "
                                "for the outputs (created if missing)")
    return os.path.abspath(out)


@contextlib.contextmanager
def staged_dir(out: str, option: str = "--out") -> Iterator[str]:
    """A folder to write ``out``'s files into, renamed into place when the block ends without
    an error (see the module's docstring). Refuses, before anything is written, an ``out``
    that is a file."""
    target = _check_out_dir(out, option)
    parent = os.path.dirname(target)
    try:
        os.makedirs(parent, exist_ok=True)
        stage = tempfile.mkdtemp(prefix=f".{os.path.basename(target)}.partial-", dir=parent)
        os.chmod(stage, 0o777 & ~_umask())  # as os.makedirs would have made ``out`` (not 0700)
    except OSError as exc:
        raise InvalidQueryError(f"{option} {out}: cannot write there ({exc.strerror})") from None
    try:
        yield stage
        with sigint_held():
            if not os.path.isdir(target):
                os.rename(stage, target)
                return
            for name in sorted(os.listdir(stage)):
                dest = os.path.join(target, name)
                if os.path.isdir(dest) and not os.path.islink(dest):
                    shutil.rmtree(dest)
                os.replace(os.path.join(stage, name), dest)
            os.rmdir(stage)
    finally:
        if os.path.isdir(stage):
            shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def staged_file(path: str, option: str) -> Iterator[str]:
    """A file name next to ``path`` to write into, renamed to ``path`` when the block ends
    without an error; removed otherwise. The name keeps ``path``'s extension (matplotlib and
    pyarrow choose the format by it)."""
    if not path or os.path.isdir(path):
        raise InvalidQueryError(f"{option} {path!r} is not a file name")
    target = os.path.abspath(path)
    base, ext = os.path.splitext(os.path.basename(target))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{base}.partial-", suffix=ext,
                                   dir=os.path.dirname(target))
    except OSError as exc:
        raise InvalidQueryError(f"{option} {path}: cannot write there ({exc.strerror})") \
            from None
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # as open(path, "w") would have made it (not 0600)
    try:
        yield tmp
        with sigint_held():
            os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


__all__ = ["sigint_held", "staged_dir", "staged_file"]
