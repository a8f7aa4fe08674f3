"""Pictures of shapes, correspondences and errors, and a self-contained HTML viewer
(host-only; the optional ``viz`` extra: ``pip install "jfmaps[viz]"``).

PNG pictures are drawn with matplotlib's Agg canvas (no display needed) by a small
painter's-algorithm renderer: each view projects the triangles orthographically, sorts
them back to front by depth and draws them as one 2D ``PolyCollection``, each face in its
colour times a Lambertian term of its normal; on closed, consistently oriented meshes the
faces turned away are culled first (half the drawing). Against mplot3d's
``Poly3DCollection`` it gives exact aspect and orthographic views, shading and no seams,
at the same speed on open meshes and faster on closed ones (``bench/RESULTS.md``,
"Pictures").
The HTML viewer embeds plotly.js (``Mesh3d`` traces), so it opens without a network.

matplotlib and plotly are imported inside the functions that need them: importing jfmaps
or running the CLI does not pay for them, and a missing extra raises
`VizDependencyError` naming the install command.

Orientation: a view is ``(azimuth, elevation)`` in degrees around the shape's up axis,
azimuth 0 looking along its thinnest horizontal axis (a person from the front or back,
a quadruped from the side). The up axis is given (``"+y"``, ``"-z"``, ...) or found
(``"auto"``): the floor is the side of the bounding box whose slab of nearest vertices
spreads widest (feet and paws), and up points away from it.

Conventions: ``p2p_21`` (n2,) gives for each vertex of shape 2 its vertex on shape 1, so
colours move as ``colors2 = colors1[p2p_21]``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from jfmaps.evaluate.errors import Correspondence, error_curve
from jfmaps.evaluate.geodesic import edge_graph
from jfmaps.mesh.record import Mesh

DEFAULT_VIEWS: tuple[tuple[float, float], ...] = ((-30.0, 10.0), (150.0, 10.0))


PANEL_PX = 360  # side of one view's square panel, in pixels


_DPI = 100


_BAR_PX = 90  # width of the colorbar strip


_TITLE_PX = 30  # height of the title strip above the panels


_CURVE_PX = 460  # width of the error-curve panel of `plot_error_map`


_AMBIENT, _DIFFUSE = 0.35, 0.65


_FLOOR_SLAB = 0.03  # fraction of the extent that counts as "touching the floor"


class VizDependencyError(ImportError):
    """matplotlib or plotly is missing; the message gives the install command."""


def require(*modules: str) -> None:
    """Check that the ``viz`` extra's modules are importable.

    Args:
        modules: module names, e.g. ``"matplotlib"``, ``"plotly"``.

    Raises:
        VizDependencyError: one is missing.
    """
    import importlib.util

    for name in modules:
        if importlib.util.find_spec(name) is None:
            raise VizDependencyError(
                f'pictures and the viewer need {name}, which is not installed: pip install "jfmaps[viz]"'
            )


def coordinate_colors(mesh: Mesh) -> np.ndarray:
    """A smooth colouring of a shape by its position: RGB = the coordinates, each scaled
    to [0.1, 0.9] over the bounding box (the margins keep shading visible).

    Args:
        mesh: the shape, (n, 3) vertices in any unit.

    Returns:
        (n, 3) float64 RGB in [0.1, 0.9].
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return 0.1 + 0.8 * (v - lo) / np.where(hi > lo, hi - lo, 1.0)


def correspondence_colors(mesh1: Mesh, p2p_21) -> tuple[np.ndarray, np.ndarray]:
    """Colour transfer through a point map: shape 1 coloured by `coordinate_colors`,
    shape 2 by pulling those colours back, ``colors2 = colors1[p2p_21]``.

    Args:
        mesh1: source shape (n1 vertices).
        p2p_21: (n2,) int, 0-based vertices of shape 1.

    Returns:
        colors1 (n1, 3), colors2 (n2, 3), RGB in [0, 1].

    Raises:
        ValueError: the map is not one-dimensional or points outside shape 1.

    Example:
        >>> c1, c2 = correspondence_colors(mesh, np.arange(mesh.n_vertices))  # doctest: +SKIP
        >>> bool((c1 == c2).all())
        True
    """
    p2p = _check_p2p(p2p_21, mesh1.n_vertices)
    colors1 = coordinate_colors(mesh1)
    return colors1, colors1[p2p]


