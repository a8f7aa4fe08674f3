"""Cotangent stiffness and lumped mass matrices (host-only, SciPy sparse, float64).

Convention: the stiffness W is positive semi-definite, ``W_ij = -(cot a_ij + cot b_ij) / 2``
for an edge (i, j) with opposite angles a_ij, b_ij, and ``W_ii = -sum_j W_ij`` so that
``W 1 = 0``. The Laplace-Beltrami eigenproblem is ``W phi = lambda A phi`` with A the
lumped (diagonal) mass. Faces of zero area are ignored: their cotangents are undefined.

Triangulation: ``"mesh"`` uses the mesh's own triangles; ``"intrinsic_delaunay"`` first
flips edges of the intrinsic triangulation (same vertices, same metric, edge lengths
measured along the surface) until every edge is Delaunay, so that every weight
``cot a_ij + cot b_ij`` is non-negative: the Laplacian then obeys a discrete maximum
principle however obtuse or sliver-shaped the input triangles are, and its eigenpairs live
on the same vertices. Mass is computed from the intrinsic triangles (same total area).
``"tufted"`` does the same on the tufted cover of Sharp & Crane, which also accepts edges
in more than two faces and inconsistently oriented faces: every face is doubled (front and
back), the copies are glued around each edge in the radial order of the faces, so that
every edge of the cover has exactly two faces, the edge lengths are mollified (so that
degenerate triangles become valid ones) and the cover is flipped to intrinsic Delaunay;
W and A are halved (the cover covers the surface twice). On an edge-manifold mesh without
degenerate triangles it gives the intrinsic Delaunay Laplacian.

References: Pinkall & Polthier 1993 (cotangent formula); Meyer, Desbrun, Schroeder & Barr,
"Discrete differential-geometry operators for triangulated 2-manifolds", 2003 (mixed
Voronoi areas); Bobenko & Springborn, "A discrete Laplace-Beltrami operator for simplicial
surfaces", 2007, and Fisher, Springborn, Schroeder & Bobenko, "An algorithm for the
construction of intrinsic Delaunay triangulations with applications to digital geometry
processing", 2007 (intrinsic Delaunay by edge flips); Sharp & Crane, "A Laplacian for
nonmanifold triangle meshes", SGP 2020 (tufted cover, intrinsic mollification).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np
import scipy.sparse as sp

from jfmaps.mesh.record import Mesh, MeshError, face_areas

MassType = Literal["barycentric", "voronoi"]


TriangulationKind = Literal["mesh", "intrinsic_delaunay", "tufted", "pointcloud"]


_DELAUNAY_TOL = 1e-12  # an edge is Delaunay when cot a + cot b >= -tol (cocircular ties)


MOLLIFY_RTOL = 1e-5  # Sharp & Crane's mollification, relative to the mean edge length


@dataclasses.dataclass(frozen=True)
class IntrinsicTriangulation:
    """A triangulation of a mesh's vertices given by edge lengths, not coordinates.

    Attributes:
        faces: (m, 3) int vertex indices; an edge may join the same two vertices twice.
        sq_lengths: (m, 3) float64, squared length of the edge opposite each corner.
        n_flips: edge flips made from the input triangulation.
        sheets: how many times the triangles cover the surface (1; 2 for the tufted
            cover): areas and cotangent weights are divided by it.
    """

    faces: np.ndarray
    sq_lengths: np.ndarray
    n_flips: int
    sheets: int = 1


def _areas_cots(sq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Areas (m,) and corner cotangents (m, 3) of triangles from squared edge lengths
    (m, 3), ``sq[:, c]`` opposite corner c: ``16 A^2 = 2 sum l_i^2 l_j^2 - sum l_i^4``
    (Heron) and ``cot_c = (l_{c+1}^2 + l_{c+2}^2 - l_c^2) / (4 A)``. Zero area: cot 0."""
    a, b, c = sq[:, 0], sq[:, 1], sq[:, 2]
    area = 0.25 * np.sqrt(np.clip(2 * (a * b + b * c + c * a) - (a * a + b * b + c * c), 0.0, None))
    num = np.roll(sq, -1, axis=1) + np.roll(sq, -2, axis=1) - sq
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = np.where(area[:, None] > 0, num / (4.0 * area[:, None]), 0.0)
    return area, cot


