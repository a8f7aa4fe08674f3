"""Point clouds (host, NumPy / SciPy): a cloud is held as a `Mesh` whose faces are the
union of its points' local triangulations (Sharp & Crane, "A Laplacian for nonmanifold
triangle meshes", SGP 2020, sec. 5.7), consistently oriented, with ``cover = COVER``.

Each point's k nearest neighbours are projected on its tangent plane (the plane of least
variance of the neighbourhood: PCA), triangulated there by 2D Delaunay, and the triangles
that contain the point (its fan) are kept. The union is a triangle soup covering the
surface about `COVER` times (a triangle is usually kept by each of its three corners);
the record's areas (`jfmaps.mesh.record.face_areas`) divide by its cover, so its area, its
unit-area normalisation, the orientation term's face integrals and the farthest-point
samples are those of the sampled surface. Each fan is turned to agree with its centre
point's normal: the file's normals when it has them, else the PCA normals made consistent
by propagation along a minimum spanning tree of the neighbour graph (Hoppe et al.,
"Surface reconstruction from unorganized points", SIGGRAPH 1992; `orient_normals`), each
connected part facing outwards. With the file's normals, each triangulation also leaves out
the neighbours that face the other way (the other side of a gap between two parts that come
close: `local_fans`). Everything downstream is the mesh
pipeline's: the Laplacian (`jfmaps.spectral.pointcloud`), the descriptors, the fit, the
point maps, the geodesics (the soup's edge graph: the local Delaunay neighbours) and the
pictures (drawn as points).

Example:
    >>> cloud = point_cloud(points)  # doctest: +SKIP
    >>> cloud.cover, cloud.area  # about the sampled surface's area  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import Delaunay, QhullError, cKDTree

from jfmaps.mesh.record import Mesh, MeshError, make_mesh

# neighbours per local triangulation (Sharp & Crane use 30)
DEFAULT_NEIGHBOURS = 30
# a triangle is kept by each of its corners whose local triangulation has it
COVER = 3


def _check_points(x: np.ndarray, k: int) -> None:
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"points must be an (n, 3) array, got shape {x.shape}")
    if not np.isfinite(x).all():
        bad = np.flatnonzero(~np.isfinite(x).all(axis=1))
        raise ValueError(
            f"the point cloud has {bad.size} points with non-finite coordinates (e.g. {bad[:5].tolist()}); "
            "remove or repair them"
        )
    if k < 3:
        raise ValueError(f"need k >= 3 neighbours per local triangulation, got k={k}")
    if x.shape[0] <= k:
        raise ValueError(f"a point cloud needs more than k={k} points (one neighbourhood), got {x.shape[0]}")


def _fan(flat: np.ndarray) -> np.ndarray | None:
    """The triangles (t, 3) of a 2D Delaunay triangulation of ``flat`` (m, 2) that hold
    its first point (indices into ``flat``), or None: a degenerate (collinear)
    neighbourhood, or no triangle holds it."""
    try:
        simplices = Delaunay(flat).simplices
    except QhullError:
        return None
    fan = simplices[(simplices == 0).any(axis=1)]
    return fan if len(fan) else None


def local_fans(points, k: int = DEFAULT_NEIGHBOURS, normals=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each point's fan of its local Delaunay triangulation (module docstring).

    With oriented ``normals``, a point's triangulation holds only the neighbours whose
    normal faces its own side (``n_i . n_j > 0``): across the gap between two parts that
    come close (a hand by a thigh, a leg by a leg) the surfaces face each other, so the
    other part's points are left out and no triangle bridges the gap. A point with fewer
    than 3 such neighbours, or whose triangulation of them is degenerate, keeps its whole
    neighbourhood. (The 39 bench pairs' vertex clouds with their meshes' vertex normals:
    `bench/RESULTS.md`, Point clouds; with estimated normals the filter cuts good edges
    where the estimate is wrong, on thin parts, and `point_cloud` does not apply it.)

    Args:
        points: (n, 3) coordinates, n > k, distinct.
        k: neighbours of each point, itself excluded (>= 3).
        normals: (n, 3) oriented normals (any length), or None: no filter.

    Returns:
        triangles (m, 3) int64 point indices (about 6 n: each point's fan, unoriented),
        centre (m,) int64 the point whose fan each triangle is, normals (n, 3) the unit
        PCA normals (unoriented) of the neighbourhoods.

    Raises:
        ValueError: too few points, k < 3, non-finite coordinates, duplicate points.
    """
    x = np.asarray(points, dtype=np.float64)
    _check_points(x, k)
    tree = cKDTree(x)
    twins = tree.query_pairs(0.0, output_type="ndarray")
    if twins.size:
        a, b = twins[0]
        raise ValueError(
            f"the point cloud has {len(twins)} duplicate points (e.g. {a} and {b} coincide); merge duplicates first"
        )
    _, nbr = tree.query(x, k + 1)  # (n, k + 1), the point itself first
    local = x[nbr] - x[:, None, :]  # (n, k + 1, 3) about the centre point
    # the tangent plane: the two directions of largest variance of each neighbourhood
    centred = local - local.mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)  # (n, 3, 3), rows by variance
    flat = np.einsum("nkd,npd->nkp", local, vt[:, :2, :])  # (n, k + 1, 2)
    if normals is None:
        facing = np.ones(nbr.shape, dtype=bool)
    else:
        nrm = np.asarray(normals, dtype=np.float64)
        facing = np.einsum("nd,nkd->nk", nrm, nrm[nbr]) > 0
        facing[:, 0] = True  # the point itself, whatever its normal
    tris, centres = [], []
    for i in range(x.shape[0]):
        fan = None
        if 3 < facing[i].sum() < facing.shape[1]:  # 3 neighbours or more face its side, not all
            same = np.flatnonzero(facing[i])  # the point itself first
            fan = _fan(flat[i][same])
            fan = None if fan is None else same[fan]
        if fan is None:
            fan = _fan(flat[i])
        if fan is None:  # a degenerate (collinear) neighbourhood contributes nothing
            continue
        tris.append(nbr[i][fan])
        centres.append(np.full(len(fan), i))
    if not tris:
        return np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64), vt[:, 2]
    return np.concatenate(tris).astype(np.int64), np.concatenate(centres).astype(np.int64), vt[:, 2]