def _pair_colors(mesh1: Mesh, mesh2: Mesh, p2p_21):
    colors1, colors2 = correspondence_colors(mesh1, p2p_21)
    if colors2.shape[0] != mesh2.n_vertices:
        raise ValueError(f"the point map has {colors2.shape[0]} entries for {mesh2.n_vertices} target vertices")
    return colors1, colors2


def spread_errors(mesh1: Mesh, errors, idx1) -> np.ndarray:
    """Per-vertex errors on shape 1 from errors known at ground-truth points: each vertex
    takes the error of its nearest ground-truth point along the edge graph (one
    multi-source Dijkstra); a vertex listed several times gets the mean of its errors.

    Args:
        mesh1: shape 1 (n1 vertices).
        errors: (m,) errors at the points ``idx1``, e.g. ``geodesic_errors(...).direct``.
        idx1: (m,) int, 0-based vertices of shape 1 (``Correspondence.idx1``).

    Returns:
        (n1,) float64 errors, in the units of ``errors``.

    Raises:
        ValueError: lengths differ or an index is out of range.
    """
    from scipy.sparse import csgraph

    errors = np.asarray(errors, dtype=np.float64).ravel()
    idx1 = np.asarray(idx1, dtype=np.int64).ravel()
    n = mesh1.n_vertices
    if errors.shape != idx1.shape:
        raise ValueError(f"{errors.size} errors for {idx1.size} ground-truth points")
    if idx1.size == 0 or idx1.min() < 0 or idx1.max() >= n:
        raise ValueError(f"ground-truth points must be non-empty vertices of shape 1 (0..{n - 1})")
    count = np.bincount(idx1, minlength=n)
    at_vertex = np.bincount(idx1, weights=errors, minlength=n) / np.maximum(count, 1)
    if count.all():
        return at_vertex
    seeds = np.flatnonzero(count)
    _, _, nearest = csgraph.dijkstra(
        edge_graph(mesh1), directed=False, indices=seeds, min_only=True, return_predecessors=True
    )
    # vertices in a component without ground truth keep no error (-9999 from SciPy): 0
    return np.where(nearest >= 0, at_vertex[np.maximum(nearest, 0)], 0.0)


def _check_p2p(p2p_21, n1: int) -> np.ndarray:
    p2p = np.asarray(p2p_21)
    if p2p.ndim != 1 or not np.issubdtype(p2p.dtype, np.integer):
        raise ValueError(f"the point map must be a 1-D integer array, got {p2p.dtype} {p2p.shape}")
    if p2p.size and (p2p.min() < 0 or p2p.max() >= n1):
        raise ValueError(f"the point map points outside shape 1's {n1} vertices")
    return p2p.astype(np.int64)


_AXES = {"x": 0, "y": 1, "z": 2}