def _halfedge_twins(faces: np.ndarray, n: int) -> np.ndarray:
    """Twin of each half-edge (m * 3,), -1 on the boundary. Half-edge ``3 f + c`` runs from
    corner c+1 to corner c+2 of face f (it is opposite corner c).

    Raises:
        MeshError: an edge in more than two faces, or two faces that traverse an edge in
            the same direction (inconsistent orientation).
    """
    u = np.roll(faces, -1, axis=1).ravel()
    v = np.roll(faces, -2, axis=1).ravel()
    key = np.minimum(u, v).astype(np.int64) * n + np.maximum(u, v)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    counts = np.diff(np.r_[starts, ks.size])
    if counts.max(initial=0) > 2:
        raise MeshError(
            f"{int((counts > 2).sum())} edges lie in more than two faces: the intrinsic "
            "Delaunay Laplacian needs an edge-manifold mesh; use triangulation='tufted' "
            "(Sharp & Crane's cover accepts them), repair it or use triangulation='mesh'"
        )
    twin = np.full(key.size, -1, dtype=np.int64)
    pair = starts[counts == 2]
    h0, h1 = order[pair], order[pair + 1]
    if np.any(u[h0] == u[h1]):
        raise MeshError(
            f"{int((u[h0] == u[h1]).sum())} edges are traversed in the same direction by "
            "both of their faces: the faces are not consistently oriented; reorient them "
            "(e.g. trimesh's fix_normals) or use triangulation='tufted' or 'mesh'"
        )
    twin[h0], twin[h1] = h1, h0
    return twin


def intrinsic_delaunay(mesh: Mesh, max_flips: int | None = None) -> IntrinsicTriangulation:
    """Intrinsic Delaunay triangulation of a mesh by edge flips (module references).

    Every interior edge whose opposite angles sum to more than pi is flipped: the two
    triangles are unfolded into the plane and the other diagonal's length is measured
    there, so the surface metric is unchanged. Flipping continues until all edges are
    Delaunay (guaranteed to terminate). Faces of zero area are left out first, as in the
    cotangent Laplacian. A Python loop over the flips after a vectorised first test
    (the 27,894-vertex TOSCA cat: 16,485 flips in 0.4 s).

    Args:
        mesh: an edge-manifold, consistently oriented mesh.
        max_flips: safety limit (default 50 x the number of edges).

    Returns:
        `IntrinsicTriangulation`.

    Raises:
        MeshError: non-manifold edges, inconsistent orientation, or the flip limit.

    Example:
        >>> tri = intrinsic_delaunay(mesh)  # doctest: +SKIP
        >>> W, A = laplacian(mesh, triangulation="intrinsic_delaunay")  # doctest: +SKIP
    """
    f, _, _, sq = _mesh_geometry(mesh)
    twin = _halfedge_twins(f, mesh.n_vertices)
    faces, sq, n_flips = _flip_to_delaunay(f, sq, twin, max_flips)
    return IntrinsicTriangulation(faces=faces, sq_lengths=sq, n_flips=n_flips)


