"""Training the weights (device steps; optax): `learn_weights` runs Adam on minibatches of
prepared pairs (a fixed batch size, so one compiled step) with the gradient flowing from the
loss through the exact solve into the weights, nothing unrolled (Corman, Ovsjanikov & Chambolle
2014 learn descriptors through the map solve likewise), evaluates a validation set every
``eval_every`` steps with early stopping (the best parameters are kept), and is deterministic
given the seed; `learn` does it in one call from pairs with ground truth. Also the training
defaults the ``jfmaps learn`` command line reads.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from collections.abc import Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.descriptors import wks_default_params
from jfmaps.fmap import FmapWeights
from jfmaps.learn.config import BATCH_SIZE, EVAL_EVERY, LEARN_TERMS, LOSS, LR, PATIENCE, REG, STEPS, LearnConfig
from jfmaps.learn.data import SOFT_SAMPLES, TrainingPair, prepare_training_pairs, split_pairs, stack_pairs
from jfmaps.learn.losses import TAU, LossKind, training_loss
from jfmaps.learn.params import TERMS, WeightParams, params_to_weights, training_config, uniform_params
from jfmaps.matching.config import DEFAULT_WEIGHTS, MatchConfig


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
    from pairs with ground truth (the parameters: `jfmaps.learn.params`; the losses:
    `jfmaps.learn.losses`; the training: the module docstring).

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
        >>> res.weights.comm.shape  # doctest: +SKIP
        (20,)
    """
    import optax
    from tqdm import tqdm

    terms = TERMS if learn_terms is True else () if learn_terms is False else tuple(learn_terms)
    # the settings' checks, in one place (`LearnConfig`)
    LearnConfig(
        steps=steps,
        lr=lr,
        batch_size=batch_size,
        reg=reg,
        learn_terms=terms,
        loss=loss,
        tau=tau,
        eval_every=eval_every,
        patience=patience,
        seed=seed,
    )
    if learn_descriptors:
        if config is None or config.descriptors.descriptor != "wks" or train[0].shapes is None:
            raise ValueError(
                "learn_descriptors needs WKS descriptors, the recipe (config) and pairs prepared with shapes=True"
            )
        wks = base.wks
        if wks is None:
            wks = wks_default_params(config.descriptors.n_descr, config.descriptors.subsample)
            base = dataclasses.replace(base, wks=wks)
        start = np.sort(np.asarray(wks.positions))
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


def learn(
    pairs: Sequence,
    config: MatchConfig | None = None,
    base: FmapWeights | None = None,
    settings: LearnConfig | None = None,
    *,
    cache_dir=None,
    progress: bool | None = None,
    **flat,
) -> LearnResult:
    """Learn descriptor weights from `jfmaps.data.datasets.ShapePair` s in one call: the
    recipe made learnable (`training_config`), a seeded train/validation split
    (`split_pairs`), the pairs prepared once (`prepare_training_pairs`), then
    `learn_weights`.

    Args:
        pairs: pairs with ground truth.
        config: the recipe (default `MatchConfig()`).
        base: the scalar weights to start from (default `jfmaps.DEFAULT_WEIGHTS`).
        settings: the `LearnConfig` (default: the defaults).
        cache_dir: basis cache folder.
        progress: a progress bar on stderr; None: when stderr is a terminal.
        **flat: `LearnConfig` settings replaced by name (``steps``, ``lr``, ``val``, ...).

    Returns:
        `LearnResult` with ``config`` (the recipe the weights belong to) and the names of
        the training and validation pairs filled in.

    Example:
        >>> res = learn(pairs, MatchConfig.from_flat(k=30), steps=50)  # doctest: +SKIP
    """
    settings = (settings or LearnConfig()).replace(**flat)
    options = {n: v for n, v in settings.to_flat().items() if n not in ("seed", "val")}
    seed, n_val = settings.seed, settings.val
    config = training_config(config)
    base = DEFAULT_WEIGHTS if base is None else base
    train_idx, val_idx = split_pairs(len(pairs), n_val, seed)
    soft = SOFT_SAMPLES if settings.loss == "geodesic" else 0
    prepared = prepare_training_pairs(
        pairs, config, cache_dir=cache_dir, soft_samples=soft, shapes=settings.learn_descriptors
    )
    res = learn_weights(
        [prepared[i] for i in train_idx],
        [prepared[i] for i in val_idx],
        base=base,
        seed=seed,
        config=config,
        progress=progress,
        **options,
    )
    return dataclasses.replace(
        res,
        config=config,
        train_pairs=tuple(pairs[i].name for i in train_idx),
        val_pairs=tuple(pairs[i].name for i in val_idx),
        options={"seed": seed, "n_val": len(val_idx), **options},
    )