def find_up_axis(mesh: Mesh) -> str:
    """The shape's up direction, by the floor heuristic: for each of the six sides of the
    bounding box, the vertices within 3% of the extent from it span a footprint (area of
    their bounding rectangle over the box's face); the widest footprint is the floor.

    Args:
        mesh: the shape.

    Returns:
        one of ``"+x", "-x", "+y", "-y", "+z", "-z"``: up points away from the floor.

    Example:
        >>> find_up_axis(load_sample_pair().mesh1)  # TOSCA stands on z = 0  # doctest: +SKIP
        '+z'
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    ext = np.maximum(v.max(axis=0) - v.min(axis=0), 1e-300)
    best, best_fp = "+y", -1.0
    for ax, name in enumerate("xyz"):
        rest = [a for a in range(3) if a != ax]
        for sign in (1.0, -1.0):
            h = sign * v[:, ax]
            slab = v[h <= h.min() + _FLOOR_SLAB * ext[ax]][:, rest]
            fp = float(np.prod((slab.max(axis=0) - slab.min(axis=0)) / ext[rest]))
            if fp > best_fp:
                best, best_fp = ("+" if sign > 0 else "-") + name, fp
    return best


def _frame(mesh: Mesh, up: str) -> np.ndarray:
    """(3, 3) rows: right, up, toward the viewer at azimuth 0 (a right-handed frame)."""
    up = find_up_axis(mesh) if up == "auto" else up
    if len(up) != 2 or up[0] not in "+-" or up[1] not in _AXES:
        raise ValueError(f"up must be 'auto' or one of +x, -x, +y, -y, +z, -z; got {up!r}")
    u = np.zeros(3)
    u[_AXES[up[1]]] = 1.0 if up[0] == "+" else -1.0
    v = np.asarray(mesh.vertices, dtype=np.float64)
    ext = v.max(axis=0) - v.min(axis=0)
    horizontal = [a for a in range(3) if a != _AXES[up[1]]]
    toward = np.zeros(3)
    toward[min(horizontal, key=lambda a: ext[a])] = 1.0
    return np.stack([np.cross(u, toward), u, toward])


def _rotation(frame: np.ndarray, view: tuple[float, float]) -> np.ndarray:
    """(3, 3) world -> camera rotation (rows: screen x, screen y, toward the viewer)."""
    az, el = np.deg2rad(view[0]), np.deg2rad(view[1])
    ca, sa, ce, se = np.cos(az), np.sin(az), np.cos(el), np.sin(el)
    turn = np.array([[ca, 0.0, -sa], [0.0, 1.0, 0.0], [sa, 0.0, ca]])  # about up
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, ce, -se], [0.0, se, ce]])  # look down by el
    return tilt @ turn @ frame


def outward_sign(mesh: Mesh) -> float:
    """Whether back faces can be culled: +1 (or -1) when the mesh is closed and
    consistently oriented with outward (inward) normals, 0 otherwise (open surfaces,
    inconsistent or non-manifold faces: every face is drawn).

    Closed and consistent: every directed edge appears once, and so does its reverse; the
    normals' side is the sign of the enclosed signed volume.

    Args:
        mesh: the shape.

    Returns:
        +1.0, -1.0 or 0.0.
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    n = np.int64(mesh.n_vertices)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    directed = np.sort(e[:, 0] * n + e[:, 1])
    reverse = np.sort(e[:, 1] * n + e[:, 0])
    if np.any(directed[1:] == directed[:-1]) or not np.array_equal(directed, reverse):
        return 0.0
    v = np.asarray(mesh.vertices, dtype=np.float64)
    volume = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum()
    return float(np.sign(volume))


def _face_colors(mesh: Mesh, vertex_rgb: np.ndarray, rot: np.ndarray, cull: float):
    """Projected triangles sorted back to front, with shaded colours; faces turned away
    from the viewer are left out when ``cull`` (`outward_sign`) is nonzero.

    Returns:
        tri (m', 3, 2) screen coordinates, rgb (m', 3) in [0, 1].
    """
    p = np.asarray(mesh.vertices, dtype=np.float64) @ rot.T
    f = np.asarray(mesh.faces)
    tri = p[f]  # (m, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    light = np.array([-0.35, 0.45, 0.82])  # from the upper left, behind the viewer
    light /= np.linalg.norm(light)
    # two-sided: on open surfaces the viewer sees both sides of the faces
    shade = _AMBIENT + _DIFFUSE * np.abs(normal @ light)
    rgb = vertex_rgb[f].mean(axis=1) * shade[:, None]
    keep = np.flatnonzero(cull * normal[:, 2] >= 0.0) if cull else np.arange(f.shape[0])
    order = keep[np.argsort(tri[keep, :, 2].mean(axis=1))]
    return tri[order, :, :2], np.clip(rgb[order], 0.0, 1.0)


