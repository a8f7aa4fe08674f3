"""Refinement of functional maps (device: pure jax.numpy, jitted).

ICP (Ovsjanikov et al., "Functional maps", SIGGRAPH 2012, section 6.1): alternate the
point map of the current C_12 and the closest orthonormal map to the functional map of
that point map (orthogonal Procrustes by SVD), until C stops moving or a fixed number of
iterations. One compiled program per shape signature.

ZoomOut (Melzi, Ren, Rodola, Sharma, Wonka & Ovsjanikov, "ZoomOut: spectral upsampling
for efficient shape correspondence", SIGGRAPH Asia 2019): from a small map, alternate the
point map at the current size k and the functional map of that point map at size
k + step, up to k_final. All arrays keep the final size, with an active-size mask, inside
one `lax.fori_loop`: the whole refinement is one compiled program, which a second pair of
the same sizes reuses.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular

from jfmaps.matching.convert import fmap_to_p2p, nn_search, p2p_to_fmap
from jfmaps.spectral.basis import Basis

# Default number of widths of ZoomOut's searches by n1 * n2 (first row that applies):
# each width compiles its own search (~0.1-0.15 s), which pays off from about 4k x 4k
# vertices (measured: on FAUST 5k pairs a second width saves about what it costs to compile)
WIDTH_BUCKETS_BY_PAIRS = ((10_000 * 10_000, 4), (4_000 * 4_000, 2), (0, 1))


def sign_patterns(k0: int) -> np.ndarray:
    """(2^(k0-1), k0-1) float signs +-1 of eigenfunctions 2..k0, one row per seed of
    `sign_seeds` in its order (row b: ``-1`` at j when bit ``k0 - 2 - j`` of b is set).

    Example:
        >>> sign_patterns(3).tolist()
        [[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]]
    """
    bits = (np.arange(2 ** (k0 - 1))[:, None] >> np.arange(k0 - 2, -1, -1)[None, :]) & 1
    return 1.0 - 2.0 * bits


def sign_seeds(c0: jax.Array, k0: int) -> jax.Array:
    """Starting maps for ZoomOut that need no descriptor: the ``2^(k0-1)`` diagonal maps
    ``diag(c0, +-1, ..., +-1)`` (k0, k0), one per sign pattern of eigenfunctions 2..k0.

    A near-isometry maps each of the first, well separated eigenfunctions to plus or
    minus its counterpart, so one of the patterns starts ZoomOut (Melzi et al. 2019, which
    starts from such small maps) in the basin of the right map; `jfmaps.matching.select` then
    tells them apart. ``c0`` is ``C_12[0, 0]`` of any point map (`jfmaps.matching.program.constant_column`:
    the sign of the constant eigenvectors).

    Returns:
        (2^(k0-1), k0, k0) maps, pattern b's sign of eigenfunction j + 1 being ``-1`` when
        bit ``k0 - 2 - j`` of b is set (``itertools.product`` order, ``+1`` first).
    """
    patterns = jnp.asarray(sign_patterns(k0), c0.dtype)
    signs = jnp.concatenate([jnp.full((patterns.shape[0], 1), c0), patterns], axis=1)
    return jax.vmap(jnp.diag)(signs)


# the eigenfunctions whose order `seed_permutation` may change (0: the constant, 1: the
# first, kept)
PERMUTED_EIGENFUNCTIONS = (2, 3, 4)


def seed_permutation(maps: jax.Array, k0: int) -> jax.Array:
    """The order of the first eigenfunctions of shape 1 that those of shape 2 follow in the
    fitted maps: (k0,) int q with ``phi2_i ~ +-phi1_q(i)``.

    On non-isometric pairs (animals of different species) the eigenvalues of the first
    eigenfunctions cross, and the ground truth's functional map is a signed permutation
    of them, not the signed diagonal the sign seeds assume (bench/RESULTS.md, the default
    on shapes nobody tuned on). The descriptor fits, even where they end in a wrong basin,
    mostly carry that order in their leading block: q is the permutation of eigenfunctions
    `PERMUTED_EIGENFUNCTIONS` (the others kept) that puts the most of ``sum_c |maps[c]|``
    on its entries.

    Args:
        maps: (c, k, k) maps (C_12; e.g. the fits screened by ZoomOut), k >= k0.
        k0: the seeds' size (`sign_seeds`); below 5, the identity.
    """
    import itertools

    if k0 <= max(PERMUTED_EIGENFUNCTIONS):
        return jnp.arange(k0)
    perms = []
    for q in itertools.permutations(PERMUTED_EIGENFUNCTIONS):
        row = list(range(k0))
        for i, j in zip(PERMUTED_EIGENFUNCTIONS, q):
            row[i] = j
        perms.append(row)
    table = jnp.asarray(perms)  # (6, k0)
    weight = jnp.sum(jnp.abs(maps[:, :k0, :k0]), axis=0)  # (k0, k0): shape 2's i against shape 1's j
    rows = jnp.asarray(PERMUTED_EIGENFUNCTIONS)
    score = jnp.sum(weight[rows[None, :], table[:, rows]], axis=1)
    return table[jnp.argmax(score)]


def orthonormal_projection(C: jax.Array) -> jax.Array:
    """Closest matrix to C (k2, k1) with orthonormal columns or rows: ``U I V^T`` from the
    SVD ``C = U S V^T`` (Procrustes)."""
    U, _, Vt = jnp.linalg.svd(C, full_matrices=False)
    return U @ Vt


@partial(jax.jit, static_argnames=("n_iter", "adjoint", "nn_dtype"))
def icp_refine(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    n_iter: int = 10,
    tol: float = 1e-10,
    adjoint: bool = False,
    nn_dtype=None,
) -> jax.Array:
    """ICP refinement of C_12 (k2, k1) (module docstring).

    Args:
        C_12: (k2, k1) initial map; the first k1 / k2 basis functions are used.
        basis1, basis2: the bases.
        n_iter: maximum number of iterations (static).
        tol: stop when ``||C_new - C||_F <= tol``.
        adjoint: use the adjoint point-map conversion.
        nn_dtype: dtype of the nearest-neighbour searches (see `jfmaps.matching.convert.nn_search`).

    Returns:
        The refined C_12, (k2, k1), with orthonormal columns (k2 >= k1) or rows.

    Example:
        >>> C_icp = icp_refine(C_12, basis1, basis2, n_iter=10)  # doctest: +SKIP
    """
    k2, k1 = C_12.shape

    def step(C):
        p2p_21 = fmap_to_p2p(C, basis1, basis2, adjoint=adjoint, nn_dtype=nn_dtype)
        return orthonormal_projection(p2p_to_fmap(p2p_21, basis1, basis2, k1=k1, k2=k2))

    def cond(state):
        _, delta, it = state
        return (delta > tol) & (it < n_iter)

    def body(state):
        C, _, it = state
        C_new = step(C)
        return C_new, jnp.linalg.norm(C_new - C), it + 1

    C, _, _ = jax.lax.while_loop(cond, body, (C_12, jnp.array(jnp.inf, C_12.dtype), 0))
    return C


def _masked(basis: Basis, k: jax.Array, k_max: int) -> Basis:
    """The first k_max basis functions with those past the active size k zeroed."""
    active = (jnp.arange(k_max) < k).astype(basis.evecs.dtype)
    return Basis(evecs=basis.evecs[:, :k_max] * active, evals=basis.evals[:k_max], mass=basis.mass)


def _search_widths(k0: int, step: int, k_final: int, n_buckets: int) -> tuple[int, ...]:
    """Widths of ZoomOut's point-map searches: the iterations' sizes k0, k0 + step, ...
    (all below k_final) split in at most ``n_buckets`` runs of consecutive sizes, each
    searched at the largest size of its run (exact: the map and the masked bases are zero
    past the current size); the split minimises the total width searched."""
    sizes = list(range(k0, k_final, step))
    L, B = len(sizes), max(1, min(n_buckets, len(sizes)))
    # cost[b][j]: least total width for the first j sizes in b runs; cut[b][j]: last run start
    inf = float("inf")
    cost = [[inf] * (L + 1) for _ in range(B + 1)]
    cut = [[0] * (L + 1) for _ in range(B + 1)]
    cost[0][0] = 0
    for b in range(1, B + 1):
        for j in range(1, L + 1):
            for i in range(j):
                c = cost[b - 1][i] + (j - i) * sizes[j - 1]
                if c < cost[b][j]:
                    cost[b][j], cut[b][j] = c, i
    widths, j = [], L
    for b in range(B, 0, -1):
        if j == 0:
            break
        widths.append(sizes[j - 1])
        j = cut[b][j]
    return tuple(sorted(set(widths)))


def _zoomout_iterations(C_12: jax.Array, basis1: Basis, basis2: Basis, k_final: int, step: int) -> int:
    """Iterations of a ZoomOut from the square C_12 (k0, k0) to k_final in steps of
    ``step`` (the last one cut to land on k_final), after checking the sizes.

    Raises:
        ValueError: a non-square start, k_final not in (k0, min(k1, k2)], step < 1.
    """
    k0 = C_12.shape[0]
    if C_12.shape[0] != C_12.shape[1]:
        raise ValueError(f"ZoomOut starts from a square map, got {C_12.shape}")
    if not k0 < k_final <= min(basis1.k, basis2.k):
        raise ValueError(
            f"k_final={k_final} must exceed the initial size {k0} and fit both bases ({basis1.k}, {basis2.k})"
        )
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    return -(-(k_final - k0) // step)


def _on_samples(basis1: Basis, basis2: Basis, sub1: jax.Array, sub2: jax.Array | None) -> tuple[Basis, Basis]:
    """Both bases on their sampled vertices ``sub1``, ``sub2`` with unit weights (zero on
    padded vertices, which keep zero mass): ZoomOut's fast variant."""

    def sampled(b: Basis, sub) -> Basis:
        return Basis(evecs=b.evecs[sub], evals=b.evals, mass=(b.mass[sub] > 0).astype(b.evecs.dtype))

    return sampled(basis1, sub1), sampled(basis2, sub2)


