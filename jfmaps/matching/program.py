"""One pure program per pair: prepared shapes in, maps out.

The host prepares each shape once (`prepare_shape`: unit area, eigenbasis, face geometry,
samples); the device part of a match is one jitted, vmappable, differentiable function
`match_pair(shape1, shape2, config, weights)`: descriptors -> the map energy's exact
minimiser (thesis ch. 2) at every weight candidate -> refinement -> ground-truth-free
scores and choice (`jfmaps.matching.select`) -> point map. ``config`` (a `MatchConfig`) is static;
``weights`` (`FmapWeights`) are traced: changing them does not recompile, gradients flow
into them through ``C_fit`` (the solver's map, differentiated implicitly), and a batch can
vmap over them. Batches pad ragged shapes with `pad_shape` (zero mass, zero basis rows,
zero-area faces; padded vertices are never sampled nor returned by nearest neighbours).

Shape 1 is the source, shape 2 the target: ``p2p_21`` gives for each target vertex its
source vertex, ``C_12`` maps coefficients of shape 1 to shape 2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.descriptors import WksParams, compute_descriptors, normalize_descriptors
from jfmaps.fmap import (
    FaceGeometry,
    FmapProblem,
    FmapWeights,
    SolveInfo,
    compress_descriptor_pairs,
    laplacian_mask,
    multiplication_operators,
    orientation_operators,
    solve_fmap,
    solve_standard,
    with_map_prior,
)
from jfmaps.matching.config import DEFAULT_WEIGHTS, FitConfig, MatchConfig
from jfmaps.matching.convert import fmap_to_p2p, fmap_to_p2p_cells
from jfmaps.matching.refine import seed_permutation, sign_seeds, zoomout_refine
from jfmaps.matching.select import (
    fine_signals,
    orientation_allowed,
    orientation_score,
    point_map_coverage,
    ranked_by_coverage,
    repaired_finalists,
    residual_tiebreak,
    reversed_candidates,
    select_candidate,
    shortlist,
    signal_residual,
    spectral_defect,
    spectral_gap,
    start_consensus,
)
from jfmaps.matching.shape import X64_REMEDY, Shape
from jfmaps.spectral.basis import Basis, project, subsample, truncate


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class CandidateScores:
    """The weight candidates of a match and their scores (`jfmaps.matching.select`).

    Attributes:
        orientation: (c,) orientation scores of the refined maps (> 0.5: swapped).
        defect: (c,) spectral defects of the refined maps.
        coverage: (c,) coverage of each refined map's point map (`point_map_coverage`,
            on the ZoomOut samples when the shapes carry them); NaN off the shortlist.
        final_coverage: (c,) coverage of the finalists' point maps refined to the final
            size on the final samples (`compare_finalists`); NaN elsewhere (all NaN
            without finalists).
        final_defect: (c,) spectral defect of those refined maps; NaN elsewhere.
        final_residual: (c,) the product of their residuals of the fine signals
            (`jfmaps.matching.select.residual_tiebreak`); NaN elsewhere, and all NaN
            when the ties are not broken (``finalist_residual=0``).
        consensus: (c,) each screened start's consensus
            (`jfmaps.matching.select.start_consensus`) on a pair far from an isometry
            (``MatchConfig.nominates_by_consensus``); 0 on a near pair; NaN without it
            (no finalists, or shapes without ``final_points``).
        chosen: int scalar, the kept candidate.
        C_12: (c, k', k') refined map of each candidate: the screened maps (k' =
            ``screen_k``) when ZoomOut starts from several maps (the weight candidates'
            fits first, then the sign seeds, then the repaired starts), else the refined
            maps (k' = k_out).
        far: bool scalar, the pair is far from an isometry (`pair_is_far`): its wide seeds
            and consensus finalists (``MatchConfig.widens_seeds``,
            ``MatchConfig.nominates_by_consensus``) took the far branch; a near pair's
            spare seed slots hold the coarse seeds (``MatchConfig.coarse_seeds``; without,
            repeats of infinite defect).
        repaired: (r,) int, the start each of the last r candidates repairs
            (`repair_starts`; -1: no reversed start was left to repair, the slot has
            infinite defect); (0,) without repairs.
    """

    orientation: jax.Array
    defect: jax.Array
    coverage: jax.Array
    final_coverage: jax.Array
    final_defect: jax.Array
    final_residual: jax.Array
    consensus: jax.Array
    chosen: jax.Array
    C_12: jax.Array
    repaired: jax.Array
    far: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PairMatch:
    """Output of `match_pair` (device arrays).

    Attributes:
        C_12: (k_out, k_out) refined map of the chosen candidate.
        p2p_21: (n2,) int point map, target vertex -> source vertex.
        C_fit: (k, k) the solver's map of the chosen candidate, before refinement
            (differentiable in the weights); the given weights' map when a sign seed
            was chosen.
        info: `SolveInfo` of that solve.
        scores: `CandidateScores` of all candidates.
    """

    C_12: jax.Array
    p2p_21: jax.Array
    C_fit: jax.Array
    info: SolveInfo
    scores: CandidateScores


def constant_column(basis1: Basis, basis2: Basis) -> jax.Array:
    """``C_12 e_1`` of any map that comes from a point map, (k2,): constants go to
    constants, ``sqrt(area_2 / area_1) e_1`` (signs of the constant eigenvectors included;
    padding is appended, so vertex 0 is real)."""
    sign = jnp.sign(basis1.evecs[0, 0] * basis2.evecs[0, 0])
    ratio = jnp.sqrt(jnp.sum(basis2.mass) / jnp.sum(basis1.mass))
    return jnp.zeros(basis2.evecs.shape[1], basis2.evecs.dtype).at[0].set(sign * ratio)


def build_problem(
    basis1: Basis,
    basis2: Basis,
    descr1: jax.Array,
    descr2: jax.Array,
    fit: FitConfig,
    geom1: FaceGeometry | None = None,
    geom2: FaceGeometry | None = None,
) -> FmapProblem:
    """The `FmapProblem` of a pair at size ``fit.k``: projected descriptors (n, p) ->
    (k, p), Laplacian mask, multiplication operators, orientation operators (when
    ``fit.orient`` is not "none"; needs the face geometries) and the fixed constant
    column. The operators are compressed (`compress_descriptor_pairs`) when
    ``fit.compressed(p)``.

    Example:
        >>> P = build_problem(b1, b2, d1, d2, FitConfig(k=30, orient="none"))  # doctest: +SKIP
    """
    b1, b2 = truncate(basis1, fit.k), truncate(basis2, fit.k)
    dtype = b1.evecs.dtype
    if fit.compressed(descr1.shape[1]):
        f1, f2, n_active = compress_descriptor_pairs(descr1, b1.mass, descr2, b2.mass)
    else:
        f1, f2, n_active = descr1, descr2, None
    if fit.orient != "none":
        if geom1 is None or geom2 is None:
            raise ValueError("the orientation term needs the face geometry of both shapes")
        O1 = orientation_operators(geom1, b1, f1, n_active=n_active)
        O2 = orientation_operators(geom2, b2, f2, reversing=fit.orient == "reverse", n_active=n_active)
    else:
        O1 = O2 = jnp.zeros((0, fit.k, fit.k), dtype)
    return FmapProblem(
        F=project(b1, descr1),
        G=project(b2, descr2),
        mask=laplacian_mask(b1.evals, b2.evals, fit.mask),
        X=multiplication_operators(b1, f1, n_active),
        Y=multiplication_operators(b2, f2, n_active),
        O1=O1,
        O2=O2,
        c0=constant_column(b1, b2) if fit.fix_constant else None,
        n_active=n_active,
    )


def pair_problem(
    shape1: Shape, shape2: Shape, config: MatchConfig, landmarks: jax.Array | None = None, wks: WksParams | None = None
) -> FmapProblem:
    """The `FmapProblem` of two prepared shapes under a recipe: the descriptors of
    ``config.descriptors`` (plus landmark kernels) from the first ``config.k_descr``
    eigenpairs (or the shapes' learned descriptors instead or besides, as
    ``config.descriptors.learned`` says; normalised alike), then `build_problem` at
    ``config.fit``. The first stage of `match_pair`;
    also what `jfmaps.learn` trains on. Traceable under jit and vmap, differentiable in
    ``wks``.

    Args:
        shape1, shape2: `prepare_shape` outputs.
        config: the `MatchConfig`.
        landmarks: optional (L, 2) int (source vertex, target vertex).
        wks: optional `WksParams` of the WKS descriptors (e.g. learned; ``FmapWeights.wks``);
            None: the automatic scales.
    """
    descr = config.descriptors
    lms = (None, None) if landmarks is None else (landmarks[:, 0], landmarks[:, 1])
    d1, d2 = (
        compute_descriptors(
            truncate(s.basis, config.k_descr),
            descr.descriptor,
            descr.n_descr,
            subsample=descr.subsample,
            landmarks=lm,
            wks_params=wks,
        )
        for s, lm in zip((shape1, shape2), lms)
    )
    if (shape1.features is None) != (shape2.features is None):
        raise ValueError("one shape carries learned descriptors and the other not; prepare both with the same model")
    if shape1.features is not None and shape2.features is not None:
        l1 = normalize_descriptors(shape1.features, shape1.basis.mass)
        l2 = normalize_descriptors(shape2.features, shape2.basis.mass)
        if descr.learned == "replace":
            d1, d2 = l1, l2
        else:
            d1, d2 = jnp.concatenate([d1, l1], axis=1), jnp.concatenate([d2, l2], axis=1)
    return build_problem(shape1.basis, shape2.basis, d1, d2, config.fit, shape1.geom, shape2.geom)


def fit_fmap(problem: FmapProblem, weights: FmapWeights, fit: FitConfig) -> tuple[jax.Array, SolveInfo]:
    """The one fit entry point: C_12 (k, k) minimising the energy of ``fit.solver`` and
    its `SolveInfo`.

    ``"comm"``: the full energy (`jfmaps.fmap.solve_fmap`). ``"std"``: descriptor
    preservation and Laplacian commutativity only (the commutativity and orientation
    weights are ignored), by exact row solves (`jfmaps.fmap.solve_standard`); its info has
    ``iterations = 0`` and the relative residual of the normal equations.
    Differentiable in the problem and the weights; traceable under jit and vmap.
    """
    if fit.solver == "comm":
        return solve_fmap(problem, weights)
    C = solve_standard(problem.F, problem.G, problem.mask, weights.desc, weights.lap, problem.c0)
    wd = jnp.broadcast_to(jnp.asarray(weights.desc, C.dtype), (problem.F.shape[1],))
    residual = C @ (problem.F * wd) @ problem.F.T + weights.lap * problem.mask * C - (problem.G * wd) @ problem.F.T
    rhs = (problem.G * wd) @ problem.F.T
    if problem.c0 is not None:
        residual, rhs = residual[:, 1:], rhs[:, 1:]
    rel = jnp.linalg.norm(residual) / jnp.maximum(jnp.linalg.norm(rhs), jnp.finfo(C.dtype).tiny)
    tol = 1e-8 if C.dtype == jnp.float64 else 1e-4
    return C, SolveInfo(residual=rel, iterations=jnp.zeros((), jnp.int32), converged=rel <= tol)


def refine_fmap(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    config: MatchConfig,
    sub1: jax.Array | None = None,
    sub2: jax.Array | None = None,
) -> jax.Array:
    """The recipe's refinement of C_12 (k, k) by its refinement record's own step
    (`ZoomOut.refine`, `ICP.refine`, `NoRefine.refine`; ZoomOut's fast variant on the
    samples ``sub1``, ``sub2`` when given)."""
    return config.refine.refine(
        C_12,
        basis1,
        basis2,
        config.fit.k,
        adjoint=config.adjoint,
        nn_dtype=jnp.dtype(config.search),
        sub1=sub1,
        sub2=sub2,
    )


def _candidate_weights(weights: FmapWeights, config: MatchConfig) -> tuple[jax.Array, jax.Array] | None:
    """The (c,) comm and orient weights of every candidate (the given ones first), or
    None with one candidate."""
    extra = config.extra_candidates
    if not extra:
        return None
    if jnp.ndim(weights.comm) or jnp.ndim(weights.orient):
        raise ValueError(
            "weight candidates need scalar comm and orient weights; use candidates=() with per-descriptor weights"
        )
    dtype = jnp.result_type(float)
    comm = jnp.stack([jnp.asarray(weights.comm, dtype)] + [jnp.asarray(c, dtype) for c, _ in extra])
    orient = jnp.stack([jnp.asarray(weights.orient, dtype)] + [jnp.asarray(o, dtype) for _, o in extra])
    return comm, orient


def pair_is_far(basis1: Basis, basis2: Basis, config: MatchConfig, far: bool | None = None) -> jax.Array | bool:
    """True (bool scalar) when the pair's `jfmaps.matching.select.spectral_gap` is at least
    ``config.isometry_gap``: far from an isometry (animals of different species). With
    ``far`` given (the host's answer, `host_pair_is_far`), that Python bool: the program's
    near / far branches are then static (`on_branch`)."""
    if far is not None:
        return far
    return spectral_gap(basis1.evals, basis2.evals) >= config.isometry_gap


def host_pair_is_far(basis1: Basis, basis2: Basis, config: MatchConfig) -> bool | None:
    """`pair_is_far` evaluated on the host (the eigenvalues only), as a Python bool: the
    static ``far`` of `match_pair`, so that a call compiles and runs only its pair's branch
    (a near pair's first call on a 5k pair: 11.4-11.7 s against 13.8-16.4 s with both
    branches compiled). The point maps are those of the traced decision (the 39 bench
    pairs and 20 train pairs compared bit for bit), the scores equal to round-off. None
    when the recipe's program holds no branch on it (no wide seeds, no consensus
    finalists): near and far pairs then share one program."""
    if not (config.widens_seeds or config.nominates_by_consensus):
        return None
    gap = spectral_gap(np.asarray(basis1.evals), np.asarray(basis2.evals), xp=np)  # (in NumPy: no program)
    return bool(gap >= config.isometry_gap)


def on_branch(far, if_far: Callable[[], Any], if_near: Callable[[], Any]):
    """``if_far()`` or ``if_near()``: chosen in Python when ``far`` is a Python bool (only
    that branch is traced and compiled), else by ``jax.lax.cond`` (under ``jax.vmap``, both
    run)."""
    if isinstance(far, bool):
        return if_far() if far else if_near()
    return jax.lax.cond(far, if_far, if_near)


def without_spare(spare: jax.Array, orient: jax.Array, defect: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The (c,) orientation scores and spectral defects with the ``spare`` (c,) slots
    (`spare_seeds`) made reversed and of infinite defect: the selection among the other
    starts, which those slots then neither join nor move (the orientation filter's least
    score is the others')."""
    return jnp.where(spare, 1.0, orient), jnp.where(spare, jnp.inf, defect)


def spare_seeds(basis1: Basis, basis2: Basis, config: MatchConfig, c: int, far: bool | None = None) -> jax.Array:
    """(c + n_seeds,) bool: the seed slots `screen_starts` fills with repeats on a
    near-isometric pair under wide seeds (``MatchConfig.widens_seeds``), after the c fits;
    all False otherwise."""
    n = config.n_seeds
    slot = jnp.arange(c + n)
    if not config.widens_seeds:
        return jnp.zeros(slot.shape, bool)
    if not config.coarse_far:
        return (slot >= c + n // 2) & jnp.logical_not(pair_is_far(basis1, basis2, config, far))
    # (a far pair's wide seeds fill the first half, a near pair's diagonal ones a quarter)
    return slot >= c + jnp.where(pair_is_far(basis1, basis2, config, far), n // 2, n // 4)


def screen_starts(
    C_fit: jax.Array,
    basis1: Basis,
    basis2: Basis,
    config: MatchConfig,
    screen1: jax.Array,
    screen2: jax.Array,
    *,
    seeds: bool = True,
    far: bool | None = None,
) -> jax.Array:
    """ZoomOut's starts, each refined by the fast ZoomOut on the screening samples up to
    ``config.screen_size``: the fitted maps (c, k, k), then (with ``seeds``) the sign seeds
    (`jfmaps.matching.refine.sign_seeds`, when ``config.seed_count``): on pairs far from
    an isometry (`pair_is_far`) with ``permute_seeds``, in the order of the eigenfunctions
    the fits carry (`jfmaps.matching.refine.seed_permutation`), and with ``wide_seeds``
    over one more eigenfunction, the near pairs' seeds then screened again with ZoomOut's
    step ``refine.coarse_step`` in the spare slots (`spare_seeds`; with
    ``MatchConfig.coarse_seeds``, else repeated there); (c + ``config.n_seeds``, ks, ks)."""
    z, ks = config.refine, config.screen_size
    b1, b2 = truncate(basis1, ks), truncate(basis2, ks)

    def zoom(C, step=z.screen_step):
        return zoomout_refine(
            C,
            b1,
            b2,
            k_final=ks,
            step=step,
            adjoint=config.adjoint,
            nn_dtype=jnp.dtype(config.search),
            sub1=screen1,
            sub2=screen2,
        )

    fits = jax.vmap(zoom)(C_fit)
    if not (seeds and config.seed_count):
        return fits
    c0, k0 = constant_column(basis1, basis2)[0], config.seed_count
    if config.widens_seeds:

        def coarse(signed):
            return jax.vmap(lambda C: zoom(C, z.coarse_step))(signed)

        def far_seeds():
            # the 2^K patterns of one more eigenfunction, in the fits' order
            q = seed_permutation(fits, k0 + 1)
            signed = sign_seeds(c0, k0 + 1) @ jnp.eye(k0 + 1, dtype=c0.dtype)[q]
            if config.coarse_far:
                return jnp.concatenate([jax.vmap(zoom)(signed), coarse(signed)])
            return jax.vmap(zoom)(signed)

        def near_seeds():
            # the diagonal seeds, in the spare slots (`spare_seeds`) again
            signed = sign_seeds(c0, k0)
            if config.coarse_seeds:
                # and again with a coarser step: from the same point map at size K, the
                # step-1 screening can drift into another basin (bench/RESULTS.md); with
                # ``coarse_far``, the coarse ones repeated in the far pairs' extra slots
                again = coarse(signed)
                return jnp.concatenate([jax.vmap(zoom)(signed)] + [again] * (3 if config.coarse_far else 1))
            return jnp.tile(jax.vmap(zoom)(signed), (2, 1, 1))

        screened = on_branch(pair_is_far(basis1, basis2, config, far), far_seeds, near_seeds)
    else:
        signed = sign_seeds(c0, k0)
        if config.permute_seeds:
            # on pairs far from an isometry, the seeds follow the eigenfunctions' order
            q = jnp.where(pair_is_far(basis1, basis2, config, far), seed_permutation(fits, k0), jnp.arange(k0))
            signed = signed @ jnp.eye(k0, dtype=signed.dtype)[q]
        screened = jax.vmap(zoom)(signed)
    return jnp.concatenate([fits, screened])


# the repair's fit: a prior toward the start's own map of this strength, relative to the
# descriptor term's scale ||F||^2 / k, and this orientation weight (ten times the
# default's; bench/RESULTS.md, the repair of reversed starts)
REPAIR_PRIOR = 1.0
REPAIR_ORIENT = 1e-2


def repair_starts(problem: FmapProblem, weights: FmapWeights, C_starts: jax.Array, config: MatchConfig) -> jax.Array:
    """Reversed starts fitted again (`ZoomOut.repairs`): each (ks, ks) start's leading
    (k, k) block becomes the prior of the map energy (`jfmaps.fmap.with_map_prior`, of
    strength ``REPAIR_PRIOR ||F||^2 / k``) fitted with the orientation weight
    `REPAIR_ORIENT`. A start that is right in one direction (left to right) and wrong in
    the other (front to back) reverses the orientation; the fit keeps what the prior and
    the descriptors agree on and the orientation term turns the rest back. Traceable,
    vmapped over the starts; returns (r, k, k), to be screened like the others."""
    k = config.fit.k
    strength = REPAIR_PRIOR * jnp.sum(problem.F**2) / k
    w = FmapWeights(desc=weights.desc, lap=weights.lap, comm=weights.comm, orient=REPAIR_ORIENT)

    def refit(C):
        prior, w_prior = with_map_prior(problem, w, C[:k, :k], strength)
        return fit_fmap(prior, w_prior, config.fit)[0]

    return jax.vmap(refit)(C_starts)


def compare_finalists(
    refined: jax.Array,
    orient: jax.Array,
    defect: jax.Array,
    coverage: jax.Array,
    basis1: Basis,
    basis2: Basis,
    config: MatchConfig,
    finals1: jax.Array,
    finals2: jax.Array,
    curvature1: jax.Array | None = None,
    curvature2: jax.Array | None = None,
    points1: jax.Array | None = None,
    spare: jax.Array | None = None,
    far: bool | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """The finalists among the screened starts (``config.finalists`` of largest coverage on
    the shortlist, `jfmaps.matching.select.ranked_by_coverage`, and
    ``config.repair_finalists`` repaired starts, `jfmaps.matching.select.repaired_finalists`;
    the repaired slots are the last ``config.n_repairs`` starts), each refined from its
    screened (ks, ks) map to ``k_final`` by the fast ZoomOut on the final samples
    ``finals1``, ``finals2`` (s,), and compared there by the coverage of their point maps
    less ``config.finalist_defect`` times the spectral defect of their refined maps, near
    ties broken by the residuals of the fine signals when the shapes' ``curvature1``,
    ``curvature2`` (n,) are given, ``config.finalist_residual > 0`` and the pair's spectral
    gap is below ``config.isometry_gap`` (`jfmaps.matching.select.residual_tiebreak`,
    `spectral_gap`). On a pair at or above that gap, with ``config.nominates_by_consensus`` and the
    positions ``points1`` (s'', 3) of the source's final samples, the
    ``config.consensus_finalists`` starts of most consensus among those the orientation
    filter keeps and of finite defect (`jfmaps.matching.select.start_consensus` of the
    screened maps' point maps on the final samples) join the finalists (with fewer such
    starts, the others fill the slots, unmeasured); a near pair runs the other branch
    (``jax.lax.cond``): there, with ``config.coarse_seeds`` and the ``spare`` (c,) slots
    that hold the coarse seeds (`spare_seeds`), the coarse seed of smallest defect that the
    orientation filter keeps joins the finalists instead when that defect is below every
    other start's the filter keeps, its score less ``config.coarse_margin`` (the other
    finalists are chosen as if those slots were not there, `without_spare`; when it does
    not join, its refinement is skipped); without coarse seeds a near pair's
    finalists are those without consensus. The kept one's refined map is then finished by
    `finish_finalist`.

    At the screening's size a start of the right basin and one turned front to back and
    left to right (on humans: orientation kept, about the same defect and coverage) can
    score alike; refined to the final size, the turned one folds more; on the animals the
    defect of the refined maps tells more than at the screening's size (measured:
    bench/RESULTS.md, the default on shapes nobody tuned on).

    Returns:
        (chosen start index, (c,) final coverages, (c,) final defects and (c,) residuals:
        NaN off the finalists (residuals: everywhere without the tie-break), -inf on a
        finalist whose screened coverage was not measured (or a repaired one the
        orientation filter drops), (c,) consensus (NaN without), the chosen finalist's
        refined map (k_out, k_out)).
    """
    coarse = spare if spare is not None and config.coarse_seeds else None
    if coarse is not None:
        coarse_allowed, coarse_defect = orientation_allowed(orient) & jnp.isfinite(defect), defect
        orient, defect = without_spare(coarse, orient, defect)
    idx, measured = ranked_by_coverage(orient, defect, coverage, config.finalists)
    if config.repair_finalists and config.n_repairs:
        rep, kept = repaired_finalists(orient, defect, config.n_repairs, config.repair_finalists)
        idx, measured = jnp.concatenate([idx, rep]), jnp.concatenate([measured, kept])
    sub1, sub2 = subsample(basis1, finals1), subsample(basis2, finals2)
    nn = dict(adjoint=config.adjoint, nn_dtype=jnp.dtype(config.search))
    is_far = pair_is_far(basis1, basis2, config, far)

    # ZoomOut on from the screened maps themselves (ks, ks), where the screening stopped
    # (screened up to k_final already: they are compared as they are)
    def refine_all(starts):
        if starts.shape[-1] < config.k_out:
            starts = jax.vmap(lambda C: refine_fmap(C, basis1, basis2, config, finals1, finals2))(starts)
        return starts, jax.vmap(lambda C: fmap_to_p2p(C, sub1, sub2, **nn))(starts)

    by_consensus = config.nominates_by_consensus and points1 is not None
    m_cons = min(config.consensus_finalists, orient.shape[0]) if by_consensus else 0
    m_far = m_cons + (1 if config.coarse_far else 0)
    m_near = 1 if coarse is not None else 0
    m = max(m_far, m_near)
    if m:
        voters = orientation_allowed(orient) & jnp.isfinite(defect)
        ks = refined.shape[-1]
        t1, t2 = truncate(sub1, ks), truncate(sub2, ks)
        pad = jnp.full((m,), idx[0])

        def by_agreement():
            # the starts of most consensus
            p2p_starts = jax.lax.map(lambda C: fmap_to_p2p(C, t1, t2, **nn), refined)
            agree = start_consensus(p2p_starts, points1, voters)
            pick = jnp.argsort(-jnp.where(voters, agree, -jnp.inf), stable=True)[:m_cons]
            return agree, pick, voters[pick]

        def nominated():
            if not config.coarse_far:
                return by_agreement()
            if not m_cons:
                return coarsest()
            (agree, pick, kept), (_, pick_c, kept_c) = by_agreement(), coarsest()
            return agree, jnp.concatenate([pick, pick_c]), jnp.concatenate([kept, kept_c])

        def coarsest():
            # the coarse seed of smallest screened defect among those the filter keeps, if
            # below every other start's there (the step-1 screening lost a better start)
            among = coarse_allowed & coarse
            pick = jnp.argmin(jnp.where(among, coarse_defect, jnp.inf), keepdims=True)
            best_other = jnp.min(jnp.where(coarse_allowed & ~coarse, coarse_defect, jnp.inf))
            kept = among[pick] & (coarse_defect[pick] < best_other)
            # (one not kept leaves no entry: its slot repeats the first finalist)
            return jnp.zeros(orient.shape, orient.dtype), jnp.where(kept, pick, idx[0]), kept

        def repeated():
            # no nominee: the slots repeat the first finalist, whose entries they leave as
            # they are (unmeasured)
            r, p = refine_all(refined[idx])
            return tuple(jnp.concatenate([x] + [x[:1]] * m) for x in (r, p))

        def branch(choose, own, skip):
            def run():
                if not own:
                    return jnp.zeros(orient.shape, orient.dtype), pad, jnp.zeros((m,), bool), *repeated()
                agree, pick, kept = choose()
                pick, kept = pad.at[:own].set(pick), jnp.zeros((m,), bool).at[:own].set(kept)

                def nominees():
                    return refine_all(refined[jnp.concatenate([idx, pick])])

                # (``skip``: a nominee the rule does not keep is not refined)
                maps = jax.lax.cond(jnp.any(kept), nominees, repeated) if skip else nominees()
                return agree, pick, kept, *maps

            return run

        consensus, pick, kept, maps, p2p = on_branch(
            is_far, branch(nominated, m_far, skip=False), branch(coarsest, m_near, skip=True)
        )
        idx, measured = jnp.concatenate([idx, pick]), jnp.concatenate([measured, kept])
        if not m_cons:
            consensus = jnp.full(orient.shape, jnp.nan, orient.dtype)
    else:
        consensus = jnp.full(orient.shape, jnp.nan, orient.dtype)
        maps, p2p = refine_all(refined[idx])
    cov = jax.vmap(lambda p: point_map_coverage(p, sub1.mass))(p2p)
    cov = jnp.where(measured, cov, -jnp.inf)
    k = maps.shape[-1]
    dfc = jax.vmap(lambda C: spectral_defect(C, basis1.evals[:k], basis2.evals[:k]))(maps)
    # (a repaired finalist can also be a ranked one: the larger of its two entries)
    touched = jnp.zeros(orient.shape, bool).at[idx].set(True)

    def spread(x):
        return jnp.where(touched, jnp.full(orient.shape, -jnp.inf, orient.dtype).at[idx].max(x), jnp.nan)

    score = cov - config.finalist_defect * dfc
    if coarse is not None:
        # the coarse finalist must beat the others clearly (`MatchConfig.coarse_margin`)
        score = score - config.coarse_margin * coarse[idx]
    if config.finalist_residual and curvature1 is not None and curvature2 is not None:
        (h1, w1), (h2, w2) = fine_signals(basis1, curvature1), fine_signals(basis2, curvature2)
        h1, w1, h2, w2 = h1[finals1], w1[finals1], h2[finals2], w2[finals2]
        res = jax.vmap(lambda p: signal_residual(p, h1, h2) * signal_residual(p, w1, w2))(p2p)
        best = residual_tiebreak(score, res, config.finalist_margin, jnp.where(is_far, 0.0, config.finalist_residual))
        residual = spread(jnp.where(measured, res, -jnp.inf))
    else:
        best = jnp.argmax(score)
        residual = jnp.full(orient.shape, jnp.nan, orient.dtype)
    return idx[best], spread(cov), spread(jnp.where(measured, dfc, -jnp.inf)), residual, consensus, maps[best]


def finish_finalist(
    C_kept: jax.Array,
    screened: jax.Array,
    basis1: Basis,
    basis2: Basis,
    config: MatchConfig,
    sub1: jax.Array | None = None,
    sub2: jax.Array | None = None,
) -> jax.Array:
    """The final map from the kept finalist: the last ``config.finish_steps`` steps of the
    recipe's ZoomOut (on all vertices, or on its samples ``sub1``, ``sub2``) from the leading
    block of size `MatchConfig.finish_size` of its refined map ``C_kept`` (k_out, k_out);
    at the fit's size k, from the (k, k) block of its screened map ``screened`` (the whole
    ZoomOut, as without finalists); at ``k_out``, ``C_kept`` as it is.

    The finalists are refined on samples (`compare_finalists`); the last steps at full
    resolution give what the whole ZoomOut from the (k, k) block gives, for a fraction of
    its searches (measured: bench/RESULTS.md, the default on shapes nobody tuned on).
    """
    size = config.finish_size
    if size >= config.k_out:
        return C_kept
    start = screened[:size, :size] if size == config.fit.k else C_kept[:size, :size]
    return refine_fmap(start, basis1, basis2, config, sub1, sub2)


@partial(jax.jit, static_argnames=("config", "far"))
def match_pair(
    shape1: Shape,
    shape2: Shape,
    config: MatchConfig,
    weights: FmapWeights = DEFAULT_WEIGHTS,
    landmarks: jax.Array | None = None,
    far: bool | None = None,
) -> PairMatch:
    """The device part of a match (module docstring): a pure function of two prepared
    shapes, the static recipe and the traced weights.

    Steps: descriptors of ``config.descriptors`` (plus landmark kernels) from the first
    ``config.k_descr`` eigenpairs; the problem at size k; the exact solve at the weights
    and at each further ``(w_comm, w_orient)`` of ``config.extra_candidates`` (vmapped);
    refinement of each, or, when ZoomOut starts from several maps (``config.screens``:
    the fits and the sign seeds), the screening of each (`screen_starts`); orientation
    score and spectral defect of each, the repairs of reversed starts (`repair_starts`) and
    the choice (`jfmaps.matching.select.select_candidate`); after screening, the finalists'
    comparison (`compare_finalists`) and the kept one's last ZoomOut steps
    (`finish_finalist`), or, without finalists, the full ZoomOut of the chosen start from
    the (k, k) block of its screened map; the point map (exact search, or the
    coarse-to-fine search when both shapes carry cells). Each stage runs under a named
    scope, ``stage:NAME`` (problem, fits, screening, repairs, choice, finalists, finish,
    point_map; refinement without screening), which profiles and the compiled module's
    operation names carry (`jax.profiler`; `bench/bench_stages.py` reads the device
    time by stage from them).

    Args:
        shape1, shape2: `prepare_shape` outputs (padded or not; the fast ZoomOut runs when
            both carry samples).
        config: the `MatchConfig` (static).
        weights: `FmapWeights` (traced); per-descriptor desc (p,), comm (p,), orient (p,)
            arrays need ``candidates=()`` and, for comm and orient, uncompressed operators
            (``FitConfig(compress=False)``); ``weights.wks`` (e.g. learned WKS scales)
            replaces the automatic WKS scales.
        landmarks: optional (L, 2) int (source vertex, target vertex).
        far: static, the pair's `host_pair_is_far` (only its branch is traced and
            compiled; the maps are those of None), or None: decided in the program
            (``jax.lax.cond``; what ``jax.vmap`` over pairs of both kinds needs).

    Returns:
        `PairMatch`. Host checks (convergence, finiteness) are the caller's: see
        `jfmaps.match`.

    Example:
        >>> s1, s2 = prepare_shape(mesh1, cfg), prepare_shape(mesh2, cfg)  # doctest: +SKIP
        >>> out = match_pair(s1, s2, cfg, FmapWeights(comm=0.5))  # doctest: +SKIP
        >>> loss = lambda w: jnp.sum((match_pair(s1, s2, cfg, w).C_fit - C_gt) ** 2)  # doctest: +SKIP
        >>> grads = jax.grad(loss)(FmapWeights())  # doctest: +SKIP
    """
    for shape in (shape1, shape2):
        if shape.basis.evecs.dtype != jnp.float64:
            raise TypeError(
                f"the shapes' bases are {shape.basis.evecs.dtype}, jfmaps needs float64; {X64_REMEDY} "
                "before prepare_shape"
            )
    if shape1.plan != shape2.plan:
        raise ValueError(
            f"the shapes were prepared for different plans ({shape1.plan} and {shape2.plan}); "
            "prepare both with jfmaps.matching.prepare_pair"
        )
    if (shape1.samples is None) != (shape2.samples is None):
        raise ValueError("one shape carries ZoomOut samples and the other not; prepare both with the same samples")
    if (shape1.finals is None) != (shape2.finals is None):
        raise ValueError("one shape carries final samples and the other not; prepare both with the same plan")
    if (shape1.final_points is None) != (shape2.final_points is None):
        raise ValueError(
            "one shape carries its final samples' positions and the other not; prepare both with the same recipe"
        )
    for shape in (shape1, shape2):
        if shape.final_points is not None and (
            shape.finals is None or shape.final_points.shape != (shape.finals.shape[0], 3)
        ):
            raise ValueError(
                f"a shape's final_points have shape {shape.final_points.shape}, not (final samples, 3); "
                "prepare the shapes with prepare_shape"
            )
    if (shape1.curvature is None) != (shape2.curvature is None):
        raise ValueError("one shape carries its curvature and the other not; prepare both with the same recipe")
    if (shape1.cells is None) != (shape2.cells is None):
        raise ValueError(
            "one shape carries the dense path's cells and the other not; prepare both with the same basis method"
        )
    b1, b2 = shape1.basis, shape2.basis
    with jax.named_scope("stage:problem"):
        problem = pair_problem(shape1, shape2, config, landmarks, weights.wks)
    stacked = _candidate_weights(weights, config)
    with jax.named_scope("stage:fits"):
        if stacked is None:
            C_fit, info = fit_fmap(problem, weights, config.fit)
            C_fit, info = jax.tree_util.tree_map(lambda x: x[None], (C_fit, info))
        else:
            C_fit, info = jax.vmap(
                lambda wc, wo: fit_fmap(
                    problem, FmapWeights(desc=weights.desc, lap=weights.lap, comm=wc, orient=wo), config.fit
                )
            )(*stacked)
    sub1, sub2 = shape1.samples, shape2.samples  # (None, or ZoomOut's samples)

    def refine(C):
        return refine_fmap(C, b1, b2, config, sub1, sub2)

    # coverage is measured on the ZoomOut samples when the shapes carry them
    cov1, cov2 = (b1, b2) if sub1 is None or sub2 is None else (subsample(b1, sub1), subsample(b2, sub2))

    def scores(maps):
        k = maps.shape[-1]
        orient = jax.vmap(lambda C: orientation_score(C, problem.O1, problem.O2))(maps)
        defect = jax.vmap(lambda C: spectral_defect(C, b1.evals[:k], b2.evals[:k]))(maps)
        return orient, defect

    def choose(maps, orient, defect):
        coverage = jnp.full(orient.shape, jnp.nan, orient.dtype)
        if config.shortlist > 1 and maps.shape[0] > 1:
            short, _ = shortlist(orient, defect, config.shortlist)
            # one search at a time (lax.map, not vmap): vmapped, the shortlist's searches
            # held all their blocks of distances at once, 207 MB of the program's 293 MB
            # of temporaries on a 5k pair (XLA's memory analysis), for the same maps
            p2p = jax.lax.map(
                lambda C: fmap_to_p2p(C, cov1, cov2, adjoint=config.adjoint, nn_dtype=jnp.dtype(config.search)),
                maps[short],
            )
            coverage = coverage.at[short].set(jax.vmap(lambda p: point_map_coverage(p, cov1.mass, cov2.mass))(p2p))
        return coverage, select_candidate(orient, defect, coverage)

    repaired = jnp.zeros((0,), jnp.int32)
    if config.screens:
        # ZoomOut from many starts: screen each on samples, refine the chosen one in full
        if shape1.screen is None or shape2.screen is None:
            raise ValueError(
                "the recipe screens ZoomOut's starts but a shape carries no screening samples; "
                "prepare both shapes with this recipe"
            )
        with jax.named_scope("stage:screening"):
            refined = screen_starts(C_fit, b1, b2, config, shape1.screen, shape2.screen, far=far)
            orient, defect = scores(refined)
        # the spare seed slots are never chosen nor repaired; with coarse seeds in them,
        # only as the near pair's coarse finalist (`compare_finalists`)
        spare = spare_seeds(b1, b2, config, C_fit.shape[0], far)
        if not config.coarse_seeds:
            defect = jnp.where(spare, jnp.inf, defect)
        with jax.named_scope("stage:repairs"):
            if config.n_repairs:
                # the reversed starts of smallest defect, fitted again and screened; a slot
                # with no reversed start to repair is never chosen (infinite defect)
                source, is_reversed = reversed_candidates(*without_spare(spare, orient, defect), config.n_repairs)
                fixed = screen_starts(
                    repair_starts(problem, weights, refined[source], config),
                    b1,
                    b2,
                    config,
                    shape1.screen,
                    shape2.screen,
                    seeds=False,
                )
                o_fix, d_fix = scores(fixed)
                refined = jnp.concatenate([refined, fixed])
                orient = jnp.concatenate([orient, jnp.where(is_reversed, o_fix, 1.0)])
                defect = jnp.concatenate([defect, jnp.where(is_reversed, d_fix, jnp.inf)])
                repaired = jnp.where(is_reversed, source, -1).astype(jnp.int32)
                spare = jnp.concatenate([spare, jnp.zeros(fixed.shape[:1], bool)])
        with jax.named_scope("stage:choice"):
            coverage, chosen = choose(refined, *without_spare(spare, orient, defect))
        final_coverage = final_defect = final_residual = consensus = jnp.full(orient.shape, jnp.nan, orient.dtype)
        if config.compares_finalists and shape1.finals is not None and shape2.finals is not None:
            with jax.named_scope("stage:finalists"):
                chosen, final_coverage, final_defect, final_residual, consensus, C_kept = compare_finalists(
                    refined,
                    orient,
                    defect,
                    coverage,
                    b1,
                    b2,
                    config,
                    shape1.finals,
                    shape2.finals,
                    shape1.curvature,
                    shape2.curvature,
                    shape1.final_points,
                    spare,
                    far,
                )
            with jax.named_scope("stage:finish"):
                C_12 = finish_finalist(C_kept, refined[chosen], b1, b2, config, sub1, sub2)
        else:
            with jax.named_scope("stage:finish"):
                C_12 = refine(refined[chosen][: config.fit.k, : config.fit.k])
        fit_index = jnp.where(chosen < C_fit.shape[0], chosen, 0)
    else:
        with jax.named_scope("stage:refinement"):
            refined = jax.vmap(refine)(C_fit) if stacked is not None else refine(C_fit[0])[None]
            orient, defect = scores(refined)
            coverage, chosen = choose(refined, orient, defect)
        final_coverage = final_defect = final_residual = consensus = jnp.full(orient.shape, jnp.nan, orient.dtype)
        C_12, fit_index = refined[chosen], chosen
    with jax.named_scope("stage:point_map"):
        if shape1.cells is None:
            p2p_21 = fmap_to_p2p(C_12, b1, b2, adjoint=config.adjoint, nn_dtype=jnp.dtype(config.search))
        else:
            p2p_21 = fmap_to_p2p_cells(
                C_12, b1, b2, shape1.cells, shape2.cells, adjoint=config.adjoint, nn_dtype=jnp.dtype(config.search)
            )
    return PairMatch(
        C_12=C_12,
        p2p_21=p2p_21,
        C_fit=C_fit[fit_index],
        info=jax.tree_util.tree_map(lambda x: x[fit_index], info),
        scores=CandidateScores(
            orientation=orient,
            defect=defect,
            coverage=coverage,
            final_coverage=final_coverage,
            final_defect=final_defect,
            final_residual=final_residual,
            consensus=consensus,
            chosen=chosen,
            C_12=refined,
            repaired=repaired,
            far=jnp.asarray(pair_is_far(b1, b2, config, far)),
        ),
    )
