"""Product-preserving function transfer: the extended basis and its transfer matrix
(device: pure jax.numpy; the lasso uses jaxopt, and only here).

Thesis ch. 3; Nogneng, Melzi, Rodolà, Castellani, Bronstein & Ovsjanikov, "Improved
functional mappings via product preservation", Eurographics 2018.

A functional map that comes from a point map preserves pointwise products,
``C(f h) = C(f) C(h)``. A basis of k functions ``Phi = (phi_0 = const, phi_1 .. phi_{k-1})``
is extended with the symmetric products,

    B = (phi_0 .. phi_{k-1}, phi_l phi_m for 1 <= l <= m <= k-1),  K = k + k (k - 1) / 2

columns (products with phi_0 are multiples of basis functions and are left out). The image
of ``phi_l phi_m`` is ``psi_l psi_m`` with ``Psi = Phi2 C_12``; expanding it in the extended
basis of shape 2 gives the extended map ``C~`` (K2, K1) of `extended_fmap` (lemma 3.4.2):

    C~ = [[C, R(C)], [0, C' (x) C']],   C' = C[1:, 1:],

where ``C' (x) C'`` is the Kronecker product restricted to symmetric products and ``R(C)``
holds the terms of ``psi_l psi_m`` that involve the constant function. A function is fitted
as ``f1 ~ B1 a`` and transferred as ``f2 = B2 C~ a``. The thesis writes both orders
``(l, m)`` and ``(m, l)``; the duplicate columns carry nothing (tests/test_transfer.py shows
the same transfer).

Index convention: ``k`` counts every basis function, the constant included (the library's
``C_12`` is (k2, k1) in these units); the thesis' ``k1`` (non-constant functions) is our
``k1 - 1``.

The constant function: ``phi_0 phi_i = c phi_i`` with ``c = phi_0``'s value, which holds on
a connected mesh (one zero eigenvalue). On a mesh with several components phi_0 is
piecewise constant and the products with it are not in the basis.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.spectral.basis import Basis

__all__ = [
    "ExtendedBasis",
    "ProductApproach",
    "extended_basis",
    "extended_size",
    "product_pairs",
    "extended_fmap",
    "product_expand",
    "product_coefficients",
    "product_uncertainty",
    "product_transfer",
    "canonical_coefficients",
    "heat_embedding",
]

ProductApproach = Literal["uncertainty", "svd", "ridge", "lasso"]

DEFAULT_CUT = 1e-3  # approach B: singular values under 0.1% of the largest are dropped
DEFAULT_GAMMA = 1.0  # "uncertainty": weight of the estimated transfer error
DEFAULT_FLOOR = 0.02  # "uncertainty": least error assumed for a basis function's image
_NUMERICAL_RIDGE = 1e-6  # "uncertainty": relative ridge that keeps the solve regular
LASSO_MAXITER = 2000
LASSO_TOL = 1e-9


def product_pairs(k: int) -> tuple[np.ndarray, np.ndarray]:
    """The basis indices ``(l, m)`` of the product columns of the extended basis of ``k``
    functions: column ``k + j`` of `ExtendedBasis.functions` is ``phi_l[j] * phi_m[j]``.

    Host NumPy (static under jit): all pairs ``1 <= l <= m <= k - 1``, row-major, so
    ``K = k + len(l)`` (`extended_size`).

    Returns:
        l, m: (k (k - 1) / 2,) int arrays.

    Example:
        >>> l, m = product_pairs(4)
        >>> list(zip(l.tolist(), m.tolist()))
        [(1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3)]
    """
    l, m = np.triu_indices(k - 1)
    return l + 1, m + 1


def extended_size(k: int) -> int:
    """Number of columns K = k + k (k - 1) / 2 of the extended basis of k functions."""
    return k + k * (k - 1) // 2


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ExtendedBasis:
    """The extended basis of one shape, its Gram matrix and (optionally) the SVD of
    ``sqrt(A) B``.

    Computed once per shape (`extended_basis`) and reused for any number of functions.

    Attributes:
        functions: (n, K) the columns of B: k basis functions, then the products
            ``phi_l phi_m``, 1 <= l <= m <= k-1, in row-major order.
        mass: (n,) lumped vertex areas (0 on padded vertices).
        gram: (K, K) ``B^T A B``.
        const: scalar, the value of the constant basis function ``phi_0``.
        V: (K, K) right singular vectors of ``sqrt(A) B`` (columns), singular values
            descending; None unless built with ``decompose=True``.
        s: (K,) singular values of ``sqrt(A) B``, descending (units: sqrt(area) x the
            functions' units); None unless built with ``decompose=True``.
    """

    functions: jax.Array
    mass: jax.Array
    gram: jax.Array
    const: jax.Array
    V: jax.Array | None = None
    s: jax.Array | None = None

    @property
    def k(self) -> int:
        K = self.functions.shape[-1]
        return int(round((np.sqrt(1 + 8 * K) - 1) / 2))

    @property
    def K(self) -> int:
        return int(self.functions.shape[-1])

    def require_svd(self, what: str) -> tuple[jax.Array, jax.Array]:
        """The SVD ``(V, s)``; raise ValueError naming ``what`` when it was not computed."""
        if self.V is None or self.s is None:
            raise ValueError(
                f"{what} needs the SVD of the extended basis: build it with extended_basis(basis, k, decompose=True)"
            )
        return self.V, self.s


def product_expand(u: jax.Array, v: jax.Array, const: jax.Array) -> jax.Array:
    """Coefficients in the extended basis of the product of two functions of the basis.

    For ``u, v`` (k,) or (k, q), coefficients in ``(phi_0 .. phi_{k-1})`` with ``phi_0 =
    const``, returns the (K,) or (K, q) coefficients of ``(Phi u) (Phi v)`` in B: exact, the
    expansion behind lemma 3.4.2.
    """
    k = u.shape[0]
    i, j = product_pairs(k)
    lin = const * (u[0] * v + v[0] * u)
    lin = lin.at[0].multiply(0.5)  # phi_0 phi_0 = const phi_0, counted once
    off_diagonal = (i != j).reshape((-1,) + (1,) * (u.ndim - 1))  # l < m: both orders
    quad = u[i] * v[j] + off_diagonal * (u[j] * v[i])
    return jnp.concatenate([lin, quad], axis=0)


@partial(jax.jit, static_argnames=("k", "decompose"))
def extended_basis(basis: Basis, k: int, decompose: bool = False) -> ExtendedBasis:
    """The extended basis of the first k basis functions, its Gram matrix ``B^T A B``
    (n K^2 flops) and, with ``decompose``, the SVD of ``sqrt(A) B``.

    The SVD is taken from the Gram matrix, ``B^T A B = V S^2 V^T`` (one symmetric
    eigensolve of K x K, the bulk of the cost (measured: bench/RESULTS.md, Speed and memory),
    which is why it is optional: the default ``"uncertainty"`` coefficients need only
    the Gram matrix; approach B, ridge, lasso, canonical coefficients and `heat_p2p` need the
    SVD). Singular values below ``sqrt(eps) s_1`` of the basis' dtype are not resolved:
    1.5e-8 in float64 (the bases of `compute_basis`), 3.5e-4 in float32, where the 0.1% cut
    of approach B would be marginal.

    Args:
        basis: a basis with at least k functions, the first constant (a connected mesh).
        k: number of basis functions (static), the constant included.
        decompose: also compute the SVD (static).

    Returns:
        `ExtendedBasis` with K = k + k (k - 1) / 2 columns. Memory: the (n, K) functions
        and one (n, K) temporary: n K 8 bytes each in float64, e.g. 184 MB at k = 40,
        n = 28k (bench/RESULTS.md measures the peak).

    Example:
        >>> ext1 = extended_basis(basis1, 30)   # doctest: +SKIP
        >>> ext1.K  # doctest: +SKIP
        465
    """
    if not 1 < k <= basis.k:
        raise ValueError(f"the extended basis needs 2 <= k <= {basis.k} basis functions, got k={k}")
    phi = basis.evecs[:, :k]
    l, m = product_pairs(k)
    B = jnp.concatenate([phi, phi[:, l] * phi[:, m]], axis=1)
    gram = B.T @ (basis.mass[:, None] * B)
    const = jnp.sum(basis.mass * phi[:, 0]) / jnp.sum(basis.mass)
    if not decompose:
        return ExtendedBasis(functions=B, mass=basis.mass, gram=gram, const=const)
    w, V = jnp.linalg.eigh(gram)
    w, V = w[::-1], V[:, ::-1]
    return ExtendedBasis(functions=B, mass=basis.mass, gram=gram, const=const, V=V, s=jnp.sqrt(jnp.clip(w, 0.0)))


@jax.jit
def extended_fmap(C_12: jax.Array, const2: jax.Array) -> jax.Array:
    """The extended transfer matrix ``C~`` (K2, K1) of a functional map (lemma 3.4.2).

    Column j of ``C~`` holds the coefficients in B2 of the image of the j-th column of B1:
    ``C e_j`` for a basis function, the expansion of ``psi_l psi_m`` for a product
    (``Psi = Phi2 C``), exactly, with no Python loop over basis pairs.

    Args:
        C_12: (k2, k1) functional map.
        const2: value of the constant basis function of shape 2 (`ExtendedBasis.const`).

    Returns:
        (K2, K1) with K = k + k (k - 1) / 2.
    """
    k2, k1 = C_12.shape
    l, m = product_pairs(k1)
    products = product_expand(C_12[:, l], C_12[:, m], const2)  # (K2, P1)
    linear = jnp.concatenate([C_12, jnp.zeros((extended_size(k2) - k2, k1), C_12.dtype)], axis=0)
    return jnp.concatenate([linear, products], axis=1)


def _lasso(ext: ExtendedBasis, b: jax.Array, eps: float) -> jax.Array:
    """argmin_a ||sqrt(A) (B a - f)||^2 + lam ||a||_1 by accelerated proximal gradient
    (jaxopt), all columns at once; ``lam = eps lam_max`` per column, ``lam_max =
    2 ||B^T A f||_inf`` (the smallest weight with a = 0)."""
    from jaxopt import ProximalGradient
    from jaxopt.prox import prox_lasso

    _, s = ext.require_svd("the lasso")
    # scaled by the Lipschitz constant s_1^2 of the gradient, so that the step is 1
    G = ext.gram / s[0] ** 2
    b = b / s[0] ** 2

    def fun(a, _):  # half the data term, constant dropped; its gradient is G a - b
        return 0.5 * jnp.sum(a * (G @ a)) - jnp.sum(a * b)

    l1 = jnp.broadcast_to(eps * jnp.max(jnp.abs(b), axis=0, keepdims=True), b.shape)
    solver = ProximalGradient(
        fun=fun, prox=prox_lasso, stepsize=1.0, maxiter=LASSO_MAXITER, tol=LASSO_TOL, acceleration=True, jit=True
    )
    return solver.run(jnp.zeros_like(b), hyperparams_prox=l1, _=None).params


def product_uncertainty(C_12: jax.Array, gamma: float = DEFAULT_GAMMA, floor: float = DEFAULT_FLOOR) -> jax.Array:
    """Estimated squared transfer error of each extended-basis column under C_12 (K1,).

    No ground truth is used. For a map that comes from a point map (``C = Phi2^+ Pi Phi1``)
    of an area-preserving correspondence, ``psi_l = Phi2 C e_l`` is the projection of
    ``phi_l o T`` (norm 1 on unit-area shapes), so ``d_l = 1 - ||C e_l||^2`` is the energy
    its image lost (at least ``floor``, for errors that keep the norm: a computed map is
    never exact). The image of a product is wrong by ``psi_l r_m + r_l psi_m + r_l r_m``
    (``r = phi o T - psi``), of squared norm about ``n_l d_m + n_m d_l + d_l d_m`` with
    ``n_l = ||C e_l||^2`` (errors uncorrelated with the functions). Basis functions get 0:
    their coefficients are those of standard transfer.

    Args:
        C_12: (k2, k1) functional map.
        gamma: scale of the estimate (1: the estimate as it is).
        floor: least ``d_l``.

    Returns:
        (K1,) non-negative weights, K1 = k1 + k1 (k1 - 1) / 2.
    """
    k1 = C_12.shape[1]
    n = jnp.sum(C_12**2, axis=0)
    d = jnp.clip(1.0 - n, floor)
    l, m = product_pairs(k1)
    w = n[l] * d[m] + n[m] * d[l] + d[l] * d[m]
    return gamma * jnp.concatenate([jnp.zeros(k1, C_12.dtype), w])


@partial(jax.jit, static_argnames=("approach",))
def product_coefficients(
    ext: ExtendedBasis,
    f: jax.Array,
    approach: ProductApproach = "svd",
    cut: float = DEFAULT_CUT,
    eps: float = 1e-3,
    C_12: jax.Array | None = None,
    gamma: float = DEFAULT_GAMMA,
    floor: float = DEFAULT_FLOOR,
) -> jax.Array:
    """Coefficients ``a`` with ``f ~ B a`` in the extended basis (B is not full rank).

    Approaches:
        ``"uncertainty"`` (jfmaps' default, beyond the thesis; needs ``C_12``): the fit
        that minimises the source approximation error plus the estimated transfer error,
        ``||sqrt(A)(B a - f)||^2 + sum_j w_j a_j^2`` with ``w = product_uncertainty(C_12,
        gamma, floor)`` (+ a ridge of 1e-6 times the Gram's largest diagonal entry):
        products whose images the map cannot carry are not used, so a square or computed
        map degrades to standard transfer instead of amplifying its errors (measured in bench/RESULTS.md);
    thesis section 3.5:
        ``"svd"`` (approach B, default): ``a = V S^+ U^T sqrt(A) f`` with the singular values
        below ``cut`` times the largest set to zero (the thesis: 0.1%);
        ``"ridge"`` (approach A, p = 2): ``argmin ||sqrt(A)(B a - f)||^2 + lam ||a||^2`` in
        closed form, ``lam = eps s_1^2`` (relative to the largest singular value, so scale
        free);
        ``"lasso"`` (approach A, p = 1): the same with ``lam ||a||_1``, ``lam = eps lam_max``
        where ``lam_max = 2 ||B^T A f||_inf`` is the weight from which a = 0; accelerated
        proximal gradient (jaxopt), at most 2,000 iterations, tolerance 1e-9 on the step.

    Args:
        ext: the extended basis of the shape f lives on.
        f: (n,) or (n, q) functions.
        approach: see above (static).
        cut: relative singular value cut of ``"svd"``.
        eps: relative weight of ``"ridge"`` / ``"lasso"``.

    Returns:
        (K,) or (K, q) coefficients. Linear in f (svd, ridge); differentiable in f.
    """
    vec = f.ndim == 1
    F = f[:, None] if vec else f
    b = ext.functions.T @ (ext.mass[:, None] * F)  # B^T A f = V S U^T sqrt(A) f
    if approach == "uncertainty":
        if C_12 is None:
            raise ValueError("approach='uncertainty' needs the map C_12")
        w = product_uncertainty(C_12, gamma, floor) + _NUMERICAL_RIDGE * jnp.max(jnp.diag(ext.gram))
        a = jnp.linalg.solve(ext.gram + jnp.diag(w), b)
        return a[:, 0] if vec else a
    if approach not in ("svd", "ridge", "lasso"):
        raise ValueError(f"approach must be 'uncertainty', 'svd', 'ridge' or 'lasso', got {approach!r}")
    V, s = ext.require_svd(f"approach={approach!r}")
    s2 = s**2
    if approach == "svd":
        inv = jnp.where(s > cut * s[0], 1.0 / jnp.where(s2 > 0, s2, 1.0), 0.0)
        a = V @ (inv[:, None] * (V.T @ b))
    elif approach == "ridge":
        a = V @ ((V.T @ b) / (s2 + eps * s2[0])[:, None])
    else:
        a = _lasso(ext, b, eps)
    return a[:, 0] if vec else a


@partial(jax.jit, static_argnames=("approach",))
def product_transfer(
    C_12: jax.Array,
    ext1: ExtendedBasis,
    ext2: ExtendedBasis,
    f: jax.Array,
    approach: ProductApproach = "uncertainty",
    cut: float = DEFAULT_CUT,
    eps: float = 1e-3,
    gamma: float = DEFAULT_GAMMA,
    floor: float = DEFAULT_FLOOR,
) -> jax.Array:
    """Product-preserving transfer ``f2 = B2 C~ a`` of functions on shape 1 (thesis ch. 3).

    Args:
        C_12: (k2, k1) functional map, with ``ext1.k == k1`` and ``ext2.k == k2``.
        ext1, ext2: extended bases of the two shapes (`extended_basis`).
        f: (n1,) or (n1, q) functions on shape 1.
        approach, cut, eps, gamma, floor: how the coefficients are fitted
            (`product_coefficients`; default ``"uncertainty"``, thesis: ``"svd"``).

    Returns:
        (n2,) or (n2, q) transferred functions. Differentiable in C_12 and f.

    Example:
        >>> ext1, ext2 = extended_basis(basis1, 30), extended_basis(basis2, 40)  # doctest: +SKIP
        >>> g = product_transfer(C_12, ext1, ext2, f)  # C_12 (40, 30)  # doctest: +SKIP
    """
    k2, k1 = C_12.shape
    if (ext1.k, ext2.k) != (k1, k2):
        raise ValueError(
            f"C_12 is {C_12.shape} but the extended bases have k = {ext2.k} (target) and "
            f"{ext1.k} (source); build them with k2 = {k2} and k1 = {k1}"
        )
    a = product_coefficients(ext1, f, approach, cut, eps, C_12, gamma, floor)
    return ext2.functions @ (extended_fmap(C_12, ext2.const) @ a)


def canonical_coefficients(ext: ExtendedBasis, a: jax.Array) -> jax.Array:
    """Canonical coefficients ``S V^T a`` (K,) or (K, q): their Euclidean distance is the
    area-weighted L2 distance of the functions ``B a`` (``||B a||_A^2 = a^T V S^2 V^T a``).
    Needs the SVD (``extended_basis(..., decompose=True)``)."""
    V, s = ext.require_svd("canonical coefficients")
    return s.reshape((-1,) + (1,) * (a.ndim - 1)) * (V.T @ a)


def heat_embedding(basis: Basis, k: int, t: float, C_12: jax.Array | None = None) -> jax.Array:
    """Heat-kernel coefficients of every vertex, ``h(x) = e^{-t Lambda} Phi[x]`` (k, n),
    mapped by ``C_12`` (k2, k) when given: the coefficients of ``k_t(x, .)`` (or its image).

    ``t`` is in the units of 1 / eigenvalue (area units on a unit-area mesh)."""
    h = jnp.exp(-t * basis.evals[:k])[:, None] * basis.evecs[:, :k].T
    return h if C_12 is None else C_12 @ h
