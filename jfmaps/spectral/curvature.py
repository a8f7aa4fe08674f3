"""Signed mean curvature of a mesh or point cloud (host, NumPy / SciPy): the Laplacian of
the coordinates, ``-Delta x = 2 H n`` (Meyer, Desbrun, Schroeder & Barr, "Discrete
differential-geometry operators for triangulated 2-manifolds", 2003).

It is a fine, intrinsic-looking but extrinsic signal that tells apart what the spectrum
of a near-symmetric shape does not: on humans, the chest from the back and the face from
the back of the head (the finalists' residual, `jfmaps.matching.select.fine_signals`).

Example:
    >>> h = mean_curvature(mesh)  # (n,), 1 / length, > 0 where the surface is convex  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np

from jfmaps.mesh.record import Mesh, area_weighted_normals
from jfmaps.spectral.laplacian import laplacian

# the signal kept by the finalists' residual is clipped at these percentiles (the
# curvature of a few needle triangles or fingertips would outweigh the body)
CLIP_PERCENTILES = (1.0, 99.0)


def vertex_normals(mesh: Mesh) -> np.ndarray:
    """(n, 3) unit area-weighted vertex normals (`jfmaps.mesh.record.area_weighted_normals`
    normalised: the faces' orientation; zero on a vertex in no face of positive area)."""
    normals = area_weighted_normals(mesh)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)


def mean_curvature(mesh: Mesh, clip: tuple[float, float] | None = None) -> np.ndarray:
    """Signed mean curvature (n,) of a mesh (or a point-cloud record): ``<W X / m, N>``
    with the cotangent stiffness W and barycentric vertex areas m of
    `jfmaps.spectral.laplacian.laplacian` (a cloud's own Laplacian) and the area-weighted
    vertex normals N; units 1 / length (a sphere of radius r: 2 / r, i.e. twice the mean
    curvature, positive with outward normals).

    Args:
        mesh: the shape (its scale sets the units: unit-area meshes give scale-free values).
        clip: optional (low, high) percentiles to clip the values to, e.g.
            `CLIP_PERCENTILES`; None: none.
    """
    W, area = laplacian(mesh)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    h = np.sum((W @ v) / area[:, None] * vertex_normals(mesh), axis=1)
    if clip is not None:
        h = np.clip(h, *np.percentile(h, clip))
    return h
