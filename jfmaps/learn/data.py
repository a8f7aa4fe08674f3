"""Host preparation of training pairs with ground truth: each distinct mesh prepared once
through the package's host path (`jfmaps.matching.shape.plan_pair`, `prepare_shape`), each
pair's uncompressed `FmapProblem` and ground-truth map (`TrainingPair`), its soft target's
farthest-point samples and Dijkstra geodesics (`soft_target`), padding and stacking for batches
(`stack_pairs`) and the seeded train/validation split (`split_pairs`). After this, training is
device work only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from functools import partial
from typing import TypeVar

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.fmap import FmapProblem
from jfmaps.learn.losses import SoftTarget
from jfmaps.matching.config import MatchConfig
from jfmaps.matching.convert import p2p_to_fmap
from jfmaps.matching.program import pair_problem
from jfmaps.matching.shape import PairPlan, Shape, pad_shape, plan_pair, prepare_shape

T = TypeVar("T")

SOFT_SAMPLES = 300  # target samples per pair of the soft point map


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrainingPair:
    """One training pair (device arrays; stack pairs on a leading axis for batches).

    Attributes:
        problem: the pair's `FmapProblem` at the recipe's size k, uncompressed (one
            operator per descriptor, so that per-descriptor weights apply).
        C_gt: (k, k) ground-truth functional map in the same bases,
            ``Phi2^T A2 Pi_21 Phi1`` (`jfmaps.p2p_to_fmap` of the ground-truth point map).
        soft: the pair's `SoftTarget` (``loss="geodesic"``), or None.
        shapes: (source, target) `Shape` s, from which the problem is rebuilt when WKS
            scales are learned (`stack_pairs` pads them to common sizes), or None.
    """

    problem: FmapProblem
    C_gt: jax.Array
    soft: SoftTarget | None = None
    shapes: tuple[Shape, Shape] | None = None


def _pad_soft(soft: SoftTarget, n1: int) -> SoftTarget:
    """``soft`` with its source padded to n1 vertices (zero basis rows and distances,
    -inf log-mass: padded vertices get no probability)."""
    pad = n1 - soft.phi1.shape[0]
    return SoftTarget(
        phi1=jnp.pad(soft.phi1, ((0, pad), (0, 0))),
        log_mass1=jnp.pad(soft.log_mass1, (0, pad), constant_values=-jnp.inf),
        phi2=soft.phi2,
        dist=jnp.pad(soft.dist, ((0, 0), (0, pad))),
    )


def stack_pairs(pairs: Sequence[TrainingPair]) -> TrainingPair:
    """Stack pairs of equal sizes (k, p, and soft-map samples s) on a leading axis; the
    soft-map targets' sources and the shapes are padded to the largest vertex (and face)
    counts (`jfmaps.pad_shape`: the same problems); the rest of a `TrainingPair` is sized
    by k and p alone."""
    if not pairs:
        raise ValueError("no training pairs given")
    if pairs[0].soft is not None:
        softs = _every([pair.soft for pair in pairs], "soft target")
        n1 = max(soft.phi1.shape[0] for soft in softs)
        pairs = [dataclasses.replace(pair, soft=_pad_soft(soft, n1)) for pair, soft in zip(pairs, softs)]
    if pairs[0].shapes is not None:
        pair_shapes = _every([pair.shapes for pair in pairs], "shapes")
        shapes = [s for two in pair_shapes for s in two]
        n = max(s.n for s in shapes)
        geoms = None if shapes[0].geom is None else _every([s.geom for s in shapes], "face geometry")
        m = None if geoms is None else max(g.faces.shape[0] for g in geoms)
        pairs = [
            dataclasses.replace(pair, shapes=(pad_shape(s1, n, m), pad_shape(s2, n, m)))
            for pair, (s1, s2) in zip(pairs, pair_shapes)
        ]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *pairs)


def _every(values: Sequence[T | None], what: str) -> list[T]:
    """``values``, all given (as the first is: records stack only when prepared alike);
    ValueError naming ``what`` when some are None."""
    given = [v for v in values if v is not None]
    if len(given) != len(values):
        raise ValueError(
            f"{len(values) - len(given)} of {len(values)} have no {what}: pairs stack only when prepared alike"
        )
    return given


@partial(jax.jit, static_argnames=("config",))
def prepare_training_pair(shape1: Shape, shape2: Shape, p2p_21: jax.Array, config: MatchConfig) -> TrainingPair:
    """The `TrainingPair` of two prepared shapes: the pair's problem under ``config``
    (`jfmaps.pair_problem`) and the ground-truth map ``C_gt`` (k, k) of the ground-truth
    point map ``p2p_21`` (n2,) in the same bases (`jfmaps.p2p_to_fmap`).

    Args:
        shape1, shape2: `jfmaps.prepare_shape` outputs for ``config``.
        p2p_21: (n2,) int ground-truth point map (e.g. `jfmaps.dense_p2p`).
        config: a `training_config` recipe (static).
    """
    k = config.fit.k
    return TrainingPair(
        problem=pair_problem(shape1, shape2, config), C_gt=p2p_to_fmap(p2p_21, shape1.basis, shape2.basis, k, k)
    )


def soft_target(
    shape1: Shape, shape2: Shape, mesh1, mesh2, p2p_21, k: int, n_samples: int = SOFT_SAMPLES
) -> SoftTarget:
    """Host preparation of a pair's `SoftTarget`: ``n_samples`` farthest-point samples of
    the target's vertices (Euclidean, so spread evenly over the surface), their
    ground-truth images on the source, and Dijkstra distances (`jfmaps.evaluate.geodesic`) from
    each image to every source vertex over sqrt(area(mesh1)); unreachable vertices (other
    components) take the largest finite distance.

    Args:
        shape1, shape2: `jfmaps.prepare_shape` outputs (not padded).
        mesh1, mesh2: the meshes (distances are measured on mesh1).
        p2p_21: (n2,) int ground-truth point map.
        k: basis functions kept.
        n_samples: target samples (at most n2; pairs stacked together need the same count).
    """
    from jfmaps.evaluate.geodesic import geodesics_from
    from jfmaps.mesh.sampling import farthest_point_sampling

    n2 = shape2.n
    samples = np.asarray(farthest_point_sampling(jnp.asarray(mesh2.vertices), min(n_samples, n2)))
    dist = geodesics_from(mesh1, np.asarray(p2p_21)[samples]) / np.sqrt(mesh1.area)
    finite = np.isfinite(dist)
    dist = np.where(finite, dist, dist[finite].max())
    mass1 = np.asarray(shape1.basis.mass)
    return SoftTarget(
        phi1=jnp.asarray(shape1.basis.evecs[:, :k]),
        log_mass1=jnp.asarray(np.where(mass1 > 0, np.log(np.maximum(mass1, 1e-300)), -np.inf)),
        phi2=jnp.asarray(shape2.basis.evecs[samples, :k]),
        dist=jnp.asarray(dist),
    )


def prepare_training_pairs(
    pairs: Sequence, config: MatchConfig, *, cache_dir=None, soft_samples: int = 0, shapes: bool = False
) -> list[TrainingPair]:
    """Host preparation of `jfmaps.data.datasets.ShapePair` s with ground truth: each pair is
    settled once (`jfmaps.matching.shape.plan_pair`) and each distinct mesh is prepared once
    for its plan (`jfmaps.prepare_shape`: unit area, basis from the cache in ``cache_dir``,
    face geometry), even when it appears in several pairs; the ground
    truth is made dense with `jfmaps.dense_p2p`. After this, training is device work
    only.

    Args:
        pairs: `ShapePair` s (mesh1 the source, mesh2 the target, gt).
        config: a `training_config` recipe.
        cache_dir: basis cache folder (None: no disk cache).
        soft_samples: target samples of each pair's `SoftTarget` (`soft_target`), which
            ``loss="geodesic"`` needs; 0: none.
        shapes: keep each pair's prepared shapes (learning WKS scales needs them).

    Returns:
        one `TrainingPair` per pair, in order.
    """
    import hashlib

    from jfmaps.evaluate.errors import dense_p2p

    cache: dict = {}

    def shape_of(mesh, settled: MatchConfig, plan: PairPlan) -> Shape:
        key = hashlib.sha1(
            np.ascontiguousarray(mesh.vertices).tobytes() + np.ascontiguousarray(mesh.faces).tobytes()
        ).hexdigest()
        if (key, plan) not in cache:
            cache[key, plan] = prepare_shape(mesh, settled, cache_dir=cache_dir, plan=plan)
        return cache[key, plan]

    out = []
    for pair in pairs:
        settled, plan = plan_pair(config, pair.mesh1.n_vertices, pair.mesh2.n_vertices)
        # training fits maps and never refines them: no ZoomOut samples to draw (which would
        # also give pairs on either side of fast ZoomOut's size different plans, whose shapes
        # do not stack)
        plan = dataclasses.replace(plan, samples=0)
        s1, s2 = shape_of(pair.mesh1, settled, plan), shape_of(pair.mesh2, settled, plan)
        p2p = dense_p2p(pair.gt, pair.mesh2)
        tp = prepare_training_pair(s1, s2, jnp.asarray(p2p), config)
        if soft_samples:
            tp = dataclasses.replace(
                tp, soft=soft_target(s1, s2, pair.mesh1, pair.mesh2, p2p, config.fit.k, soft_samples)
            )
        if shapes:
            tp = dataclasses.replace(tp, shapes=(s1, s2))
        out.append(tp)
    return out


def split_pairs(n: int, n_val: int | None = None, seed: int = 0) -> tuple[list[int], list[int]]:
    """A seeded split of n pairs into training and validation indices.

    Args:
        n: number of pairs.
        n_val: validation pairs; None: a fifth of them (at least one from 3 pairs on,
            none below).
        seed: seed of the permutation.

    Returns:
        (train indices, validation indices), each sorted.
    """
    if n_val is None:
        n_val = max(1, round(n / 5)) if n >= 3 else 0
    if not 0 <= n_val < n:
        raise ValueError(f"{n_val} validation pairs out of {n}: leave at least one training pair")
    order = np.random.default_rng(seed).permutation(n)
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())
