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
differentiated implicitly (``jax.lax.custom_linear_solve`` / the linear-solve rule), not by
unrolling iterations.

References: Nogneng & Ovsjanikov, "Informative descriptor preservation via commutativity
for shape matching", EG 2017; Ren et al., SIGGRAPH Asia 2018 (orientation term).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Literal

import jax
import jax.numpy as jnp

from .energies import commutator_term, descriptor_term_weighted, laplacian_term
from .operators import OP_CHUNK

__all__ = ["FmapProblem", "FmapWeights", "SolveInfo", "SolverMethod", "fmap_energy", "solve_fmap"]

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
    ``comm`` (p,) and ``orient`` (r,). All are traced values (differentiable)."""

    desc: jax.Array | float = 1.0
    lap: jax.Array | float = 1e-3
    comm: jax.Array | float = 1.0
    orient: jax.Array | float = 0.0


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


def _chunked(n_active, *stacks):
    """Operator stacks (q, ...) as chunks (n_chunks, c, ...) and which chunks to use: one
    chunk of all q slots without a count (``live`` None); chunks of `OP_CHUNK` zero-padded
    slots with one, live while they start below ``n_active``."""
    q = stacks[0].shape[0]
    if n_active is None or q == 0:
        return tuple(a[None] for a in stacks), None
    n_chunks = -(-q // OP_CHUNK)
    pad = n_chunks * OP_CHUNK - q
    out = tuple(
        jnp.pad(a, [(0, pad)] + [(0, 0)] * (a.ndim - 1)).reshape(n_chunks, OP_CHUNK, *a.shape[1:])
        for a in stacks
    )
    return out, jnp.arange(n_chunks) * OP_CHUNK < n_active


def _chunk_sum(fn, live, chunks):
    """``sum_i fn(*chunk_i)`` over the chunks (tuple of (n_chunks, c, ...) arrays); the
    chunks that are not live are skipped (their slots are zero)."""
    if live is None:
        return fn(*(a[0] for a in chunks))
    out = jax.eval_shape(fn, *(a[0] for a in chunks))
    zero = jnp.zeros(out.shape, out.dtype)

    def body(acc, xs):
        alive, chunk = xs
        return acc + jax.lax.cond(alive, lambda c: fn(*c), lambda c: zero, chunk), None

    return jax.lax.scan(body, zero, (live, chunks))[0]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _Parts:
    """H(C) = C A + S C + M * C - 2 sum_p wc_p Y_p C X_p - sum_r wo_r (O2 C O1^T + O2^T C O1),
    using that multiplication operators are symmetric (orientation operators are not).
    The operator stacks are chunked (`_chunked`); ``*_live`` says which chunks count."""

    A: jax.Array
    S: jax.Array
    M: jax.Array
    B: jax.Array
    comm: tuple  # chunks of X (k1, k1), Y (k2, k2), wc, Xw (k1, c k1) = [X_1 .. X_c],
    #              Yw (k2, c k2) = [2 wc_1 Y_1 .. 2 wc_c Y_c]
    comm_live: jax.Array | None
    orient: tuple  # chunks of O1, O2, wo
    orient_live: jax.Array | None


def _parts(problem: FmapProblem, weights: FmapWeights) -> _Parts:
    """Precomputed pieces of H and B."""
    wd, wc, wo = _weights_vectors(problem, weights)
    (X, Y, wc), comm_live = _chunked(problem.n_active, problem.X, problem.Y, wc)
    orient, orient_live = _chunked(problem.n_active, problem.O1, problem.O2, wo)
    k1, k2 = X.shape[-1], Y.shape[-1]
    Xw = jnp.transpose(X, (0, 2, 1, 3)).reshape(X.shape[0], k1, -1)
    Yw = jnp.transpose(2.0 * wc[..., None, None] * Y, (0, 2, 1, 3)).reshape(Y.shape[0], k2, -1)
    comm = (X, Y, wc, Xw, Yw)
    A = (
        (problem.F * wd) @ problem.F.T
        + _chunk_sum(lambda X, Y, w, *_: jnp.einsum("p,pab,pbc->ac", w, X, X), comm_live, comm)
        + _chunk_sum(lambda O1, O2, w: jnp.einsum("r,rab,rcb->ac", w, O1, O1), orient_live, orient)
    )
    S = _chunk_sum(lambda X, Y, w, *_: jnp.einsum("p,pab,pbc->ac", w, Y, Y), comm_live, comm) + _chunk_sum(
        lambda O1, O2, w: jnp.einsum("r,rba,rbc->ac", w, O2, O2), orient_live, orient
    )
    return _Parts(
        A=A, S=S, M=weights.lap * problem.mask, B=(problem.G * wd) @ problem.F.T,
        comm=comm, comm_live=comm_live, orient=orient, orient_live=orient_live,
    )


def _matvec(parts: _Parts, C):
    k2, k1 = C.shape

    def comm_cross(X, Y, w, Xw, Yw):  # sum_p 2 wc_p Y_p C X_p as two GEMMs over the chunk
        c = X.shape[0]
        CX = jnp.transpose((C @ Xw).reshape(k2, c, k1), (1, 0, 2)).reshape(c * k2, k1)
        return Yw @ CX

    def orient_cross(O1, O2, w):
        CO = jnp.einsum("ab,rcb->rac", C, O1)  # C O1^T
        CO_t = jnp.einsum("ab,rbc->rac", C, O1)  # C O1
        return jnp.einsum("r,ria,rac->ic", w, O2, CO) + jnp.einsum("r,rai,rac->ic", w, O2, CO_t)

    cross = _chunk_sum(comm_cross, parts.comm_live, parts.comm)
    if parts.orient[0].shape[1]:
        cross = cross + _chunk_sum(orient_cross, parts.orient_live, parts.orient)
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

    def comm_blocks(X, Y, w, *_):
        return 2.0 * jnp.einsum("pi,pab->iab", w[:, None] * jnp.einsum("pii->pi", Y), X)

    def orient_blocks(O1, O2, w):
        return jnp.einsum("ri,rab->iab", w[:, None] * jnp.einsum("rii->ri", O2), O1 + jnp.swapaxes(O1, 1, 2))

    blocks = (
        parts.A[None]
        + jnp.diagonal(parts.S)[:, None, None] * eye
        + parts.M[:, :, None] * eye
        - _chunk_sum(comm_blocks, parts.comm_live, parts.comm)
        - _chunk_sum(orient_blocks, parts.orient_live, parts.orient)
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

    def comm_cross(X, Y, w, *_):
        return 2.0 * jnp.einsum("p,pia,pjb->ijab", w, Y, X)

    def orient_cross(O1, O2, w):
        return jnp.einsum("r,ria,rjb->ijab", w, O2, O1) + jnp.einsum("r,rai,rbj->ijab", w, O2, O1)

    cross = _chunk_sum(comm_cross, parts.comm_live, parts.comm)
    cross = cross + _chunk_sum(orient_cross, parts.orient_live, parts.orient)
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
        problem: the `FmapProblem` (see `build_problem` in the pipeline for the recipe).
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
        >>> bool(info.converged)
        True
    """
    k2, k1 = problem.mask.shape
    if tol is None:
        tol = 1e-10 if problem.F.dtype == jnp.float64 else 1e-5
    if method == "auto":
        method = "dense" if k1 * k2 <= DENSE_MAX_UNKNOWNS else "cg"
    if method not in ("dense", "cg"):
        raise ValueError(f"unknown solver method {method!r}; use 'auto', 'cg' or 'dense'")
    parts = _parts(problem, weights)
    free = _free_mask(problem)
    C0 = _fixed_part(problem)
    rhs = free * (parts.B - _matvec(parts, C0))

    def restricted(C):
        return free * _matvec(parts, free * C)

    if method == "dense":
        H = _dense_matrix(parts)
        f = free.ravel()
        H = H * f[:, None] * f[None, :] + jnp.diag(1.0 - f)
        X = jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(H), rhs.ravel()).reshape(k2, k1)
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
