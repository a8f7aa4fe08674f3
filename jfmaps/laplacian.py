"""Cotangent stiffness and lumped mass matrices (host-only, SciPy sparse, float64).

Convention: the stiffness W is positive semi-definite, ``W_ij = -(cot a_ij + cot b_ij) / 2``
for an edge (i, j) with opposite angles a_ij, b_ij, and ``W_ii = -sum_j W_ij`` so that
``W 1 = 0``. The Laplace-Beltrami eigenproblem is ``W phi = lambda A phi`` with A the
lumped (diagonal) mass. Faces of zero area are ignored: their cotangents are undefined.

References: Pinkall & Polthier 1993 (cotangent formula); Meyer, Desbrun, Schroeder & Barr,
"Discrete differential-geometry operators for triangulated 2-manifolds", 2003 (mixed
Voronoi areas).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.sparse as sp

from .mesh import Mesh, MeshError, face_areas

__all__ = ["MassType", "cotangent_stiffness", "lumped_mass", "laplacian"]

MassType = Literal["barycentric", "voronoi"]


def _face_geometry(mesh: Mesh):
    """Faces of positive area, their areas and the cotangents of their corner angles.

    Returns:
        faces (m', 3), areas (m',), cot (m', 3) where cot[:, c] is the cotangent of the
        angle at corner c, and sq (m', 3) the squared length of the edge opposite corner c.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    areas = face_areas(mesh)
    keep = areas > 0
    f, areas = f[keep], areas[keep]
    p = v[f]  # (m, 3 corners, 3)
    # edge opposite corner c goes from corner c+1 to corner c+2
    e = np.roll(p, -2, axis=1) - np.roll(p, -1, axis=1)  # (m, 3, 3)
    sq = np.einsum("mci,mci->mc", e, e)
    # angle at corner c is between edges to c+1 and c+2: cot = (a.b) / |a x b| = (a.b)/(2 area)
    a = np.roll(p, -1, axis=1) - p
    b = np.roll(p, -2, axis=1) - p
    cot = np.einsum("mci,mci->mc", a, b) / (2.0 * areas[:, None])
    return f, areas, cot, sq


def cotangent_stiffness(mesh: Mesh) -> sp.csr_matrix:
    """Cotangent stiffness matrix W (n x n, symmetric PSD, ``W 1 = 0``), float64 CSR.

    Example:
        >>> W = cotangent_stiffness(mesh)  # doctest: +SKIP
        >>> abs(W @ np.ones(mesh.n_vertices)).max() < 1e-10
        True
    """
    n = mesh.n_vertices
    f, _, cot, _ = _face_geometry(mesh)
    # the edge opposite corner c joins corners c+1 and c+2
    i = np.roll(f, -1, axis=1).ravel()
    j = np.roll(f, -2, axis=1).ravel()
    w = 0.5 * cot.ravel()
    off = sp.coo_matrix((-w, (i, j)), shape=(n, n))
    off = off + off.T
    diag = -np.asarray(off.sum(axis=1)).ravel()
    return (off + sp.diags(diag)).tocsr()


def lumped_mass(mesh: Mesh, kind: MassType = "barycentric") -> np.ndarray:
    """Lumped vertex areas, (n,) float64, summing to the mesh area.

    Args:
        mesh: the mesh.
        kind: ``"barycentric"``: one third of the area of each adjacent triangle (the
            thesis' choice). ``"voronoi"``: mixed Voronoi areas of Meyer et al. 2003 (the
            original MATLAB code's choice): the Voronoi region inside non-obtuse triangles,
            and half / a quarter of the area at the obtuse / other corners of obtuse ones.

    Raises:
        ValueError: unknown ``kind``.
    """
    n = mesh.n_vertices
    f, areas, cot, sq = _face_geometry(mesh)
    if kind == "barycentric":
        per_corner = np.repeat(areas[:, None] / 3.0, 3, axis=1)
    elif kind == "voronoi":
        # Voronoi part of corner c: (|e_{c,c+1}|^2 cot(c+2) + |e_{c,c+2}|^2 cot(c+1)) / 8,
        # with |e_{c,c+1}| the edge opposite corner c+2.
        sq_next, sq_prev = np.roll(sq, -2, axis=1), np.roll(sq, -1, axis=1)
        cot_next, cot_prev = np.roll(cot, -2, axis=1), np.roll(cot, -1, axis=1)
        voronoi = (sq_next * cot_next + sq_prev * cot_prev) / 8.0
        obtuse = cot < 0  # corner angle > 90 degrees
        any_obtuse = obtuse.any(axis=1, keepdims=True)
        fallback = np.where(obtuse, areas[:, None] / 2.0, areas[:, None] / 4.0)
        per_corner = np.where(any_obtuse, fallback, voronoi)
    else:
        raise ValueError(f"unknown mass kind {kind!r}; use 'barycentric' or 'voronoi'")
    mass = np.bincount(f.ravel(), weights=per_corner.ravel(), minlength=n)
    return mass


def laplacian(mesh: Mesh, mass: MassType = "barycentric") -> tuple[sp.csr_matrix, np.ndarray]:
    """Stiffness W and lumped mass diagonal of a mesh: ``(cotangent_stiffness, lumped_mass)``.

    Raises:
        MeshError: if a vertex gets zero mass (it lies in no triangle of positive area).
    """
    W = cotangent_stiffness(mesh)
    A = lumped_mass(mesh, mass)
    zero = np.flatnonzero(A <= 0)
    if zero.size:
        raise MeshError(
            f"{zero.size} vertices have zero mass (e.g. {zero[:5].tolist()}): they lie in no "
            "triangle of positive area; remove them or repair the faces"
        )
    return W, A
