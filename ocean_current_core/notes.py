"""Notes: things a user should be told once (an old schema read, a steady field held), sent to
the ``ocean_current`` logger; the CLI prints them on stderr, the node logs them."""

from __future__ import annotations

import logging

log = logging.getLogger("ocean_current")
_SAID: set[str] = set()


def say_once(key: str, message: str) -> None:
    """Log ``message`` as a warning the first time ``key`` is seen in this process."""
    if key not in _SAID:
        _SAID.add(key)
        log.warning(message)
