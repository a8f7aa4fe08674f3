"""Mesh validation (host-only): degenerate, duplicate and unreferenced elements,
non-manifold edges and vertices, components and boundaries (`validate_mesh`, `MeshReport`).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from jfmaps.mesh.record import Mesh, MeshError, MeshWarning, face_areas


@dataclasses.dataclass(frozen=True)
class MeshReport:
    """What `validate_mesh` found. Counts, with up to 5 example indices each.

    Attributes:
        n_vertices, n_faces: sizes.
        nonfinite_vertices: vertices with a NaN or infinite coordinate (fatal).
        out_of_range_faces: faces with an index outside [0, n) (fatal).
        degenerate_faces: faces of zero area, repeated indices included (warned; the
            Laplacian ignores them).
        duplicate_faces: faces listing the same vertex set as an earlier face (warned).
        unreferenced_vertices: vertices in no face of positive area (fatal: zero mass).
        nonmanifold_edges: edges shared by more than two faces (warned).
        nonmanifold_vertices: vertices whose faces form several fans ("bow-ties",
            warned).
        boundary_loops: number of boundary loops (information).
        components: number of connected components (warned when > 1: matching prepares
            the largest, `jfmaps.mesh.parts`).
    """

    n_vertices: int
    n_faces: int
    nonfinite_vertices: tuple[int, tuple[int, ...]]
    out_of_range_faces: tuple[int, tuple[int, ...]]
    degenerate_faces: tuple[int, tuple[int, ...]]
    duplicate_faces: tuple[int, tuple[int, ...]]
    unreferenced_vertices: tuple[int, tuple[int, ...]]
    nonmanifold_edges: tuple[int, tuple[int, ...]]
    nonmanifold_vertices: tuple[int, tuple[int, ...]]
    boundary_loops: int
    components: int


def _row_ids(rows: np.ndarray, base: int) -> np.ndarray:
    """One int64 per row of non-negative integers below ``base``, ordered and equal as the
    rows are (mixed-radix digits; 1D sorts instead of ``np.unique(axis=0)``, which sorts
    rows as byte strings, slowly on dense meshes; measured: bench/RESULTS.md, Dense meshes).
    Rows too wide for 63 bits get their rank among the distinct rows instead."""
    rows = np.asarray(rows, dtype=np.int64)
    if float(base) ** rows.shape[1] < 2.0**63:
        key = np.zeros(rows.shape[0], dtype=np.int64)
        for j in range(rows.shape[1]):
            key = key * base + rows[:, j]
        return key
    return np.unique(rows, axis=0, return_inverse=True)[1].ravel()


def _nonmanifold_vertices(f: np.ndarray, n: int) -> np.ndarray:
    """Vertices whose incident faces split into more than one edge-connected fan.

    Nodes are face corners (node ``h = c * m + face``, also the half-edge from that corner
    to the next one); two corners are joined when their faces share an edge through the
    corners' common vertex. A vertex is manifold when all its corners fall into one
    connected component (each corner's label equals the smallest at its vertex), faster
    than joining corners through sorted (edge, corner) tables (measured: bench/RESULTS.md,
    Dense meshes).
    """
    m = f.shape[0]
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    M = 3 * m
    a = np.ascontiguousarray(f.T, dtype=np.int64).ravel()  # the vertex of each corner node (int64: ids below)
    nxt = np.arange(M) + m
    nxt[2 * m :] -= M  # the next corner of the same face
    b = a[nxt]  # half-edge h runs from a[h] to b[h]
    ids = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(ids, kind="stable")
    same = ids[order[1:]] == ids[order[:-1]]
    u, w = order[:-1][same], order[1:][same]  # two half-edges of one edge
    flip = a[w] != a[u]  # w runs the other way
    rows = np.concatenate([u, nxt[u]])  # u's corners at a[u] and at b[u]
    cols = np.concatenate([np.where(flip, nxt[w], w), np.where(flip, w, nxt[w])])  # w's there
    g = sp.coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(M, M))
    _, labels = csgraph.connected_components(g, directed=False)
    smallest = np.full(n, M, dtype=labels.dtype)
    np.minimum.at(smallest, a, labels)
    return np.unique(a[labels != smallest[a]])


def _count(idx: np.ndarray) -> tuple[int, tuple[int, ...]]:
    idx = np.asarray(idx).ravel()
    return int(idx.size), tuple(int(i) for i in idx[:5])


def validate_mesh(mesh: Mesh, *, name: str = "mesh", warn: bool = True) -> MeshReport:
    """Check a mesh for the defects that break or weaken the pipeline.

    Fatal (raise `MeshError`): no faces, non-finite coordinates, face indices out of range,
    vertices in no face of positive area (they get zero mass, which makes the generalised
    eigenproblem singular). Warned (`MeshWarning`): degenerate and duplicate faces,
    non-manifold edges, several connected components. Boundary loops are only reported.
    A point cloud (``mesh.is_cloud``): non-finite coordinates and points in no local
    triangle (copies of another point aside) are fatal; coincident points (merged) and
    several connected parts of its neighbour graph are warned; its local triangles are
    non-manifold by construction and not reported.

    Args:
        mesh: the mesh.
        name: how messages refer to the mesh (a file name, say).
        warn: emit `MeshWarning`s for the non-fatal defects.

    Returns:
        A `MeshReport` with counts and example indices.

    Raises:
        MeshError: for the fatal defects above, naming counts, examples and a remedy.
    """
    if mesh.is_cloud:
        return _validate_cloud(mesh, name, warn)
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    n, m = v.shape[0], f.shape[0]
    if m == 0 or n < 3:
        raise MeshError(f"{name}: needs at least one triangle (has {n} vertices, {m} faces)")
    nonfinite = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if nonfinite.size:
        c, ex = _count(nonfinite)
        raise MeshError(f"{name}: {c} vertices have non-finite coordinates (e.g. {list(ex)}); repair or remove them")
    bad_faces = np.flatnonzero(np.any((f < 0) | (f >= n), axis=1))
    if bad_faces.size:
        c, ex = _count(bad_faces)
        raise MeshError(
            f"{name}: {c} faces index vertices outside [0, {n}) (e.g. faces {list(ex)}); the file is corrupt or 1-based"
        )
    areas = face_areas(mesh)
    scale = max(float(np.ptp(v, axis=0).max()), np.finfo(float).tiny)
    positive = areas > 1e-14 * scale**2
    degenerate = np.flatnonzero(~positive)
    good = np.flatnonzero(positive)
    _, first = np.unique(_row_ids(np.sort(f, axis=1), n), return_index=True)
    is_first = np.zeros(m, dtype=bool)
    is_first[first] = True
    duplicate = np.flatnonzero(~is_first)
    referenced = np.zeros(n, dtype=bool)
    referenced[f[good].ravel()] = True
    unreferenced = np.flatnonzero(~referenced)

    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, edge_first, counts = np.unique(_row_ids(edges, n), return_index=True, return_counts=True)
    uniq = edges[edge_first]
    nonmanifold = np.flatnonzero(counts > 2)
    bnd = uniq[counts == 1]
    if bnd.size:
        g = sp.coo_matrix((np.ones(len(bnd)), (bnd[:, 0], bnd[:, 1])), shape=(n, n))
        n_bc, labels = csgraph.connected_components(g, directed=False)
        boundary_loops = int(np.count_nonzero(np.bincount(labels[bnd.ravel()])))
    else:
        boundary_loops = 0
    adj = sp.coo_matrix((np.ones(len(uniq)), (uniq[:, 0], uniq[:, 1])), shape=(n, n))
    n_comp, labels = csgraph.connected_components(adj, directed=False)
    components = int(np.count_nonzero(np.bincount(labels[referenced]))) if referenced.any() else 0

    report = MeshReport(
        n_vertices=n,
        n_faces=m,
        nonfinite_vertices=_count(nonfinite),
        out_of_range_faces=_count(bad_faces),
        degenerate_faces=_count(degenerate),
        duplicate_faces=_count(duplicate),
        unreferenced_vertices=_count(unreferenced),
        nonmanifold_edges=_count(nonmanifold),
        nonmanifold_vertices=_count(_nonmanifold_vertices(f[good], n)),
        boundary_loops=boundary_loops,
        components=components,
    )
    if unreferenced.size:
        c, ex = report.unreferenced_vertices
        raise MeshError(
            f"{name}: {c} vertices belong to no triangle of positive area (e.g. {list(ex)}); "
            "they would get zero mass. Remove them (this renumbers vertices, so remap any "
            "ground truth) or fix the faces"
        )
    if warn:
        notes = []
        if degenerate.size:
            notes.append(
                f"{report.degenerate_faces[0]} degenerate (zero-area) faces, e.g. "
                f"{list(report.degenerate_faces[1])}, ignored by the Laplacian"
            )
        if duplicate.size:
            notes.append(f"{report.duplicate_faces[0]} duplicate faces, e.g. {list(report.duplicate_faces[1])}")
        if nonmanifold.size:
            notes.append(f"{report.nonmanifold_edges[0]} non-manifold edges")
        if report.nonmanifold_vertices[0]:
            c, ex = report.nonmanifold_vertices
            notes.append(f"{c} non-manifold vertices (bow-ties), e.g. {list(ex)}")
        if components > 1:
            notes.append(_parts_note(components, "connected components"))
        if notes:
            warnings.warn(f"{name}: " + "; ".join(notes), MeshWarning, stacklevel=2)
    return report


def _parts_note(count: int, what: str) -> str:
    return f"{count} {what} (matching prepares the largest; the others follow its nearest vertices: --parts)"


def _validate_cloud(mesh: Mesh, name: str, warn: bool) -> MeshReport:
    """`validate_mesh` of a point cloud record (`jfmaps.mesh.cloud`)."""
    from jfmaps.mesh.cloud import copies_of

    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    n, m = v.shape[0], f.shape[0]
    nonfinite = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if nonfinite.size:
        c, ex = _count(nonfinite)
        raise MeshError(f"{name}: {c} points have non-finite coordinates (e.g. {list(ex)}); repair or remove them")
    copies, _ = copies_of(mesh)
    referenced = np.zeros(n, dtype=bool)
    referenced[f.ravel()] = True
    alone = np.flatnonzero(~referenced)
    alone = alone[~np.isin(alone, copies)]
    if m == 0 or alone.size:
        c, ex = _count(alone)
        raise MeshError(f"{name}: {c} points lie in no local triangle (e.g. {list(ex)}); remove outliers")
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    adj = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, labels = csgraph.connected_components(adj, directed=False)
    components = int(np.unique(labels[referenced]).size)
    none = (0, ())
    report = MeshReport(
        n_vertices=n,
        n_faces=m,
        nonfinite_vertices=none,
        out_of_range_faces=none,
        degenerate_faces=none,
        duplicate_faces=none,
        unreferenced_vertices=none,
        nonmanifold_edges=none,
        nonmanifold_vertices=none,
        boundary_loops=0,
        components=components,
    )
    if warn:
        notes = []
        if copies.size:
            c, ex = _count(copies)
            notes.append(f"{c} points coincide with earlier ones (e.g. {list(ex)}); merged, their indices kept")
        if components > 1:
            notes.append(_parts_note(components, "connected parts of the neighbour graph"))
        if notes:
            warnings.warn(f"{name}: " + "; ".join(notes), MeshWarning, stacklevel=3)
    return report
