"""The Laplacian of a point cloud (host, NumPy / SciPy sparse, float64): Sharp & Crane's
construction ("A Laplacian for nonmanifold triangle meshes", SGP 2020, sec. 5.7).

The union of the points' local Delaunay triangulations (`jfmaps.mesh.cloud`) is a triangle
soup that covers the surface about three times and is neither manifold nor consistently
oriented: its tufted cover (`jfmaps.spectral.laplacian.tufted_delaunay`) is flipped to
intrinsic Delaunay, and the cotangent stiffness and lumped mass built on it are divided by
`COVER`. Everything downstream of ``(W, A)`` is the mesh pipeline's. `cloud_laplacian`
takes a cloud record (its triangles built once, when it was read); `point_cloud_laplacian`
takes bare coordinates.

Example:
    >>> W, A = point_cloud_laplacian(points, k=30)  # doctest: +SKIP
    >>> A.sum()  # about the sampled surface's area  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from jfmaps.mesh.cloud import COVER, DEFAULT_NEIGHBOURS, local_triangles
from jfmaps.mesh.record import Mesh, make_mesh
from jfmaps.spectral.laplacian import MassType, laplacian

__all__ = ["COVER", "DEFAULT_NEIGHBOURS", "TIE", "cloud_laplacian", "local_triangles", "point_cloud_laplacian"]

# springs tying merged coincident points, relative to the largest stiffness entry
TIE = 1e3


def point_cloud_mesh(points, k: int = DEFAULT_NEIGHBOURS) -> Mesh:
    """The points with their local triangles (`local_triangles`) as a plain `Mesh` (cover
    1): a triangle soup covering the surface about `COVER` times (its area is about 3 times
    the surface's)."""
    return make_mesh(np.asarray(points, dtype=np.float64), local_triangles(points, k))


def _soup_laplacian(soup: Mesh, mass: MassType) -> tuple[sp.csr_matrix, np.ndarray]:
    """The tufted intrinsic Delaunay Laplacian of a soup of cover `COVER` (a plain mesh),
    divided by the cover."""
    W, A = laplacian(soup, mass=mass, triangulation="tufted")
    if not (A > 0).all():
        bad = np.flatnonzero(A <= 0)
        raise ValueError(f"{bad.size} points lie in no local triangle (e.g. {bad[:5].tolist()}); raise k")
    return (W / COVER).tocsr(), A / COVER


def _tie_copies(W, A, first, inverse, count) -> tuple[sp.csr_matrix, np.ndarray]:
    """The Laplacian (W, A) of the distinct points (``np.unique``'s ``first``, ``inverse``,
    ``count``) spread to all points: each group's mass shared equally and its stiffness
    spread evenly among its copies, the copies tied by springs of `TIE` times the largest
    stiffness (`point_cloud_laplacian`, ``merge``)."""
    n = len(inverse)
    share = sp.csr_matrix((1.0 / count[inverse], (np.arange(n), inverse)), shape=(n, len(first)))
    copies = np.flatnonzero(first[inverse] != np.arange(n))
    rep = first[inverse[copies]]
    tie = TIE * abs(W).max()
    rows = np.r_[copies, rep, copies, rep]
    cols = np.r_[copies, rep, rep, copies]
    vals = np.r_[np.full(2 * len(copies), tie), np.full(2 * len(copies), -tie)]
    springs = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    return (share @ W @ share.T + springs).tocsr(), A[inverse] / count[inverse]


def _distinct(x: np.ndarray):
    unique, first, inverse, count = np.unique(x, axis=0, return_index=True, return_inverse=True, return_counts=True)
    return unique, first, inverse.ravel(), count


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
        unique, first, inverse, count = _distinct(x)
        if len(unique) < len(x):
            W, A = _soup_laplacian(point_cloud_mesh(unique, k), mass)
            return _tie_copies(W, A, first, inverse, count)
    return _soup_laplacian(point_cloud_mesh(x, k), mass)


def cloud_laplacian(cloud: Mesh, mass: MassType = "barycentric") -> tuple[sp.csr_matrix, np.ndarray]:
    """`point_cloud_laplacian` of a cloud record (`jfmaps.mesh.cloud.point_cloud`), on the
    local triangles it holds (built once, when it was read), its coincident points tied
    (they are vertices in no triangle of the record)."""
    x = np.asarray(cloud.vertices, dtype=np.float64)
    faces = np.asarray(cloud.faces)
    unique, first, inverse, count = _distinct(x)
    if len(unique) == len(x):
        return _soup_laplacian(make_mesh(x, faces), mass)
    W, A = _soup_laplacian(make_mesh(unique, inverse[faces]), mass)
    return _tie_copies(W, A, first, inverse, count)
