"""The figures of the report (matplotlib, PNG): each with a title, axes with units, a colour
bar or legend, and the data attribution where real data are shown."""

from __future__ import annotations

import os
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InvalidQueryError
from ..interpolation import METHODS, Interpolator, Method
from .positions import position
from .validation import direction_deg

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..snapshot import Snapshot
    from ..sources import Source

OUTSIDE_COLOR = "#c9d6e3"  # map background: outside the data grid
FIGSIZE = (12, 7)   # inches at DPI: every figure is 1200 x 700 pixels
DPI = 100
COLORS = {"data": "black", "nearest": "tab:gray", "trilinear": "tab:blue",
          "newton": "tab:orange", "spline": "tab:green", "pchip": "tab:red"}
# Matched as whole words of the file name and attributes (a bare substring would find "mom"
# in "momentum" and credit GFDL for a ROMS file).
ATTRIBUTIONS = (
    (("nordic-4km", "met norway", "met.no", "norwegian meteorological"), "Model results of "
     "the Norwegian Meteorological Institute (MET Norway), Nordic-4km ROMS; credit MET Norway"),
    (("croco", "benguela test model"),
     "CROCO (croco-ocean.org) Benguela test configuration"),
    (("cmems", "glorys", "copernicus", "mercator"),
     "Generated using E.U. Copernicus Marine Service Information"),
    (("gfdl", "gt4d", "gt4d011", "ferret"),
     "NOAA/GFDL model output distributed with the PMEL Ferret benchmarks (public domain)"),
    (("hycom",), "HYCOM consortium data, approved for public release; distribution unlimited"),
)


def _plt() -> ModuleType:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def attribution_for(db: Source) -> str:
    """The attribution line the shown data require (from the catalog)."""
    rows = [(s["name"], s["attributes"], s["synthetic"]) for s in db.catalog_sources()]
    lines = []
    for name, attrs, synthetic in rows:
        if synthetic:
            text = "SYNTHETIC data: the ocean_current default dataset (not observations)"
        else:
            import re
            blob = (name + " " + attrs).lower()
            text = next((t for keys, t in ATTRIBUTIONS if any(
                re.search(r"(?<![a-z0-9])" + re.escape(k) + r"(?![a-z])", blob)
                for k in keys)), f"Data: {name}")
        if text not in lines:
            lines.append(text)
    return "; ".join(lines)


def _finish(fig: Figure, path: str, attribution: str) -> str:
    if attribution:
        fig.text(0.01, 0.005, attribution, fontsize=8, color="dimgray", ha="left", va="bottom")
    fig.savefig(path, dpi=DPI)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path


def surface_valid(snap: Snapshot) -> np.ndarray:
    """(ny, nx) booleans: where the current at 0 m is known at the column's node (the
    shallowest level's value held up to the surface where the data allow it: z-levels and a
    model's top s-level; not on a file that kept only deeper levels, as the CROCO one)."""
    nz, ny, nx = snap.u.shape
    if snap.curvilinear:
        lat, lon = snap.lat.ravel(), snap.lon.ravel()
    else:
        lon2, lat2 = np.meshgrid(snap.lon, snap.lat)
        lat, lon = lat2.ravel(), lon2.ravel()
    u, v = Interpolator(snap, Method.TRILINEAR).velocity(lat, lon, np.zeros(lat.size))
    return (np.isfinite(u) & np.isfinite(v)).reshape(ny, nx)