@partial(jax.jit, static_argnames=("k_final", "step", "adjoint", "nn_dtype", "width_buckets"))
def zoomout_refine(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    k_final: int,
    step: int = 1,
    adjoint: bool = False,
    nn_dtype=None,
    sub1: jax.Array | None = None,
    sub2: jax.Array | None = None,
    width_buckets: int | None = None,
) -> jax.Array:
    """ZoomOut from a square map C_12 (k0, k0) to size (k_final, k_final) (module doc).

    Iterations: sizes k0 + step, k0 + 2 step, ..., up to k_final (the last step is cut
    to land exactly on k_final). Each computes the point map at the current size and the
    functional map of that point map at the next size.

    Args:
        C_12: (k0, k0) initial map.
        basis1, basis2: bases with at least k_final functions.
        k_final: final size (static).
        step: size increase per iteration (static).
        adjoint: use the adjoint point-map conversion.
        nn_dtype: dtype of the nearest-neighbour searches (e.g. ``jnp.float32``, about
            twice as fast on a CPU); default: the inputs' dtype (exact).
        sub1, sub2: optional vertex subsamples (e.g. `farthest_point_sampling`) of each
            shape, both or neither: the fast variant, which iterates between the
            subsamples only (maps by least squares on the sampled rows, as the paper's
            fast variant); convert the returned map on the full bases for a
            full-resolution point map.
        width_buckets: the searches of the iterations run at this many widths (static;
            each compiles its own search, the iterations pick theirs with a
            ``lax.switch``): the iterations' sizes are split in runs searched at their
            largest size (the same result, fewer flops: 1 searches all at the largest
            size below k_final, 4 cut 30 -> 100 by 5 to 0.69x of the flops of searching
            at k_final). Default by ``n1 * n2``: `WIDTH_BUCKETS_BY_PAIRS`.

    Returns:
        C_12 (k_final, k_final). Convert with `fmap_to_p2p` for the final point map.

    Example:
        >>> C = zoomout_refine(C_30, basis1, basis2, k_final=100, step=5)  # doctest: +SKIP
    """
    k0 = C_12.shape[0]
    n_iter = _zoomout_iterations(C_12, basis1, basis2, k_final, step)
    C = jnp.zeros((k_final, k_final), C_12.dtype).at[:k0, :k0].set(C_12)
    if sub1 is not None:
        # the fast variant (`_on_samples`), maps by least squares through one QR of the
        # target's sampled rows: their leading k columns are Q[:, :k] R[:k, :k], so the fit
        # at size k is inv(R)[:k, :k] Q[:, :k]^T (pulled rows), matrix products only
        basis1, basis2 = _on_samples(basis1, basis2, sub1, sub2)
        Q, R = jnp.linalg.qr(basis2.evecs[:, :k_final])
        R_inv = solve_triangular(R, jnp.eye(k_final, dtype=R.dtype), lower=False)

    if width_buckets is None:
        pairs = basis1.evecs.shape[0] * basis2.evecs.shape[0]
        width_buckets = next(b for least, b in WIDTH_BUCKETS_BY_PAIRS if pairs >= least)
    if width_buckets < 1:
        raise ValueError(f"width_buckets must be >= 1, got {width_buckets}")
    widths = _search_widths(k0, step, k_final, width_buckets)

    def search(C, k_cur):
        def at(w):
            return lambda C: fmap_to_p2p(
                C[:w, :w], _masked(basis1, k_cur, w), _masked(basis2, k_cur, w), adjoint=adjoint, nn_dtype=nn_dtype
            )

        if len(widths) == 1:
            return at(widths[0])(C)
        return jax.lax.switch(jnp.searchsorted(jnp.asarray(widths), k_cur), [at(w) for w in widths], C)

    def body(i, C):
        k_cur = jnp.minimum(k0 + i * step, k_final)
        k_next = jnp.minimum(k_cur + step, k_final)
        p2p_21 = search(C, k_cur)
        b1, b2 = _masked(basis1, k_next, k_final), _masked(basis2, k_next, k_final)
        if sub1 is None:
            return p2p_to_fmap(p2p_21, b1, b2, k1=k_final, k2=k_final)
        # least squares on the samples: C = argmin ||Phi2_sub C - Phi1_sub[p2p]|| on the
        # active (k_next, k_next) block, zero elsewhere (inv(R) is upper triangular)
        active = (jnp.arange(k_final) < k_next).astype(Q.dtype)
        return R_inv @ (active[:, None] * (Q.T @ b1.evecs[p2p_21]))

    return jax.lax.fori_loop(0, n_iter, body, C)


