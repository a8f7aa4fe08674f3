"""Geodesic distances by Dijkstra on the mesh edge graph (host-only, SciPy).

Edge-graph distances over-estimate true geodesics by a few percent on irregular meshes
(paths follow edges); every number computed here is reported with
``GEODESIC_METHOD = "dijkstra-edge-graph"``. On a point cloud (`jfmaps.mesh.cloud`) the
graph is that of its local triangles: each point joined to its Delaunay neighbours among
its k nearest (a subgraph of the k-nearest-neighbour graph), coincident points joined, and
its numbers are reported with ``CLOUD_GEODESIC_METHOD``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from jfmaps.mesh.record import Mesh

GEODESIC_METHOD = "dijkstra-edge-graph"
CLOUD_GEODESIC_METHOD = "dijkstra-local-delaunay-graph"


def geodesic_method(mesh: Mesh) -> str:
    """How `geodesics_from` and `pair_geodesics` measure on this shape."""
    return CLOUD_GEODESIC_METHOD if mesh.is_cloud else GEODESIC_METHOD


_BLOCK_ELEMS = (
    1 << 20
)  # distances held at once when running many sources (8 MB: reused by malloc, no fresh pages per pass)


def edge_graph(mesh: Mesh) -> sp.csr_matrix:
    """Symmetric sparse (n, n) matrix of edge lengths."""
    f = np.asarray(mesh.faces, dtype=np.int64)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    n = mesh.n_vertices
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    # the distinct edges in lexicographic order, by one int64 each (a 1D sort: np.unique's
    # rows are sorted as byte strings, 3x slower on a 93k mesh)
    ids = np.unique(e[:, 0] * n + e[:, 1])
    e = np.column_stack([ids // n, ids % n])
    e = e[e[:, 0] != e[:, 1]]
    length = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    if mesh.is_cloud:  # a merged copy lies in no triangle: join it to its first occurrence
        from jfmaps.mesh.cloud import copies_of

        copies, rep = copies_of(mesh)
        tiny = 1e-12 * max(float(np.ptp(v, axis=0).max()), np.finfo(float).tiny)  # an edge (0 is none)
        e = np.concatenate([e, np.column_stack([copies, rep])])
        length = np.concatenate([length, np.full(copies.size, tiny)])
    g = sp.coo_matrix((length, (e[:, 0], e[:, 1])), shape=(n, n))
    return (g + g.T).tocsr()


def geodesics_from(mesh: Mesh, sources, *, graph: sp.csr_matrix | None = None) -> np.ndarray:
    """Distances from each source to every vertex, (len(sources), n) float64."""
    graph = edge_graph(mesh) if graph is None else graph
    return csgraph.dijkstra(graph, directed=False, indices=np.asarray(sources, dtype=np.int64))


def pair_geodesics(mesh: Mesh, a, b, *, graph: sp.csr_matrix | None = None, radius: float | None = None) -> np.ndarray:
    """Geodesic distances d(a_i, b_i) for index arrays a, b of equal length, (m,) float64.

    Dijkstra runs only from the distinct entries of ``b`` (or of ``a``, whichever has
    fewer), in blocks of sources so that memory stays at ``_BLOCK_ELEMS`` distances; no
    all-pairs matrix is formed. A first pass stops each search at ``radius`` (default
    ``0.05 sqrt(area)``, where a good map's errors lie); the sources whose partner was not
    reached are searched again with the radius doubled, and so on until every partner is
    reached, so the result is exact either way. The doubling keeps long distances (the
    mirrored errors of a good map, a flipped map's errors) from costing a whole-mesh search
    each: a search costs about the area of its ball, and the balls of a doubling sequence
    add up to 4/3 of the last one. A pair joins the passes only once the radius reaches its
    Euclidean distance (a lower bound of every path), which skips the passes that cannot
    reach its partner.
    """
    a = np.asarray(a, dtype=np.int64).ravel()
    b = np.asarray(b, dtype=np.int64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"index arrays differ in length: {a.shape} vs {b.shape}")
    graph = edge_graph(mesh) if graph is None else graph
    if np.unique(a).size < np.unique(b).size:
        a, b = b, a
    radius = 0.05 * np.sqrt(mesh.area) if radius is None else float(radius)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    euclid = np.linalg.norm(v[a] - v[b], axis=1)  # a lower bound of every path between them
    out = np.full(a.shape[0], np.inf)
    todo = np.arange(a.shape[0])
    longest = 0.5 * float(graph.data.sum())  # no finite path is longer than all edges
    while todo.size:
        # the last pass is unlimited: a partner in another connected component stays inf
        limit = radius if radius < longest else np.inf
        now = todo[euclid[todo] <= limit]  # the others cannot be reached within this radius
        if now.size:
            out[now] = _dijkstra_pairs(graph, a[now], b[now], limit=limit)
        if limit == np.inf:
            break
        todo = todo[~np.isfinite(out[todo])]
        radius *= 2.0
    return out


def _dijkstra_pairs(graph, a, b, limit: float) -> np.ndarray:
    sources, inverse = np.unique(b, return_inverse=True)
    out = np.empty(a.shape[0], dtype=np.float64)
    block = max(1, _BLOCK_ELEMS // max(graph.shape[0], 1))
    for start in range(0, sources.size, block):
        d = csgraph.dijkstra(graph, directed=False, indices=sources[start : start + block], limit=limit)
        sel = (inverse >= start) & (inverse < start + block)
        out[sel] = d[inverse[sel] - start, a[sel]]
    return out
