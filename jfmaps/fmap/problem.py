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

__all__ = ["FmapProblem", "FmapWeights", "SolveInfo", "SolverMethod", "fmap_energy", "solve_fmap"]

SolverMethod = Literal["auto", "cg", "dense"]
DENSE_MAX_UNKNOWNS = 1600  # k1 * k2 up to which "auto" uses the dense solve


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FmapProblem:
    """The data of the map energy for one pair (vmap over a leading axis for batches).

    Attributes:
        F: (k1, p) projected descriptors of shape 1.
        G: (k2, p) projected descriptors of shape 2.
        mask: (k2, k1) Laplacian mask.
        X: (p, k1, k1) multiplication operators on shape 1 (p may be 0).
        Y: (p, k2, k2) multiplication operators on shape 2.
        O1: (r, k1, k1) orientation operators on shape 1 (r may be 0).
        O2: (r, k2, k2) orientation operators on shape 2 (negated for reversing maps).
        c0: (k2,) fixed first column ``C e_1``, or None for a free column.
    """

    F: jax.Array
    G: jax.Array
    mask: jax.Array
    X: jax.Array
    Y: jax.Array
    O1: jax.Array
    O2: jax.Array
    c0: jax.Array | None = None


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
    return wd, jnp.concatenate([wc, wo])


def fmap_energy(C_12: jax.Array, problem: FmapProblem, weights: FmapWeights) -> jax.Array:
    """The energy E(C) of the module docstring (scalar)."""
    wd, wq = _weights_vectors(problem, weights)
    ops1 = jnp.concatenate([problem.X, problem.O1])
    ops2 = jnp.concatenate([problem.Y, problem.O2])
    return (
        descriptor_term_weighted(C_12, problem.F, problem.G, wd)
        + weights.lap * laplacian_term(C_12, problem.mask)
        + commutator_term(C_12, ops1, ops2, wq)
    )


def _parts(problem: FmapProblem, weights: FmapWeights):
    """Precomputed pieces of H and B."""
    wd, wq = _weights_vectors(problem, weights)
    X = jnp.concatenate([problem.X, problem.O1])
    Y = jnp.concatenate([problem.Y, problem.O2])
    A = (problem.F * wd) @ problem.F.T + jnp.einsum("q,qab,qcb->ac", wq, X, X)
    Syy = jnp.einsum("q,qba,qbc->ac", wq, Y, Y)
    lapM = weights.lap * problem.mask
    B = (problem.G * wd) @ problem.F.T
    return A, Syy, lapM, X, Y, wq, B


def _matvec(parts, C):
    A, Syy, lapM, X, Y, wq, _ = parts
    YC = jnp.einsum("qab,bc->qac", Y, C)
    CX = jnp.einsum("ab,qbc->qac", C, X)
    cross = jnp.einsum("q,qac,qdc->ad", wq, YC, X) + jnp.einsum("q,qba,qbd->ad", wq, Y, CX)
    return C @ A + Syy @ C + lapM * C - cross


def _free_mask(problem: FmapProblem):
    k2, k1 = problem.mask.shape
    free = jnp.ones((k2, k1), problem.F.dtype)
    return free if problem.c0 is None else free.at[:, 0].set(0.0)


def _fixed_part(problem: FmapProblem):
    k2, k1 = problem.mask.shape
    C0 = jnp.zeros((k2, k1), problem.F.dtype)
    return C0 if problem.c0 is None else C0.at[:, 0].set(problem.c0)


def _row_block_inverses(parts, free):
    """Inverses of the diagonal (row) blocks of H restricted to the free entries,
    (k2, k1, k1): block i = A + (S_y)_ii I + diag(w M_i) - sum_q w_q (Y_q)_ii (X_q + X_q^T)."""
    A, Syy, lapM, X, Y, wq, _ = parts
    k2, k1 = lapM.shape
    eye = jnp.eye(k1, dtype=A.dtype)
    diagY = jnp.einsum("qii->qi", Y)  # (q, k2)
    blocks = (
        A[None]
        + jnp.diagonal(Syy)[:, None, None] * eye
        + lapM[:, :, None] * eye
        - jnp.einsum("qi,qab->iab", wq[:, None] * diagY, X + jnp.swapaxes(X, 1, 2))
    )
    # pin fixed unknowns: identity rows/columns keep the blocks invertible
    pin = (1.0 - free)[:, :, None]  # (k2, k1, 1), 1 on fixed entries
    keep = free[:, :, None] * free[:, None, :]
    blocks = blocks * keep + pin * eye
    return jnp.linalg.inv(blocks)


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


def _dense_matrix(parts):
    """H in the row-major Kronecker form, (k2 k1, k2 k1); only for small maps."""
    A, Syy, lapM, X, Y, wq, _ = parts
    k2, k1 = lapM.shape
    n = k1 * k2
    H = jnp.kron(jnp.eye(k2, dtype=A.dtype), A.T) + jnp.kron(Syy, jnp.eye(k1, dtype=A.dtype))
    H = H + jnp.diag(lapM.ravel())
    cross = jnp.einsum("q,qia,qjb->ijab", wq, Y, X) + jnp.einsum("q,qai,qbj->ijab", wq, Y, X)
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
    rhs = free * (parts[-1] - _matvec(parts, C0))

    def restricted(C):
        return free * _matvec(parts, free * C)

    if method == "dense":
        H = _dense_matrix(parts)
        f = free.ravel()
        H = H * f[:, None] * f[None, :] + jnp.diag(1.0 - f)
        X = jnp.linalg.solve(H, rhs.ravel()).reshape(k2, k1)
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
