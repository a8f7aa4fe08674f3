"""The full quadratic map energy (thesis ch. 2) as a record, and its exact minimiser.

    E(C) = sum_p wd_p ||C F_p - G_p||^2 + w_lap sum_ij M_ij C_ij^2
         + sum_p wc_p ||C X_p - Y_p C||^2 + sum_p wo_p ||C O1_p - O2_p C||^2

is quadratic in C: its minimiser solves ``H(C) = B`` with the linear operator

    H(C) = C (F Wd F^T + S_x) + S_y C + w_lap M * C - sum_q w_q (Y_q C X_q^T + Y_q^T C X_q)

(S_x = sum_q w_q X_q X_q^T, S_y = sum_q w_q Y_q^T Y_q, q running over the commutativity
and orientation operators) and ``B = G Wd F^T``. `solve_fmap` solves it exactly: a dense
Cholesky-free solve of the Kronecker form for small maps, or preconditioned conjugate
gradients (block-Jacobi over the rows of C, warm-started at the preconditioned
right-hand side) for large ones, never forming the (k1 k2)^2 matrix. Both are
differentiated implicitly (``jax.lax.custom_linear_solve``: the backward pass solves with
the same Cholesky factor or the same preconditioned conjugate gradients), not by
unrolling iterations or differentiating the factorisation.

References: Nogneng & Ovsjanikov, "Informative descriptor preservation via commutativity
for shape matching", EG 2017; Ren et al., SIGGRAPH Asia 2018 (orientation term).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import TYPE_CHECKING, Literal, cast

import jax
import jax.numpy as jnp

from jfmaps.descriptors import WksParams
from jfmaps.fmap.energies import commutator_term, descriptor_term_weighted, laplacian_term
from jfmaps.fmap.operators import OP_CHUNK

if TYPE_CHECKING:
    import numpy as np

__all__ = ["FmapProblem", "FmapWeights", "SolveInfo", "SolverMethod", "fmap_energy", "solve_fmap", "with_map_prior"]

SolverMethod = Literal["auto", "cg", "dense"]
DENSE_MAX_UNKNOWNS = 1024  # k1 * k2 up to which "auto" uses the dense solve (k = 32; measured)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FmapProblem:
    """The data of the map energy for one pair (vmap over a leading axis for batches).

    Attributes:
        F: (k1, p) projected descriptors of shape 1.
        G: (k2, p) projected descriptors of shape 2.
        mask: (k2, k1) Laplacian mask.
        X: (p, k1, k1) multiplication operators on shape 1 (p may be 0); symmetric, as
            every ``Phi^T Diag(A f) Phi`` is (the solver relies on it).
        Y: (p, k2, k2) multiplication operators on shape 2, symmetric.
        O1: (r, k1, k1) orientation operators on shape 1 (r may be 0).
        O2: (r, k2, k2) orientation operators on shape 2 (negated for reversing maps).
        c0: (k2,) fixed first column ``C e_1``, or None for a free column.
        n_active: optional int scalar from `compress_descriptor_pairs`: X, Y, O1 and O2
            are zero past their leading ``n_active`` slots (up to the chunk of
            `OP_CHUNK` slots it falls in), and the solver skips those chunks. None: use
            every slot (per-descriptor weights need this uncompressed form).
    """

    F: jax.Array
    G: jax.Array
    mask: jax.Array
    X: jax.Array
    Y: jax.Array
    O1: jax.Array
    O2: jax.Array
    c0: jax.Array | None = None
    n_active: jax.Array | None = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FmapWeights:
    """Weights of the energy terms: scalars, or per-descriptor arrays for ``desc`` (p,),
    ``comm`` (p,) and ``orient`` (r,); and optionally the WKS scales of the descriptors
    the terms weigh (``wks``: `jfmaps.descriptors.WksParams`, used by
    `jfmaps.pair_problem`; None: the recipe's automatic scales). All are traced values
    (differentiable); the solver reads the four weights only."""

    desc: jax.Array | np.ndarray | float = 1.0
    lap: jax.Array | np.ndarray | float = 1e-3
    comm: jax.Array | np.ndarray | float = 1.0
    orient: jax.Array | np.ndarray | float = 0.0
    wks: WksParams | None = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SolveInfo:
    """Convergence of `solve_fmap`: ``residual = ||H(C) - B|| / ||B||`` on the free
    entries, ``iterations`` (0 for the dense solve), ``converged = residual <= tol``."""

    residual: jax.Array
    iterations: jax.Array
    converged: jax.Array


def _weights_vectors(problem: FmapProblem, weights: FmapWeights):
    p, r = problem.X.shape[0], problem.O1.shape[0]
    dtype = problem.F.dtype
    wd = jnp.broadcast_to(jnp.asarray(weights.desc, dtype), (problem.F.shape[1],))
    wc = jnp.broadcast_to(jnp.asarray(weights.comm, dtype), (p,))
    wo = jnp.broadcast_to(jnp.asarray(weights.orient, dtype), (r,))
    return wd, wc, wo


def fmap_energy(C_12: jax.Array, problem: FmapProblem, weights: FmapWeights) -> jax.Array:
    """The energy E(C) of the module docstring (scalar)."""
    wd, wc, wo = _weights_vectors(problem, weights)
    return (
        descriptor_term_weighted(C_12, problem.F, problem.G, wd)
        + weights.lap * laplacian_term(C_12, problem.mask)
        + commutator_term(C_12, problem.X, problem.Y, wc)
        + commutator_term(C_12, problem.O1, problem.O2, wo)
    )


def with_map_prior(
    problem: FmapProblem, weights: FmapWeights, C_prior: jax.Array, strength
) -> tuple[FmapProblem, FmapWeights]:
    """The problem and weights of ``E(C) + strength ||C - C_prior||^2``: the prior as k1
    further descriptor pairs ``(e_i, C_prior e_i)`` of weight ``strength`` (the map must
    send each basis function of shape 1 where ``C_prior`` does), so that `solve_fmap`
    minimises it unchanged.

    Args:
        problem: `FmapProblem` at (k2, k1).
        weights: its `FmapWeights` (``desc`` scalar or (p,)).
        C_prior: (k2, k1) map the solution is pulled toward.
        strength: non-negative scalar (traced).

    Returns:
        (problem with F (k1, p + k1) and G (k2, p + k1), weights with desc (p + k1,)).
    """
    k1 = problem.F.shape[0]
    dtype = problem.F.dtype
    wd = jnp.broadcast_to(jnp.asarray(weights.desc, dtype), (problem.F.shape[1],))
    prior = dataclasses.replace(
        problem,
        F=jnp.concatenate([problem.F, jnp.eye(k1, dtype=dtype)], axis=1),
        G=jnp.concatenate([problem.G, C_prior.astype(dtype)], axis=1),
    )
    desc = jnp.concatenate([wd, jnp.full((k1,), strength, dtype)])
    return prior, dataclasses.replace(weights, desc=desc)


def _chunk_sum(fn, q: int, n_active):
    """``sum over chunks of fn(take, own)`` for a stack of q operator slots, in chunks of
    `OP_CHUNK` slots; chunks that start at or after ``n_active`` are skipped (their slots
    are zero). ``take(a, axis=0, width=1)`` cuts the chunk's slots out of an array whose
    ``axis`` holds ``width`` entries per slot; ``own`` (c,) is 1 on the slots the chunk owns
    (the last chunk starts early to stay in range: its slots of the previous chunk get 0;
    multiply the slot weights by it). Without a count: one chunk of all q slots."""
    c = OP_CHUNK
    if n_active is None or q <= c:
        return fn(lambda a, axis=0, width=1: a, 1.0)
    out = jax.eval_shape(lambda: fn(lambda a, axis=0, width=1: jax.lax.slice_in_dim(a, 0, c * width, axis=axis), 1.0))
    zero = jnp.zeros(out.shape, out.dtype)

    def body(acc, i):
        start = jnp.minimum(i * c, q - c)
        own = (start + jnp.arange(c) >= i * c).astype(out.dtype)

        def take(a, axis=0, width=1):
            return jax.lax.dynamic_slice_in_dim(a, start * width, c * width, axis=axis)

        return jax.lax.cond(i * c < n_active, lambda acc: acc + fn(take, own), lambda acc: acc, acc), None

    return jax.lax.scan(body, zero, jnp.arange(-(-q // c)))[0]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _Parts:
    """H(C) = C A + S C + M * C - 2 sum_p wc_p Y_p C X_p - sum_r wo_r (O2 C O1^T + O2^T C O1),
    using that multiplication operators are symmetric (orientation operators are not).
    Sums over operators run in chunks (`_chunk_sum`) past ``n_active`` skipped."""

    A: jax.Array
    S: jax.Array
    M: jax.Array
    B: jax.Array
    X: jax.Array
    Y: jax.Array
    wc: jax.Array
    Xw: jax.Array  # (k1, p k1): [X_1 ... X_p], so that C @ Xw = [C X_1 ... C X_p]
    Yw: jax.Array  # (k2, p k2): [2 wc_1 Y_1 ... 2 wc_p Y_p]
    O1: jax.Array
    O2: jax.Array
    wo: jax.Array
    n_active: jax.Array | None


def _comm_sum(fn, parts: _Parts):
    """`_chunk_sum` over the multiplication operators: ``fn(take, own)``."""
    return _chunk_sum(fn, parts.X.shape[0], parts.n_active)


def _orient_sum(fn, parts: _Parts):
    """`_chunk_sum` over the orientation operators (zero without any)."""
    return _chunk_sum(fn, parts.O1.shape[0], parts.n_active)


def _parts(problem: FmapProblem, weights: FmapWeights) -> _Parts:
    """Precomputed pieces of H and B."""
    wd, wc, wo = _weights_vectors(problem, weights)
    X, Y, O1, O2 = problem.X, problem.Y, problem.O1, problem.O2
    p, r, k1, k2 = X.shape[0], O1.shape[0], X.shape[-1], Y.shape[-1]
    n_active = problem.n_active
    A = (
        (problem.F * wd) @ problem.F.T
        + _chunk_sum(lambda t, own: jnp.einsum("p,pab,pbc->ac", t(wc) * own, t(X), t(X)), p, n_active)
        + _chunk_sum(lambda t, own: jnp.einsum("r,rab,rcb->ac", t(wo) * own, t(O1), t(O1)), r, n_active)
    )
    S = _chunk_sum(lambda t, own: jnp.einsum("p,pab,pbc->ac", t(wc) * own, t(Y), t(Y)), p, n_active) + _chunk_sum(
        lambda t, own: jnp.einsum("r,rba,rbc->ac", t(wo) * own, t(O2), t(O2)), r, n_active
    )
    return _Parts(
        A=A,
        S=S,
        M=cast(jax.Array, weights.lap * problem.mask),  # a host weight times a device mask is a device array
        B=(problem.G * wd) @ problem.F.T,
        X=X,
        Y=Y,
        wc=wc,
        Xw=jnp.transpose(X, (1, 0, 2)).reshape(k1, p * k1),
        Yw=jnp.transpose(2.0 * wc[:, None, None] * Y, (1, 0, 2)).reshape(k2, p * k2),
        O1=O1,
        O2=O2,
        wo=wo,
        n_active=n_active,
    )


def _matvec(parts: _Parts, C):
    k2, k1 = C.shape

    def comm_cross(t, own):  # sum_p 2 wc_p Y_p C X_p as two GEMMs over the chunk
        CX = jnp.transpose((C @ t(parts.Xw, 1, k1)).reshape(k2, -1, k1), (1, 0, 2))
        return t(parts.Yw, 1, k2) @ (CX * jnp.reshape(own, (-1, 1, 1))).reshape(-1, k1)

    def orient_cross(t, own):
        O1, O2, w = t(parts.O1), t(parts.O2), t(parts.wo) * own
        CO = jnp.einsum("ab,rcb->rac", C, O1)  # C O1^T
        CO_t = jnp.einsum("ab,rbc->rac", C, O1)  # C O1
        return jnp.einsum("r,ria,rac->ic", w, O2, CO) + jnp.einsum("r,rai,rac->ic", w, O2, CO_t)

    cross = _comm_sum(comm_cross, parts)
    if parts.O1.shape[0]:
        cross = cross + _orient_sum(orient_cross, parts)
    return C @ parts.A + parts.S @ C + parts.M * C - cross


def _free_mask(problem: FmapProblem):
    k2, k1 = problem.mask.shape
    free = jnp.ones((k2, k1), problem.F.dtype)
    return free if problem.c0 is None else free.at[:, 0].set(0.0)


def _fixed_part(problem: FmapProblem):
    k2, k1 = problem.mask.shape
    C0 = jnp.zeros((k2, k1), problem.F.dtype)
    return C0 if problem.c0 is None else C0.at[:, 0].set(problem.c0)


def _row_block_inverses(parts: _Parts, free):
    """Inverses of the diagonal (row) blocks of H restricted to the free entries,
    (k2, k1, k1): block i = A + S_ii I + diag(M_i) - 2 sum_p wc_p (Y_p)_ii X_p
    - sum_r wo_r (O2_r)_ii (O1_r + O1_r^T)."""
    eye = jnp.eye(parts.A.shape[0], dtype=parts.A.dtype)

    def comm_blocks(t, own):
        w = t(parts.wc) * own
        return 2.0 * jnp.einsum("pi,pab->iab", w[:, None] * jnp.einsum("pii->pi", t(parts.Y)), t(parts.X))

    def orient_blocks(t, own):
        w, O1 = t(parts.wo) * own, t(parts.O1)
        return jnp.einsum("ri,rab->iab", w[:, None] * jnp.einsum("rii->ri", t(parts.O2)), O1 + jnp.swapaxes(O1, 1, 2))

    blocks = (
        parts.A[None]
        + jnp.diagonal(parts.S)[:, None, None] * eye
        + parts.M[:, :, None] * eye
        - _comm_sum(comm_blocks, parts)
        - _orient_sum(orient_blocks, parts)
    )
    # pin fixed unknowns: identity rows/columns keep the blocks invertible
    pin = (1.0 - free)[:, :, None]  # (k2, k1, 1), 1 on fixed entries
    keep = free[:, :, None] * free[:, None, :]
    blocks = blocks * keep + pin * eye
    # the blocks are SPD (diagonal blocks of H): Cholesky is both safer and much faster
    # on CPU than a general LU inverse
    chol = jnp.linalg.cholesky(blocks)
    return jax.scipy.linalg.cho_solve((chol, True), jnp.broadcast_to(eye, blocks.shape))


def _pcg(matvec, b, precond, x0, tol, maxiter):
    bnorm = jnp.linalg.norm(b)
    r = b - matvec(x0)
    z = precond(r)
    state = (x0, r, z, z, jnp.vdot(r, z), 0)

    def cond(s):
        return (jnp.linalg.norm(s[1]) > tol * bnorm) & (s[5] < maxiter)

    def body(s):
        x, r, z, p, rz, it = s
        Ap = matvec(p)
        alpha = rz / jnp.vdot(p, Ap)
        x = x + alpha * p
        r = r - alpha * Ap
        z = precond(r)
        rz_new = jnp.vdot(r, z)
        p = z + (rz_new / rz) * p
        return x, r, z, p, rz_new, it + 1

    x, r, _, _, _, it = jax.lax.while_loop(cond, body, state)
    return x, it


def _dense_matrix(parts: _Parts):
    """H in the row-major Kronecker form, (k2 k1, k2 k1); only for small maps."""
    k2, k1 = parts.M.shape
    n = k1 * k2
    eye1, eye2 = jnp.eye(k1, dtype=parts.A.dtype), jnp.eye(k2, dtype=parts.A.dtype)
    H = jnp.kron(eye2, parts.A.T) + jnp.kron(parts.S, eye1) + jnp.diag(parts.M.ravel())

    def comm_cross(t, own):
        return 2.0 * jnp.einsum("p,pia,pjb->ijab", t(parts.wc) * own, t(parts.Y), t(parts.X))

    def orient_cross(t, own):
        w, O1, O2 = t(parts.wo) * own, t(parts.O1), t(parts.O2)
        return jnp.einsum("r,ria,rjb->ijab", w, O2, O1) + jnp.einsum("r,rai,rbj->ijab", w, O2, O1)

    cross = _comm_sum(comm_cross, parts) + _orient_sum(orient_cross, parts)
    return H - cross.reshape(n, n)


@partial(jax.jit, static_argnames=("method", "tol", "maxiter"))
def solve_fmap(
    problem: FmapProblem,
    weights: FmapWeights = FmapWeights(),
    *,
    method: SolverMethod = "auto",
    tol: float | None = None,
    maxiter: int = 2000,
) -> tuple[jax.Array, SolveInfo]:
    """Exact minimiser C_12 (k2, k1) of the full map energy (module docstring).

    Args:
        problem: the `FmapProblem` (`jfmaps.matching.program.build_problem` builds the recipe's).
        weights: the `FmapWeights`.
        method: ``"dense"`` (Kronecker form, O((k1 k2)^3), small maps), ``"cg"``
            (block-Jacobi preconditioned conjugate gradients), or ``"auto"``: dense when
            ``k1 * k2 <= DENSE_MAX_UNKNOWNS``, else cg.
        tol: relative residual at which cg stops and that ``converged`` checks; default
            1e-10 in float64, 1e-5 in float32.
        maxiter: cg iteration cap.

    Returns:
        C_12 (k2, k1) and a `SolveInfo`. Differentiable in every array of the problem
        and in the weights (implicit rule, no unrolled iterations); vmappable.

    Example:
        >>> C_12, info = solve_fmap(problem, FmapWeights(comm=1e-1))  # doctest: +SKIP
        >>> bool(info.converged)  # doctest: +SKIP
        True
    """
    k2, k1 = problem.mask.shape
    if tol is None:
        tol = 1e-10 if problem.F.dtype == jnp.float64 else 1e-5
    if method == "auto":
        method = "dense" if k1 * k2 <= DENSE_MAX_UNKNOWNS else "cg"
    if method not in ("dense", "cg"):
        raise ValueError(f"unknown solver method {method!r}; use 'auto', 'cg' or 'dense'")
    if problem.n_active is not None and (jnp.ndim(weights.comm) or jnp.ndim(weights.orient)):
        raise ValueError(
            "per-descriptor commutativity or orientation weights need one operator per "
            "descriptor, but this problem's operators are compressed combinations; build it "
            "with FitConfig(compress=False) (flat name compress=False)"
        )
    parts = _parts(problem, weights)
    free = _free_mask(problem)
    C0 = _fixed_part(problem)
    if method == "dense":
        H_full = _dense_matrix(parts)

        def apply(C):  # H(C) from the Kronecker form (no second, matrix-free program)
            return (H_full @ C.ravel()).reshape(k2, k1)
    else:

        def apply(C):
            return _matvec(parts, C)

    rhs = free * (parts.B - apply(C0))

    def restricted(C):
        return free * apply(free * C)

    if method == "dense":
        f = free.ravel()
        H = H_full * f[:, None] * f[None, :] + jnp.diag(1.0 - f)
        # implicit rule: the backward pass reuses the forward Cholesky factor (one more
        # triangular solve pair) instead of differentiating the factorisation (measured
        # 10x the forward's time at k = 30); gradients reach H through the matvec
        factor = jax.scipy.linalg.cho_factor(jax.lax.stop_gradient(H))
        X = jax.lax.custom_linear_solve(
            lambda x: H @ x, rhs.ravel(), lambda _, b: jax.scipy.linalg.cho_solve(factor, b), symmetric=True
        ).reshape(k2, k1)
        iterations = jnp.array(0)
    else:
        inv_blocks = _row_block_inverses(parts, free)

        def precond(R):
            return free * jnp.einsum("iab,ib->ia", inv_blocks, R)

        def solve(mv, b):
            return _pcg(mv, b, precond, precond(b), tol, maxiter)

        X, iterations = jax.lax.custom_linear_solve(restricted, rhs, solve, symmetric=True, has_aux=True)
    resid = jnp.linalg.norm(restricted(X) - rhs) / jnp.maximum(jnp.linalg.norm(rhs), jnp.finfo(rhs.dtype).tiny)
    info = SolveInfo(residual=resid, iterations=iterations, converged=resid <= tol)
    return C0 + free * X, info
