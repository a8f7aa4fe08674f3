"""The Laplacian of a point cloud (host, NumPy / SciPy sparse, float64): Sharp & Crane's
construction ("A Laplacian for nonmanifold triangle meshes", SGP 2020, sec. 5.7).

Each point's k nearest neighbours are projected on its tangent plane (the plane of least
variance of the neighbourhood: PCA), triangulated there by 2D Delaunay, and the triangles
that contain the point are kept. The union of these local triangulations is a triangle soup
that covers the surface about three times (a triangle is usually kept by each of its three
corners) and is neither manifold nor consistently oriented: its tufted cover
(`jfmaps.spectral.laplacian.tufted_delaunay`) is flipped to intrinsic Delaunay, and the
cotangent stiffness and lumped mass built on it are divided by 3. Everything downstream of
``(W, A)`` is the mesh pipeline's.

Example:
    >>> W, A = point_cloud_laplacian(points, k=30)  # doctest: +SKIP
    >>> A.sum()  # about the sampled surface's area
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, QhullError, cKDTree

from jfmaps.mesh.record import Mesh, make_mesh
from jfmaps.spectral.laplacian import MassType, laplacian

# neighbours per local triangulation (Sharp & Crane use 30)
DEFAULT_NEIGHBOURS = 30
# a triangle is kept by each of its corners whose local triangulation has it
COVER = 3
# springs tying merged coincident points, relative to the largest stiffness entry
TIE = 1e3


def local_triangles(points, k: int = DEFAULT_NEIGHBOURS) -> np.ndarray:
    """The union of the points' local Delaunay triangles (module docstring), duplicates
    kept (they weigh as the cover does).

    Args:
        points: (n, 3) coordinates, n > k, distinct.
        k: neighbours of each point, itself excluded (>= 3).

    Returns:
        (m, 3) int64 triangles, point indices, about 6 n of them (each point's fan).

    Raises:
        ValueError: too few points, k < 3, non-finite coordinates, duplicate points.
    """
    x = np.asarray(points, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"points must be an (n, 3) array, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("the point cloud has non-finite coordinates")
    if k < 3 or x.shape[0] <= k:
        raise ValueError(f"need k >= 3 neighbours and more than k points, got k={k} and {x.shape[0]} points")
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
    out = []
    for i in range(x.shape[0]):
        try:
            simplices = Delaunay(flat[i]).simplices
        except QhullError:  # a degenerate (collinear) neighbourhood contributes nothing
            continue
        fan = simplices[(simplices == 0).any(axis=1)]
        out.append(nbr[i][fan])
    if not out:
        return np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(out).astype(np.int64)


def point_cloud_mesh(points, k: int = DEFAULT_NEIGHBOURS) -> Mesh:
    """The points with their local triangles (`local_triangles`) as a `Mesh`: a triangle
    soup covering the surface about `COVER` times (its area is about 3 times the
    surface's)."""
    return make_mesh(np.asarray(points, dtype=np.float64), local_triangles(points, k))


def point_cloud_laplacian(
    points, k: int = DEFAULT_NEIGHBOURS, mass: MassType = "barycentric", merge: bool = False
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Stiffness W (n, n) CSR and lumped mass A (n,) of a point cloud (module docstring):
    the tufted intrinsic Delaunay Laplacian of the union of local triangulations, divided
    by `COVER`. ``W 1 = 0``, W symmetric positive semi-definite, ``sum(A)`` about the
    sampled surface's area (units: those of the points, squared).

    Args:
        points: (n, 3) coordinates.
        k: neighbours per local triangulation.
        mass: lumped mass kind (`jfmaps.spectral.laplacian.lumped_mass`).
        merge: coincident points (a mesh's vertices along a seam) are refused (False) or
            merged (True): the Laplacian is built on the distinct points, each group's
            mass is shared equally and its stiffness spread evenly among the group's
            copies (a function equal on the copies keeps its energy and norm), and the
            copies are tied by springs of `TIE` times the largest stiffness, so that
            their differences sit far above the spectrum (eigenvalues ~ TIE / mass).

    Raises:
        ValueError: from `local_triangles`; a point in no local triangle (zero mass).
    """
    x = np.asarray(points, dtype=np.float64)
    if merge and x.ndim == 2:
        unique, first, inverse, count = np.unique(x, axis=0, return_index=True, return_inverse=True, return_counts=True)
        if len(unique) < len(x):
            W, A = point_cloud_laplacian(unique, k, mass)
            inverse = inverse.ravel()
            share = sp.csr_matrix((1.0 / count[inverse], (np.arange(len(x)), inverse)), shape=(len(x), len(unique)))
            copies = np.flatnonzero(first[inverse] != np.arange(len(x)))
            rep = first[inverse[copies]]
            tie = TIE * abs(W).max()
            rows = np.r_[copies, rep, copies, rep]
            cols = np.r_[copies, rep, rep, copies]
            vals = np.r_[np.full(2 * len(copies), tie), np.full(2 * len(copies), -tie)]
            springs = sp.csr_matrix((vals, (rows, cols)), shape=(len(x), len(x)))
            return (share @ W @ share.T + springs).tocsr(), A[inverse] / count[inverse]
    soup = point_cloud_mesh(x, k)
    W, A = laplacian(soup, mass=mass, triangulation="tufted")
    if not (A > 0).all():
        bad = np.flatnonzero(A <= 0)
        raise ValueError(f"{bad.size} points lie in no local triangle (e.g. {bad[:5].tolist()}); raise k")
    return (W / COVER).tocsr(), A / COVER
