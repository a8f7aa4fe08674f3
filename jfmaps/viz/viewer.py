"""The interactive HTML viewer of a point map (host-only; plotly, imported when writing):
both shapes side by side in transferred colours, rotated together, with an optional
error map; point clouds (`jfmaps.mesh.cloud`) are drawn as markers; plotly.js is
embedded, so the page opens without a network.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jfmaps.evaluate.errors import Correspondence
from jfmaps.mesh.record import Mesh
from jfmaps.viz.colors import _pair_colors, spread_errors
from jfmaps.viz.deps import require
from jfmaps.viz.orient import DEFAULT_VIEWS, _frame, _rotation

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


def _mesh_trace(go, mesh: Mesh, *, vertexcolor=None, intensity=None, coloraxis=None, visible=True):
    v = np.asarray(mesh.vertices, dtype=np.float32)
    if mesh.is_cloud:
        marker = {"size": 2.5, "color": vertexcolor if intensity is None else intensity}
        if coloraxis is not None:
            marker["coloraxis"] = coloraxis
        return go.Scatter3d(
            x=v[:, 0], y=v[:, 1], z=v[:, 2], mode="markers", marker=marker, hoverinfo="skip", visible=visible
        )
    f = np.asarray(mesh.faces, dtype=np.int32)
    extra = {"vertexcolor": vertexcolor, "intensity": intensity, "coloraxis": coloraxis}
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
        visible=visible,
        **{key: value for key, value in extra.items() if value is not None},
    )


def _hex(rgb: np.ndarray) -> list[str]:
    """(n, 3) RGB in [0, 1] -> '#rrggbb' strings (plotly's vertex colours)."""
    b = np.round(np.clip(rgb, 0.0, 1.0) * 255).astype(np.int64)
    code = (b[:, 0] << 16) | (b[:, 1] << 8) | b[:, 2]
    return [f"#{c:06x}" for c in code]
