"""Values on vertices for pictures (host-only): colours by position, their transfer
through a point map (``p2p_21`` (n2,) gives for each vertex of shape 2 its vertex on
shape 1, so ``colors2 = colors1[p2p_21]``), and errors known at ground-truth points
spread to every vertex.
"""

from __future__ import annotations

import numpy as np

from jfmaps.evaluate.geodesic import edge_graph
from jfmaps.mesh.record import Mesh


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
        >>> bool((c1 == c2).all())  # doctest: +SKIP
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
