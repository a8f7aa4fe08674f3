"""The PNG figures (host-only; matplotlib, imported when drawing): functions on shapes
with a shared colorbar, a point map by colour transfer, the error map of a point map
beside its cumulative curve, and the error curves of several methods.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from jfmaps.evaluate.errors import Correspondence, error_curve
from jfmaps.mesh.record import Mesh
from jfmaps.viz.colors import _pair_colors, spread_errors
from jfmaps.viz.orient import DEFAULT_VIEWS
from jfmaps.viz.render import _TITLE_PX, PANEL_PX, _draw_row, _figure, _px_axes, _save

_BAR_PX = 90  # width of the colorbar strip


_CURVE_PX = 460  # width of the error-curve panel of `plot_error_map`


def plot_functions(
    meshes: Sequence[Mesh],
    values: Sequence,
    path: str | os.PathLike,
    *,
    titles: Sequence[str] | None = None,
    label: str | None = None,
    cmap: str = "viridis",
    vmin: float | None = None,
    vmax: float | None = None,
    views: Sequence[tuple[float, float]] = DEFAULT_VIEWS,
    up: str = "auto",
) -> Path:
    """Shapes side by side, each coloured by a function on its vertices, shaded, in each
    view, with one shared colorbar; written as a PNG.

    The image is ``len(meshes) * len(views) * PANEL_PX + 90`` pixels wide and
    ``PANEL_PX + 30`` high.

    Args:
        meshes: the shapes (one or more).
        values: one (n_i,) array of vertex values per mesh (e.g. a function and its
            transfer through a map).
        path: output PNG file.
        titles: one title per mesh.
        label: colorbar label (name and units of the values).
        cmap: matplotlib colormap name.
        vmin, vmax: colour range; default: the range of all values.
        views: (azimuth, elevation) pairs in degrees (see `jfmaps.viz.orient`).
        up: ``"auto"`` or the up axis, e.g. ``"+y"``; found on the first mesh and used
            for all (views look the same way at every shape).

    Returns:
        the path written.

    Raises:
        ValueError: a value array does not match its mesh, or values are not finite.
        VizDependencyError: matplotlib is missing.

    Example:
        >>> plot_functions([m1, m2], [f1, f1[p2p_21]], "f.png", titles=["f", "transfer"])  # doctest: +SKIP
    """
    if len(meshes) != len(values) or (titles is not None and len(titles) != len(meshes)):
        raise ValueError(f"{len(meshes)} meshes need as many value arrays (and titles)")
    vals = [np.asarray(f, dtype=np.float64).ravel() for f in values]
    for m, f in zip(meshes, vals):
        if f.shape != (m.n_vertices,):
            raise ValueError(f"{f.size} values for a mesh of {m.n_vertices} vertices")
        if not np.isfinite(f).all():
            raise ValueError("the values to plot contain NaN or infinity")
    lo = min(float(f.min()) for f in vals) if vmin is None else vmin
    hi = max(float(f.max()) for f in vals) if vmax is None else vmax
    fig = _figure(len(meshes) * len(views) * PANEL_PX + _BAR_PX, PANEL_PX + _TITLE_PX)
    norm, colormap = _colormap(cmap, lo, hi)
    _draw_row(fig, meshes, [colormap(norm(f))[:, :3] for f in vals], titles, views, up)
    _colorbar(fig, norm, colormap, label, len(meshes) * len(views) * PANEL_PX)
    return _save(fig, path)


def _colormap(cmap: str, lo: float, hi: float):
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    return Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1.0), colormaps[cmap]


def _colorbar(fig, norm, colormap, label: str | None, x: int) -> None:
    from matplotlib.cm import ScalarMappable

    cax = _px_axes(fig, x + 12, _TITLE_PX + 30, 16, PANEL_PX - 60)
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=colormap), cax=cax)
    if label:
        bar.set_label(label)


def plot_correspondence(
    mesh1: Mesh,
    mesh2: Mesh,
    p2p_21,
    path: str | os.PathLike,
    *,
    titles: Sequence[str] = ("source (shape 1)", "target (shape 2): colours pulled through the map"),
    views: Sequence[tuple[float, float]] = DEFAULT_VIEWS,
    up: str = "auto",
) -> Path:
    """A point map pictured by colour transfer (`correspondence_colors`): the source
    coloured by its coordinates, the target by the colours of its matched source
    vertices; a good map gives the same smooth colouring on both, a left-right flip
    swaps colours across the plane of symmetry. Written as a PNG of
    ``2 * len(views) * PANEL_PX`` x ``PANEL_PX + 30`` pixels.

    Args:
        mesh1: source shape (n1 vertices).
        mesh2: target shape (n2 vertices).
        p2p_21: (n2,) int, 0-based vertices of shape 1.
        path: output PNG file.
        titles: the two panels' titles.
        views: (azimuth, elevation) pairs in degrees.
        up: ``"auto"`` or the up axis; found on shape 1 and used for both shapes.

    Returns:
        the path written.

    Raises:
        ValueError: the map does not fit the meshes.
        VizDependencyError: matplotlib is missing.
    """
    colors1, colors2 = _pair_colors(mesh1, mesh2, p2p_21)
    fig = _figure(2 * len(views) * PANEL_PX, PANEL_PX + _TITLE_PX)
    _draw_row(fig, [mesh1, mesh2], [colors1, colors2], titles, views, up)
    return _save(fig, path)


def plot_error_map(
    mesh1: Mesh,
    errors,
    gt: Correspondence,
    path: str | os.PathLike,
    *,
    vmax: float = 0.1,
    views: Sequence[tuple[float, float]] = DEFAULT_VIEWS,
    up: str = "auto",
) -> Path:
    """Geodesic errors of a point map on the source, beside their cumulative curve.

    The errors known at the ground-truth points are spread to all vertices by
    `spread_errors`, drawn in each view (colour range 0 to ``vmax``, in units of
    sqrt(area)), with the cumulative curve (`error_curve`) on the right. The PNG is
    ``len(views) * PANEL_PX + 90 + 460`` x ``PANEL_PX + 30`` pixels.

    Args:
        mesh1: shape 1, where the errors are measured.
        errors: (m,) errors at ``gt.idx1`` (``geodesic_errors(...).direct``), or a
            `GeodesicErrors`.
        gt: the ground truth the errors were measured against.
        path: output PNG file.
        vmax: top of the colour range (larger errors are drawn in its colour).
        views: (azimuth, elevation) pairs in degrees.
        up: ``"auto"`` or the up axis.

    Returns:
        the path written.

    Raises:
        ValueError: the errors do not fit the ground truth.
        VizDependencyError: matplotlib is missing.
    """
    direct = np.asarray(getattr(errors, "direct", errors), dtype=np.float64)
    per_vertex = spread_errors(mesh1, direct, gt.idx1)
    width = len(views) * PANEL_PX + _BAR_PX
    fig = _figure(width + _CURVE_PX, PANEL_PX + _TITLE_PX)
    norm, colormap = _colormap("inferno_r", 0.0, vmax)
    _draw_row(
        fig, [mesh1], [colormap(norm(per_vertex))[:, :3]], [f"geodesic error (mean {direct.mean():.4f})"], views, up
    )
    _colorbar(fig, norm, colormap, "error / sqrt(area)", len(views) * PANEL_PX)
    ax = _px_axes(fig, width + 100, _TITLE_PX + 10, _CURVE_PX - 120, PANEL_PX - 60)
    _curve_axes(ax, {"this map": direct})
    return _save(fig, path)


def _curve_axes(ax, curves: Mapping[str, np.ndarray], thresholds=None) -> None:
    for name, errs in curves.items():
        t, frac = error_curve(errs, thresholds)
        ax.plot(t, 100.0 * frac, label=f"{name} (mean {np.mean(errs):.4f})")
    ax.set_xlabel("geodesic error / sqrt(area)")
    ax.set_ylabel("% of points within")
    ax.set_ylim(-1, 102)  # curves at 0% and 100% stay clear of the frame
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)


def plot_error_curves(curves: Mapping[str, np.ndarray], path: str | os.PathLike, *, thresholds=None) -> Path:
    """Cumulative geodesic-error curves of several methods, labelled with their mean
    errors, as a 640 x 480 PNG.

    Args:
        curves: method name -> (m,) errors (e.g. ``geodesic_errors(...).direct``).
        path: output PNG file.
        thresholds: (t,) thresholds; default that of `error_curve` (0 to 0.25).

    Returns:
        the path written.

    Raises:
        ValueError: no curves.
        VizDependencyError: matplotlib is missing.
    """
    if not curves:
        raise ValueError("give at least one method's errors")
    fig = _figure(640, 480)
    ax = fig.add_axes((0.12, 0.12, 0.83, 0.83))
    _curve_axes(ax, {k: np.asarray(v, dtype=np.float64) for k, v in curves.items()}, thresholds)
    return _save(fig, path)
