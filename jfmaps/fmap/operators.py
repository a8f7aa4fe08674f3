"""Reduced operators of the map energy: multiplication (descriptor commutativity) and
orientation operators (device: pure jax.numpy, differentiable in the descriptors).

Multiplication operator of a function f on a shape with basis Phi (Nogneng & Ovsjanikov,
EG 2017; thesis eq. 2.1): ``X_f = Phi^+ Diag(f) Phi = Phi^T Diag(A f) Phi`` (k x k,
symmetric). A map that comes from a point map commutes with them: ``C X_f = Y_g C``.

Orientation operator (Ren, Poulenard, Wonka & Ovsjanikov, "Continuous and
orientation-preserving correspondences via functional maps", SIGGRAPH Asia 2018):
``O_f = Phi^+ (h -> <n x grad f, grad h>) Phi``. An orientation-preserving map satisfies
``C O_f = O_g C``; a reversing one ``C O_f = -O_g C``. Gradients are per face (piecewise
linear functions), and the per-vertex value is the area-weighted average of the adjacent
faces, so ``O_f[i, j] = sum_faces area * mean_corners(phi_i) * <n x grad f, grad phi_j>``.

Both are linear in the function, so the commutativity energy of p descriptor pairs
``sum_p ||C X(f_p) - Y(g_p) C||^2`` only depends on the span of the stacked pairs
``h_p = (f_p, g_p)``: `compress_descriptor_pairs` replaces them by orthogonal
combinations ordered by mass norm and says how many are numerically nonzero (WKS
descriptors are smooth and highly correlated: 100 of a FAUST pair have 24 above 1e-12 of
the largest). The operator builders then skip the negligible ones in chunks of
`OP_CHUNK`, and so does the solver.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jfmaps.spectral.basis import Basis

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "COMPRESS_RTOL",
    "OP_CHUNK",
    "BLOCKED_MIN_VERTICES",
    "FaceGeometry",
    "compress_descriptor_pairs",
    "multiplication_operators",
    "orientation_operators",
]

OP_CHUNK = 4  # operators built and applied together; chunks past the numerical rank are skipped
# (4 rather than 8: faster fits with 20 WKS at k = 50 and 100 in float32, measured A/B)
_CHUNK_ELEMENTS = 1 << 20  # cap on the (n, chunk, k) intermediate of one chunk (8 MiB in float64)
# meshes with more vertices build their operators in blocks of rows (`_row_blocked`): the
# default recipe's maps on smaller meshes are those of the chunk-of-descriptors build
BLOCKED_MIN_VERTICES = 60_000
_BLOCK_ELEMENTS = 1 << 24  # cap on a row block's (rows, p, k) products (128 MiB in float64)
# relative eigenvalue of the pairs' Gram matrix below which a combination is dropped:
# measured on the FAUST 5k pair tr_reg_080 -> 085 (20 and 100 WKS, k = 50 and 100), the
# minimum energy then moves by < 1e-15 (float64) / < 2e-8 (float32) relative
COMPRESS_RTOL = {"float64": 1e-12, "float32": 1e-6}


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FaceGeometry:
    """Per-face geometry for gradients (built on the host by `jfmaps.fmap.geometry`).

    Attributes:
        faces: (m, 3) int vertex indices.
        areas: (m,) face areas (0 on padded faces).
        normals: (m, 3) unit normals.
        grad_bary: (m, 3, 3) gradient of the barycentric (hat) function of each corner,
            ``grad_bary[f, c]`` in R^3, units 1 / length.
    """

    faces: jax.Array | np.ndarray
    areas: jax.Array | np.ndarray
    normals: jax.Array | np.ndarray
    grad_bary: jax.Array | np.ndarray


def compress_descriptor_pairs(
    f1: jax.Array, mass1: jax.Array, f2: jax.Array, mass2: jax.Array, rtol: float | None = None
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Orthogonal combinations of descriptor pairs with the same commutativity energy.

    With ``H = [f1; f2]`` (the pairs stacked, mass inner product) and V the eigenvectors of
    its Gram matrix ``f1^T A1 f1 + f2^T A2 f2`` (p, p) by decreasing eigenvalue, the columns
    ``f1 V``, ``f2 V`` satisfy ``sum_r ||C X(f1 V_r) - Y(f2 V_r) C||^2 = sum_p ||C X(f1_p) -
    Y(f2_p) C||^2`` for every C (and likewise for the orientation operators), since
    ``H V V^T H^T = H H^T``. Combinations whose eigenvalue is below ``rtol`` times the
    largest carry (almost) nothing: the returned count of the others lets the operator
    builders and `jfmaps.fmap.solve_fmap` skip them. V is held constant under
    differentiation: at the pairs themselves the energy and its derivatives in them are
    unchanged to first order (``H V V^T = H``), and no derivative of an eigendecomposition
    with near-equal eigenvalues is taken. The descriptor term keeps the original columns.

    Args:
        f1: (n1, p) descriptors on shape 1; mass1 (n1,) its lumped mass.
        f2: (n2, p) the corresponding descriptors on shape 2; mass2 (n2,).
        rtol: relative eigenvalue threshold; default `COMPRESS_RTOL` of the dtype.

    Returns:
        f1 V (n1, p), f2 V (n2, p) and the number of leading columns above the threshold
        (int32 scalar; the slots after it are negligible).

    Example:
        >>> g1, g2, n = compress_descriptor_pairs(d1, b1.mass, d2, b2.mass)  # doctest: +SKIP
        >>> X = multiplication_operators(b1, g1, n_active=n)  # doctest: +SKIP
    """
    if rtol is None:
        rtol = COMPRESS_RTOL["float64" if f1.dtype == jnp.float64 else "float32"]
    gram = f1.T @ (mass1[:, None] * f1) + f2.T @ (mass2[:, None] * f2)
    lam, V = jnp.linalg.eigh(jax.lax.stop_gradient(gram))
    lam, V = lam[::-1], V[:, ::-1]
    n_active = jnp.sum(lam > rtol * lam[0]).astype(jnp.int32)
    return f1 @ V, f2 @ V, n_active


