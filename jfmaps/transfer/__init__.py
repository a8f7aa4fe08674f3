"""Function transfer between shapes (device: pure jax.numpy).

- `standard`: ``f2 = Phi2 C_12 Phi1^+ f`` and the pull-back ``f1[p2p_21]``;
- `product`: the product-preserving transfer of thesis ch. 3 (extended basis, ``C~``);
- `recovery`: point maps from heat kernels, standard or extended (thesis figs. 3.12-3.13);
- `mlp`: the non-linear transfer of thesis ch. 4 (a small network fitted on shape 1).

`transfer` picks one by name.
"""

from __future__ import annotations

from typing import Literal

import jax

from jfmaps.spectral.basis import Basis
from jfmaps.transfer.config import TransferConfig, TransferMethod
from jfmaps.transfer.mlp import (
    MLP_STEPS,
    MLPParams,
    MLPTransfer,
    apply_mlp,
    fit_mlp,
    init_mlp,
    map_uncertainty,
    mlp_transfer,
)
from jfmaps.transfer.product import (
    DEFAULT_CUT,
    DEFAULT_FLOOR,
    DEFAULT_GAMMA,
    ExtendedBasis,
    ProductApproach,
    canonical_coefficients,
    extended_basis,
    extended_fmap,
    extended_size,
    heat_embedding,
    product_coefficients,
    product_expand,
    product_pairs,
    product_transfer,
    product_uncertainty,
)
from jfmaps.transfer.recovery import RecoveryKind, heat_p2p
from jfmaps.transfer.standard import p2p_transfer, standard_transfer


def transfer(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    f: jax.Array,
    method: TransferMethod = "product",
    *,
    approach: ProductApproach = "uncertainty",
    cut: float = DEFAULT_CUT,
    eps: float = 1e-3,
    gamma: float = DEFAULT_GAMMA,
    floor: float = DEFAULT_FLOOR,
    steps: int = MLP_STEPS,
    seed: int = 0,
    robust: float = 0.0,
    progress: bool | None = None,
) -> jax.Array:
    """Transfer functions f (n1,) or (n1, q) of shape 1 to shape 2 through C_12 (k2, k1).

    Args:
        C_12: (k2, k1) functional map (a rectangular map, k2 > k1, suits ``"product"``).
        basis1, basis2: bases with at least k1 / k2 functions.
        f: (n1,) or (n1, q) functions.
        method: ``"standard"`` (`standard_transfer`), ``"product"`` (`product_transfer`,
            thesis ch. 3; the extended bases built here: build them once with
            `extended_basis` to transfer many batches) or ``"mlp"`` (`mlp_transfer`, thesis
            ch. 4; the fitted networks are dropped here: call `mlp_transfer` to keep them).
        approach, cut, eps, gamma, floor: the product method's coefficients
            (`product_coefficients`).
        steps, seed, robust, progress: the mlp method's training (`mlp_transfer`; robust
            = 10 helps on doubtful maps, bench/RESULTS.md).

    Returns:
        (n2,) or (n2, q) functions on shape 2, in the order of f's columns.

    Example:
        >>> g = transfer(C_12, basis1, basis2, xyz, method="product")  # doctest: +SKIP
    """
    if method == "standard":
        return standard_transfer(C_12, basis1, basis2, f)
    if method == "product":
        k2, k1 = C_12.shape
        decompose = approach != "uncertainty"  # the SVD costs most of the time; only B, A need it
        ext1, ext2 = extended_basis(basis1, k1, decompose), extended_basis(basis2, k2)
        return product_transfer(C_12, ext1, ext2, f, approach, cut, eps, gamma, floor)
    if method == "mlp":
        return mlp_transfer(C_12, basis1, basis2, f, steps=steps, seed=seed, robust=robust, progress=progress)[0]
    raise ValueError(f"method must be 'standard', 'product' or 'mlp', got {method!r}")