def _flip_to_delaunay(f: np.ndarray, sq: np.ndarray, twin: np.ndarray, max_flips: int | None):
    """Flip the edges of a triangulation given by faces f (m, 3), squared lengths sq (m, 3)
    and half-edge twins (m * 3,) (`_halfedge_twins`' convention) until every edge is
    Delaunay. Returns the new faces, squared lengths and the number of flips."""
    _, cot = _areas_cots(sq)
    cot_flat = cot.ravel()
    interior = np.flatnonzero(twin >= 0)
    bad = interior[(interior < twin[interior]) & (cot_flat[interior] + cot_flat[twin[interior]] < -_DELAUNAY_TOL)]
    if max_flips is None:
        max_flips = 50 * max(1, interior.size // 2 + int((twin < 0).sum()))
    F = f.ravel().tolist()
    L = sq.ravel().tolist()
    T = twin.tolist()
    # a stack of half-edge positions; a position may go stale when its face is flipped
    # through another edge, but every edge whose faces change is pushed again
    stack = bad.tolist()

    def cot_at(h):
        base = h - h % 3
        a, b, c = L[base], L[base + 1], L[base + 2]
        area16 = 2 * (a * b + b * c + c * a) - (a * a + b * b + c * c)
        if area16 <= 0:
            return 0.0
        return (a + b + c - 2 * L[h]) / np.sqrt(area16)  # (l1 + l2 - l0) / (4 A)

    n_flips = 0
    while stack:
        h = stack.pop()
        t = T[h]
        if t < 0:
            continue
        if cot_at(h) + cot_at(t) >= -_DELAUNAY_TOL:
            continue
        fb, c = h - h % 3, h % 3
        gb, d = t - t % 3, t % 3
        x, a, b = F[fb + c], F[fb + (c + 1) % 3], F[fb + (c + 2) % 3]
        y = F[gb + d]
        if x == y:
            continue
        h_bx, h_xa = fb + (c + 1) % 3, fb + (c + 2) % 3  # edges b->x, x->a of face f
        h_ay, h_yb = gb + (d + 1) % 3, gb + (d + 2) % 3  # edges a->y, y->b of face g
        l_ab, l_bx, l_xa, l_ay, l_yb = L[h], L[h_bx], L[h_xa], L[h_ay], L[h_yb]
        t_bx, t_xa, t_ay, t_yb = T[h_bx], T[h_xa], T[h_ay], T[h_yb]
        # unfold: a = (0, 0), b = (e, 0), x above, y below the edge
        e = np.sqrt(l_ab)
        px = (l_xa - l_bx + l_ab) / (2 * e)
        py = np.sqrt(max(l_xa - px * px, 0.0))
        qx = (l_ay - l_yb + l_ab) / (2 * e)
        qy = -np.sqrt(max(l_ay - qx * qx, 0.0))
        l_xy = (px - qx) ** 2 + (py - qy) ** 2
        # new faces f = (x, a, y), g = (x, y, b); half-edge 3 f + c is opposite corner c
        F[fb : fb + 3] = [x, a, y]
        F[gb : gb + 3] = [x, y, b]
        L[fb : fb + 3] = [l_ay, l_xy, l_xa]
        L[gb : gb + 3] = [l_yb, l_bx, l_xy]
        new = ((fb, t_ay), (fb + 1, gb + 2), (fb + 2, t_xa), (gb, t_yb), (gb + 1, t_bx), (gb + 2, fb + 1))
        for he, tw in new:
            T[he] = tw
            if tw >= 0:
                T[tw] = he
        n_flips += 1
        if n_flips > max_flips:
            raise MeshError(f"intrinsic Delaunay flipping did not finish within {max_flips} flips")
        stack.extend((fb, fb + 2, gb, gb + 1))
    return (np.asarray(F, dtype=np.int64).reshape(-1, 3), np.asarray(L, dtype=np.float64).reshape(-1, 3), n_flips)


def _mollify(sq: np.ndarray, rtol: float) -> np.ndarray:
    """Intrinsic mollification (Sharp & Crane 2020, sec. 4.5): add the smallest epsilon to
    every edge length such that each triangle satisfies the triangle inequality with
    margin ``delta = rtol * mean edge length``. sq: (m, 3) squared lengths."""
    length = np.sqrt(sq)
    delta = rtol * length.mean()
    slack = np.roll(length, -1, axis=1) + np.roll(length, -2, axis=1) - length  # l_j + l_k - l_i
    eps = max(0.0, float(np.max(delta - slack, initial=-np.inf)))
    return (length + eps) ** 2


def _tufted_cover(mesh: Mesh, mollify: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tufted cover (Sharp & Crane 2020, sec. 4.3): faces (2m, 3) (each face, then
    each face reversed), mollified squared lengths (2m, 3) and half-edge twins (6m,).

    Around each edge, the faces are sorted by the angle of their opposite vertex about the
    edge; the copy of face i whose normal points to increasing angle is glued to the copy
    of face i+1 whose normal points back (cyclically), so each cover edge has two faces
    (a boundary edge glues a face's front to its back). Faces with a repeated vertex are
    left out."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    m, n = f.shape[0], mesh.n_vertices
    p = v[f]
    e = np.roll(p, -2, axis=1) - np.roll(p, -1, axis=1)  # edge opposite corner c: c+1 -> c+2
    sq = _mollify(np.einsum("mci,mci->mc", e, e), mollify)
    swap = np.array([1, 0, 2])  # corner c of a face is corner swap[c] of its reversed copy
    faces = np.concatenate([f, f[:, swap]])
    sq_cover = np.concatenate([sq, sq[:, swap]])

    u = np.roll(f, -1, axis=1).ravel()  # front half-edge 3 i + c runs u -> w
    w = np.roll(f, -2, axis=1).ravel()
    opp = f.ravel()
    lo, hi = np.minimum(u, w), np.maximum(u, w)
    axis = v[hi] - v[lo]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    r = v[opp] - v[lo]
    r -= np.einsum("hi,hi->h", r, axis)[:, None] * axis
    key = lo * n + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    counts = np.diff(np.r_[starts, ks.size])
    group_start = np.repeat(starts, counts)  # per sorted position
    ref = r[order][starts]
    ref = np.repeat(ref / np.linalg.norm(ref, axis=1, keepdims=True), counts, axis=0)
    b2 = np.cross(axis[order], ref)
    angle = np.arctan2(np.einsum("hi,hi->h", r[order], b2), np.einsum("hi,hi->h", r[order], ref))
    order = order[np.lexsort((angle, ks))]  # by edge, then by angle about lo -> hi

    front = order
    back = 3 * (m + front // 3) + swap[front % 3]
    forward = u[front] < w[front]  # the front copy runs lo -> hi: its normal faces + angle
    plus = np.where(forward, front, back)
    minus = np.where(forward, back, front)
    pos = np.arange(order.size)
    nxt = group_start + (pos - group_start + 1) % np.repeat(counts, counts)
    twin = np.empty(6 * m, dtype=np.int64)
    twin[plus] = minus[nxt]
    twin[minus[nxt]] = plus
    return faces, sq_cover, twin


def tufted_delaunay(mesh: Mesh, mollify: float = MOLLIFY_RTOL, max_flips: int | None = None) -> IntrinsicTriangulation:
    """Intrinsic Delaunay triangulation of the tufted cover of a mesh (Sharp & Crane,
    "A Laplacian for nonmanifold triangle meshes", SGP 2020; module docstring).

    Accepts what `intrinsic_delaunay` refuses: edges in more than two faces, inconsistent
    orientation, degenerate (zero-area) triangles. The result covers the surface twice
    (``sheets=2``).

    Args:
        mesh: any triangle mesh (faces with a repeated vertex are left out).
        mollify: mollification margin relative to the mean edge length (0: none).
        max_flips: safety limit (default 50 x the number of cover edges).

    Returns:
        `IntrinsicTriangulation` with 2 m faces and ``sheets=2``.

    Raises:
        MeshError: the flip limit.

    Example:
        >>> W, A = laplacian(mesh, triangulation="tufted")  # doctest: +SKIP
    """
    faces, sq, twin = _tufted_cover(mesh, mollify)
    faces, sq, n_flips = _flip_to_delaunay(faces, sq, twin, max_flips)
    return IntrinsicTriangulation(faces=faces, sq_lengths=sq, n_flips=n_flips, sheets=2)


def _face_geometry(mesh: Mesh, triangulation: TriangulationKind = "mesh"):
    """Faces of positive area, their areas and the cotangents of their corner angles, on
    the mesh's triangles, its intrinsic Delaunay triangulation or its tufted cover.

    Returns:
        faces (m', 3), areas (m',), cot (m', 3) where cot[:, c] is the cotangent of the
        angle at corner c, and sq (m', 3) the squared length of the edge opposite corner c.
        On the tufted cover, areas and cotangents are divided by its 2 sheets, so that
        the stiffness and mass built from them are those of the surface.

    Raises:
        ValueError: unknown triangulation.
    """
    if triangulation == "mesh":
        return _mesh_geometry(mesh)
    if triangulation == "intrinsic_delaunay":
        tri = intrinsic_delaunay(mesh)
    elif triangulation == "tufted":
        tri = tufted_delaunay(mesh)
    elif triangulation == "pointcloud":
        raise ValueError(
            "the point-cloud Laplacian has no faces of its own; use laplacian(mesh, triangulation='pointcloud')"
        )
    else:
        raise ValueError(
            f"unknown triangulation {triangulation!r}; use 'mesh', 'intrinsic_delaunay', 'tufted' or 'pointcloud'"
        )
    areas, cot = _areas_cots(tri.sq_lengths)
    keep = areas > 0
    return tri.faces[keep], areas[keep] / tri.sheets, cot[keep] / tri.sheets, tri.sq_lengths[keep]


def _mesh_geometry(mesh: Mesh):
    """`_face_geometry` of the mesh's own triangles, from the coordinates."""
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


def cotangent_stiffness(mesh: Mesh, triangulation: TriangulationKind = "mesh") -> sp.csr_matrix:
    """Cotangent stiffness matrix W (n x n, symmetric PSD, ``W 1 = 0``), float64 CSR.

    Args:
        mesh: the mesh.
        triangulation: ``"mesh"``, ``"intrinsic_delaunay"`` or ``"tufted"`` (module
            docstring).

    Example:
        >>> W = cotangent_stiffness(mesh)  # doctest: +SKIP
        >>> abs(W @ np.ones(mesh.n_vertices)).max() < 1e-10  # doctest: +SKIP
        True
    """
    return _stiffness(mesh.n_vertices, *_face_geometry(mesh, triangulation))


def _stiffness(n: int, f, areas, cot, sq) -> sp.csr_matrix:
    # the edge opposite corner c joins corners c+1 and c+2
    i = np.roll(f, -1, axis=1).ravel()
    j = np.roll(f, -2, axis=1).ravel()
    w = 0.5 * cot.ravel()
    off = sp.coo_matrix((-w, (i, j)), shape=(n, n))
    off = off + off.T
    diag = -np.asarray(off.sum(axis=1)).ravel()
    return (off + sp.diags(diag)).tocsr()


def lumped_mass(mesh: Mesh, kind: MassType = "barycentric", triangulation: TriangulationKind = "mesh") -> np.ndarray:
    """Lumped vertex areas, (n,) float64, summing to the mesh area.

    Args:
        mesh: the mesh.
        triangulation: ``"mesh"``, ``"intrinsic_delaunay"`` or ``"tufted"`` (module
            docstring).
        kind: ``"barycentric"``: one third of the area of each adjacent triangle (the
            thesis' choice). ``"voronoi"``: mixed Voronoi areas of Meyer et al. 2003 (the
            original MATLAB code's choice): the Voronoi region inside non-obtuse triangles,
            and half / a quarter of the area at the obtuse / other corners of obtuse ones.

    Raises:
        ValueError: unknown ``kind``.
    """
    return _mass(mesh.n_vertices, kind, *_face_geometry(mesh, triangulation))


def _mass(n: int, kind: MassType, f, areas, cot, sq) -> np.ndarray:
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


def laplacian(
    mesh: Mesh, mass: MassType = "barycentric", triangulation: TriangulationKind = "mesh"
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Stiffness W and lumped mass diagonal of a mesh: ``(cotangent_stiffness, lumped_mass)``
    on the same triangulation (``"mesh"``, ``"intrinsic_delaunay"`` or ``"tufted"``,
    computed once), or the Laplacian of its vertices alone (``"pointcloud"``:
    `jfmaps.spectral.pointcloud.point_cloud_laplacian`, coincident vertices merged). A
    point cloud record (``mesh.is_cloud``) always gets its point-cloud Laplacian
    (`jfmaps.spectral.pointcloud.cloud_laplacian`), whatever the triangulation.

    Raises:
        MeshError: if a vertex gets zero mass (it lies in no triangle of positive area),
            or the intrinsic triangulation cannot be built (see `intrinsic_delaunay`).
    """
    if mesh.is_cloud:
        from jfmaps.spectral.pointcloud import cloud_laplacian

        return cloud_laplacian(mesh, mass=mass)
    if triangulation == "pointcloud":
        from jfmaps.spectral.pointcloud import point_cloud_laplacian

        return point_cloud_laplacian(mesh.vertices, mass=mass, merge=True)
    geometry = _face_geometry(mesh, triangulation)
    W = _stiffness(mesh.n_vertices, *geometry)
    A = _mass(mesh.n_vertices, mass, *geometry)
    zero = np.flatnonzero(A <= 0)
    if zero.size:
        raise MeshError(
            f"{zero.size} vertices have zero mass (e.g. {zero[:5].tolist()}): they lie in no "
            "triangle of positive area; remove them or repair the faces"
        )
    return W, A
