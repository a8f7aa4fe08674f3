"""Ground-truth-free scores of a functional map, to pick the best of several candidate
maps and to detect left-right swaps (device: pure jax.numpy, jitted).

Three scores, all measured on a refined map:

- `orientation_score`: the orientation operators of Ren et al. 2018 (`jfmaps.fmap`)
  commute with an orientation-preserving map, ``C O1 = O2 C``, and anti-commute with a
  reversing one, ``C O1 = -O2 C``. The score ``e+ / (e+ + e-)`` with
  ``e+- = sum_p ||C O1_p -+ O2_p C||^2`` is near 0 for a preserving map and near 1 for a
  left-right swap: an intrinsic symmetry of the shape reverses orientation, which no
  isometry-based energy (Laplacian commutativity, bijectivity) can see.
- `spectral_defect`: how far a refined map (ZoomOut's output is the functional map of
  its last point map) is from a functional map of an isometry: ``||C^T C - I||^2`` (area
  preservation, the bijectivity term of ZoomOut's energy) plus the commutativity with
  ``log(1 + Laplacian)``, ``sum_ij C_ij^2 (log(1 + mu_i) - log(1 + lambda_j))^2``, both per
  basis function. A map stuck in a wrong basin (a limb sent to another, a twisted torso)
  folds and stretches, and scores high. The logarithm weighs every band alike: with the
  raw eigenvalues the highest frequencies outweigh the rest, and wrong basins that are
  smooth there win on anisotropic and non-isometric pairs (measured: bench/RESULTS.md, A
  default recipe across datasets).

- `point_map_coverage`: the fraction of the source's area that the map's point map hits
  (a bijective map covers it all). A map of the right basin and one of a near-isometric
  wrong basin (on humans: the body turned front to back and left to right, which keeps
  the orientation) have about the same defect, but the wrong one folds the point map
  onto part of the body: on 90 train pairs the coverage ranks ZoomOut's starts better
  than the defect (Spearman +0.83 / +0.80 / +0.52 against +0.78 / +0.76 / +0.51 on
  FAUST_r / SCAPE_r / SMAL_r; bench/RESULTS.md, the score study).

`shortlist` keeps the ``m`` candidates of smallest defect among those the orientation
score calls preserving and that preserve about as well as the best one (all candidates
when none preserves); `select_candidate` keeps, among them, the one whose point map
covers the most (with ``m = 1``: the smallest defect alone). `ranked_by_coverage` gives
the few of largest coverage, the finalists that `jfmaps.matching.program.match_pair`
refines further and compares by coverage again (``MatchConfig.finalists``): at the
screening's size the right start and a turned one can cover alike, refined to the final
size the right one covers more. `repaired_finalists` adds the repaired starts of smallest
defect to them (``MatchConfig.repair_finalists``): on humans the repair of a start turned
front to back is often the right map, and refined it covers more than the turned one.
`residual_tiebreak` lets fine signals decide between finalists whose scores are close:
the residual of the signed mean curvature and of the highest WKS energies carried by a
point map (`fine_signals`, `signal_residual`); a turned map scores about as well as the
right one on coverage and defect, but sends the chest to the back. Fine signals agree
only across near-isometric shapes, so the tie-break is for pairs of a small
`spectral_gap`.

References: Ren, Poulenard, Wonka & Ovsjanikov, "Continuous and orientation-preserving
correspondences via functional maps", SIGGRAPH Asia 2018; Melzi, Ren, Rodola, Sharma,
Wonka & Ovsjanikov, "ZoomOut", SIGGRAPH Asia 2019 (the energy ZoomOut decreases).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from jfmaps.descriptors import compute_descriptors
from jfmaps.fmap import laplacian_mask, laplacian_term
from jfmaps.spectral.basis import Basis

SWAP_THRESHOLD = 0.5  # orientation scores above it are left-right swaps


# candidates whose orientation score exceeds the best one's by more than this are not
# kept, even below SWAP_THRESHOLD: partly reversed maps (a wrong basin can be more
# isometric than the right one; measured: bench/RESULTS.md, A default recipe across datasets)
ORIENT_SLACK = 0.15


@jax.jit
def orientation_score(C_12: jax.Array, O1: jax.Array, O2: jax.Array) -> jax.Array:
    """Orientation score ``e+ / (e+ + e-)`` in [0, 1] (module docstring).

    Args:
        C_12: (k2, k1) map; its leading (r2, r1) block is scored, the operators' size.
        O1: (p, r1, r1) orientation operators of shape 1 (`orientation_operators`).
        O2: (p, r2, r2) orientation operators of shape 2, built for preserving maps.

    Returns:
        Scalar: below `SWAP_THRESHOLD` the map preserves orientation, above it the map
        swaps left and right; 0 without operators (p = 0).
    """
    C = C_12[: O2.shape[1], : O1.shape[1]]
    a = jnp.einsum("ab,pbc->pac", C, O1)
    b = jnp.einsum("pab,bc->pac", O2, C)
    e_plus, e_minus = jnp.sum((a - b) ** 2), jnp.sum((a + b) ** 2)
    total = e_plus + e_minus
    return jnp.where(total > 0, e_plus / jnp.where(total > 0, total, 1.0), 0.0)


@jax.jit
def spectral_defect(C_12: jax.Array, evals1: jax.Array, evals2: jax.Array) -> jax.Array:
    """Distance of a refined map from the functional map of an isometry (module doc).

    Args:
        C_12: (k, k) map, e.g. the output of ZoomOut (the functional map of its last
            point map).
        evals1, evals2: (k,) eigenvalues of the unit-area shapes.

    Returns:
        Scalar ``(||C^T C - I||^2 + sum_ij C_ij^2 (log(1 + mu_i) - log(1 + lambda_j))^2) / k``
        (mu: evals2, lambda: evals1).
    """
    k = C_12.shape[1]
    ortho = jnp.sum((C_12.T @ C_12 - jnp.eye(k, dtype=C_12.dtype)) ** 2)
    # Laplacian commutativity with the standard mask of the log eigenvalues
    comm = laplacian_term(C_12, laplacian_mask(jnp.log1p(evals1), jnp.log1p(evals2)))
    return (ortho + comm) / k


@jax.jit
def point_map_coverage(p2p_21: jax.Array, mass1: jax.Array, mass2: jax.Array | None = None) -> jax.Array:
    """Fraction of shape 1's area hit by a point map: ``sum(mass1[unique(p2p_21)]) /
    sum(mass1)``, in (0, 1] (1: every source vertex is some target vertex's image).

    Args:
        p2p_21: (n2,) int point map (of all target vertices, or of samples of them).
        mass1: (n1,) lumped vertex areas of shape 1 (0 on padded vertices).
        mass2: optional (n2,) lumped areas of the mapped target vertices: those of zero
            mass (padding) hit nothing, so that a padded pair scores as the unpadded one.
    """
    hits = jnp.ones(p2p_21.shape, mass1.dtype) if mass2 is None else (mass2 > 0).astype(mass1.dtype)
    hit = jnp.zeros(mass1.shape[0], mass1.dtype).at[p2p_21].max(hits)
    return jnp.sum(hit * mass1) / jnp.sum(mass1)


def orientation_allowed(orient: jax.Array) -> jax.Array:
    """(c,) bool: the candidates whose ``orient`` score is below `SWAP_THRESHOLD` and within
    `ORIENT_SLACK` of the smallest score; all of them when none is below the threshold."""
    preserving = (orient < SWAP_THRESHOLD) & (orient <= jnp.min(orient) + ORIENT_SLACK)
    return jnp.where(jnp.any(preserving), preserving, True)


def _smallest_defect(defect: jax.Array, among: jax.Array, m: int) -> tuple[jax.Array, jax.Array]:
    """The ``min(m, c)`` indices of smallest ``defect`` among the candidates flagged in
    ``among`` (then the others), smallest first (ties: lowest index), and their flags."""
    order = jnp.argsort(jnp.where(among, defect, jnp.inf), stable=True)[: min(m, defect.shape[0])]
    return order, among[order]


@partial(jax.jit, static_argnames=("r",))
def reversed_candidates(orient: jax.Array, defect: jax.Array, r: int) -> tuple[jax.Array, jax.Array]:
    """The ``r`` candidates of smallest ``defect`` among those `orientation_allowed` drops
    (the reversed and partly reversed ones) and of finite defect, smallest defect first.

    Returns:
        (indices (r',) int, reversed (r',) bool), r' = min(r, c): positions whose flag is
        False fill the list when fewer than r' candidates are reversed.
    """
    return _smallest_defect(defect, ~orientation_allowed(orient) & jnp.isfinite(defect), r)


@partial(jax.jit, static_argnames=("m",))
def shortlist(orient: jax.Array, defect: jax.Array, m: int) -> tuple[jax.Array, jax.Array]:
    """The ``m`` candidates of smallest ``defect`` among those whose ``orient`` score is
    below `SWAP_THRESHOLD` and within `ORIENT_SLACK` of the smallest score (among all when
    none is below the threshold), smallest defect first (ties: lowest index).

    Args:
        orient: (c,) orientation scores.
        defect: (c,) spectral defects.
        m: shortlist length, 1 <= m (static; more than c gives c).

    Returns:
        (indices (m',) int, allowed (m',) bool), m' = min(m, c): positions whose flag is
        False fill the list when fewer than m' candidates are allowed.
    """
    return _smallest_defect(defect, orientation_allowed(orient), m)


@partial(jax.jit, static_argnames=("m",))
def ranked_by_coverage(
    orient: jax.Array, defect: jax.Array, coverage: jax.Array, m: int
) -> tuple[jax.Array, jax.Array]:
    """The ``m`` candidates of largest measured coverage among the `shortlist` (all c
    candidates), largest first (ties: the smaller defect); the first is `select_candidate`'s
    choice.

    Args:
        orient: (c,) orientation scores.
        defect: (c,) spectral defects.
        coverage: (c,) point-map coverages (`point_map_coverage`); NaN where not measured.
        m: how many, 1 <= m (static; more than c gives c).

    Returns:
        (indices (m',) int, measured (m',) bool), m' = min(m, c): a position whose flag is
        False holds a candidate whose coverage was not measured on the shortlist (or of
        infinite defect); with none measured, the first is the smallest defect.
    """
    order, allowed = shortlist(orient, defect, orient.shape[0])
    measured = allowed & ~jnp.isnan(coverage[order]) & jnp.isfinite(defect[order])
    cov = jnp.where(measured, coverage[order], -jnp.inf)
    rank = jnp.argsort(-cov, stable=True)[: min(m, orient.shape[0])]
    return order[rank], measured[rank]


@partial(jax.jit, static_argnames=("r", "m"))
def repaired_finalists(orient: jax.Array, defect: jax.Array, r: int, m: int) -> tuple[jax.Array, jax.Array]:
    """The ``m`` repaired starts (the last ``r`` of the c candidates) of smallest defect
    among those `orientation_allowed` keeps, smallest first: finalists beside
    `ranked_by_coverage`'s, whatever their coverage.

    Returns:
        (indices (m',) int into the c candidates, kept (m',) bool), m' = min(m, r): a
        position whose flag is False holds a repaired start the filter drops, or an empty
        repair slot (infinite defect).
    """
    c = orient.shape[0]
    slots = jnp.arange(c - r, c)
    among = orientation_allowed(orient)[slots] & jnp.isfinite(defect[slots])
    order, kept = _smallest_defect(defect[slots], among, min(m, r))
    return slots[order], kept


@jax.jit
def select_candidate(orient: jax.Array, defect: jax.Array, coverage: jax.Array | None = None) -> jax.Array:
    """Index of the chosen candidate (module docstring).

    Args:
        orient: (c,) orientation scores.
        defect: (c,) spectral defects.
        coverage: optional (c,) point-map coverages (`point_map_coverage`); NaN where not
            measured. None: the smallest defect of the `shortlist`.

    Returns:
        int scalar in [0, c): among the `shortlist` (all c candidates), the largest
        measured coverage (ties: the smaller defect; a candidate of infinite defect is
        never chosen by coverage); without coverage, or none measured on the shortlist,
        its smallest defect.
    """
    if coverage is None:
        return shortlist(orient, defect, orient.shape[0])[0][0]
    return ranked_by_coverage(orient, defect, coverage, 1)[0][0]


# two point maps agree at a target point when they send it within this distance of each
# other on the unit-area source (`start_consensus`)
CONSENSUS_RADIUS = 0.05


def start_consensus(p2p_21: jax.Array, points1: jax.Array, among: jax.Array) -> jax.Array:
    """How much each start's point map agrees with the others': (c,), for start a the mean
    over the starts b flagged in ``among`` (other than a) of the share of target points
    that a and b send within `CONSENSUS_RADIUS` of each other on the source (unit area);
    0 where no other start votes.

    Far from an isometry the starts that end in the right basin tend to end near each
    other, the wrong ones each in its own (measured: bench/RESULTS.md, the default on
    shapes nobody tuned on).

    Args:
        p2p_21: (c, s) int point maps of s target points into the rows of ``points1``.
        points1: (s1, 3) positions of the source points (unit-area shape).
        among: (c,) bool, the starts that vote (e.g. `orientation_allowed`).
    """
    x = points1[p2p_21]  # (c, s, 3)

    def agreement(xa):
        return jnp.mean(jnp.sum((x - xa[None]) ** 2, axis=-1) < CONSENSUS_RADIUS**2, axis=1, dtype=x.dtype)

    votes = among.astype(x.dtype)
    agree = jax.lax.map(agreement, x) @ votes  # (c,): each start's agreement summed over the voters
    return (agree - votes) / jnp.maximum(jnp.sum(votes) - votes, 1.0)


# eigenvalues (after the constant) that `spectral_gap` compares
GAP_EIGENVALUES = 50


def spectral_gap(evals1: Any, evals2: Any, m: int = GAP_EIGENVALUES, xp: Any = jnp) -> jax.Array:
    """How far a pair is from an isometry by its spectra alone: the mean over eigenvalues
    1..m of ``|log(mu_i / lambda_i)|`` (unit-area shapes; 0 for isometric shapes).
    Measured: 0.01-0.04 on the FAUST and SCAPE bench pairs, a median of 0.09 on SMAL_r
    pairs (bench/RESULTS.md, the default on shapes nobody tuned on).

    Args:
        evals1, evals2: (K,) ascending eigenvalues, K > m (the first, 0, is skipped):
            jax arrays, or NumPy arrays with ``xp=numpy``.
        xp: the array namespace: ``jax.numpy`` (in programs), or ``numpy`` for NumPy
            arrays on the host (no program compiled).
    """
    return xp.mean(xp.abs(xp.log(evals2[1 : m + 1] / evals1[1 : m + 1])))


# WKS energies of the finalists' fine signals, of which the highest quarter is compared
RESIDUAL_WKS = 100
RESIDUAL_BAND = 25


@jax.jit
def fine_signals(basis: Basis, curvature: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The fine signals a finalist's point map must carry (`residual_tiebreak`).

    Args:
        basis: the shape's `Basis` (n, K), unit area.
        curvature: (n,) signed mean curvature of the unit-area shape, clipped
            (`jfmaps.spectral.curvature.mean_curvature`; 0 on padded vertices).

    Returns:
        ((n,) the curvature projected on the basis, ``E E^T M h``; (n, `RESIDUAL_BAND`) the
        highest energies of `RESIDUAL_WKS` automatic WKS energies, each column normalised,
        `jfmaps.descriptors.compute_descriptors`).
    """
    E, M = basis.evecs, basis.mass
    projected = E @ (E.T @ (M * curvature))
    wks = compute_descriptors(basis, "wks", RESIDUAL_WKS)[:, RESIDUAL_WKS - RESIDUAL_BAND :]
    return projected, wks


@jax.jit
def signal_residual(p2p_21: jax.Array, f1: jax.Array, f2: jax.Array) -> jax.Array:
    """How badly a point map carries a signal: ``mean_i ||f1[p2p_21[i]] - f2[i]||^2 /
    mean_i ||f2[i]||^2`` (0: carried exactly; about 2 for unrelated signals).

    Args:
        p2p_21: (s,) int point map of s target points (into the rows of ``f1``).
        f1: (s1,) or (s1, p) signal on the source points; f2: (s,) or (s, p) on the target's.
    """
    diff = (f1[p2p_21] - f2).reshape(f2.shape[0], -1)
    return jnp.mean(jnp.sum(diff**2, axis=1)) / jnp.mean(jnp.sum(f2.reshape(f2.shape[0], -1) ** 2, axis=1))


def residual_tiebreak(
    score: jax.Array, residual: jax.Array, margin: float | jax.Array, ratio: float | jax.Array
) -> jax.Array:
    """The finalist kept: the one of largest ``score``, unless finalists whose score is
    within ``margin`` of it carry the fine signals markedly better (``residual`` below
    ``ratio`` times its residual): then the one of those of smallest residual.

    On humans a map turned front to back and left to right keeps the orientation, and its
    coverage and defect are about the right map's (sometimes better), but it carries the
    curvature and the highest WKS energies worse; as the last word alone those residuals
    keep wrong maps elsewhere (bench/RESULTS.md, the finalists study), so they only break
    near ties.

    Args:
        score: (f,) the finalists' scores (``-inf``: not a finalist).
        residual: (f,) the product of their residuals (`signal_residual` of the two
            `fine_signals`); NaN never wins.
        margin: how far below the best score a finalist may be and still win.
        ratio: how much smaller its residual must be (0: never); may be traced.

    Returns:
        int scalar, the index into ``score`` of the kept finalist.
    """
    best = jnp.argmax(score)
    close = (score >= score[best] - margin) & (residual < ratio * residual[best])
    return jnp.where(jnp.any(close), jnp.argmin(jnp.where(close, residual, jnp.inf)), best)
