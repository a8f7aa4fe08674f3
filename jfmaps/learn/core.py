"""Learning descriptor weights through the exact map solver (device; optax).

The map energy of thesis ch. 2 weighs each descriptor p twice: in descriptor
preservation (``wd_p ||C F_p - G_p||^2``) and in descriptor commutativity
(``wc_p ||C X_p - Y_p C||^2``). Here those 2p weights (and optionally the scales of the
Laplacian, commutativity and orientation terms) are learned from pairs with ground
truth, by gradient descent on a loss of the fitted map ``C_fit(w)``. The gradient flows
from the loss, through the exact solve (differentiated implicitly: `jfmaps.fmap.solve_fmap`),
into the weights; nothing is unrolled.

Parametrisation (`WeightParams`): per-descriptor log-weights ``theta`` turned into
relative weights of mean 1, ``w_p = p softmax(theta)_p = exp(theta_p) / mean(exp(theta))``
(the energy's minimiser is invariant to a common scale, so the normalisation removes a
direction the loss cannot see), times the recipe's term weights; log-scales ``s`` of the
Laplacian, commutativity and orientation terms multiply those (``exp(s) = 1``: the
recipe's weights). All zeros is the uniform, untrained recipe, where training starts.

Losses. `geodesic_loss` (the default): the expected geodesic error of a soft point map
(Litany et al. 2017). Each of s farthest-point samples of the target is spread over the
source vertices by ``P_s = softmax_j(-||phi2_s - C_fit phi1_j||^2 / tau + log a1_j)``, the
embedding that the nearest-neighbour point map compares (`jfmaps.fmap_to_p2p`) with the
source's lumped mass as prior (so that the density does not depend on the triangulation),
and scored with the geodesic distances on the source from the sample's true image
(`SoftTarget`, Dijkstra, computed once per pair on the host). As tau -> 0 it tends to the
unrefined map's error at the samples (`sample_geodesic_error`, what validation uses).
`map_loss`: the relative squared distance of ``C_fit`` to the ground-truth map ``C_gt =
Phi2^T A2 Pi_21 Phi1`` in the same mass-orthonormal bases, ``||C_fit - C_gt||_F^2 /
||C_gt||_F^2``, i.e. the mass-weighted distance ``||Phi2 C_fit - Pi_21 Phi1||^2_{A2}`` of
the two spectral embeddings up to a constant (Donati et al. 2020); it weighs every
frequency alike and drove the orientation scale down 12-22x (`bench/RESULTS.md`). A
penalty ``reg * (var(theta_d) + var(theta_c) + mean(s^2))`` pulls the log-weights toward
uniform: without it the weights spread over orders of magnitude and fit the training
set's shapes only (the first measurement of issue 16). By default the Laplacian and
commutativity scales are learned and the orientation scale is kept (`LEARN_TERMS`).

WKS scales (``learn_descriptors=True``): the energies' positions in each shape's
log-eigenvalue range and the bandwidth (`jfmaps.WksParams`, stored in ``FmapWeights.wks``)
are learned too. Positions stay sorted inside (0, 1) through p+1 gaps, ``t =
cumsum(softmax(log g0 + u))[:p]`` (g0 the gaps of the starting positions, u = 0 at the
start), and the bandwidth is ``exp(s)`` times the recipe's; the penalty gains ``mean(((t -
t0) / spacing)^2) + s^2`` (spacing: the mean gap of the starting positions t0). Then each
step rebuilds the pairs' problems from their shapes (descriptors, operators), so training
pairs carry their shapes (`prepare_training_pairs` with ``shapes=True``).

Training (`learn_weights`): minibatches of training pairs (a fixed batch size, so one
compiled step), Adam (optax), a validation set evaluated every ``eval_every`` steps with
early stopping after ``patience`` evaluations without improvement (the best parameters
are kept), a progress bar on stderr (tqdm; off when stderr is not a terminal), and
determinism given the seed. A step is device work only: each pair's `FmapProblem` and
``C_gt`` (and `SoftTarget`) are built once (`prepare_training_pairs`) from the shapes'
cached bases.

References:
    Corman, Ovsjanikov & Chambolle, "Supervised descriptor learning for non-rigid shape
    matching", ECCV workshops 2014 (learning descriptors through the map solve).
    Litany et al., "Deep functional maps", ICCV 2017 (soft geodesic loss).
    Donati, Sharma & Ovsjanikov, "Deep geometric functional maps", CVPR 2020
    (loss on the map against the ground-truth map).
    Nogneng & Ovsjanikov, "Informative descriptor preservation via commutativity for
    shape matching", EG 2017 (the energy).
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from collections.abc import Sequence
from functools import partial
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.descriptors import WksParams, wks_default_params
from jfmaps.fmap import FmapProblem, FmapWeights, solve_fmap
from jfmaps.matching.config import DEFAULT_WEIGHTS, MatchConfig
from jfmaps.matching.convert import p2p_to_fmap
from jfmaps.matching.program import pair_problem
from jfmaps.matching.shape import Shape, pad_shape, prepare_shape

LossKind = Literal["map", "geodesic", "sample"]


TERMS = ("lap", "comm", "orient")  # the term scales of `WeightParams.terms`, in order


# training defaults of `learn_weights` and `jfmaps learn` (bench/RESULTS.md, "Issue 16")
STEPS = 200


LR = 0.1


BATCH_SIZE = 4


REG = 0.01


# the orientation scale stays: the map loss drove it down 12-22x and broke TOSCA (RESULTS.md)
LEARN_TERMS = ("lap", "comm")


LOSS = "geodesic"


TAU = 0.3  # temperature of the soft point map (squared spectral distance, unit-area bases)


SOFT_SAMPLES = 300  # target samples per pair of the soft point map


EVAL_EVERY = 5


PATIENCE = 6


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


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class WeightParams:
    """Learned parameters (module docstring); all zeros is the uniform recipe.

    Attributes:
        desc: (p,) log-weights of descriptor preservation.
        comm: (p,) log-weights of descriptor commutativity.
        terms: (3,) log-scales of the Laplacian, commutativity and orientation terms
            (`TERMS`), relative to the recipe's weights.
        wks_gaps: (p+1,) offsets of the log-gaps between the WKS positions (module
            docstring), or None: the WKS scales are not learned.
        wks_sigma: () log-multiplier of the WKS bandwidth (with ``wks_gaps``), or None.
    """

    desc: jax.Array
    comm: jax.Array
    terms: jax.Array
    wks_gaps: jax.Array | None = None
    wks_sigma: jax.Array | None = None


@dataclasses.dataclass(frozen=True)
class LearnResult:
    """Output of `learn_weights` (host arrays).

    Attributes:
        params: the best `WeightParams` (lowest validation loss; the last without
            validation pairs).
        weights: the `FmapWeights` they give (desc (p,), comm (p,), lap, orient scalars;
            wks: the learned `jfmaps.WksParams` with ``learn_descriptors``, else ``base.wks``).
        history: one dict per evaluation: ``step``, ``train`` (mean minibatch
            objective since the previous evaluation), ``val`` (validation loss, or None).
        best_step: the step of ``params`` (0: the uniform start).
        steps_run: steps taken (fewer than asked when stopped early).
        stopped_early: whether early stopping ended the run.
        compile_s: seconds of the first step (compilation included).
        step_s: median seconds of the other steps.
        total_s: seconds of the whole run.
        config: the recipe the weights belong to (filled in by `learn`).
        train_pairs, val_pairs: names of the pairs (filled in by `learn`).
        options: the training settings (seed, n_val and `learn_weights` keywords; by `learn`).
    """

    params: WeightParams
    weights: FmapWeights
    history: list
    best_step: int
    steps_run: int
    stopped_early: bool
    compile_s: float
    step_s: float
    total_s: float
    config: MatchConfig | None = None
    train_pairs: tuple = ()
    val_pairs: tuple = ()
    options: dict = dataclasses.field(default_factory=dict)

    def summary(self) -> dict:
        """The run as a JSON-able dict (what `jfmaps.learn.weights.save_weights` stores)."""
        return {
            "loss": self.options.get("loss", LOSS),
            "options": self.options,
            "train_pairs": list(self.train_pairs),
            "val_pairs": list(self.val_pairs),
            "best_step": self.best_step,
            "steps_run": self.steps_run,
            "stopped_early": self.stopped_early,
            "history": self.history,
            "compile_s": self.compile_s,
            "step_s": self.step_s,
            "total_s": self.total_s,
        }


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


def parse_terms(text: str) -> tuple[str, ...]:
    """Term scales named on a command line: "none", "all" or comma-separated `TERMS`.

    Raises:
        ValueError: a name that is not one of `TERMS`.
    """
    text = text.strip()
    names = () if text == "none" else TERMS if text == "all" else tuple(t.strip() for t in text.split(",") if t.strip())
    if not set(names) <= set(TERMS):
        raise ValueError(f"--learn-terms {text}: term scales are none, all, or names from {','.join(TERMS)}")
    return names


def stack_pairs(pairs: Sequence[TrainingPair]) -> TrainingPair:
    """Stack pairs of equal sizes (k, p, and soft-map samples s) on a leading axis; the
    soft-map targets' sources and the shapes are padded to the largest vertex (and face)
    counts (`jfmaps.pad_shape`: the same problems); the rest of a `TrainingPair` is sized
    by k and p alone."""
    if not pairs:
        raise ValueError("no training pairs given")
    if pairs[0].soft is not None:
        n1 = max(pair.soft.phi1.shape[0] for pair in pairs)
        pairs = [dataclasses.replace(pair, soft=_pad_soft(pair.soft, n1)) for pair in pairs]
    if pairs[0].shapes is not None:
        shapes = [s for pair in pairs for s in pair.shapes]
        n = max(s.n for s in shapes)
        m = None if shapes[0].geom is None else max(s.geom.faces.shape[0] for s in shapes)
        pairs = [dataclasses.replace(pair, shapes=tuple(pad_shape(s, n, m) for s in pair.shapes)) for pair in pairs]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *pairs)


def uniform_params(p: int, dtype=jnp.float64, descriptors: bool = False) -> WeightParams:
    """The starting point: uniform relative weights and the recipe's term weights (and,
    with ``descriptors``, the starting WKS scales: zero gap offsets and bandwidth
    log-multiplier)."""
    wks = dict(wks_gaps=jnp.zeros(p + 1, dtype), wks_sigma=jnp.zeros((), dtype)) if descriptors else {}
    return WeightParams(desc=jnp.zeros(p, dtype), comm=jnp.zeros(p, dtype), terms=jnp.zeros(len(TERMS), dtype), **wks)


def _relative(theta: jax.Array) -> jax.Array:
    """Relative weights of mean 1: ``exp(theta) / mean(exp(theta))``."""
    return theta.shape[0] * jax.nn.softmax(theta)


def _wks_positions(start: jax.Array, gaps: jax.Array) -> jax.Array:
    """Positions in (0, 1), (p,), in the order of ``start`` (p,) (distinct, inside (0, 1)):
    the gaps of the sorted ``start`` scaled by ``exp(gaps)`` (p+1,) and renormalised to
    sum 1 (module docstring), so that they never cross. (The automatic scales run
    downwards below 28 energies, where the 2-sigma margins overlap.)"""
    order = jnp.argsort(start)
    ends = jnp.zeros(1, start.dtype), jnp.ones(1, start.dtype)
    g0 = jnp.diff(jnp.concatenate([ends[0], start[order], ends[1]]))
    return jnp.zeros_like(start).at[order].set(jnp.cumsum(jax.nn.softmax(jnp.log(g0) + gaps))[:-1])


def params_to_weights(params: WeightParams, base: FmapWeights) -> FmapWeights:
    """The `FmapWeights` of ``params`` on top of the recipe's scalar weights ``base``:
    desc (p,) = ``base.desc`` times relative weights of mean 1, comm (p,) likewise times
    ``exp(terms[1])``, lap and orient scalars times ``exp(terms[0])``, ``exp(terms[2])``;
    with learned WKS scales, ``base.wks`` moved by them (module docstring), else
    ``base.wks``. Jittable and differentiable.

    Raises:
        ValueError: WKS scales are learned but ``base.wks`` is None.
    """
    scale = jnp.exp(params.terms)
    wks = base.wks
    if params.wks_gaps is not None:
        if base.wks is None:
            raise ValueError(
                "learned WKS scales move base.wks: give base weights with wks "
                "(e.g. jfmaps.wks_default_params of the recipe)"
            )
        wks = WksParams(
            positions=_wks_positions(jnp.asarray(base.wks.positions), params.wks_gaps),
            log_sigma=base.wks.log_sigma + params.wks_sigma,
        )
    return FmapWeights(
        desc=base.desc * _relative(params.desc),
        lap=base.lap * scale[0],
        comm=base.comm * scale[1] * _relative(params.comm),
        orient=base.orient * scale[2],
        wks=wks,
    )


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


def weight_penalty(params: WeightParams, base: FmapWeights | None = None) -> jax.Array:
    """``var(theta_desc) + var(theta_comm) + mean(terms^2)``, plus with learned WKS scales
    ``mean(((t - t0) / spacing)^2) + wks_sigma^2`` (t the positions, t0 = ``base.wks``'s,
    spacing their mean gap; needs ``base``): zero at the start, the squared spread of the
    log-weights and the squared moves of the energies (in spacings) otherwise (scalar)."""
    value = jnp.var(params.desc) + jnp.var(params.comm) + jnp.mean(params.terms**2)
    if params.wks_gaps is None:
        return value
    if base is None or base.wks is None:
        raise ValueError("the penalty on learned WKS scales needs the base weights with their wks")
    t0 = jnp.asarray(base.wks.positions)
    spacing = (jnp.max(t0) - jnp.min(t0)) / (t0.shape[0] - 1) if t0.shape[0] > 1 else 1.0
    moved = (_wks_positions(t0, params.wks_gaps) - t0) / spacing
    return value + jnp.mean(moved**2) + params.wks_sigma**2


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


@partial(jax.jit, static_argnames=("learn_terms", "optimizer", "loss", "config"))
def _train_step(params, opt_state, train, idx, base, reg, tau, *, learn_terms: tuple, optimizer, loss, config):
    """One Adam step on the minibatch ``train[idx]``; returns (params, state, objective)."""
    import optax

    batch = jax.tree_util.tree_map(lambda x: x[idx], train)
    value, grads = jax.value_and_grad(training_loss)(params, batch, base, reg, loss, tau, config)
    keep = jnp.asarray([name in learn_terms for name in TERMS], grads.terms.dtype)
    grads = dataclasses.replace(grads, terms=grads.terms * keep)
    updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, value


@partial(jax.jit, static_argnames=("loss", "config"))
def _val_loss(params, pairs, base, tau, loss, config):
    return training_loss(params, pairs, base, 0.0, loss, tau, config)


def learn_weights(
    train: Sequence[TrainingPair],
    val: Sequence[TrainingPair] = (),
    *,
    base: FmapWeights,
    steps: int = STEPS,
    lr: float = LR,
    batch_size: int = BATCH_SIZE,
    reg: float = REG,
    learn_terms: bool | Sequence[str] = LEARN_TERMS,
    loss: LossKind = LOSS,
    tau: float = TAU,
    eval_every: int = EVAL_EVERY,
    patience: int = PATIENCE,
    seed: int = 0,
    progress: bool | None = None,
    learn_descriptors: bool = False,
    config: MatchConfig | None = None,
) -> LearnResult:
    """Learn per-descriptor weights (and optionally the term scales and the WKS scales)
    from pairs with ground truth (module docstring).

    Args:
        train: training pairs (`prepare_training_pair`), all of the same k and p.
        val: validation pairs for early stopping and the choice of the kept parameters
            (none: keep the last).
        base: the recipe's scalar weights (e.g. `jfmaps.DEFAULT_WEIGHTS`).
        steps: most optimisation steps.
        lr: Adam's learning rate (on log-weights: 0.1 changes a weight by about 10%
            per step).
        batch_size: pairs per minibatch (at most the number of training pairs);
            minibatches run through a seeded random permutation of the pairs, epoch
            after epoch.
        reg: weight of `weight_penalty`.
        learn_terms: also learn the Laplacian, commutativity and orientation scales
            (True), or those of the named `TERMS` (e.g. ``("lap", "comm")``).
        loss: "map" (`map_loss`) or "geodesic" (`geodesic_loss`, temperature ``tau``;
            needs pairs prepared with soft-map targets). Validation uses `map_loss` with
            "map" and `sample_geodesic_error` (the unrefined error at the samples) with
            "geodesic".
        tau: the soft point map's temperature.
        eval_every: steps between validation evaluations.
        patience: evaluations without a lower validation loss before stopping.
        seed: seed of the minibatch order (the start is deterministic: uniform).
        progress: show a tqdm bar on stderr; None: when stderr is a terminal.
        learn_descriptors: also learn the WKS energies' positions and bandwidth, starting
            from ``base.wks`` (None: the recipe's automatic scales,
            `jfmaps.wks_default_params`); needs ``config`` and pairs prepared with
            ``shapes=True``.
        config: the `training_config` recipe of the pairs (static; needed with
            ``learn_descriptors``).

    Returns:
        `LearnResult`.

    Raises:
        ValueError: no training pairs, mismatched sizes, or bad settings.
        RuntimeError: the loss became non-finite.

    Example:
        >>> res = learn_weights(train, val, base=jfmaps.DEFAULT_WEIGHTS, steps=100)  # doctest: +SKIP
        >>> res.weights.comm.shape
        (20,)
    """
    import optax
    from tqdm import tqdm

    for name, value, low in (
        ("steps", steps, 1),
        ("batch_size", batch_size, 1),
        ("eval_every", eval_every, 1),
        ("patience", patience, 1),
    ):
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if not (lr > 0 and reg >= 0 and tau > 0):
        raise ValueError(f"lr and tau must be > 0 and reg >= 0, got lr={lr!r}, tau={tau!r}, reg={reg!r}")
    terms = TERMS if learn_terms is True else () if learn_terms is False else tuple(learn_terms)
    if not set(terms) <= set(TERMS) or loss not in ("map", "geodesic"):
        raise ValueError(
            f"learn_terms must be a bool or names from {TERMS}, loss 'map' or 'geodesic'; "
            f"got learn_terms={learn_terms!r}, loss={loss!r}"
        )
    if learn_descriptors and (config is None or config.descriptors.kind != "wks" or train[0].shapes is None):
        raise ValueError(
            "learn_descriptors needs WKS descriptors, the recipe (config) and pairs prepared with shapes=True"
        )
    if learn_descriptors and base.wks is None:
        base = dataclasses.replace(base, wks=wks_default_params(config.descriptors.n, config.descriptors.subsample))
    if learn_descriptors:
        start = np.sort(np.asarray(base.wks.positions))
        if not (start[0] > 0 and start[-1] < 1 and np.all(np.diff(start) > 0)):
            raise ValueError(
                f"learned WKS scales start from distinct positions inside (0, 1), got {start}; with the "
                "automatic scales use n_descr >= 15"
            )
    val_kind = "map" if loss == "map" else "sample"
    train_set = stack_pairs(list(train))
    val_set = stack_pairs(list(val)) if len(val) else None
    n_train = train_set.C_gt.shape[0]
    batch_size = min(batch_size, n_train)
    p = train_set.problem.F.shape[-1]
    if train_set.problem.X.shape[1] != p or train_set.problem.n_active is not None:
        raise ValueError("training pairs need one commutativity operator per descriptor (uncompressed problems)")
    dtype = train_set.problem.F.dtype
    base = jax.tree_util.tree_map(lambda w: jnp.asarray(w, dtype), base)
    params = uniform_params(p, dtype, descriptors=learn_descriptors)
    optimizer = optax.adam(lr)
    opt_state = optimizer.init(params)
    rng = np.random.default_rng(seed)
    order = np.empty(0, np.int64)
    reg_arr, tau_arr = jnp.asarray(reg, dtype), jnp.asarray(tau, dtype)

    def evaluate(step: int, train_value):
        value = None if val_set is None else float(_val_loss(params, val_set, base, tau_arr, val_kind, config))
        if value is not None and not np.isfinite(value):
            raise RuntimeError(f"the validation loss is {value} at step {step}; lower lr or raise reg")
        history.append({"step": step, "train": train_value, "val": value})
        return value

    history: list = []
    best_val = evaluate(0, float(_val_loss(params, train_set, base, tau_arr, loss, config)))
    best, best_step, since_best = params, 0, 0
    times, window, stopped = [], [], False
    t_start = time.perf_counter()
    show = sys.stderr.isatty() if progress is None else progress
    with tqdm(total=steps, desc="learn", file=sys.stderr, disable=not show, leave=False) as bar:
        for step in range(1, steps + 1):
            if order.size < batch_size:
                order = np.concatenate([order, rng.permutation(n_train)])
            idx, order = order[:batch_size], order[batch_size:]
            t0 = time.perf_counter()
            params, opt_state, value = _train_step(
                params,
                opt_state,
                train_set,
                jnp.asarray(idx),
                base,
                reg_arr,
                tau_arr,
                learn_terms=terms,
                optimizer=optimizer,
                loss=loss,
                config=config,
            )
            value = float(value)
            times.append(time.perf_counter() - t0)
            if not np.isfinite(value):
                raise RuntimeError(f"the training loss is {value} at step {step}; lower lr or raise reg")
            window.append(value)
            bar.update(1)
            if step % eval_every and step != steps:
                continue
            val_value = evaluate(step, float(np.mean(window)))
            window = []
            bar.set_postfix(train=f"{history[-1]['train']:.4f}", val="-" if val_value is None else f"{val_value:.4f}")
            if val_value is None:
                best, best_step = params, step
            elif val_value < best_val:
                best, best_val, best_step, since_best = params, val_value, step, 0
            else:
                since_best += 1
                if since_best >= patience:
                    stopped = True
                    break
    host = jax.tree_util.tree_map(np.asarray, best)
    weights = jax.tree_util.tree_map(np.asarray, params_to_weights(best, base))
    return LearnResult(
        params=host,
        weights=weights,
        history=history,
        best_step=best_step,
        steps_run=step,
        stopped_early=stopped,
        compile_s=times[0],
        step_s=statistics.median(times[1:]) if len(times) > 1 else times[0],
        total_s=time.perf_counter() - t_start,
    )


def training_config(config: MatchConfig | None = None) -> MatchConfig:
    """The recipe that learned weights belong to: ``config`` (default `MatchConfig()`)
    with one operator per descriptor (``compress=False``) and no weight candidates
    (``candidates=()``), which per-descriptor weights need. ZoomOut's sign seeds stay as
    ``config`` has them (by default on, the fit having an orientation term): with them the
    learned weights' refined maps are 0.58x those without on the 26 unseen pairs of the
    mixed split (bench/RESULTS.md, issue 16; a wrong fit is then not the only start).

    Raises:
        ValueError: the recipe asks for the classical solver, compression or candidates.
    """
    config = config or MatchConfig()
    if config.fit.solver != "comm":
        raise ValueError("learning weights needs the full energy: solver='comm' (--solver comm)")
    if config.fit.compress:
        raise ValueError("per-descriptor weights need one operator per descriptor: compress off (--compress off)")
    if config.candidates:
        raise ValueError("learned weights replace the weight candidates: use candidates=() (--candidates none)")
    return config.replace(compress=False, candidates=())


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
    """Host preparation of `jfmaps.data.datasets.ShapePair` s with ground truth: each distinct
    mesh is prepared once (`jfmaps.prepare_shape`: unit area, basis from the cache in
    ``cache_dir``, face geometry), even when it appears in several pairs; the ground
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

    shapes: dict = {}

    def shape_of(mesh) -> Shape:
        key = hashlib.sha1(
            np.ascontiguousarray(mesh.vertices).tobytes() + np.ascontiguousarray(mesh.faces).tobytes()
        ).hexdigest()
        if key not in shapes:
            shapes[key] = prepare_shape(mesh, config, cache_dir=cache_dir, samples=0)
        return shapes[key]

    out = []
    for pair in pairs:
        s1, s2, p2p = shape_of(pair.mesh1), shape_of(pair.mesh2), dense_p2p(pair.gt, pair.mesh2)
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