def default_point(snap: Snapshot, surface: np.ndarray | None = None) -> tuple[float, float]:
    """The report's point when none is given: a water column inside the grid (at least one
    column in from every edge, along each axis with three columns or more), with the most
    valid levels (the deepest water on z-levels), nearest the grid's middle (in grid indices)
    among those. Preferred, in this order: inside, current known at the surface (where the
    float starts; ``surface``: :func:`surface_valid`, computed when not given), the most valid
    levels, its eight neighbours as deep (the float's first steps and the profile's cell stay
    in full columns), nearest the middle. At a grid node, so that every method's profile there
    is the column's own and the data dots are the data the methods interpolate."""
    nz, ny, nx = snap.u.shape
    count = (np.isfinite(snap.u) & np.isfinite(snap.v)).sum(axis=0)
    if not count.any():
        raise InvalidQueryError(f"snapshot {snap.time} has no valid data column: nothing to "
                                "report on")
    if surface is None:
        surface = surface_valid(snap)
    j, i = np.mgrid[0:ny, 0:nx]
    inside = np.ones((ny, nx), bool)
    if ny >= 3:
        inside &= (j >= 1) & (j <= ny - 2)
    if nx >= 3:
        inside &= (i >= 1) & (i <= nx - 2)
    water = count > 0
    # Each neighbour as deep as the column (a missing neighbour, beyond the edge, is not).
    padded = np.pad(count, 1, constant_values=-1)
    full = np.ones((ny, nx), bool)
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            full &= padded[1 + dj:1 + dj + ny, 1 + di:1 + di + nx] >= count
    middle = ((j - 0.5 * (ny - 1)) ** 2 + (i - 0.5 * (nx - 1)) ** 2).astype(float)
    # Lexicographic preference, the first key the most important (lexsort: last key first).
    keys = (middle, ~full, -count, ~(surface & water), ~(inside & water), ~water)
    best = int(np.lexsort(tuple(k.ravel() for k in keys))[0])
    jb, ib = divmod(best, nx)
    return column_position(snap, jb, ib)


def column_position(snap: Snapshot, j: int, i: int) -> tuple[float, float]:
    """(lat, lon) of column (j, i) on any grid."""
    if snap.curvilinear:
        return float(snap.lat[j, i]), float(snap.lon[j, i])
    return float(snap.lat[j]), float(snap.lon[i])


def column_depths(snap: Snapshot, j: int, i: int) -> np.ndarray:
    """The level depths of column (j, i): its own on s-levels, the shared axis otherwise."""
    return snap.depth[:, j, i] if snap.column_depths else snap.depth


def surrounding_columns(snap: Snapshot, lat: float, lon: float) -> list[tuple[int, int, float]]:
    """The data columns a point's value comes from: ``(j, i, bilinear weight)`` of the (up to)
    four surrounding nodes with non-zero weight, heaviest first."""
    if snap.curvilinear:
        from ..curvilinear import grid_of
        i, j, fx, fy = grid_of(snap.lon, snap.lat).locate_scalar(lat, lon)
        corners = [(j, i, (1 - fx) * (1 - fy)), (j, i + 1, fx * (1 - fy)),
                   (j + 1, i, (1 - fx) * fy), (j + 1, i + 1, fx * fy)]
        return sorted([c for c in corners if c[2] > 1e-12], key=lambda c: -c[2])

    def locate(ax: np.ndarray, x: float) -> list[tuple[int, float]]:
        if ax.size == 1:
            return [(0, 1.0)]
        k = int(np.clip(np.searchsorted(ax, x, side="right") - 1, 0, ax.size - 2))
        f = float(np.clip((x - ax[k]) / (ax[k + 1] - ax[k]), 0.0, 1.0))
        return [(k, 1.0 - f), (k + 1, f)]
    x = float(snap.lon[0] + (lon - snap.lon[0]) % 360.0)
    cols = [(j, i, wj * wi) for j, wj in locate(snap.lat, lat) for i, wi in locate(snap.lon, x)]
    return sorted([c for c in cols if c[2] > 1e-12], key=lambda c: -c[2])


# Line styles that keep every method visible where two coincide (newton and spline often do).
STYLES = {"nearest": dict(ls="-", lw=1.0, drawstyle="steps-mid"),
          "trilinear": dict(ls=":", lw=2.2), "newton": dict(ls=(0, (6, 3)), lw=2.4),
          "spline": dict(ls="-", lw=1.2), "pchip": dict(ls="-.", lw=1.6)}
MARKERS = ("o", "s", "^", "D")


