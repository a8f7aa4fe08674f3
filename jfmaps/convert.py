"""Conversion between functional maps and point maps (device: pure jax.numpy).

Conventions: ``C_12`` is (k2, k1); ``p2p_21`` is (n2,) and gives, for each vertex of
shape 2, its vertex on shape 1, so functions move as ``f2 = f1[p2p_21]``.

The nearest-neighbour search is exact (a full scan, no tree), chunked over the queries
so that no n1 x n2 matrix is ever formed: memory is ``chunk * n1`` scalars with
``chunk * n1 <= NN_BLOCK_ELEMS``. Vertices with zero mass (padding) are never returned.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from .spectral import Basis

__all__ = ["nn_search", "fmap_to_p2p", "p2p_to_fmap", "NN_BLOCK_ELEMS"]

NN_BLOCK_ELEMS = 1 << 23  # 8M distances per block: 32 MiB in float32, 64 MiB in float64


_ARGMIN_BLOCK = 128  # columns per block of the two-level argmin


@partial(jax.jit, static_argnames=("chunk",))
def _nn_chunked(query, db, db_valid, chunk: int):
    q, n = query.shape[0], db.shape[0]
    n_chunks = -(-q // chunk)
    padded = jnp.pad(query, ((0, n_chunks * chunk - q), (0, 0)))
    # ||x - y||^2 = ||x||^2 - 2 x.y + ||y||^2; ||x||^2 is constant per query row.
    db_sq = jnp.where(db_valid, jnp.sum(db**2, axis=1), jnp.inf)
    B = _ARGMIN_BLOCK
    n_blocks = -(-n // B)
    db = jnp.pad(db, ((0, n_blocks * B - n), (0, 0)))
    db_sq = jnp.pad(db_sq, (0, n_blocks * B - n), constant_values=jnp.inf)

    def one(block):
        # two-level argmin: a plain min per block of B columns (vectorised), the first
        # block holding the row minimum, then the argmin inside it (a full-width argmin
        # is a scalar loop on CPU). Ties go to the lowest index, as with argmin.
        d = (db_sq[None, :] - 2.0 * block @ db.T).reshape(block.shape[0], n_blocks, B)
        best = jnp.argmin(jnp.min(d, axis=2), axis=1)
        inner = jnp.take_along_axis(d, best[:, None, None], axis=1)[:, 0, :]
        return best * B + jnp.argmin(inner, axis=1)

    idx = jax.lax.map(one, padded.reshape(n_chunks, chunk, -1))
    return idx.reshape(-1)[:q]


def nn_search(
    query: jax.Array, db: jax.Array, db_valid: jax.Array | None = None, *, dtype=None
) -> jax.Array:
    """Index of the nearest row of ``db`` for every row of ``query`` (Euclidean, exact).

    Args:
        query: (q, d) points.
        db: (n, d) points.
        db_valid: optional (n,) bool; invalid rows are never returned.
        dtype: compute the distances in this dtype (e.g. float32, twice as fast on a CPU;
            near-ties may then resolve differently); default: the inputs' dtype.

    Returns:
        (q,) int indices into db. Ties go to the lowest index.
    """
    if dtype is not None:
        query, db = query.astype(dtype), db.astype(dtype)
    n = db.shape[0]
    if db_valid is None:
        db_valid = jnp.ones(n, dtype=bool)
    chunk = int(max(1, min(query.shape[0], NN_BLOCK_ELEMS // max(n, 1))))
    return _nn_chunked(query, db, db_valid, chunk)


def fmap_to_p2p(
    C_12: jax.Array, basis1: Basis, basis2: Basis, *, adjoint: bool = False, nn_dtype=None
) -> jax.Array:
    """Point map p2p_21 (n2,) from a functional map C_12 (k2, k1).

    Standard: the rows of ``Phi1 C_12^T`` (shape 1 pushed into the k2-dimensional spectral
    embedding of shape 2) are searched for each row of ``Phi2`` (Ovsjanikov et al. 2012).
    Adjoint: the rows of ``Phi1`` are searched for each row of ``Phi2 C_12`` (the pull-back
    of shape 2 into shape 1's embedding; the same for an orthonormal C).

    Args:
        C_12: (k2, k1) map; the first k1 / k2 basis functions are used.
        basis1, basis2: bases with at least k1 / k2 functions.
        adjoint: use the adjoint embedding.
        nn_dtype: dtype of the nearest-neighbour search (see `nn_search`).

    Returns:
        p2p_21 (n2,) int, vertex indices on shape 1.

    Example:
        >>> p2p_21 = fmap_to_p2p(C_12, basis1, basis2)  # doctest: +SKIP
    """
    k2, k1 = C_12.shape
    phi1 = basis1.evecs[:, :k1]
    phi2 = basis2.evecs[:, :k2]
    valid1 = basis1.mass > 0
    if adjoint:
        return nn_search(phi2 @ C_12, phi1, valid1, dtype=nn_dtype)
    return nn_search(phi2, phi1 @ C_12.T, valid1, dtype=nn_dtype)


@partial(jax.jit, static_argnames=("k1", "k2"))
def p2p_to_fmap(p2p_21: jax.Array, basis1: Basis, basis2: Basis, k1: int | None = None, k2: int | None = None) -> jax.Array:
    """Functional map ``C_12 = Phi2^+ Pi_21 Phi1 = Phi2^T A2 Phi1[p2p_21]``, (k2, k1).

    Args:
        p2p_21: (n2,) vertex indices on shape 1.
        basis1, basis2: the bases; ``k1``/``k2`` (static) default to their sizes.

    Returns:
        C_12 (k2, k1).
    """
    k1 = basis1.evecs.shape[1] if k1 is None else k1
    k2 = basis2.evecs.shape[1] if k2 is None else k2
    pulled = basis1.evecs[p2p_21, :k1]  # (n2, k1)
    return basis2.evecs[:, :k2].T @ (basis2.mass[:, None] * pulled)
