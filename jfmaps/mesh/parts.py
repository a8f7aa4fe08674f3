"""The largest connected part of a mesh (host-only, `largest_part`).

A mesh in several pieces (a scan's floating specks, a fingertip a hole cut off) has one
zero eigenvalue per piece, and the low eigenfunctions of the small pieces are constants
that nothing can tell apart: its spectral embedding is no longer the shape's. Matching
then prepares the shape on its largest part (by area) and lets every vertex of the
other parts follow its nearest vertex of that part in space (`jfmaps.matching.shape`:
its basis rows are that vertex's, with zero mass, so that the point maps send it where
they send its neighbour and no map lands on it).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from jfmaps.evaluate.geodesic import edge_graph
from jfmaps.mesh.record import Mesh, face_areas, make_mesh


@dataclasses.dataclass(frozen=True)
class Part:
    """The largest connected part of a mesh and how the whole mesh follows it.

    Attributes:
        mesh: the part (its vertices renumbered 0..n_part-1, same coordinates and cover).
        vertices: (n_part,) int64, each part vertex's index in the whole mesh (ascending).
        nearest: (n,) int64, for every vertex of the whole mesh the part vertex nearest to
            it in space (index into ``mesh``); a part vertex's is itself.
        share: the part's share of the whole mesh's area, in (0, 1].
        count: the number of connected parts of the whole mesh (>= 2).
    """

    mesh: Mesh
    vertices: np.ndarray
    nearest: np.ndarray
    share: float
    count: int


def largest_part(mesh: Mesh) -> Part | None:
    """The connected part of largest area of a mesh (parts joined through its faces'
    edges, `jfmaps.evaluate.geodesic.edge_graph`), or None when the mesh is connected.

    Args:
        mesh: a mesh whose every vertex is in a face (`jfmaps.mesh.validate_mesh`).

    Returns:
        `Part`, or None for a connected mesh (nothing to do).

    Example:
        >>> import numpy as np
        >>> from jfmaps.mesh.record import make_mesh
        >>> tri = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
        >>> two = make_mesh(np.vstack([2 * tri, tri + [5, 0, 0]]), [[0, 1, 2], [3, 4, 5]])
        >>> part = largest_part(two)
        >>> part.vertices.tolist(), part.nearest.tolist(), part.share
        ([0, 1, 2], [0, 1, 2, 1, 1, 1], 0.8)
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    n = mesh.n_vertices
    # (the edge graph of the geodesics: a cloud's merged copies, in no triangle, join their
    # first occurrence there)
    count, labels = csgraph.connected_components(edge_graph(mesh), directed=False)
    if count == 1:
        return None
    areas = np.bincount(labels[f[:, 0]], weights=face_areas(mesh), minlength=count)
    big = int(np.argmax(areas))
    inside = labels == big
    vertices = np.flatnonzero(inside)
    new = np.full(n, -1, dtype=np.int64)
    new[vertices] = np.arange(vertices.size)
    part = make_mesh(mesh.vertices[vertices], new[f[inside[f[:, 0]]]], cover=mesh.cover)
    nearest = new.copy()
    outside = np.flatnonzero(~inside)
    nearest[outside] = cKDTree(part.vertices).query(mesh.vertices[outside])[1]
    return Part(mesh=part, vertices=vertices, nearest=nearest, share=float(areas[big] / areas.sum()), count=count)
