"""The PNG renderer (host-only; matplotlib's Agg canvas, imported when drawing): a
painter's algorithm that projects the triangles orthographically, sorts them back to front
and draws them as one shaded 2D ``PolyCollection``, culling back faces on closed,
consistently oriented meshes; point clouds (`jfmaps.mesh.cloud`) drawn the same way as
shaded round markers, back to front; the layout of a row of square view panels under their
titles; and the PNG save.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jfmaps.mesh.record import Mesh, area_weighted_normals
from jfmaps.viz.deps import require
from jfmaps.viz.orient import _frame, _rotation, outward_sign

PANEL_PX = 360  # side of one view's square panel, in pixels


_DPI = 100


_TITLE_PX = 30  # height of the title strip above the panels


_AMBIENT, _DIFFUSE = 0.35, 0.65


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


def _point_colors(mesh: Mesh, vertex_rgb: np.ndarray, rot: np.ndarray):
    """A cloud's projected points sorted back to front, with colours shaded by the normals
    of its oriented local triangles (summed at each point; two-sided).

    Returns:
        xy (n', 2) screen coordinates, rgb (n', 3) in [0, 1]; points in no triangle (a
        merged copy) are left out.
    """
    p = np.asarray(mesh.vertices, dtype=np.float64) @ rot.T
    normal = area_weighted_normals(mesh) @ rot.T
    length = np.linalg.norm(normal, axis=1)
    keep = np.flatnonzero(length > 0)
    normal = normal[keep] / length[keep, None]
    light = np.array([-0.35, 0.45, 0.82])
    light /= np.linalg.norm(light)
    shade = _AMBIENT + _DIFFUSE * np.abs(normal @ light)
    rgb = vertex_rgb[keep] * shade[:, None]
    order = np.argsort(p[keep, 2])
    return p[keep][order, :2], np.clip(rgb[order], 0.0, 1.0)


def marker_size(n_points: int) -> float:
    """Marker area (points squared) of a cloud of n points in one panel: about the area
    each point covers on screen when half of them face the viewer."""
    return float(np.clip(4.5e4 / max(n_points, 1), 0.5, 30.0))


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

    if mesh.is_cloud:
        xy, rgb = _point_colors(mesh, vertex_rgb, rot)
        ax.scatter(xy[:, 0], xy[:, 1], s=marker_size(mesh.n_vertices), c=rgb, marker="o", linewidths=0)
    else:
        tri, rgb = _face_colors(mesh, vertex_rgb, rot, cull)
        # not antialiased: antialiasing leaves hairline seams between the triangles, and
        # hiding them with edges in the face colour slows the drawing down markedly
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
    return dataclasses.replace(mesh, vertices=np.asarray(mesh.vertices, dtype=np.float64) - _center(mesh))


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
