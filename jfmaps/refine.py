"""Refinement of functional maps (device: pure jax.numpy, jitted).

ICP (Ovsjanikov et al., "Functional maps", SIGGRAPH 2012, section 6.1): alternate the
point map of the current C_12 and the closest orthonormal map to the functional map of
that point map (orthogonal Procrustes by SVD), until C stops moving or a fixed number of
iterations. One compiled program per shape signature.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from .convert import fmap_to_p2p, p2p_to_fmap
from .spectral import Basis

__all__ = ["icp_refine", "orthonormal_projection"]


def orthonormal_projection(C: jax.Array) -> jax.Array:
    """Closest matrix to C (k2, k1) with orthonormal columns or rows: ``U I V^T`` from the
    SVD ``C = U S V^T`` (Procrustes)."""
    U, _, Vt = jnp.linalg.svd(C, full_matrices=False)
    return U @ Vt


@partial(jax.jit, static_argnames=("n_iter", "adjoint"))
def icp_refine(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    n_iter: int = 10,
    tol: float = 1e-10,
    adjoint: bool = False,
) -> jax.Array:
    """ICP refinement of C_12 (k2, k1) (module docstring).

    Args:
        C_12: (k2, k1) initial map; the first k1 / k2 basis functions are used.
        basis1, basis2: the bases.
        n_iter: maximum number of iterations (static).
        tol: stop when ``||C_new - C||_F <= tol``.
        adjoint: use the adjoint point-map conversion.

    Returns:
        The refined C_12, (k2, k1), with orthonormal columns (k2 >= k1) or rows.

    Example:
        >>> C_icp = icp_refine(C_12, basis1, basis2, n_iter=10)  # doctest: +SKIP
    """
    k2, k1 = C_12.shape

    def step(C):
        p2p_21 = fmap_to_p2p(C, basis1, basis2, adjoint=adjoint)
        return orthonormal_projection(p2p_to_fmap(p2p_21, basis1, basis2, k1=k1, k2=k2))

    def cond(state):
        _, delta, it = state
        return (delta > tol) & (it < n_iter)

    def body(state):
        C, _, it = state
        C_new = step(C)
        return C_new, jnp.linalg.norm(C_new - C), it + 1

    C, _, _ = jax.lax.while_loop(cond, body, (C_12, jnp.array(jnp.inf, C_12.dtype), 0))
    return C