def local_triangles(points, k: int = DEFAULT_NEIGHBOURS) -> np.ndarray:
    """The union of the points' local Delaunay triangles (`local_fans`), duplicates kept
    (they weigh as the cover does): (m, 3) int64, unoriented."""
    return local_fans(points, k)[0]


# neighbours of the orientation's propagation graph (fewer than the triangulations': the
# graph must not reach across the gap between two parts)
ORIENT_NEIGHBOURS = 10


def orient_normals(points, normals, k: int = ORIENT_NEIGHBOURS) -> np.ndarray:
    """Unoriented unit normals made consistent (module docstring: Hoppe et al. 1992).

    The k-nearest-neighbour graph is weighted by ``1 - |n_i . n_j|`` (small between nearly
    parallel normals; Hoppe's weight) plus ``|n_i . e| + |n_j . e|`` for the unit edge
    direction e (large for an edge along the normals: between two parts facing each other
    across a gap, a leg by a leg, whose normals are parallel too but opposite), its minimum
    spanning tree walked breadth first and each normal turned to agree with its parent's;
    then each connected part is turned as a whole to face outwards
    (``sum_i n_i . (x_i - centroid) > 0``). On the 43 distinct bench shapes' vertices
    (PCA normals of 30 neighbours) 93% of the normals agree in sign with the meshes'
    (Hoppe's weight alone, 30 neighbours: 88%); the others are mostly on thin parts
    (fingers, tails, ears) whose neighbourhoods span the part and whose PCA normal is ill
    defined anyway (`bench/RESULTS.md`, Point clouds).

    Args:
        points: (n, 3) coordinates; normals: (n, 3) unit normals, either sign.
        k: neighbours in the propagation graph.

    Returns:
        (n, 3) float64 normals, each equal to the input's or its negative.
    """
    x = np.asarray(points, dtype=np.float64)
    nrm = np.array(normals, dtype=np.float64)
    n = x.shape[0]
    _, nbr = cKDTree(x).query(x, min(k, n - 1) + 1)
    rows = np.repeat(np.arange(n), nbr.shape[1] - 1)
    cols = nbr[:, 1:].ravel()
    e = x[cols] - x[rows]
    e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), np.finfo(float).tiny)
    weight = (
        1.0
        - np.abs(np.einsum("id,id->i", nrm[rows], nrm[cols]))
        + np.abs(np.einsum("id,id->i", nrm[rows], e))
        + np.abs(np.einsum("id,id->i", nrm[cols], e))
        + 1e-9  # > 0: an edge, not a gap
    )
    graph = sp.coo_matrix((weight, (rows, cols)), shape=(n, n)).tocsr()
    tree = csgraph.minimum_spanning_tree(graph.maximum(graph.T))
    n_parts, labels = csgraph.connected_components(tree, directed=False)
    sign = np.ones(n)
    for part in range(n_parts):
        members = np.flatnonzero(labels == part)
        order, parent = csgraph.breadth_first_order(tree, members[0], directed=False)
        # turned iff it disagrees with its parent as given, in breadth-first order (a
        # parent's sign is settled before its children's)
        against = np.einsum("id,id->i", nrm[order[1:]], nrm[parent[order[1:]]]) < 0
        for i, p, turn in zip(order[1:].tolist(), parent[order[1:]].tolist(), against.tolist()):
            sign[i] = -sign[p] if turn else sign[p]
        outward = np.einsum("id,id->", sign[members, None] * nrm[members], x[members] - x[members].mean(axis=0))
        if outward < 0:
            sign[members] *= -1.0
    return nrm * sign[:, None]