def _fit_both_ways(p2p_21, p2p_12, basis1: Basis, basis2: Basis, active: jax.Array, weight: float) -> jax.Array:
    """C_12 (K, K) that best explains both point maps on the active block: the least
    squares ``||Phi2 C - Pi_21 Phi1||^2_A2 + weight ||Pi_12 Phi2 C - Phi1||^2_A1`` (Ren et
    al. 2021, the bijective functional-map energy), by its normal equations; identity past
    the active size (the masked bases are zero there)."""
    phi1, phi2 = basis1.evecs, basis2.evecs
    pushed = phi2[p2p_12]  # (n1, K): Pi_12 Phi2
    gram = phi2.T @ (basis2.mass[:, None] * phi2) + weight * pushed.T @ (basis1.mass[:, None] * pushed)
    rhs = phi2.T @ (basis2.mass[:, None] * phi1[p2p_21]) + weight * pushed.T @ (basis1.mass[:, None] * phi1)
    return jnp.linalg.solve(gram + jnp.diag(1.0 - active), rhs)


def _nearest_of_two(query, a, b, weight, valid, nn_dtype):
    """For each row q of ``query`` (m, d), the row j of the (n, d) embeddings minimising
    ``||q - a_j||^2 + weight ||q - b_j||^2``, by one search of width d + 1: that sum is
    ``(1 + weight) (||q - c_j||^2 + r_j^2)`` plus a constant of q, with the weighted mean
    ``c_j = (a_j + weight b_j) / (1 + weight)`` and ``r_j^2 = weight ||a_j - b_j||^2 /
    (1 + weight)^2`` (so the search of ``[q, 0]`` among ``[c_j, r_j]`` finds it)."""
    w = jnp.asarray(weight, a.dtype)
    centre = (a + w * b) / (1 + w)
    spread = jnp.sqrt(w) / (1 + w) * jnp.linalg.norm(a - b, axis=1, keepdims=True)
    padded = jnp.concatenate([query, jnp.zeros_like(query[:, :1])], axis=1)
    return nn_search(padded, jnp.concatenate([centre, spread], axis=1), valid, dtype=nn_dtype)


