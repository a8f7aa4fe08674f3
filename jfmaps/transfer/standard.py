"""Standard function transfer through a functional map (device: pure jax.numpy).

``f2 = Phi2 C_12 Phi1^+ f1`` (Ovsjanikov et al., SIGGRAPH 2012), and the pull-back
through a point map, ``f2 = f1[p2p_21]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jfmaps.spectral.basis import Basis, project, truncate

__all__ = ["standard_transfer", "p2p_transfer"]


@jax.jit
def standard_transfer(C_12: jax.Array, basis1: Basis, basis2: Basis, f: jax.Array) -> jax.Array:
    """Transfer functions of shape 1 to shape 2 in the spectral basis.

    Args:
        C_12: (k2, k1) functional map; the first k1 / k2 basis functions are used.
        basis1, basis2: bases with at least k1 / k2 functions.
        f: (n1,) or (n1, q) functions on shape 1.

    Returns:
        (n2,) or (n2, q): ``Phi2 C_12 Phi1^T A1 f``.

    Example:
        >>> g = standard_transfer(C_12, basis1, basis2, f)  # doctest: +SKIP
    """
    k2, k1 = C_12.shape
    a1 = project(truncate(basis1, k1), f)
    return basis2.evecs[:, :k2] @ (C_12 @ a1)


@jax.jit
def p2p_transfer(p2p_21: jax.Array, f: jax.Array) -> jax.Array:
    """Pull functions back through a point map: ``f2 = f1[p2p_21]``, (n2,) or (n2, q)."""
    return jnp.asarray(f)[p2p_21]
