"""Topological noise and holes made on purpose (host, NumPy / SciPy): test shapes of the
kind scans give, with the vertex map that carries a ground truth over.

`weld_touching` glues the parts of a surface that come close in space but lie far apart
on the surface (a hand resting on a hip, thighs that touch): the vertices of each such
contact are merged into one, which adds shortcuts to the surface's intrinsic metric (the
topological noise of the SHREC'16 TOPKIDS shapes, where limbs fuse with the body where
they touch). `cut_holes` removes the faces within a geodesic radius of some centres (the
holes of a partial scan). Both return a `Perturbed`: the new mesh and, for each old vertex,
its new index (-1: removed); `remap_truth` carries a `Correspondence` over.

Example:
    >>> welded = weld_touching(mesh, radius=0.02)  # doctest: +SKIP
    >>> gt = remap_truth(pair.gt, map2=welded.vertex_map)  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from jfmaps.evaluate.errors import Correspondence
from jfmaps.evaluate.geodesic import edge_graph
from jfmaps.mesh.record import Mesh, make_mesh


@dataclasses.dataclass(frozen=True)
class Perturbed:
    """A perturbed mesh and where the old vertices went.

    Attributes:
        mesh: the new mesh.
        vertex_map: (n_old,) int, each old vertex's index in ``mesh`` (-1: removed).
        changed: how many old vertices were merged (`weld_touching`) or removed
            (`cut_holes`).
    """

    mesh: Mesh
    vertex_map: np.ndarray
    changed: int


def _compact(vertices: np.ndarray, faces: np.ndarray, rep: np.ndarray) -> tuple[Mesh, np.ndarray]:
    """The mesh whose vertex i is ``vertices[i]`` merged into ``rep[i]`` (rep[i] = -1:
    removed): faces renamed, faces with a repeated vertex and repeated faces dropped,
    vertices in no face dropped; returns the mesh and each old vertex's new index."""
    f = rep[faces]
    f = f[(f >= 0).all(1)]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    f = f[np.sort(first)]
    used = np.unique(f)
    new = np.full(vertices.shape[0], -1, dtype=np.int64)
    new[used] = np.arange(used.size)
    vertex_map = np.where(rep >= 0, new[np.maximum(rep, 0)], -1)
    return make_mesh(vertices[used], new[f]), vertex_map


def weld_touching(mesh: Mesh, radius: float, *, min_geodesic: float | None = None) -> Perturbed:
    """Merge the vertices of touching parts (module docstring).

    Two vertices touch when they are within ``radius`` of each other in space but farther
    than ``min_geodesic`` apart along the surface (Dijkstra on the edge graph): touching
    pairs are merged, closest first and each vertex at most once, into one vertex at
    their midpoint, so that the two surfaces are zipped together (a face whose corners
    all merge with another face's is kept once). The mesh stays a triangle mesh, with
    non-manifold edges and vertices where parts were glued (the Laplacian handles them:
    `jfmaps.spectral.laplacian`, tufted cover).

    Args:
        mesh: the shape (any scale; ``radius`` and ``min_geodesic`` in its units).
        radius: contact distance in space.
        min_geodesic: least surface distance of a contact; default a tenth of the
            shape's size, ``0.1 * sqrt(area)`` (closer pairs are neighbours on the
            surface, not a contact).

    Returns:
        `Perturbed` (``changed``: vertices merged into another).
    """
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    min_geodesic = 0.1 * np.sqrt(mesh.area) if min_geodesic is None else float(min_geodesic)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    pairs = cKDTree(v).query_pairs(radius, output_type="ndarray")
    rep = np.arange(v.shape[0])
    if pairs.size:
        # a pair touches when its surface distance exceeds min_geodesic: one bounded
        # search from each vertex of a pair
        src, inv = np.unique(pairs[:, 0], return_inverse=True)
        d = csgraph.dijkstra(edge_graph(mesh), indices=src, limit=min_geodesic)
        touch = pairs[~np.isfinite(d[inv, pairs[:, 1]])]
        # glue the two surfaces vertex to vertex: the closest touching pairs first, each
        # vertex merged once (a zipper; merging whole groups would collapse the contact)
        touch = touch[np.argsort(np.linalg.norm(v[touch[:, 0]] - v[touch[:, 1]], axis=1), kind="stable")]
        used = np.zeros(v.shape[0], dtype=bool)
        v = v.copy()
        for a, b in touch:
            if not (used[a] or used[b]):
                used[a] = used[b] = True
                rep[b] = a
                v[a] = 0.5 * (v[a] + v[b])
    welded, vertex_map = _compact(v, np.asarray(mesh.faces), rep)
    return Perturbed(mesh=welded, vertex_map=vertex_map, changed=int(np.sum(rep != np.arange(rep.size))))


def cut_holes(mesh: Mesh, centers, radius: float) -> Perturbed:
    """Remove the faces whose three vertices lie within geodesic distance ``radius`` of
    one of ``centers`` (Dijkstra on the edge graph), and the vertices left in no face.

    Args:
        mesh: the shape.
        centers: (h,) int vertex indices, one per hole.
        radius: hole radius along the surface, in the mesh's units.

    Returns:
        `Perturbed` (``changed``: vertices removed).
    """
    centers = np.atleast_1d(np.asarray(centers, dtype=np.int64))
    if centers.size == 0 or centers.min() < 0 or centers.max() >= mesh.n_vertices:
        raise ValueError(f"hole centres must be vertex indices in [0, {mesh.n_vertices}), got {centers.tolist()}")
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    d = csgraph.dijkstra(edge_graph(mesh), indices=centers, limit=radius).min(axis=0)
    faces = np.asarray(mesh.faces)
    keep = ~(d[faces] <= radius).all(axis=1)
    rep = np.arange(mesh.n_vertices)
    cut, vertex_map = _compact(np.asarray(mesh.vertices, dtype=np.float64), faces[keep], rep)
    return Perturbed(mesh=cut, vertex_map=vertex_map, changed=int(np.sum(vertex_map < 0)))


def remap_truth(gt: Correspondence, map1=None, map2=None) -> Correspondence:
    """A ground truth carried over to perturbed shapes: each index through its shape's
    ``vertex_map`` (None: that shape unchanged), keeping the entries whose vertices (and
    mirrored vertices) all survive.

    Raises:
        ValueError: no entry survives.
    """

    def through(idx, vertex_map):
        if idx is None or vertex_map is None:
            return idx
        return np.asarray(vertex_map)[np.asarray(idx)]

    idx1, idx2 = through(gt.idx1, map1), through(gt.idx2, map2)
    sym1, sym2 = through(gt.idx1_sym, map1), through(gt.idx2_sym, map2)
    keep = np.all([np.asarray(i) >= 0 for i in (idx1, idx2, sym1, sym2) if i is not None], axis=0)
    if not keep.any():
        raise ValueError("no ground-truth entry survives the perturbation")
    return Correspondence(
        idx1=np.asarray(idx1)[keep],
        idx2=np.asarray(idx2)[keep],
        idx1_sym=None if sym1 is None else np.asarray(sym1)[keep],
        idx2_sym=None if sym2 is None else np.asarray(sym2)[keep],
    )
