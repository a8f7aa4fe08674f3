"""Energy terms of the functional map objective, each a small pure function of C_12.

References: Ovsjanikov et al., "Functional maps", SIGGRAPH 2012 (descriptor preservation,
Laplacian commutativity); Ren, Melzi, Wonka & Ovsjanikov, "Structured regularization of
functional map computations", SGP 2019 (resolvent mask).
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp

__all__ = [
    "MaskKind",
    "commutator_term",
    "descriptor_term",
    "descriptor_term_weighted",
    "laplacian_mask",
    "laplacian_term",
    "standard_energy",
]

MaskKind = Literal["standard", "resolvent"]


def descriptor_term(C_12: jax.Array, F: jax.Array, G: jax.Array) -> jax.Array:
    """Descriptor preservation ``||C_12 F - G||_F^2``; F (k1, p), G (k2, p)."""
    return jnp.sum((C_12 @ F - G) ** 2)


def descriptor_term_weighted(C_12: jax.Array, F: jax.Array, G: jax.Array, weights: jax.Array) -> jax.Array:
    """Weighted descriptor preservation ``sum_p w_p ||C_12 F_p - G_p||^2``; weights (p,)."""
    return jnp.sum(weights * jnp.sum((C_12 @ F - G) ** 2, axis=0))


def laplacian_mask(evals1: jax.Array, evals2: jax.Array, kind: MaskKind = "standard", gamma: float = 0.5) -> jax.Array:
    """Mask M (k2, k1) with ``||Lambda2 C - C Lambda1||^2 = sum_ij M_ij C_ij^2``.

    Args:
        evals1: (k1,) eigenvalues of shape 1.
        evals2: (k2,) eigenvalues of shape 2.
        kind: ``"standard"``: ``M_ij = (mu_i - lambda_j)^2`` (raw eigenvalues, so its scale
            follows the meshes' area: normalise them). ``"resolvent"``: Ren et al. 2019,
            the squared modulus of the difference of the resolvents ``1 / (x^gamma - i)``
            (up to the factor i) of eigenvalues rescaled by the largest of both shapes.
        gamma: resolvent exponent.

    Returns:
        (k2, k1) non-negative mask.
    """
    if kind == "standard":
        return (evals2[:, None] - evals1[None, :]) ** 2
    if kind == "resolvent":
        scale = jnp.maximum(jnp.max(evals1), jnp.max(evals2))
        g1 = (evals1 / scale) ** gamma
        g2 = (evals2 / scale) ** gamma
        re = g2[:, None] / (g2[:, None] ** 2 + 1) - g1[None, :] / (g1[None, :] ** 2 + 1)
        im = 1 / (g2[:, None] ** 2 + 1) - 1 / (g1[None, :] ** 2 + 1)
        return re**2 + im**2
    raise ValueError(f"unknown Laplacian mask {kind!r}; use 'standard' or 'resolvent'")


def laplacian_term(C_12: jax.Array, mask: jax.Array) -> jax.Array:
    """Laplacian commutativity ``sum_ij M_ij C_ij^2`` for a mask from `laplacian_mask`."""
    return jnp.sum(mask * C_12**2)


def standard_energy(
    C_12: jax.Array, F: jax.Array, G: jax.Array, mask: jax.Array, w_desc: float, w_lap: float
) -> jax.Array:
    """``w_desc ||C F - G||^2 + w_lap sum M * C^2`` (the classical energy)."""
    return w_desc * descriptor_term(C_12, F, G) + w_lap * laplacian_term(C_12, mask)


def commutator_term(C_12: jax.Array, ops1: jax.Array, ops2: jax.Array, weights: jax.Array) -> jax.Array:
    """``sum_q w_q ||C X_q - Y_q C||_F^2`` for operator stacks ops1 (q, k1, k1), ops2
    (q, k2, k2) and weights (q,) (descriptor commutativity, orientation)."""
    diff = jnp.einsum("ab,qbc->qac", C_12, ops1) - jnp.einsum("qab,bc->qac", ops2, C_12)
    return jnp.sum(weights[:, None, None] * diff**2)