def learn(
    pairs: Sequence,
    config: MatchConfig | None = None,
    base: FmapWeights | None = None,
    *,
    n_val: int | None = None,
    seed: int = 0,
    cache_dir=None,
    **options,
) -> LearnResult:
    """Learn descriptor weights from `jfmaps.data.datasets.ShapePair` s in one call: the
    recipe made learnable (`training_config`), a seeded train/validation split
    (`split_pairs`), the pairs prepared once (`prepare_training_pairs`), then
    `learn_weights`.

    Args:
        pairs: pairs with ground truth.
        config: the recipe (default `MatchConfig()`).
        base: the scalar weights to start from (default `jfmaps.DEFAULT_WEIGHTS`).
        n_val: validation pairs (`split_pairs`).
        seed: seed of the split and of the minibatch order.
        cache_dir: basis cache folder.
        **options: the keywords of `learn_weights` (steps, lr, batch_size, reg, ...).

    Returns:
        `LearnResult` with ``config`` (the recipe the weights belong to) and the names of
        the training and validation pairs filled in.
    """
    config = training_config(config)
    base = DEFAULT_WEIGHTS if base is None else base
    train_idx, val_idx = split_pairs(len(pairs), n_val, seed)
    soft = SOFT_SAMPLES if options.get("loss", LOSS) == "geodesic" else 0
    prepared = prepare_training_pairs(
        pairs, config, cache_dir=cache_dir, soft_samples=soft, shapes=options.get("learn_descriptors", False)
    )
    res = learn_weights(
        [prepared[i] for i in train_idx], [prepared[i] for i in val_idx], base=base, seed=seed, config=config, **options
    )
    return dataclasses.replace(
        res,
        config=config,
        train_pairs=tuple(pairs[i].name for i in train_idx),
        val_pairs=tuple(pairs[i].name for i in val_idx),
        options={"seed": seed, "n_val": len(val_idx), **options},
    )
