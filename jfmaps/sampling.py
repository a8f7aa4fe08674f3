"""Farthest point sampling (device: jax.numpy, jitted).

Euclidean FPS over the vertices (or any embedding): each new sample is the point farthest
from those already chosen. O(n s) time, O(n) memory, one compiled loop; no geodesic
distance fields (the peer library's bottleneck).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

__all__ = ["farthest_point_sampling"]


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