def direction_line(direction: np.ndarray, z: np.ndarray, edges: bool = True
                   ) -> tuple[np.ndarray, np.ndarray]:
    """A direction profile (degrees in 0..360 against depth) as a line that does not cross the
    axis where the direction turns through north: broken (NaN) where two neighbours are more
    than 180 degrees apart, and with ``edges``, run out to 360 (or 0) at the depth where it
    turns through north and back in from 0 (or 360)."""
    d = np.asarray(direction, dtype=float)
    z = np.asarray(z, dtype=float)
    jumps = np.nonzero(np.abs(np.diff(d)) > 180.0)[0]
    if jumps.size == 0:
        return d, z
    xs, zs, start = [], [], 0
    for k in jumps:
        xs.append(d[start:k + 1])
        zs.append(z[start:k + 1])
        up = d[k + 1] < d[k]  # 350 -> 10: through 360 (north), upwards
        far = d[k + 1] + 360.0 if up else d[k + 1] - 360.0
        edge = 360.0 if up else 0.0
        zc = z[k] + (edge - d[k]) / (far - d[k]) * (z[k + 1] - z[k])
        if edges:
            xs.append(np.array([edge, np.nan, 360.0 - edge]))
            zs.append(np.array([zc, np.nan, zc]))
        else:
            xs.append(np.array([np.nan]))
            zs.append(np.array([np.nan]))
        start = int(k) + 1
    xs.append(d[start:])
    zs.append(z[start:])
    return np.concatenate(xs), np.concatenate(zs)


def profile_figure(snap: Snapshot, lat: float, lon: float, path: str, attribution: str,
                   max_depth: float = 4000.0) -> str:
    """Speed and direction over 0..max_depth at one point: the data of the columns the point's
    value comes from, and the five methods (the paper's Figures 12-13)."""
    return _finish(profile_axes(snap, lat, lon, max_depth), path, attribution)


