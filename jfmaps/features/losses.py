"""The losses of learned descriptors (device; differentiable): functional maps both ways
from the descriptors by the regularised least squares of deep functional maps, and the
unsupervised terms of ULRSSM (Cao, Roetzer & Bernard, "Unsupervised learning of robust
spectral shape matching", SIGGRAPH 2023) or a supervised map loss.

For a pair (1, 2) with descriptors d1 (n1, p), d2 (n2, p) and their projections
``F = Phi1^+ d1`` (k, p), ``G = Phi2^+ d2``:

- ``C_12 = argmin ||C F - G||^2 + w_lap sum M_ij C_ij^2`` with the resolvent Laplacian mask
  M (Ren et al. 2019; `jfmaps.fmap.solve_standard`: exact, differentiated implicitly), and
  ``C_21`` the same way;
- bijectivity ``||C_12 C_21 - I||^2 + ||C_21 C_12 - I||^2``;
- orthogonality ``||C_12^T C_12 - I||^2 + ||C_21^T C_21 - I||^2``;
- coupling of the functional and the soft point maps: at the farthest-point samples y of
  shape 2, ``Pi_21[y] = softmax(<d2_y, d1_x> / tau)`` over the real vertices x of shape 1
  (descriptors normalised to unit length), and ``mean_y ||Phi2[y] C_12 - Pi_21[y] Phi1||^2``
  (a pulled-back point map sends the basis rows of its images to the rows of
  ``Phi2 C_12``), both ways;
- supervised: ``||C_12 - C_12^gt||^2 + ||C_21 - C_21^gt||^2`` (``jfmaps.p2p_to_fmap`` of the
  ground truth).

Padded vertices (zero mass and basis rows) are left out of every sum and softmax.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from jfmaps.features.diffusionnet import diffusionnet
from jfmaps.features.shapes import FeatureShape
from jfmaps.fmap import laplacian_mask, solve_standard
from jfmaps.records import replace_flat, setting
from jfmaps.spectral.basis import Basis, project, truncate

__all__ = ["LossWeights", "fmap_layer", "pair_terms", "soft_map_coupling"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (traced: changing them does not recompile).

    Attributes:
        bij, orth, couple: the unsupervised terms' weights (ULRSSM: 1, 1, 1).
        supervised: weight of the map loss against the ground truth (0: unsupervised).
        w_lap: Laplacian term of the functional-map layer (ULRSSM's lambda: 100).
        tau: softmax temperature of the soft point maps (ULRSSM: 0.07).
    """

    bij: float | jax.Array = setting(1.0, "w_bij", "weight of the bijectivity term")
    orth: float | jax.Array = setting(1.0, "w_orth", "weight of the orthogonality term")
    couple: float | jax.Array = setting(1.0, "w_couple", "weight of the coupling of functional and soft point maps")
    supervised: float | jax.Array = setting(0.0, "w_supervised", "weight of the map loss against the ground truth")
    w_lap: float | jax.Array = setting(100.0, "layer_lap", "Laplacian weight of the functional-map layer")
    tau: float | jax.Array = setting(0.07, "tau", "temperature of the soft point maps")

    def replace(self, **flat: Any) -> LossWeights:
        """These settings with some replaced by flat name (ValueError for an unknown name or
        an invalid value)."""
        return replace_flat(self, **flat)


def fmap_layer(basis1: Basis, basis2: Basis, d1: jax.Array, d2: jax.Array, w_lap) -> jax.Array:
    """``C_12`` (k2, k1) of descriptors d1 (n1, p), d2 (n2, p) in bases of k1, k2 pairs
    (module docstring)."""
    F, G = project(basis1, d1), project(basis2, d2)
    mask = laplacian_mask(basis1.evals, basis2.evals, "resolvent")
    return solve_standard(F, G, mask, 1.0, w_lap)


def soft_map_coupling(
    C_12: jax.Array, basis1: Basis, basis2: Basis, d1: jax.Array, d2: jax.Array, samples2: jax.Array, tau
) -> jax.Array:
    """``mean_y ||Phi2[y] C_12 - Pi_21[y] Phi1||^2`` over the samples y of shape 2 (module
    docstring)."""
    f1 = d1 / (jnp.linalg.norm(d1, axis=1, keepdims=True) + 1e-12)
    f2 = d2[samples2] / (jnp.linalg.norm(d2[samples2], axis=1, keepdims=True) + 1e-12)
    logits = jnp.where(basis1.mass[None, :] > 0, f2 @ f1.T / tau, -jnp.inf)  # (s, n1)
    soft = jax.nn.softmax(logits, axis=1)
    return jnp.mean(jnp.sum((basis2.evecs[samples2] @ C_12 - soft @ basis1.evecs) ** 2, axis=1))


def pair_terms(
    params: dict,
    shape1: FeatureShape,
    shape2: FeatureShape,
    k: int,
    weights: LossWeights,
    rotations: jax.Array | None = None,
    C_gt: tuple[jax.Array, jax.Array] | None = None,
) -> dict[str, jax.Array]:
    """The loss terms of one pair (module docstring) and their weighted ``total``.

    Args:
        params: the network's parameters (`jfmaps.features.init_diffusionnet`).
        shape1, shape2: `FeatureShape` s (padded alike or not).
        k: the functional maps' size (static).
        weights: `LossWeights`.
        rotations: (2, 3, 3) rotations of the XYZ inputs of shape 1 and 2 (augmentation),
            or None (inputs as prepared, as intrinsic inputs always are).
        C_gt: ground-truth (C_12, C_21), each (k, k), for the supervised term.

    Returns:
        {"bij", "orth", "couple", "supervised", "total"}: scalars.
    """
    x1, x2 = shape1.x, shape2.x
    if rotations is not None:
        if x1.shape[1] != 3:
            raise ValueError(f"rotations turn XYZ inputs; these shapes have {x1.shape[1]} input channels")
        x1, x2 = x1 @ rotations[0].T, x2 @ rotations[1].T
    d1, d2 = diffusionnet(params, shape1.ops, x1), diffusionnet(params, shape2.ops, x2)
    b1, b2 = truncate(shape1.ops.basis, k), truncate(shape2.ops.basis, k)
    C_12 = fmap_layer(b1, b2, d1, d2, weights.w_lap)
    C_21 = fmap_layer(b2, b1, d2, d1, weights.w_lap)
    eye = jnp.eye(k, dtype=C_12.dtype)
    terms = {
        "bij": jnp.sum((C_12 @ C_21 - eye) ** 2) + jnp.sum((C_21 @ C_12 - eye) ** 2),
        "orth": jnp.sum((C_12.T @ C_12 - eye) ** 2) + jnp.sum((C_21.T @ C_21 - eye) ** 2),
        "couple": soft_map_coupling(C_12, b1, b2, d1, d2, shape2.samples, weights.tau)
        + soft_map_coupling(C_21, b2, b1, d2, d1, shape1.samples, weights.tau),
        "supervised": jnp.zeros((), C_12.dtype)
        if C_gt is None
        else jnp.sum((C_12 - C_gt[0]) ** 2) + jnp.sum((C_21 - C_gt[1]) ** 2),
    }
    terms["total"] = (
        weights.bij * terms["bij"]
        + weights.orth * terms["orth"]
        + weights.couple * terms["couple"]
        + weights.supervised * terms["supervised"]
    )
    return terms
