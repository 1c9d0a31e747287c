"""The methods' names (one place)."""

from __future__ import annotations

from ..errors import InvalidQueryError

METHODS = ("nearest", "trilinear", "newton", "spline", "pchip")


def check_method(method: str) -> str:
    """``method`` if it is one of METHODS, else an InvalidQueryError naming them."""
    if method not in METHODS:
        raise InvalidQueryError(f"unknown interpolation method {method!r} "
                                f"(choose one of {', '.join(METHODS)})")
    return method
