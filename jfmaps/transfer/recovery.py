"""Point-map recovery from a functional map through heat kernels, in the standard basis
or in the extended basis (device: pure jax.numpy; thesis section 3.6, figs. 3.12-3.13).

Each vertex x of shape 1 is embedded by the heat kernel ``k_t(x, .)`` centred there,
mapped to shape 2 by the map, and each vertex y of shape 2 is matched to the nearest
image. Standard: ``k_t(x, .)`` and its image ``Phi2 C h(x)``, ``h(x) = e^{-t Lambda1}
Phi1[x]``, compared in the (orthonormal) coefficients of the basis. Extended: the squared
kernel ``k_t(x, .)^2``, whose image under a point map is the square of the image, so its
extended-basis coefficients are exactly ``product_expand(C h(x), C h(x))`` (lemma 3.4.2);
compared in canonical coefficients, i.e. by the area-weighted L2 distance of the
functions on shape 2.
"""

from __future__ import annotations

from functools import partial
from typing import Literal

import jax

from jfmaps.matching.convert import nn_search
from jfmaps.spectral.basis import Basis
from jfmaps.transfer.product import ExtendedBasis, canonical_coefficients, heat_embedding, product_expand

__all__ = ["heat_p2p", "RecoveryKind"]

RecoveryKind = Literal["standard", "extended"]


@partial(jax.jit, static_argnames=("kind", "nn_dtype"))
def heat_p2p(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    t: float,
    ext2: ExtendedBasis | None = None,
    kind: RecoveryKind = "extended",
    nn_dtype=None,
) -> jax.Array:
    """Point map p2p_21 (n2,) from C_12 (k2, k1) by heat-kernel embeddings.

    Args:
        C_12: (k2, k1) functional map.
        basis1, basis2: bases with at least k1 / k2 functions.
        t: heat time, in units of 1 / eigenvalue (area on a unit-area mesh).
        ext2: extended basis of shape 2 with k = k2 and its SVD (``extended_basis(basis2,
            k2, decompose=True)``; needed for ``kind="extended"``).
        kind: ``"standard"`` (heat kernels) or ``"extended"`` (squared heat kernels in
            canonical extended coefficients).
        nn_dtype: dtype of the nearest-neighbour search (`jfmaps.nn_search`).

    Returns:
        (n2,) int, for each vertex of shape 2 its vertex on shape 1. Memory: two (n, K2)
        embeddings for ``"extended"`` (K2 = k2 (k2 + 1) / 2 + ... columns).
    """
    k2, k1 = C_12.shape
    h1 = heat_embedding(basis1, k1, t, C_12)  # (k2, n1), images of the kernels
    h2 = heat_embedding(basis2, k2, t)  # (k2, n2)
    if kind == "standard":
        e1, e2 = h1, h2
    else:
        if ext2 is None or ext2.k != k2:
            raise ValueError(f"kind='extended' needs the extended basis of shape 2 with k = {k2}")
        e1 = canonical_coefficients(ext2, product_expand(h1, h1, ext2.const))
        e2 = canonical_coefficients(ext2, product_expand(h2, h2, ext2.const))
    return nn_search(e2.T, e1.T, basis1.mass > 0, dtype=nn_dtype)
