"""The host wrapper of a match: `match(mesh1, mesh2, config, weights)`.

`match` is `jfmaps.matching.shape.prepare_shape` on each mesh, one call of the pure device program
`jfmaps.matching.program.match_pair`, and the host checks (convergence, finiteness). It is what the
CLI and notebooks call; batches call the two halves themselves. Shape 1 is the source,
shape 2 the target; ``p2p_21`` gives for each target vertex its source vertex.
"""

from __future__ import annotations

import dataclasses
import os
import time

import jax
import numpy as np

from jfmaps.fmap import FmapWeights, SolveInfo
from jfmaps.hostmem import no_numpy_huge_pages, release_compiled_programs
from jfmaps.matching.checks import check_match
from jfmaps.matching.config import DEFAULT_WEIGHTS, WEIGHT_FLAGS, MatchConfig, check_weights
from jfmaps.matching.exported import forget_programs, match_pair_from, pair_hint, prefetch_program
from jfmaps.matching.refine import sign_patterns
from jfmaps.matching.shape import pad_pair, plan_pair, prepare_pair
from jfmaps.mesh.record import Mesh
from jfmaps.spectral.basis import Basis


@dataclasses.dataclass(frozen=True)
class MatchResult:
    """Output of `match`.

    Attributes:
        p2p_21: (n2,) int point map, target vertex -> source vertex.
        C_12: (k_out, k_out) functional map (k_out = k_final after ZoomOut, else k).
        info: `SolveInfo` of the chosen candidate's solve.
        basis1, basis2: the bases used (of the unit-area meshes), size ``config.k_basis``.
        timings: wall times in seconds: basis_s (host preparation of both shapes),
            match_s (the device program, compilation included on a first call), total_s.
        config: the `MatchConfig` used.
        weights: the `FmapWeights` used.
        selection: with several starts, ``{"starts": [...], "orientation": [...],
            "defect": [...], "coverage": [...], "final_coverage": [...], "final_defect":
            [...], "final_residual": [...], "consensus": [...], "chosen": i, "C_12": (c, k',
            k')}``: each start's label (its fit's weights ``"w_comm=.. w_orient=.."``, or
            ``"seed +-+-"``: the sign pattern of eigenfunctions 2..K), the scores of
            `jfmaps.matching.select` (the finalists' and the consensus as
            `jfmaps.matching.program.CandidateScores` holds them), the chosen index and each
            start's refined (or screened) map; None with one.
    """

    p2p_21: np.ndarray
    C_12: np.ndarray
    info: SolveInfo
    basis1: Basis
    basis2: Basis
    timings: dict
    config: MatchConfig
    weights: FmapWeights
    selection: dict | None = None


def start_labels(config: MatchConfig, weights: FmapWeights, repaired=(), far: bool = False) -> list[str]:
    """A label per start of a match, in `jfmaps.matching.program.CandidateScores` order: the fits
    (``"w_comm=1 w_orient=0.001"``), then the sign seeds (``"seed +-+-"``: the signs of
    eigenfunctions 2..K, `jfmaps.matching.refine.sign_seeds` order; with wide seeds,
    ``MatchConfig.widens_seeds``, those of 2..K+1 on a pair ``far`` from an isometry and
    ``"seed (spare)"`` in the unused slots of a near one, or with coarse seeds,
    ``MatchConfig.coarse_seeds``, ``"seed +-+- (step 5)"``), then the repaired
    starts (``"repair of seed +-+-"``; ``"repair (none)"`` for an empty slot), given
    ``repaired``, `CandidateScores.repaired`; per-descriptor weights (learned ones) are
    labelled ``per-descriptor``."""

    def value(w):
        return f"{float(np.asarray(w)):g}" if np.ndim(w) == 0 else "per-descriptor"

    fits = [(weights.comm, weights.orient)] + list(config.extra_candidates)
    labels = [f"w_comm={value(c)} w_orient={value(o)}" for c, o in fits]
    if config.n_seeds:
        wide = config.widens_seeds and far
        patterns = sign_patterns(config.seed_count + wide)
        seeds = ["seed " + "".join("+" if x > 0 else "-" for x in row) for row in patterns]
        step = getattr(config.refine, "coarse_step", 0) if config.coarse_seeds else 0
        coarse = [f"{x} (step {step})" for x in seeds] if step and (config.coarse_far or not wide) else []
        labels += seeds + coarse
        labels += ["seed (spare)"] * (len(fits) + config.n_seeds - len(labels))  # (a near pair's under coarse_far)
    return labels + [f"repair of {labels[i]}" if i >= 0 else "repair (none)" for i in np.asarray(repaired).tolist()]


