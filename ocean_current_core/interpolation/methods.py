"""The interpolation methods as a type (one place): :class:`Method`, parsed once at the edge
(the command line's options, the node's parameters and requests, a batch's column, the public
API's first use of a name) by :func:`parse_method`, and taken as it is below."""

from __future__ import annotations

from enum import StrEnum

from ..errors import InvalidQueryError


class Method(StrEnum):
    """The paper's 3-D interpolation methods (see ``ocean_current_core.interpolation``). A
    member is its name as a ``str`` (``Method.SPLINE == "spline"``), so it keys, prints and
    compares as the name does."""

    NEAREST = "nearest"
    TRILINEAR = "trilinear"
    NEWTON = "newton"
    SPLINE = "spline"
    PCHIP = "pchip"


METHODS: tuple[Method, ...] = tuple(Method)


def parse_method(name: str) -> Method:
    """The :class:`Method` that ``name`` names, else an InvalidQueryError naming the methods
    (one line). The one check of a method's name: everything below takes a Method."""
    try:
        return Method(name)
    except ValueError:
        raise InvalidQueryError(f"unknown interpolation method {name!r} "
                                f"(choose one of {', '.join(METHODS)})") from None


def check_method(method: str) -> Method:
    """:func:`parse_method` (the older name)."""
    return parse_method(method)
