"""Samples of a mesh: farthest-point samples of its vertices, and random surface samples.

`farthest_point_sampling` (device, jitted): each new sample is the vertex farthest (in 3D)
from those already chosen; O(n s) time, O(n) memory, one compiled loop; no geodesic
distances. `farthest_samples` (host, NumPy and SciPy's KD-tree): the same rule over a
grid-thinned candidate set with local distance updates, for dense meshes.
`surface_samples` (host): points drawn uniformly on the surface, a scan-like point cloud.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from jfmaps.mesh.record import Mesh, face_areas


@partial(jax.jit, static_argnames=("n_samples",))
def farthest_point_sampling(
    points: jax.Array, n_samples: int, start: int = 0, valid: jax.Array | None = None
) -> jax.Array:
    """Indices of ``n_samples`` farthest-point samples of ``points`` (n, d), starting at
    ``start``; (n_samples,) int, distinct while ``n_samples`` does not exceed the number
    of valid points.

    ``valid`` (n,) bool marks the real points (padding contract: padded vertices are never
    sampled); ``start`` must be valid.

    Example:
        >>> sub = farthest_point_sampling(mesh.vertices, 1000)  # doctest: +SKIP
    """
    n = points.shape[0]
    if not 0 < n_samples <= n:
        raise ValueError(f"n_samples must be in [1, {n}], got {n_samples}")
    idx = jnp.zeros(n_samples, dtype=jnp.int32).at[0].set(start)
    # invalid points sit at distance -1 forever: argmax never picks them
    floor = jnp.zeros(n, points.dtype) if valid is None else jnp.where(valid, 0.0, -1.0).astype(points.dtype)
    dist = jnp.where(floor < 0, floor, jnp.sum((points - points[start]) ** 2, axis=1))

    def body(i, state):
        idx, dist = state
        nxt = jnp.argmax(dist).astype(jnp.int32)
        dist = jnp.where(floor < 0, floor, jnp.minimum(dist, jnp.sum((points - points[nxt]) ** 2, axis=1)))
        return idx.at[i].set(nxt), dist

    idx, _ = jax.lax.fori_loop(1, n_samples, body, (idx, dist))
    return idx


THIN_POINTS = 50_000  # candidates of the farthest-point sampling of dense meshes (about)


def _farthest_points(points: np.ndarray, m: int) -> np.ndarray:
    """Farthest-point sampling of points (c, 3) from the first, float64 squared distances,
    ties to the lowest index. Each new sample j can only lower the distances of the
    points within the largest current distance ``sqrt(d_j)`` of it: those are found in a
    KD-tree, so that late samples touch a few points each (3,000 samples of 50,000
    candidates: about a tenth of the time of the dense update of
    `jfmaps.mesh.sampling.farthest_point_sampling`)."""
    tree = cKDTree(points)
    picked = np.zeros(m, dtype=np.int64)
    d = np.sum((points - points[0]) ** 2, axis=1)
    for i in range(1, m):
        j = int(np.argmax(d))
        picked[i] = j
        near = np.asarray(tree.query_ball_point(points[j], np.sqrt(d[j]), return_sorted=False), dtype=np.intp)
        d[near] = np.minimum(d[near], np.sum((points[near] - points[j]) ** 2, axis=1))
    return picked


def farthest_samples(vertices: np.ndarray, area: float, n_samples: int) -> np.ndarray:
    """Farthest-point samples of a dense mesh's vertices, in O(n + THIN_POINTS m) time at most.

    Farthest-point sampling over all n vertices costs O(n m) (19 s of CPU for 3,000
    samples of a 446k-vertex mesh); here it runs over at most about `THIN_POINTS`
    candidates: the first vertex of each occupied cube of a grid of side
    ``sqrt(area / THIN_POINTS)`` (all vertices when n <= THIN_POINTS). The candidate grid
    does not depend on m, so the first m' samples of m are the m' samples. Euclidean
    distances, from the first candidate, with local updates (`_farthest_points`);
    deterministic.

    Args:
        vertices: (n, 3) positions.
        area: total surface area (units: length^2).
        n_samples: m, 1 <= m <= n.

    Returns:
        (m,) int64 vertex indices, in sampling order.

    Raises:
        ValueError: n_samples out of range, or more samples than grid candidates.
    """
    v = np.asarray(vertices, dtype=np.float64)
    n = v.shape[0]
    if not isinstance(n_samples, (int, np.integer)) or isinstance(n_samples, bool) or not 1 <= n_samples <= n:
        raise ValueError(f"samples must be an integer in [1, {n}] (the number of vertices), got {n_samples!r}")
    candidates = np.arange(n)
    if n > THIN_POINTS:
        cube = np.floor((v - v.min(axis=0)) / np.sqrt(area / THIN_POINTS)).astype(np.int64)
        key = (cube[:, 0] * (cube[:, 1].max() + 1) + cube[:, 1]) * (cube[:, 2].max() + 1) + cube[:, 2]
        candidates = np.sort(np.unique(key, return_index=True)[1])
    if n_samples > candidates.size:
        raise ValueError(
            f"samples={n_samples} exceeds the {candidates.size} grid candidates of this mesh; "
            f"use at most {candidates.size}"
        )
    return candidates[_farthest_points(v[candidates], int(n_samples))]


def surface_samples(mesh: Mesh, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
    """n points drawn uniformly on a mesh's surface: each in a face chosen with probability
    proportional to its area, at uniform barycentric coordinates (``sqrt`` of the first
    uniform draw); a scan-like point cloud (`jfmaps.mesh.cloud.point_cloud`) of the shape.

    Args:
        mesh: the shape.
        n: number of points.
        rng: a NumPy ``Generator`` (consumed), or a seed for one.

    Returns:
        (n, 3) float64 points.

    Example:
        >>> x = surface_samples(mesh, 5000, rng=0)  # doctest: +SKIP
    """
    rng = np.random.default_rng(rng)
    areas = face_areas(mesh)
    f = np.asarray(mesh.faces)[rng.choice(len(areas), size=n, p=areas / areas.sum())]
    r1, r2 = np.sqrt(rng.random((n, 1))), rng.random((n, 1))
    v = np.asarray(mesh.vertices, dtype=np.float64)
    return (1 - r1) * v[f[:, 0]] + r1 * (1 - r2) * v[f[:, 1]] + r1 * r2 * v[f[:, 2]]
