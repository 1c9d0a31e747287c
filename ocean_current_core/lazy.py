"""A package's public names loaded when first used (PEP 562), so that importing one module of
the library does not import all of it: ``ocean-current --version`` needs neither the stores nor
scipy, and importing ``ocean_current_core.errors`` runs the package's ``__init__`` first."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def lazy_names(package: str, table: Mapping[str, str],
               load_with: Mapping[str, Sequence[str]] | None = None
               ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``: ``table`` maps each public name to the
    module (relative to the package, ``.entry``) that defines it; a name is imported from there
    on first use and kept in the package, so the next use is an ordinary attribute.
    ``load_with`` names modules imported along with a module (a registry's members with the
    registry, so that what the registry builds is there when it is used)."""

    def __getattr__(name: str) -> Any:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        for other in (load_with or {}).get(module, ()):
            importlib.import_module(other, package)
        value = getattr(importlib.import_module(module, package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(table))

    return __getattr__, __dir__
