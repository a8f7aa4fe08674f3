"""The learned parameters of the map energy and the weights they give (device; jittable and
differentiable). `WeightParams` holds per-descriptor log-weights ``theta`` of descriptor
preservation and commutativity (Nogneng & Ovsjanikov 2017's energy), turned into relative
weights of mean 1, ``w_p = p softmax(theta)_p`` (the minimiser is invariant to a common scale,
so the normalisation removes a direction the loss cannot see), times the recipe's term weights,
and log-scales ``s`` of the Laplacian, commutativity and orientation terms (`TERMS`); with
learned WKS scales, the energies' positions stay sorted inside (0, 1) through p+1 gaps, ``t =
cumsum(softmax(log g0 + u))[:p]`` (g0 the starting gaps), and the bandwidth is ``exp(s)``
times the recipe's. All zeros is the uniform recipe, where training starts; `weight_penalty`
pulls back toward it (unpenalised, the weights spread over orders of magnitude and fit the
training shapes only), and `training_config` makes a recipe learnable.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jfmaps.descriptors import WksParams
from jfmaps.fmap import FmapWeights
from jfmaps.matching.config import MatchConfig

TERMS = ("lap", "comm", "orient")  # the term scales of `WeightParams.terms`, in order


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


def _wks_sigma(params: WeightParams) -> jax.Array:
    """``params.wks_sigma``, which learned WKS scales (``wks_gaps``) come with."""
    if params.wks_sigma is None:
        raise ValueError(
            "WeightParams with wks_gaps needs wks_sigma too (uniform_params(p, descriptors=True) has both)"
        )
    return params.wks_sigma


def params_to_weights(params: WeightParams, base: FmapWeights) -> FmapWeights:
    """The `FmapWeights` of ``params`` on top of the recipe's scalar weights ``base``:
    desc (p,) = ``base.desc`` times relative weights of mean 1, comm (p,) likewise times
    ``exp(terms[1])``, lap and orient scalars times ``exp(terms[0])``, ``exp(terms[2])``;
    with learned WKS scales, ``base.wks`` moved by them (module docstring), else
    ``base.wks``. Jittable and differentiable.

    Raises:
        ValueError: WKS scales are learned but ``base.wks`` is None, or ``params`` has
            ``wks_gaps`` without ``wks_sigma``.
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
            log_sigma=base.wks.log_sigma + _wks_sigma(params),
        )
    return FmapWeights(
        desc=base.desc * _relative(params.desc),
        lap=base.lap * scale[0],
        comm=base.comm * scale[1] * _relative(params.comm),
        orient=base.orient * scale[2],
        wks=wks,
    )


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
    return value + jnp.mean(moved**2) + _wks_sigma(params) ** 2


def training_config(config: MatchConfig | None = None) -> MatchConfig:
    """The recipe that learned weights belong to: ``config`` (default `MatchConfig()`)
    with one operator per descriptor (``compress=False``) and no weight candidates
    (``candidates=()``), which per-descriptor weights need. ZoomOut's sign seeds stay as
    ``config`` has them (by default on, the fit having an orientation term): a wrong fit
    is then not the only start (bench/RESULTS.md, learned descriptor weights).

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