def profile_axes(snap: Snapshot, lat: float, lon: float, max_depth: float = 4000.0) -> Figure:
    """The figure of :func:`profile_figure`, not yet written (matplotlib ``Figure``)."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=FIGSIZE, sharey=True)
    cols = surrounding_columns(snap, lat, lon)
    deepest = max(float(np.nanmax(column_depths(snap, j, i))) for j, i, _ in cols) \
        if cols else float(np.max(snap.depth))
    zmax = min(max_depth, deepest)
    z = np.linspace(0.0, zmax, 800)
    for m in METHODS:
        it = Interpolator(snap, m)
        u, v = it.velocity(np.full(z.size, lat), np.full(z.size, lon), z)
        a1.plot(np.hypot(u, v), z, color=COLORS[m], label=m, **STYLES[m])
        # A line through north is broken there, not drawn across the axis from 360 to 0.
        a2.plot(*direction_line(direction_deg(u, v), z, edges=m != "nearest"),
                color=COLORS[m], label=m, **STYLES[m])
    for n, (j, i, w) in enumerate(cols):
        cu, cv = snap.u[:, j, i], snap.v[:, j, i]
        cz = column_depths(snap, j, i)  # on s-levels the column's own level depths
        ok = np.isfinite(cu) & (cz <= zmax)
        clat, clon = column_position(snap, j, i)
        where = position(clat, clon, 3, ", ")
        label = (f"data at this column ({where})" if len(cols) == 1 else
                 f"data, column {where} (bilinear weight {w:.2f})")
        mk = MARKERS[n % len(MARKERS)]
        a1.plot(np.hypot(cu, cv)[ok], cz[ok], mk, color="black", ms=4, mfc="none"
                if n else "black", label=label)
        a2.plot(direction_deg(cu, cv)[ok], cz[ok], mk, color="black", ms=4, mfc="none"
                if n else "black")
    a1.set_xlabel("current speed (m/s)")
    a2.set_xlabel("direction the current flows to (degrees clockwise from north)")
    a1.set_ylabel("depth (m)")
    a1.invert_yaxis()
    a2.set_xlim(0, 360)
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    a1.legend(fontsize=8, loc="lower right")
    note = ("" if len(cols) == 1 else "; nearest takes, at each depth, the closest of these "
            "columns with data there")
    fig.suptitle(f"Vertical profile at {position(lat, lon, 3, ', ')}, {snap.time}: data and "
                 f"the five interpolation methods{note}", fontsize=11)
    fig.tight_layout(rect=(0, 0.03, 1, 0.96))
    return fig


def quiver_figure(snap: Snapshot, depth_index: int, lat: float, lon: float, path: str,
                  attribution: str, half_width: float | None = None,
                  method: Method = Method.SPLINE) -> str:
    """One depth before interpolation (the grid) and after it at 0.1 and 0.05 deg, with the land
    mask (the paper's Figures 14-18, 21-22). The interpolated panels zoom on a window."""
    plt = _plt()
    valid = np.isfinite(snap.u[depth_index])
    if snap.column_depths:  # a level is not a surface: its median depth over the water
        level_depths = snap.depth[depth_index][valid]
        depth = float(np.median(level_depths)) if level_depths.size else 0.0
    else:
        depth = float(snap.depth[depth_index])
    fig, axes = plt.subplots(1, 3, figsize=FIGSIZE, gridspec_kw={"wspace": 0.35})
    it = Interpolator(snap, method)
    if snap.curvilinear:
        glon, glat = snap.lon, snap.lat
        dlon = float(np.median(np.abs(np.diff(snap.lon, axis=1)))) if snap.lon.shape[1] > 1 \
            else 1.0
    else:
        glon, glat = np.meshgrid(snap.lon, snap.lat)
        dlon = float(np.median(np.diff(snap.lon))) if snap.lon.size > 1 else 1.0
    hw = half_width or max(4 * dlon, 0.5)
    lon0, lon1 = max(lon - hw, float(glon.min())), min(lon + hw, float(glon.max()))
    lat0, lat1 = max(lat - hw, float(glat.min())), min(lat + hw, float(glat.max()))
    speed_max = float(np.nanmax(np.hypot(snap.u[depth_index], snap.v[depth_index])) or 1.0)
    for ax, res in zip(axes, (None, 0.1, 0.05)):
        # Outside the grid: blue-grey background; land or below the seabed: grey; water: white.
        ax.set_facecolor(OUTSIDE_COLOR)
        ax.pcolormesh(glon, glat, np.where(valid, 0.0, 1.0), cmap="Greys", vmin=0,
                      vmax=1.6, shading="nearest", zorder=1)
        if res is None:
            lo, la = glon, glat
            u, v = snap.u[depth_index], snap.v[depth_index]
            step = max(1, int(max(glon.shape) / 45))
            if snap.curvilinear:  # the grid itself, in lon/lat (every ``step``-th line)
                for r in range(0, glon.shape[0], step):
                    ax.plot(glon[r], glat[r], color="0.55", lw=0.4, zorder=1.5)
                for c in range(0, glon.shape[1], step):
                    ax.plot(glon[:, c], glat[:, c], color="0.55", lw=0.4, zorder=1.5)
            lo, la, u, v = lo[::step, ::step], la[::step, ::step], u[::step, ::step], \
                v[::step, ::step]
            spacing = dlon * step
            title = (f"data grid ({'curvilinear, ' if snap.curvilinear else ''}{dlon:.3g} "
                     "deg)") + (f", one arrow in {step}" if step > 1 else "")
            if snap.column_depths:
                title += f"\ns-level {depth_index} (median {depth:.3g} m)"
            ax.add_patch(plt.Rectangle((lon0, lat0), lon1 - lon0, lat1 - lat0, fill=False,
                                       ec="tab:red", lw=1))
        else:
            gl = np.arange(lon0, lon1 + 1e-9, res)
            ga = np.arange(lat0, lat1 + 1e-9, res)
            lo, la = np.meshgrid(gl, ga)
            u, v = it.velocity(la.ravel(), lo.ravel(), np.full(lo.size, depth))
            u, v = u.reshape(lo.shape), v.reshape(lo.shape)
            step = max(1, int(max(gl.size, ga.size) / 45))
            lo, la, u, v = lo[::step, ::step], la[::step, ::step], u[::step, ::step], \
                v[::step, ::step]
            spacing = res * step
            title = f"{method} at {res} deg" + (f" (one arrow in {step})" if step > 1 else "")
            ax.set_xlim(lon0, lon1)
            ax.set_ylim(lat0, lat1)
        local = float(np.nanmax(np.hypot(u, v))) if np.isfinite(u).any() else 1.0
        # The longest arrow of a panel spans about one arrow spacing.
        q = ax.quiver(lo, la, u, v, np.hypot(u, v), cmap="viridis", clim=(0, speed_max), zorder=2,
                      angles="uv", scale_units="xy", scale=max(local, 1e-6) / spacing,
                      width=0.004)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("longitude (degrees east)")
        if res is None:
            ax.set_ylabel("latitude (degrees north)")
        # The zoomed panels keep their limits (the box takes the aspect); the grid's panel
        # its box (the limits take it). Either way round matplotlib would log "Ignoring fixed
        # limits" on stderr.
        ax.set_aspect(1.0 / max(np.cos(np.radians(lat)), 0.2),
                      adjustable="datalim" if res is None else "box")
    fig.colorbar(q, ax=axes, orientation="horizontal", fraction=0.05, pad=0.12,
                 label="current speed (m/s), arrows scaled per panel; white: water, grey: "
                       "land or below the seabed, blue-grey: outside the data grid")
    fig.suptitle(f"Currents at {depth:g} m, {snap.time}: before and after interpolation")
    return _finish(fig, path, attribution)


def holdout_maps(result: dict, path: str, attribution: str, method: Method = Method.SPLINE,
                 kind: str = "horizontal") -> str:
    """Where the hold-out errors are (the honest form of Figures 19-20, 23-24): absolute speed
    and direction errors of the dropped nodes, at the shallowest level."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=FIGSIZE)
    cols = result["points"].get((method, kind))
    if cols is None or cols[0].size == 0:
        for a in (a1, a2):
            a.text(0.5, 0.5, f"no {kind} hold-out on this grid", ha="center",
                   transform=a.transAxes)
    else:
        lon, lat, depth, pu, pv, tu, tv = cols
        top = depth == depth.min()
        es = np.abs(np.hypot(pu, pv) - np.hypot(tu, tv))[top]
        ed = np.abs((direction_deg(pu, pv) - direction_deg(tu, tv) + 180) % 360 - 180)[top]
        for a, e, label, cmap in ((a1, es, "absolute speed error (m/s)", "magma_r"),
                                  (a2, ed, "absolute direction error (degrees)", "cividis_r")):
            sc = a.scatter(lon[top], lat[top], c=e, s=8, cmap=cmap)
            fig.colorbar(sc, ax=a, label=label)
            a.set_xlabel("longitude (degrees east)")
            a.set_ylabel("latitude (degrees north)")
        a1.set_title(f"speed: RMSE {np.sqrt(np.mean(es ** 2)):.4f} m/s over {es.size} nodes")
        a2.set_title(f"direction: median {np.median(ed):.1f} deg")
        depth0 = float(depth.min())
        fig.suptitle(f"{kind.capitalize()} hold-out, {method}: every other node dropped and "
                     f"predicted, at {depth0:g} m ({result['time']})")
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return _finish(fig, path, attribution)


def timing_figure(bench: dict, path: str) -> str:
    """Query time of each method (the paper's Figures 25-26), with scipy and the paper's way."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=FIGSIZE)
    names = list(bench["methods"])
    single = [bench["methods"][m]["single_median_us"] for m in names]
    sc = {k: e for k, e in bench["scipy_rgi"].items() if "skipped" not in e}
    labels = names + (["scipy RGI linear"] if "linear" in sc else []) + \
        ["paper's way\n(SQL + fit)", "paper\n(reported)"]
    values = single + ([sc["linear"]["single_us"]] if "linear" in sc else []) + \
        [bench["paper_baseline"]["median_ms"] * 1e3,
         bench["paper_baseline"]["paper_reported_ms"] * 1e3]
    colors = [COLORS[m] for m in names] + (["tab:purple"] if "linear" in sc else []) + \
        ["tab:brown", "black"]
    a1.bar(range(len(values)), values, color=colors)
    a1.set_yscale("log")
    a1.set_xticks(range(len(values)), labels, rotation=30, ha="right", fontsize=8)
    a1.set_ylabel("single-point query time (microseconds, log scale)")
    a1.set_title("One point, hot snapshot (median)")
    thr = [bench["methods"][m]["batch_points_per_s"] for m in names]
    extra = [k for k in ("linear", "cubic") if k in sc]
    labels2 = names + [f"scipy RGI {k}" for k in extra]
    thr += [sc[k]["points_per_s"] for k in extra]
    a2.bar(range(len(thr)), thr, color=[COLORS[m] for m in names] +
           [{"linear": "tab:purple", "cubic": "violet"}[k] for k in extra])
    a2.set_yscale("log")
    a2.set_xticks(range(len(thr)), labels2, rotation=30, ha="right", fontsize=8)
    a2.set_ylabel("batch throughput (points per second, log scale)")
    a2.set_title("Batch of random ocean points, one core")
    m = bench["machine"]
    fig.suptitle(f"Query cost per method ({m['cpu']}, {m['cores']} cores)")
    fig.tight_layout(rect=(0, 0.03, 1, 0.95))
    return _finish(fig, path, "")


def float_plots(trajectories: dict, out: str, attribution: str) -> list[str]:
    """The float trajectories (the paper's Figure 27): 3-D and plan view, one line per method."""
    plt = _plt()
    paths = []
    fig = plt.figure(figsize=FIGSIZE)
    ax = fig.add_subplot(111, projection="3d")
    for m, t in trajectories.items():
        r = np.array([row[:6] for row in t.rows], dtype=float)
        if r.size:
            ax.plot(r[:, 2], r[:, 1], -r[:, 5], color=COLORS.get(m, None), lw=1.2, label=m)
    ax.ticklabel_format(useOffset=False)
    ax.set_xlabel("longitude (degrees east)", labelpad=12)
    ax.set_ylabel("latitude (degrees north)", labelpad=12)
    ax.set_zlabel("elevation (m, 0 = surface)")
    if ax.get_legend_handles_labels()[0]:  # no float took a step: nothing to name
        ax.legend(fontsize=8)
    ax.set_title("Profiling-float trajectories, one per interpolation method")
    paths.append(_finish(fig, os.path.join(out, "float_3d.png"), attribution))
    fig, ax = plt.subplots(figsize=FIGSIZE)
    for m, t in trajectories.items():
        r = np.array([row[:6] for row in t.rows], dtype=float)
        if r.size:
            ax.plot(r[:, 3] / 1e3, r[:, 4] / 1e3, color=COLORS.get(m, None), lw=1.2, label=m)
            ends = np.array([[c[2], c[3]] for c in t.cycle_ends])
            if ends.size:
                from ..geodesy import geographic_to_offset
                lat0, lon0 = r[0, 1], r[0, 2]
                e, n = geographic_to_offset(lat0, lon0, ends[:, 0], ends[:, 1])
                ax.plot(np.atleast_1d(e) / 1e3, np.atleast_1d(n) / 1e3, "o",
                        color=COLORS.get(m, None), ms=4)
    ax.plot([0], [0], "k*", ms=12, label="deployment point")
    ax.set_xlabel("east of the deployment point (km)")
    ax.set_ylabel("north of the deployment point (km)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Float trajectories in plan view (dots: surfacing at the end of each cycle)")
    paths.append(_finish(fig, os.path.join(out, "float_plan.png"), attribution))
    return paths

