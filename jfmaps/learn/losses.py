"""Losses of the map fitted under learned weights (device; jittable, differentiable in the
weights through the exact solve, `jfmaps.fmap.solve_fmap`, differentiated implicitly).
`map_loss` is the relative squared distance of ``C_fit`` to the ground-truth map in the same
mass-orthonormal bases, i.e. the mass-weighted distance of the two spectral embeddings up to a
constant (Donati et al. 2020); `geodesic_loss` is the expected geodesic error of a soft point
map scored with a pair's `SoftTarget` (Litany et al. 2017), and `sample_geodesic_error` its
hard limit, which validation uses; `pair_loss` and `training_loss` fit the map and score it.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Literal

import jax
import jax.numpy as jnp

from jfmaps.fmap import FmapWeights, solve_fmap
from jfmaps.learn.params import WeightParams, params_to_weights, weight_penalty
from jfmaps.matching.config import MatchConfig
from jfmaps.matching.program import pair_problem

if TYPE_CHECKING:
    from jfmaps.learn.data import TrainingPair

LossKind = Literal["map", "geodesic", "sample"]


TAU = 0.3  # temperature of the soft point map (squared spectral distance, unit-area bases)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SoftTarget:
    """What `geodesic_loss` scores a fitted map with, for one pair (device arrays).

    Attributes:
        phi1: (n1, k) source basis (unit-area mesh; zero rows on padding).
        log_mass1: (n1,) log of the source's lumped mass (-inf on padding): the soft
            map's prior, so that its density does not depend on the triangulation.
        phi2: (s, k) target basis rows at s farthest-point sample vertices.
        dist: (s, n1) geodesic distances on the source from the ground-truth image of
            each sample, over sqrt(area(source)) (Dijkstra on the edge graph; 0 on padding).
    """

    phi1: jax.Array
    log_mass1: jax.Array
    phi2: jax.Array
    dist: jax.Array


def map_loss(C_fit: jax.Array, C_gt: jax.Array) -> jax.Array:
    """Relative squared distance ``||C_fit - C_gt||_F^2 / ||C_gt||_F^2`` of two (k2, k1)
    maps in mass-orthonormal bases (module docstring; Donati et al. 2020). Scalar,
    dimensionless."""
    return jnp.sum((C_fit - C_gt) ** 2) / jnp.sum(C_gt**2)


def _embedding_d2(C_fit: jax.Array, soft: SoftTarget) -> jax.Array:
    """(s, n1) squared distances ``||phi2_s - C phi1_j||^2`` in the embedding of
    `jfmaps.fmap_to_p2p` (standard direction)."""
    k2, k1 = C_fit.shape
    emb1, phi2 = soft.phi1[:, :k1] @ C_fit.T, soft.phi2[:, :k2]
    return jnp.sum(phi2**2, axis=1)[:, None] - 2 * phi2 @ emb1.T + jnp.sum(emb1**2, axis=1)[None, :]


def geodesic_loss(C_fit: jax.Array, soft: SoftTarget, tau: float | jax.Array) -> jax.Array:
    """Expected geodesic error of the soft point map of ``C_fit`` (k2, k1) at the target
    samples: ``mean_s sum_j P_sj dist_sj`` with ``P_s = softmax_j(-||phi2_s - C phi1_j||^2
    / tau + log a1_j)``, a mass-weighted softmax over the source vertices (Litany et al.
    2017's soft correspondence, scored with geodesic distances). Scalar, in units of
    sqrt(area); as tau -> 0 it tends to the geodesic error of the nearest-neighbour map at
    the samples (`sample_geodesic_error`). Differentiable in ``C_fit``."""
    P = jax.nn.softmax(-_embedding_d2(C_fit, soft) / tau + soft.log_mass1[None, :], axis=1)
    return jnp.mean(jnp.sum(P * soft.dist, axis=1))


def sample_geodesic_error(C_fit: jax.Array, soft: SoftTarget) -> jax.Array:
    """Mean geodesic error (x sqrt(area)) of the nearest-neighbour point map of ``C_fit``
    at the soft target's samples: the hard limit of `geodesic_loss`, an estimate of the
    unrefined map's error (not differentiable)."""
    d2 = jnp.where(jnp.isfinite(soft.log_mass1)[None, :], _embedding_d2(C_fit, soft), jnp.inf)
    j = jnp.argmin(d2, axis=1)
    return jnp.mean(jnp.take_along_axis(soft.dist, j[:, None], axis=1))


def pair_loss(
    params: WeightParams,
    pair: TrainingPair,
    base: FmapWeights,
    loss: LossKind = "map",
    tau: float | jax.Array = TAU,
    config: MatchConfig | None = None,
) -> jax.Array:
    """The loss of one pair's fitted map ``C_fit(params)`` (the full energy's solver:
    learning needs solver="comm", `training_config`): `map_loss` against ``pair.C_gt``,
    `geodesic_loss` with temperature ``tau`` (needs ``pair.soft``), or
    `sample_geodesic_error` ("sample": not differentiable, for evaluation). With WKS
    scales in the weights, the problem is rebuilt from ``pair.shapes`` under ``config``
    (`jfmaps.pair_problem`), else ``pair.problem`` is used.

    Raises:
        ValueError: WKS scales without ``pair.shapes`` or ``config``; "geodesic" or
            "sample" without ``pair.soft``.
    """
    weights = params_to_weights(params, base)
    problem = pair.problem
    if weights.wks is not None:
        if pair.shapes is None or config is None:
            raise ValueError(
                "learning WKS scales rebuilds the problems: prepare the pairs with shapes=True and "
                "pass the recipe (config)"
            )
        problem = pair_problem(*pair.shapes, config, wks=weights.wks)
    C_fit, _ = solve_fmap(problem, weights)
    if loss == "map":
        return map_loss(C_fit, pair.C_gt)
    if pair.soft is None:
        raise ValueError(f"loss={loss!r} needs soft-map targets: prepare the pairs with soft_samples > 0")
    if loss == "geodesic":
        return geodesic_loss(C_fit, pair.soft, tau)
    return sample_geodesic_error(C_fit, pair.soft)


def training_loss(
    params: WeightParams,
    batch: TrainingPair,
    base: FmapWeights,
    reg: float | jax.Array = 0.0,
    loss: LossKind = "map",
    tau: float | jax.Array = TAU,
    config: MatchConfig | None = None,
) -> jax.Array:
    """The objective of `learn_weights` on a stacked batch: the mean `pair_loss` of the
    fitted maps plus ``reg * weight_penalty(params, base)``. Jittable, differentiable in
    ``params`` (and in the problems), vmapped over the batch; ``config`` (static) is the
    recipe, which learned WKS scales need."""
    losses = jax.vmap(lambda pair: pair_loss(params, pair, base, loss, tau, config))(batch)
    return jnp.mean(losses) + reg * weight_penalty(params, base)