@partial(jax.jit, static_argnames=("k_final", "step", "nn_dtype"))
def bijective_zoomout_refine(
    C_12: jax.Array,
    basis1: Basis,
    basis2: Basis,
    k_final: int,
    step: int = 1,
    weight: float = 1.0,
    nn_dtype=None,
    sub1: jax.Array | None = None,
    sub2: jax.Array | None = None,
) -> jax.Array:
    """Bijective ZoomOut: the discrete optimization of Ren, Melzi, Wonka & Ovsjanikov
    ("Discrete optimization for shape matching", SGP 2021) with its coupling and
    bijectivity terms, grown by ZoomOut's spectral upsampling.

    ZoomOut (`zoomout_refine`) follows one point map, p2p_21, which can fold: many vertices
    of shape 2 onto one part of shape 1, a limb left without preimage. Here maps run both
    ways. At size k the point maps minimise, vertex by vertex (one nearest-neighbour
    search each way, of width k + 1: `_nearest_of_two`),

        p2p_21: ||Pi_21 Phi1 C_12^T - Phi2||^2 + weight ||Pi_21 Phi1 C_21 - Phi2||^2
        p2p_12: ||Pi_12 Phi2 C_21^T - Phi1||^2 + weight ||Pi_12 Phi2 C_12 - Phi1||^2

    (the first term is ZoomOut's; the second asks p2p_21 to undo the map the other way),
    and the maps at the next size solve the bijective least squares of both point maps
    (`_fit_both_ways`). ``weight=0`` is ZoomOut both ways independently.

    Args:
        C_12: (k0, k0) initial map; C_21 starts as its transpose (the inverse of an
            orthonormal map).
        basis1, basis2: bases with at least k_final functions.
        k_final: final size (static); step: size increase per iteration (static).
        weight: the bijectivity term's weight (the reference's default is 1).
        nn_dtype: dtype of the searches (see `jfmaps.matching.convert.nn_search`).
        sub1, sub2: optional vertex subsamples of each shape, both or neither: iterate on
            the samples only, with unit weights (as `zoomout_refine`'s fast variant).

    Returns:
        C_12 (k_final, k_final). Convert with `fmap_to_p2p` for the final point map.

    Example:
        >>> C = bijective_zoomout_refine(C_30, basis1, basis2, k_final=100, step=5)  # doctest: +SKIP
    """
    k0 = C_12.shape[0]
    n_iter = _zoomout_iterations(C_12, basis1, basis2, k_final, step)
    zero = jnp.zeros((k_final, k_final), C_12.dtype)
    C12, C21 = zero.at[:k0, :k0].set(C_12), zero.at[:k0, :k0].set(C_12.T)
    if sub1 is not None:
        basis1, basis2 = _on_samples(basis1, basis2, sub1, sub2)
    valid1, valid2 = basis1.mass > 0, basis2.mass > 0

    def body(i, maps):
        C12, C21 = maps
        k_cur = jnp.minimum(k0 + i * step, k_final)
        k_next = jnp.minimum(k_cur + step, k_final)
        b1, b2 = _masked(basis1, k_cur, k_final), _masked(basis2, k_cur, k_final)
        phi1, phi2 = b1.evecs, b2.evecs
        p2p_21 = _nearest_of_two(phi2, phi1 @ C12.T, phi1 @ C21, weight, valid1, nn_dtype)
        p2p_12 = _nearest_of_two(phi1, phi2 @ C21.T, phi2 @ C12, weight, valid2, nn_dtype)
        b1, b2 = _masked(basis1, k_next, k_final), _masked(basis2, k_next, k_final)
        active = (jnp.arange(k_final) < k_next).astype(C12.dtype)
        return (
            _fit_both_ways(p2p_21, p2p_12, b1, b2, active, weight),
            _fit_both_ways(p2p_12, p2p_21, b2, b1, active, weight),
        )

    C12, _ = jax.lax.fori_loop(0, n_iter, body, (C12, C21))
    return C12