def check_landmarks(landmarks, n1: int, n2: int) -> np.ndarray | None:
    """Validated (L, 2) landmark array, or None."""
    if landmarks is None:
        return None
    lm = np.asarray(landmarks)
    if lm.ndim != 2 or lm.shape[1] != 2 or lm.shape[0] == 0 or not np.issubdtype(lm.dtype, np.integer):
        raise ValueError(
            f"landmarks must be an (L, 2) integer array of (source, target) vertices, got "
            f"shape {lm.shape} and dtype {lm.dtype}"
        )
    for col, n, side in ((0, n1, "source"), (1, n2, "target")):
        bad = (lm[:, col] < 0) | (lm[:, col] >= n)
        if bad.any():
            raise ValueError(
                f"landmark {int(np.flatnonzero(bad)[0])}: {side} vertex {int(lm[bad, col][0])} is outside [0, {n})"
            )
    return lm.astype(np.int64)


def _program_hint(
    config: MatchConfig, mesh1: Mesh, mesh2: Mesh, landmarks, weights: FmapWeights, features
) -> str | None:
    """The `jfmaps.matching.exported.pair_hint` of a match, from what decides its program's
    inputs before the preparation (the meshes' vertex and face counts, the landmarks',
    weights' and learned features' shapes), or None where loading the program ahead is not
    worth it: without JAX's persistent compilation cache (the thread would compile it, which
    is slower beside the eigensolve, whose BLAS it competes with) and on the dense path (its
    two preparing threads hold both cores; not measured)."""
    if not jax.config.jax_compilation_cache_dir:  # type: ignore[attr-defined]
        return None
    if plan_pair(config, mesh1.n_vertices, mesh2.n_vertices)[1].method == "reduced":
        return None
    sizes = (
        [(m.n_vertices, m.n_faces) for m in (mesh1, mesh2)],
        None if landmarks is None else landmarks.shape,
        jax.tree_util.tree_map(np.shape, weights),
        None if features is None else features.settings,
    )
    return pair_hint(config, sizes)


