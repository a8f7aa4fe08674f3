"""Exact minimisers of the quadratic functional map energies."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["solve_standard"]


@jax.jit
def solve_standard(
    F: jax.Array,
    G: jax.Array,
    mask: jax.Array,
    w_desc: float = 1.0,
    w_lap: float = 1e-3,
    c0: jax.Array | None = None,
) -> jax.Array:
    """Exact minimiser of ``w_desc ||C F - G||^2 + w_lap sum_ij M_ij C_ij^2``.

    The energy decouples over the rows of C: row i solves the k1 x k1 system
    ``(w_desc F F^T + w_lap diag(M_i)) c_i = w_desc F G_i^T``. All k2 systems are solved in
    one batched call; differentiable in F, G, M and the weights (JAX differentiates the
    linear solve implicitly, not by unrolling).

    With ``c0`` the first column of C is fixed, ``C e_1 = c0``: a map that comes from a
    point map sends constants to constants, so for mass-orthonormal bases with positive
    constant eigenvectors ``c0 = sqrt(area_2 / area_1) e_1``. The fixed unknowns are
    eliminated inside the same fixed-size systems.

    Args:
        F: (k1, p) projected descriptors of shape 1.
        G: (k2, p) projected descriptors of shape 2.
        mask: (k2, k1) Laplacian mask (`laplacian_mask`).
        w_desc: weight of descriptor preservation.
        w_lap: weight of Laplacian commutativity.
        c0: optional (k2,) fixed first column.

    Returns:
        C_12 (k2, k1).

    Example:
        >>> C_12 = solve_standard(F, G, laplacian_mask(ev1, ev2))  # doctest: +SKIP

    Reference: Ovsjanikov et al., "Functional maps", SIGGRAPH 2012.
    """
    k1 = F.shape[0]
    gram = w_desc * (F @ F.T)  # (k1, k1)
    systems = gram[None, :, :] + w_lap * mask[:, :, None] * jnp.eye(k1, dtype=F.dtype)[None]
    rhs = w_desc * (G @ F.T)  # (k2, k1)
    if c0 is not None:
        # move the known column to the right-hand side, then pin unknown 0 to c0
        rhs = rhs - systems[:, :, 0] * c0[:, None]
        rhs = rhs.at[:, 0].set(c0)
        e0 = jnp.zeros(k1, dtype=F.dtype).at[0].set(1.0)
        systems = systems.at[:, 0, :].set(e0).at[:, :, 0].set(e0)
    return jnp.linalg.solve(systems, rhs[..., None])[..., 0]
