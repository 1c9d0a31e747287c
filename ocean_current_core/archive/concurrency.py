"""The request concurrency setting: how many chunk requests a store has in flight at once.

Light on purpose (no zarr import): the command line, the node's parameters and the prefetcher
read it. The reading itself is :mod:`.fetch`. The default is the process's:
``OCEAN_CURRENT_READ_CONCURRENCY`` if set (a dask worker started by the command line inherits
it), else 32 (a remote object store or an HTTP server serves that many at once easily; zarr's
own default, 10, leaves a tile of 100 requests ten round trips long).
"""

from __future__ import annotations

import os

from ..errors import ConfigError

DEFAULT_CONCURRENCY = 32
MAX_CONCURRENCY = 1024
ENV = "OCEAN_CURRENT_READ_CONCURRENCY"


def check_concurrency(value: object, what: str = "read concurrency") -> int:
    """``value`` as a request concurrency (1 .. 1024), or a ConfigError naming it."""
    if isinstance(value, bool) or not isinstance(value, int) or \
            not 1 <= value <= MAX_CONCURRENCY:
        raise ConfigError(f"{what} {value!r} is not a whole number of requests in flight "
                          f"from 1 to {MAX_CONCURRENCY}")
    return value


def default_concurrency() -> int:
    """The process's request concurrency: ``OCEAN_CURRENT_READ_CONCURRENCY``, else 32."""
    text = os.environ.get(ENV, "").strip()
    if not text:
        return DEFAULT_CONCURRENCY
    try:
        value: object = int(text)
    except ValueError:
        value = text
    return check_concurrency(value, ENV)


def resolve_concurrency(value: int | None) -> int:
    """``value`` checked, or the process's default where it is None."""
    return default_concurrency() if value is None else check_concurrency(value)


__all__ = ["DEFAULT_CONCURRENCY", "ENV", "MAX_CONCURRENCY", "check_concurrency",
           "default_concurrency", "resolve_concurrency"]