@no_numpy_huge_pages()  # (their first touch can stall: `jfmaps.hostmem`)
def match(
    mesh1: Mesh,
    mesh2: Mesh,
    config: MatchConfig | None = None,
    weights: FmapWeights | None = None,
    *,
    landmarks: np.ndarray | None = None,
    cache_dir: str | os.PathLike | None = None,
    program_cache: str | os.PathLike | None = None,
    features=None,
    **flat,
) -> MatchResult:
    """Match two meshes with the functional map pipeline.

    Steps (`jfmaps.matching.program.match_pair`): scale both meshes to unit area; eigenbases of size
    ``config.k_basis``; descriptors (WKS/HKS, normalised, plus landmark kernels if given);
    exact solve of the map energy at size k (by default the full energy with descriptor
    commutativity and orientation, thesis ch. 2) at the weights and at each further
    ``(w_comm, w_orient)`` candidate; refinement (by default ZoomOut to k_final) of each;
    with several candidates, the one with the best ground-truth-free scores
    (`jfmaps.matching.select`); conversion to a point map by nearest neighbours in the spectral
    embedding. The device program runs on the pair padded to `jfmaps.matching.shape.padded_size`
    (the same maps), so that pairs of similar sizes share one compiled program.

    Args:
        mesh1: source shape (shape 1).
        mesh2: target shape (shape 2).
        config: a `MatchConfig` (default: the default recipe).
        weights: `FmapWeights` of the energy terms (default `DEFAULT_WEIGHTS`).
        landmarks: optional (L, 2) int array of corresponding vertices (source index,
            target index), 0-based; they add landmark kernel descriptors of the recipe's
            kind (16 scales per landmark, subsampled like the others).
        cache_dir: basis cache folder (None: no cache).
        program_cache: folder of exported device programs
            (`jfmaps.matching.exported`): a later process skips tracing and lowering the
            match program, and a later call of the same recipe and mesh sizes loads it in
            a thread while the meshes are prepared (None: trace it, as ``jax.jit`` does).
        features: a learned-descriptor model (`jfmaps.features.load_model`): its
            descriptors replace or join the WKS / HKS (``config.descriptors.learned``).
        **flat: flat recipe names replacing fields of ``config`` (`MatchConfig.replace`:
            ``k``, ``refine``, ``k_final``, ...) and the weights ``w_desc``, ``w_lap``,
            ``w_comm``, ``w_orient``.

    Returns:
        `MatchResult` with ``p2p_21`` of length ``mesh2.n_vertices``.

    Raises:
        ValueError: bad settings or weights, or k larger than a mesh allows.
        MeshError, BasisError: from the basis stage.
        RuntimeError: JAX's 64-bit mode is off, the solver did not converge, or the map
            has non-finite values.

    Example:
        >>> pair = load_sample_pair()  # doctest: +SKIP
        >>> res = match(pair.mesh1, pair.mesh2, k=30, refine="icp")  # doctest: +SKIP
        >>> res.p2p_21.shape  # doctest: +SKIP
        (4344,)

    Reference: Ovsjanikov et al., "Functional maps", SIGGRAPH 2012.
    """
    weights = weights or DEFAULT_WEIGHTS
    w_given = {WEIGHT_FLAGS[n][0]: flat.pop(n) for n in list(flat) if n in WEIGHT_FLAGS}
    weights = dataclasses.replace(weights, **w_given)
    config = (config or MatchConfig()).replace(**flat)
    check_weights(weights)
    if features is not None and any(np.ndim(getattr(weights, name)) > 0 for name in ("desc", "comm", "orient")):
        raise ValueError(
            "per-descriptor weights (learned with `jfmaps learn`) weigh the WKS/HKS columns, not learned "
            "descriptors; drop --weights or --features"
        )
    lm = check_landmarks(landmarks, mesh1.n_vertices, mesh2.n_vertices)
    if release_compiled_programs():  # (each new pair of vertex counts compiles its own programs)
        forget_programs()
    t_start = time.perf_counter()
    hint, prefetched = None, None
    if program_cache is not None:  # (the program the last such call ran, loaded during the preparation)
        hint = _program_hint(config, mesh1, mesh2, lm, weights, features)
        prefetched = None if hint is None else prefetch_program(program_cache, hint)
    shape1, shape2, config = prepare_pair(mesh1, mesh2, config, cache_dir=cache_dir, features=features)
    timings = {"basis_s": time.perf_counter() - t_start}
    t0 = time.perf_counter()
    lm_device = None if lm is None else jax.device_put(lm)
    # padded to a size grid, so that a pair of similar sizes reuses this one's program
    padded1, padded2 = pad_pair(shape1, shape2)
    out = match_pair_from(program_cache, padded1, padded2, config, weights, lm_device, hint, prefetched)
    out = jax.block_until_ready(out)
    timings["match_s"] = time.perf_counter() - t0
    info = out.info
    check_match(info.converged, info.residual, info.iterations, out.C_fit, out.C_12)
    selection = None
    if config.extra_candidates or config.screens:
        sc = out.scores
        far = config.widens_seeds and bool(sc.far)
        selection = {
            "starts": start_labels(config, weights, sc.repaired, far=far),
            "orientation": np.asarray(sc.orientation).tolist(),
            "defect": np.asarray(sc.defect).tolist(),
            "coverage": np.asarray(sc.coverage).tolist(),
            "final_coverage": np.asarray(sc.final_coverage).tolist(),
            "final_defect": np.asarray(sc.final_defect).tolist(),
            "final_residual": np.asarray(sc.final_residual).tolist(),
            "consensus": np.asarray(sc.consensus).tolist(),
            "chosen": int(sc.chosen),
            "C_12": np.asarray(sc.C_12),
        }
    timings["total_s"] = time.perf_counter() - t_start
    return MatchResult(
        p2p_21=np.asarray(out.p2p_21)[: shape2.n],
        C_12=np.asarray(out.C_12),
        info=info,
        basis1=shape1.basis,
        basis2=shape2.basis,
        timings=timings,
        config=config,
        weights=weights,
        selection=selection,
    )