def _chunked_operators(build, f: jax.Array, k: int, n_active: jax.Array | None, rows: int) -> jax.Array:
    """``build(fc)`` (c, k, k) for chunks fc (n, c) of the columns of f (n, p), stacked to
    (p, k, k); ``rows`` x c x k is the size of a chunk's intermediate, which sets c:
    `OP_CHUNK` when skipping (chunks that start at or after ``n_active`` are zeros, not
    built), else all columns that fit `_CHUNK_ELEMENTS`."""
    n, p = f.shape
    fit = max(1, _CHUNK_ELEMENTS // max(1, rows * k))
    chunk = min(OP_CHUNK, fit) if n_active is not None else min(p, fit)
    if n_active is None and p <= chunk:
        return build(f)
    n_chunks = -(-p // chunk)
    fc = jnp.pad(f, ((0, 0), (0, n_chunks * chunk - p))).reshape(n, n_chunks, chunk).transpose(1, 0, 2)
    if n_active is None:
        ops = jax.lax.map(build, fc)
    else:
        zeros = jnp.zeros((chunk, k, k), f.dtype)

        def one(args):
            i, block = args
            return jax.lax.cond(i * chunk < n_active, build, lambda _: zeros, block)

        ops = jax.lax.map(one, (jnp.arange(n_chunks), fc))
    return ops.reshape(n_chunks * chunk, k, k)[:p]


def _row_blocked(block_ops, rows: tuple, p: int, k: int, n_active: jax.Array | None) -> jax.Array:
    """``sum_b block_ops(rows_b)`` (p, k, k) over blocks of the leading axis of the arrays
    ``rows`` (zero-padded), each block small enough for its (block, p, k) products to fit
    `_BLOCK_ELEMENTS`; slots in chunks of `OP_CHUNK` that start at or after ``n_active``
    are zeroed, as `_chunked_operators` leaves them.

    The dense meshes' build: all descriptors at once, one large GEMM per block, instead of
    a pass over all rows per descriptor (which re-reads the (faces, 3, k) gradients once
    per descriptor)."""
    n = rows[0].shape[0]
    per = max(1, _BLOCK_ELEMENTS // (p * k))
    n_blocks = -(-n // per)
    blocks = tuple(
        jnp.pad(x, [(0, n_blocks * per - n)] + [(0, 0)] * (x.ndim - 1)).reshape(n_blocks, per, *x.shape[1:])
        for x in rows
    )
    ops = jax.lax.map(lambda b: block_ops(*b), blocks).sum(axis=0)
    if n_active is None:
        return ops
    return jnp.where((jnp.arange(p) // OP_CHUNK * OP_CHUNK < n_active)[:, None, None], ops, 0.0)


def multiplication_operators(basis: Basis, f: jax.Array, n_active: jax.Array | None = None) -> jax.Array:
    """Operators ``X_p = Phi^T Diag(A f_p) Phi`` for each column of f, (p, k, k).

    Built a chunk of descriptors at a time as one GEMM (an (n, chunk, k) intermediate of
    at most 1M entries, never an n x n array).

    Args:
        basis: (n, k) basis.
        f: (n, p) functions.
        n_active: optional count from `compress_descriptor_pairs`: the chunks of columns
            past it are left zero (not computed).
    """
    n, k = basis.evecs.shape
    weighted = basis.mass[:, None] * f  # (n, p)

    def build(phi, w):  # (b, k), (b, c) -> (c, k, k)
        b, c = w.shape
        prod = phi.T @ (w[:, :, None] * phi[:, None, :]).reshape(b, c * k)
        return prod.reshape(k, c, k).transpose(1, 0, 2)

    if n > BLOCKED_MIN_VERTICES:
        return _row_blocked(build, (basis.evecs, weighted), f.shape[1], k, n_active)
    return _chunked_operators(partial(build, basis.evecs), weighted, k, n_active, rows=n)


def orientation_operators(
    geom: FaceGeometry,
    basis: Basis,
    f: jax.Array,
    *,
    reversing: bool = False,
    n_active: jax.Array | None = None,
) -> jax.Array:
    """Orientation operators ``O_p`` of each column of f, (p, k, k); negated when
    ``reversing`` (so that the energy is always ``||C O1 - O2 C||^2``).

    Args:
        geom: per-face geometry of the shape.
        basis: (n, k) basis of the same shape.
        f: (n, p) functions (descriptors).
        reversing: build the operators for orientation-reversing maps (on shape 2).
        n_active: optional count from `compress_descriptor_pairs` (as in
            `multiplication_operators`).
    """
    n, k = basis.evecs.shape
    if n > BLOCKED_MIN_VERTICES:
        ops = _row_blocked(
            partial(_orientation_block, basis.evecs, f),
            (geom.faces, geom.areas, geom.normals, geom.grad_bary),
            f.shape[1],
            k,
            n_active,
        )
        return -ops if reversing else ops
    corners = basis.evecs[geom.faces]  # (m, 3, k)
    grad_phi = jnp.einsum("mcd,mck->mdk", geom.grad_bary, corners)  # (m, 3, k)
    phi_face = jnp.mean(corners, axis=1) * geom.areas[:, None]  # (m, k), area-weighted

    def one(fp):
        grad_f = jnp.einsum("mcd,mc->md", geom.grad_bary, fp[geom.faces])  # (m, 3)
        rot = jnp.cross(geom.normals, grad_f)
        s = jnp.einsum("md,mdk->mk", rot, grad_phi)  # (m, k)
        return phi_face.T @ s

    ops = _chunked_operators(jax.vmap(one, in_axes=1), f, k, n_active, rows=geom.faces.shape[0])
    return -ops if reversing else ops


def _orientation_block(evecs, f, faces, areas, normals, grad_bary):
    """A block of b faces' share of all orientation operators, (p, k, k), with the
    descriptors f (n, p) at once: ``<n x grad f_p, grad phi_j> = <grad f_p, grad phi_j x
    n>``, so ``O_p = phi_face^T S_p`` with ``S[:, p, j] = sum_d grad f_p[:, d] (grad phi_j
    x n)[:, d]``, (b, p, k), and one GEMM (k, b) x (b, p k)."""
    corners = evecs[faces]  # (b, 3, k)
    grad_phi = jnp.sum(grad_bary[:, :, :, None] * corners[:, :, None, :], axis=1)  # (b, 3, k)
    turned = jnp.cross(grad_phi, normals[:, :, None], axis=1)  # (b, 3, k): grad phi_j x n
    grad_f = jnp.sum(grad_bary[:, :, :, None] * f[faces][:, :, None, :], axis=1)  # (b, 3, p)
    S = jnp.sum(grad_f[:, :, :, None] * turned[:, :, None, :], axis=1)  # (b, p, k)
    phi_face = jnp.mean(corners, axis=1) * areas[:, None]  # (b, k), area-weighted
    b, p, k = S.shape
    return (phi_face.T @ S.reshape(b, p * k)).reshape(k, p, k).transpose(1, 0, 2)
