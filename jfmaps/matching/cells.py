"""Vertex cells of a dense mesh for the coarse-to-fine point-map search (host builder,
device record).

`vertex_cells` groups the vertices in cells of equal size by median bisection (a 3D
KD-tree's leaves) and gives each cell its representatives and nearest cells; the search
that uses them is `jfmaps.matching.convert.fmap_to_p2p_cells`. Host-only builder (NumPy,
SciPy's KD-tree); `Cells` is a pytree of int32 arrays for the device.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
from scipy.spatial import cKDTree


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Cells:
    """The vertices of one shape in L spatially compact cells of at most c vertices each
    (`jfmaps.matching.cells.vertex_cells`), for `fmap_to_p2p_cells`.

    Attributes:
        members: (L, c) int32 vertex indices of each cell, padded with -1.
        centre: (L,) int32 the member nearest to each cell's centroid.
        reps: (L, R) int32 representatives spread over each cell (the centres of R parts).
        neighbours: (L, K) int32 the K cells with the nearest centroids (3D, Euclidean),
            the cell itself first.
        cell_of: (n,) int32 the cell of each vertex.
    """

    members: jax.Array | np.ndarray
    centre: jax.Array | np.ndarray
    reps: jax.Array | np.ndarray
    neighbours: jax.Array | np.ndarray
    cell_of: jax.Array | np.ndarray


CELL_SIZE = 128  # vertices per cell of the coarse-to-fine search (at most)


CELL_NEIGHBOURS = 4  # source cells searched around each image of a target cell's representative


CELL_REPS_LOG2 = 3  # 2^3 = 8 representatives per cell


def _bisect(v: np.ndarray, depth: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Median bisection of the points v (n, 3) along each group's longest bounding-box
    side, ``depth`` times: the final order (n,) and the group bounds at every level
    (level d: 2^d + 1 offsets into the order; groups of floor or ceil of n / 2^d)."""
    n = v.shape[0]
    order = np.arange(n)
    bounds = [np.array([0, n])]
    for _ in range(depth):
        b = bounds[-1]
        seg = np.repeat(np.arange(b.size - 1), np.diff(b))
        pts = v[order]
        starts = b[:-1]
        extent = np.maximum.reduceat(pts, starts, axis=0) - np.minimum.reduceat(pts, starts, axis=0)
        axis = np.argmax(extent, axis=1)
        order = order[np.lexsort((order, pts[np.arange(n), axis[seg]], seg))]
        mids = starts + np.diff(b) // 2
        bounds.append(np.append(np.stack([starts, mids], axis=1).ravel(), n))
    return order, bounds


def _groups(v: np.ndarray, order: np.ndarray, bounds: np.ndarray):
    """(members (G, c) padded with -1, centroids (G, 3), the member nearest each centroid
    (G,)) of the groups ``order[bounds[g]:bounds[g + 1]]``."""
    sizes = np.diff(bounds)
    G, n = sizes.size, order.size
    members = np.full((G, int(sizes.max())), -1, dtype=np.int64)
    seg = np.repeat(np.arange(G), sizes)
    members[seg, np.arange(n) - bounds[:-1][seg]] = order
    centroids = np.add.reduceat(v[order], bounds[:-1], axis=0) / sizes[:, None]
    gap = np.where(members >= 0, np.linalg.norm(v[members] - centroids[:, None, :], axis=2), np.inf)
    return members, centroids, members[np.arange(G), np.argmin(gap, axis=1)]


def vertex_cells(vertices: np.ndarray, cell_size: int = CELL_SIZE, n_neighbours: int = CELL_NEIGHBOURS):
    """The vertices grouped in cells of equal size for `jfmaps.matching.convert.fmap_to_p2p_cells`.

    Median bisection along the longest side of each group's bounding box (the leaves of a
    balanced 3D KD-tree): ``depth = ceil(log2(n / cell_size))`` levels give ``L = 2^depth``
    cells of ``floor(n / L)`` or ``ceil(n / L)`` vertices, and `CELL_REPS_LOG2` more levels
    split each cell in ``R = 2^CELL_REPS_LOG2`` parts whose centre vertices are the cell's
    representatives. Each cell's neighbours are the ``n_neighbours`` cells with the nearest
    centroids (itself first). Deterministic.

    Args:
        vertices: (n, 3) positions.
        cell_size: c, the largest number of vertices per cell (>= 1).
        n_neighbours: K, cells searched around each image of a representative (clipped
            to L).

    Returns:
        `jfmaps.matching.cells.Cells` of NumPy int32 arrays: members (L, c'), c' = ceil(n / L) <=
        cell_size; centre (L,), reps (L, R), neighbours (L, K), cell_of (n,).

    Raises:
        ValueError: cell_size or n_neighbours below 1.

    Example:
        >>> cells = vertex_cells(mesh.vertices)  # doctest: +SKIP
        >>> cells.members.shape  # doctest: +SKIP
        (4096, 109)
    """
    for name, value in (("cell_size", cell_size), ("n_neighbours", n_neighbours)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    v = np.asarray(vertices, dtype=np.float64)
    n = v.shape[0]
    depth = int(np.ceil(np.log2(n / cell_size))) if n > cell_size else 0
    extra = max(0, min(CELL_REPS_LOG2, int(np.floor(np.log2(n))) - depth))  # parts of >= 1 vertex
    order, bounds = _bisect(v, depth + extra)
    members, centroids, centre = _groups(v, order, bounds[depth])
    L = members.shape[0]
    reps = _groups(v, order, bounds[depth + extra])[2].reshape(L, -1)
    cell_of = np.empty(n, dtype=np.int64)
    cell_of[order] = np.repeat(np.arange(L), np.diff(bounds[depth]))
    K = min(int(n_neighbours), L)
    _, nbrs = cKDTree(centroids).query(centroids, k=K)
    nbrs = np.asarray(nbrs).reshape(L, K)
    # the cell itself first, also where centroids coincide
    own = nbrs == np.arange(L)[:, None]
    nbrs = np.where(
        own.any(axis=1, keepdims=True),
        np.take_along_axis(nbrs, np.argsort(~own, axis=1, kind="stable"), axis=1),
        np.concatenate([np.arange(L)[:, None], nbrs[:, :-1]], axis=1),
    )
    i32 = np.int32
    return Cells(
        members=members.astype(i32),
        centre=centre.astype(i32),
        reps=reps.astype(i32),
        neighbours=nbrs.astype(i32),
        cell_of=cell_of.astype(i32),
    )