def point_cloud(points, normals=None, k: int = DEFAULT_NEIGHBOURS) -> Mesh:
    """A point cloud as a `Mesh` record: its points, its oriented local triangles and
    ``cover = COVER`` (module docstring).

    Coincident points (a mesh's vertices along a seam) are merged: the triangles are built
    on the distinct points, and each copy stays a vertex in no triangle, which the
    Laplacian ties to its first occurrence (`jfmaps.spectral.pointcloud`), so every index
    of the input (its ground truth, its point map) is kept.

    Args:
        points: (n, 3) coordinates.
        normals: (n, 3) oriented normals (a file's): they orient the fans and leave the
            neighbours facing the other way out of each triangulation (`local_fans`); or
            None: estimated (`orient_normals`), orienting the fans only.
        k: neighbours per local triangulation.

    Raises:
        MeshError: non-finite coordinates, too few points, normals of the wrong shape or
            not finite, a distinct point in no local triangle.

    Example:
        >>> cloud = point_cloud(np.random.default_rng(0).normal(size=(500, 3)))  # doctest: +SKIP
    """
    x = np.asarray(points, dtype=np.float64)
    try:
        _check_points(x, k)
    except ValueError as exc:
        raise MeshError(str(exc)) from None
    _, first, inverse = np.unique(x, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    if normals is None:
        tri, centre, pca = local_fans(x[first], k)
        nrm = np.zeros_like(x)
        nrm[first] = orient_normals(x[first], pca)
    else:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != x.shape or not np.isfinite(nrm).all():
            raise MeshError(f"normals must be finite and of the points' shape {x.shape}, got {nrm.shape}")
        tri, centre, _ = local_fans(x[first], k, normals=nrm[first])
    tri, centre = first[tri], first[centre]  # indices of the input's points
    p = x[tri]
    facing = np.einsum("md,md->m", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), nrm[centre])
    tri = np.where((facing < 0)[:, None], tri[:, [0, 2, 1]], tri)
    covered = np.zeros(len(x), dtype=bool)
    covered[tri.ravel()] = True
    alone = np.flatnonzero(~covered & (first[inverse] == np.arange(len(x))))
    if alone.size:
        raise MeshError(
            f"{alone.size} points lie in no local triangle (e.g. {alone[:5].tolist()}); "
            f"raise k (now {k}) or remove outliers"
        )
    return make_mesh(x, tri, cover=COVER)


def as_point_cloud(mesh: Mesh, k: int = DEFAULT_NEIGHBOURS) -> Mesh:
    """A mesh's vertices as a point cloud (`point_cloud`): its faces dropped, nothing of
    them kept (normals included); a cloud is returned unchanged."""
    return mesh if mesh.cover > 1 else point_cloud(mesh.vertices, k=k)


def copies_of(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """The coincident vertices of a cloud: (copies, representatives), each copy a later
    occurrence of its representative's coordinates (int64 arrays, possibly empty)."""
    x = np.asarray(mesh.vertices)
    _, first, inverse = np.unique(x, axis=0, return_index=True, return_inverse=True)
    rep = first[inverse.ravel()]
    copies = np.flatnonzero(rep != np.arange(len(x)))
    return copies, rep[copies]