def _figure(width_px: int, height_px: int):
    require("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_px / _DPI, height_px / _DPI), dpi=_DPI, facecolor="white")
    FigureCanvasAgg(fig)
    return fig


def _px_axes(fig, x: int, y: int, w: int, h: int):
    """Axes at pixel box (x from the left, y from the top, w, h)."""
    W, H = fig.get_size_inches() * _DPI
    return fig.add_axes((x / W, 1.0 - (y + h) / H, w / W, h / H))


def _draw(ax, mesh: Mesh, vertex_rgb: np.ndarray, rot: np.ndarray, cull: float, bounds) -> None:
    from matplotlib.collections import PolyCollection

    tri, rgb = _face_colors(mesh, vertex_rgb, rot, cull)
    # not antialiased: antialiasing leaves hairline seams between the triangles, and
    # hiding them with edges in the face colour costs 1.6x the drawing time
    ax.add_collection(PolyCollection(tri, facecolors=rgb, linewidths=0, antialiaseds=False))
    (x0, y0), (x1, y1) = bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_axis_off()


def _bounds(meshes: Sequence[Mesh], rots: Sequence[np.ndarray]):
    """A common square window (with a margin) that holds every projected mesh, centred."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for m, r in zip(meshes, rots):
        p = (np.asarray(m.vertices, dtype=np.float64) - _center(m)) @ r[:2].T
        lo, hi = np.minimum(lo, p.min(axis=0)), np.maximum(hi, p.max(axis=0))
    half = 0.53 * float(np.max(hi - lo))
    return (-half, -half), (half, half)


def _center(mesh: Mesh) -> np.ndarray:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    return 0.5 * (v.min(axis=0) + v.max(axis=0))


def _centered(mesh: Mesh) -> Mesh:
    return Mesh(vertices=np.asarray(mesh.vertices, dtype=np.float64) - _center(mesh), faces=mesh.faces)


def _draw_row(fig, meshes, rgbs, titles, views, up) -> None:
    """One row of panels from the left edge: each mesh in each view (one frame, that of
    the first mesh, so that a view looks the same way at every shape), its title centred
    over its panels."""
    frame = _frame(meshes[0], up)
    rots = [_rotation(frame, v) for v in views]
    bounds = _bounds([m for m in meshes for _ in views], rots * len(meshes))
    width, height = fig.get_size_inches() * _DPI
    for i, (mesh, rgb) in enumerate(zip(meshes, rgbs)):
        centered, cull = _centered(mesh), outward_sign(mesh)
        x = i * len(views) * PANEL_PX
        for j, rot in enumerate(rots):
            _draw(_px_axes(fig, x + j * PANEL_PX, _TITLE_PX, PANEL_PX, PANEL_PX), centered, rgb, rot, cull, bounds)
        if titles is not None:
            fig.text(
                (x + 0.5 * len(views) * PANEL_PX) / width,
                1.0 - 0.5 * _TITLE_PX / height,
                titles[i],
                ha="center",
                va="center",
                fontsize=11,
            )


def _save(fig, path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=_DPI, format="png")
    return path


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
        views: (azimuth, elevation) pairs in degrees (see the module docstring).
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


# Rotating one shape rotates the other: the two scenes share their camera.
_LINK_CAMERAS_JS = """
var gd = document.getElementById('{plot_id}');
var linking = false;
gd.on('plotly_relayout', function (ev) {
  if (linking) { return; }
  var src = ev['scene.camera'] ? 'scene' : (ev['scene2.camera'] ? 'scene2' : null);
  if (src === null) { return; }
  var upd = {};
  upd[(src === 'scene' ? 'scene2' : 'scene') + '.camera'] = ev[src + '.camera'];
  linking = true;
  Plotly.relayout(gd, upd).then(function () { linking = false; });
});
"""


def write_viewer(
    mesh1: Mesh,
    mesh2: Mesh,
    p2p_21,
    path: str | os.PathLike,
    *,
    gt: Correspondence | None = None,
    errors=None,
    titles: Sequence[str] = ("source (shape 1)", "target (shape 2)"),
    vmax: float = 0.1,
    up: str = "auto",
) -> Path:
    """An interactive, self-contained HTML page of a point map: both shapes side by side
    with the transferred colours (`correspondence_colors`), rotated together with the
    mouse; with ground truth, a button switches to the error map (geodesic errors,
    `geodesic_errors`, spread to every vertex of each shape by `spread_errors`: on shape 2
    at ``gt.idx2``, so each target vertex shows how far its match lands from the truth).

    plotly.js is embedded in the file (about 5 MB), so the page opens without a network.

    Args:
        mesh1: source shape (n1 vertices).
        mesh2: target shape (n2 vertices).
        p2p_21: (n2,) int, 0-based vertices of shape 1.
        path: output ``.html`` file.
        gt: optional ground truth; adds the error-map toggle.
        errors: optional (m,) errors at the ground-truth points, if already measured
            (default: ``geodesic_errors(mesh1, p2p_21, gt).direct``).
        titles: the two shapes' titles.
        vmax: top of the error colour range, in units of sqrt(area of shape 1).
        up: ``"auto"`` or the up axis; found on shape 1 and used for both.

    Returns:
        the path written.

    Raises:
        ValueError: the map or the ground truth does not fit the meshes.
        VizDependencyError: plotly is missing.
    """
    require("plotly")
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from jfmaps.evaluate.errors import geodesic_errors

    colors1, colors2 = _pair_colors(mesh1, mesh2, p2p_21)
    frame = _frame(mesh1, up)
    rot = _rotation(frame, DEFAULT_VIEWS[0])
    fig = make_subplots(
        rows=1,
        cols=2,
        specs=[[{"type": "scene"}, {"type": "scene"}]],
        subplot_titles=list(titles),
        horizontal_spacing=0.02,
    )
    meshes = (mesh1, mesh2)
    for col, (mesh, rgb) in enumerate(zip(meshes, (colors1, colors2)), 1):
        fig.add_trace(_mesh_trace(go, mesh, vertexcolor=_hex(rgb)), row=1, col=col)
    buttons = None
    if gt is not None:
        direct = geodesic_errors(mesh1, p2p_21, gt).direct if errors is None else np.asarray(errors, float)
        for col, (mesh, idx) in enumerate(zip(meshes, (gt.idx1, gt.idx2)), 1):
            fig.add_trace(
                _mesh_trace(go, mesh, intensity=spread_errors(mesh, direct, idx), coloraxis="coloraxis", visible=False),
                row=1,
                col=col,
            )
        fig.update_layout(
            coloraxis={
                "colorscale": "Inferno",
                "reversescale": True,
                "cmin": 0.0,
                "cmax": vmax,
                "colorbar": {"title": {"text": "error / sqrt(area)"}},
            }
        )
        buttons = [
            {"label": "transferred colours", "method": "update", "args": [{"visible": [True, True, False, False]}]},
            {
                "label": f"geodesic error (mean {direct.mean():.4f})",
                "method": "update",
                "args": [{"visible": [False, False, True, True]}],
            },
        ]
    camera = {
        "up": dict(zip("xyz", frame[1])),
        "eye": dict(zip("xyz", 2.4 * rot[2])),
        "projection": {"type": "orthographic"},
    }
    hidden = {"visible": False}
    scene = {"xaxis": hidden, "yaxis": hidden, "zaxis": hidden, "aspectmode": "data", "camera": camera}
    fig.update_layout(
        scene=scene,
        scene2=scene,
        margin={"l": 0, "r": 0, "t": 60, "b": 0},
        height=700,
        updatemenus=[
            {"type": "buttons", "direction": "right", "x": 0.0, "y": 1.08, "xanchor": "left", "buttons": buttons}
        ]
        if buttons
        else [],
    )
    path = Path(path)
    fig.write_html(path, include_plotlyjs=True, full_html=True, post_script=_LINK_CAMERAS_JS)
    return path


def _mesh_trace(go, mesh: Mesh, **kwargs):
    v = np.asarray(mesh.vertices, dtype=np.float32)
    f = np.asarray(mesh.faces, dtype=np.int32)
    return go.Mesh3d(
        x=v[:, 0],
        y=v[:, 1],
        z=v[:, 2],
        i=f[:, 0],
        j=f[:, 1],
        k=f[:, 2],
        flatshading=False,
        hoverinfo="skip",
        showscale=False,
        lighting={"ambient": 0.45, "diffuse": 0.7, "specular": 0.05},
        **kwargs,
    )


def _hex(rgb: np.ndarray) -> list[str]:
    """(n, 3) RGB in [0, 1] -> '#rrggbb' strings (plotly's vertex colours)."""
    b = np.round(np.clip(rgb, 0.0, 1.0) * 255).astype(np.int64)
    code = (b[:, 0] << 16) | (b[:, 1] << 8) | b[:, 2]
    return [f"#{c:06x}" for c in code]
