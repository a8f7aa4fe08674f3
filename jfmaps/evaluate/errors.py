"""Evaluation against ground truth: geodesic errors, error curves, transfer errors.

Geodesic errors are host work (Dijkstra, see `jfmaps.evaluate.geodesic`); `transfer_error` is a
device function (jittable, differentiable).

Geodesic errors are measured on shape 1 (where ``p2p_21`` lands) and divided by
``sqrt(area(shape 1))``; the method is recorded in every result.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.evaluate.geodesic import GEODESIC_METHOD, edge_graph, geodesic_method, pair_geodesics
from jfmaps.mesh.record import Mesh


@dataclasses.dataclass(frozen=True)
class Correspondence:
    """Ground truth between two shapes: vertex ``idx2[k]`` of shape 2 corresponds to vertex
    ``idx1[k]`` of shape 1. The left-right mirrored truth pairs ``idx2_sym[k]`` with
    ``idx1_sym[k]``, each defaulting to its direct list: give ``idx1_sym`` when the mirror is
    known on shape 1, ``idx2_sym`` when it is known on shape 2.

    Attributes:
        idx1: (m,) int, 0-based vertices on shape 1.
        idx2: (m,) int, 0-based vertices on shape 2.
        idx1_sym: optional (m,) int, mirrored truth on shape 1.
        idx2_sym: optional (m,) int, mirrored truth on shape 2.
    """

    idx1: np.ndarray
    idx2: np.ndarray
    idx1_sym: np.ndarray | None = None
    idx2_sym: np.ndarray | None = None

    @property
    def has_sym(self) -> bool:
        return self.idx1_sym is not None or self.idx2_sym is not None

    def __post_init__(self):
        if np.shape(self.idx1) != np.shape(self.idx2):
            raise ValueError(
                f"ground truth index lists differ in length: {np.shape(self.idx1)} vs {np.shape(self.idx2)}"
            )
        for sym in (self.idx1_sym, self.idx2_sym):
            if sym is not None and np.shape(sym) != np.shape(self.idx1):
                raise ValueError("the mirrored ground truth must have the length of idx1")

    @classmethod
    def identity(cls, n: int, sym: np.ndarray | None = None) -> Correspondence:
        """Shapes sharing vertex order; ``sym`` (n,) maps each vertex to its mirror."""
        idx = np.arange(n)
        return cls(idx1=idx, idx2=idx, idx1_sym=None if sym is None else np.asarray(sym))


@dataclasses.dataclass(frozen=True)
class GeodesicErrors:
    """Per-point and mean geodesic errors of a point map, in units of sqrt(area(shape 1)).

    Attributes:
        direct: (m,) errors against the ground truth.
        mirrored: (m,) errors against the mirrored ground truth, or None.
        method: how distances were computed.
    """

    direct: np.ndarray
    mirrored: np.ndarray | None
    method: str = GEODESIC_METHOD

    @property
    def mean(self) -> float:
        """Mean direct error."""
        return float(np.mean(self.direct))

    @property
    def mean_sym(self) -> float:
        """Symmetry-aware mean error: the smaller of the direct and mirrored mean errors
        (a map that is the exact left-right flip scores 0)."""
        if self.mirrored is None:
            return self.mean
        return min(self.mean, float(np.mean(self.mirrored)))

    @property
    def flipped(self) -> bool:
        """True when the map is closer to the mirrored ground truth than to the direct one."""
        return self.mirrored is not None and float(np.mean(self.mirrored)) < self.mean


def dense_p2p(gt: Correspondence, mesh2: Mesh) -> np.ndarray:
    """A ground-truth point map p2p_21 (n2,) on every vertex of shape 2 from listed
    correspondences (host-only).

    Listed target vertices take their listed source vertex (the first listing when a
    vertex is listed twice, as happens when a dense template is sampled on a coarser
    remesh); the others take the source vertex of their nearest listed target vertex
    (Euclidean, on ``mesh2``). With identity ground truth this is ``arange(n2)``. Used to
    build ground-truth functional maps (`jfmaps.p2p_to_fmap`) for learning and transfer.

    Args:
        gt: the ground truth (``idx1`` on shape 1, ``idx2`` on shape 2).
        mesh2: shape 2.

    Returns:
        (n2,) int64 vertex indices on shape 1.
    """
    from scipy.spatial import cKDTree

    idx1, idx2 = np.asarray(gt.idx1), np.asarray(gt.idx2)
    listed, first = np.unique(idx2, return_index=True)
    p2p = np.full(mesh2.n_vertices, -1, np.int64)
    p2p[listed] = idx1[first]
    missing = np.flatnonzero(p2p < 0)
    if missing.size:
        v = np.asarray(mesh2.vertices)
        _, near = cKDTree(v[listed]).query(v[missing])
        p2p[missing] = p2p[listed[near]]
    return p2p


def geodesic_errors(mesh1: Mesh, p2p_21, gt: Correspondence) -> GeodesicErrors:
    """Geodesic errors of ``p2p_21`` at the ground-truth points, normalised by sqrt(area).

    For each k, the error is ``d_1(p2p_21[idx2[k]], idx1[k]) / sqrt(area_1)``.

    Args:
        mesh1: shape 1 (distances are measured here).
        p2p_21: (n2,) point map.
        gt: the ground truth.

    Returns:
        `GeodesicErrors`.

    Example:
        >>> errs = geodesic_errors(mesh1, p2p_21, Correspondence.identity(n))  # doctest: +SKIP
        >>> errs.mean  # doctest: +SKIP
        0.0
    """
    p2p_21 = np.asarray(p2p_21, dtype=np.int64)
    if p2p_21.ndim != 1:
        raise ValueError(f"the point map must be one-dimensional, got shape {p2p_21.shape}")
    if p2p_21.min() < 0 or p2p_21.max() >= mesh1.n_vertices:
        raise ValueError(f"the point map points outside shape 1's {mesh1.n_vertices} vertices")
    graph = edge_graph(mesh1)
    scale = np.sqrt(mesh1.area)

    def errors(idx1, idx2):
        if np.max(idx2) >= p2p_21.shape[0]:
            raise ValueError(
                f"the ground truth refers to target vertex {int(np.max(idx2))} but the point "
                f"map has only {p2p_21.shape[0]} entries"
            )
        return pair_geodesics(mesh1, p2p_21[idx2], idx1, graph=graph) / scale

    direct = errors(gt.idx1, gt.idx2)
    mirrored = None
    if gt.has_sym:
        sym1 = gt.idx1 if gt.idx1_sym is None else gt.idx1_sym
        sym2 = gt.idx2 if gt.idx2_sym is None else gt.idx2_sym
        mirrored = errors(sym1, sym2)
    return GeodesicErrors(direct=direct, mirrored=mirrored, method=geodesic_method(mesh1))


def error_curve(errors, thresholds=None) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative error curve: fraction of points with error <= each threshold.

    Args:
        errors: (m,) errors.
        thresholds: (t,) increasing thresholds; default 0 to 0.25 in 101 steps (the usual
            range for errors normalised by sqrt(area)).

    Returns:
        thresholds (t,), fractions (t,) in [0, 1].
    """
    errors = np.sort(np.asarray(errors, dtype=np.float64).ravel())
    t = np.linspace(0.0, 0.25, 101) if thresholds is None else np.asarray(thresholds, float)
    return t, np.searchsorted(errors, t, side="right") / errors.size


@jax.jit
def transfer_error(f: jax.Array, g: jax.Array, mass: jax.Array) -> jax.Array:
    """Relative L2 error ``sqrt(int (f - g)^2) / sqrt(int g^2)`` with the area element.

    Args:
        f: (n,) or (n, p) transferred function(s) on a shape.
        g: same shape, the reference function(s).
        mass: (n,) lumped vertex areas of that shape.

    Returns:
        scalar, or (p,) for several functions.
    """
    w = mass if f.ndim == 1 else mass[:, None]
    return jnp.sqrt(jnp.sum(w * (f - g) ** 2, axis=0) / jnp.sum(w * g**2, axis=0))
