"""The paper's 3-D interpolation methods, precomputed per snapshot, vectorised per query.

Every method is "something in depth per column, then bilinear in the cell":

* ``nearest``   the paper's "without interpolation": of the 4 surrounding columns valid at depth
                ``h``, the nearest one (great-circle distance), at its nearest valid level;
* ``trilinear`` linear in depth between the two levels around ``h``, then bilinear;
* ``newton``    Newton's divided-difference cubic through 4 levels ``m..m+3`` with ``h`` between
                the middle two (the stencil shifted inwards at the ends of the column), linear for
                ``h < 10 m`` and ``h > 3500 m`` as in the paper; then bilinear;
* ``spline``    a cubic spline through all valid levels of each column, not-a-knot ends
                (MATLAB's ``spline``), then bilinear;
* ``pchip``     the shape-preserving piecewise cubic Hermite interpolant (Fritsch-Carlson, the end
                conditions of scipy's ``PchipInterpolator`` = MATLAB's ``pchip``), then bilinear.

Columns: a column's profile runs from its shallowest to its deepest valid level. Above the
shallowest level the value is held at that level; below the deepest valid level the column is
invalid. A column with 2 valid levels is linear; with 3, the polynomial methods use 3.
The bilinear weights are renormalised over the valid corners; with no valid corner (of non-zero
weight) the point is invalid. Outside the grid or deeper than every column: invalid (NaN); nothing
is extrapolated. Points within 1e-6 degrees / 1e-6 m of a bound are on it.

Modules: ``columns`` (the per-column fits: the precompute), ``depth`` (the depth axis and its
segment search), ``base`` (what all methods share: validation, locating through the grid, both
query paths), ``table`` (the four polynomial methods), ``nearest``. Each method's module
registers its class for the method's name (``base.register``; ``base.REGISTRY``), so that
``Interpolator(snapshot, method)`` builds it; the package's names are loaded when first used
(``ocean_current_core.lazy``: ``Method`` alone needs no numpy), and taking ``Interpolator`` or
the registry from the package loads every method's module with them.
"""

from typing import TYPE_CHECKING

from ..lazy import lazy_names

if TYPE_CHECKING:
    from ..grid import EDGE_TOL_DEG
    from .base import REGISTRY, Interpolator, query_arrays, query_scalars, register
    from .columns import (NEWTON_LINEAR_ABOVE_M, NEWTON_LINEAR_BELOW_M, ColumnCoefficients,
                          evaluation_axis)
    from .depth import EDGE_TOL_M, SharedDepthAxis
    from .methods import METHODS, Method, check_method, parse_method
    from .nearest import NearestInterpolator
    from .table import TableInterpolator

__all__ = ["EDGE_TOL_DEG", "EDGE_TOL_M", "METHODS", "NEWTON_LINEAR_ABOVE_M",
           "NEWTON_LINEAR_BELOW_M", "REGISTRY", "ColumnCoefficients", "Interpolator", "Method",
           "NearestInterpolator", "SharedDepthAxis", "TableInterpolator", "check_method",
           "evaluation_axis", "parse_method", "query_arrays", "query_scalars", "register"]

__getattr__, __dir__ = lazy_names(__name__, {
    "EDGE_TOL_DEG": "..grid",
    **dict.fromkeys(["REGISTRY", "Interpolator", "query_arrays", "query_scalars", "register"],
                    ".base"),
    **dict.fromkeys(["NEWTON_LINEAR_ABOVE_M", "NEWTON_LINEAR_BELOW_M", "ColumnCoefficients",
                     "evaluation_axis"], ".columns"),
    **dict.fromkeys(["EDGE_TOL_M", "SharedDepthAxis"], ".depth"),
    **dict.fromkeys(["METHODS", "Method", "check_method", "parse_method"], ".methods"),
    "NearestInterpolator": ".nearest",
    "TableInterpolator": ".table",
}, load_with={".base": (".nearest", ".table")})
