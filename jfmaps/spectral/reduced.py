"""Dense meshes (host-only, NumPy/SciPy, float64): a reduced Laplace-Beltrami eigenbasis
and the vertex cells of the coarse-to-fine point map (`jfmaps.matching.convert.fmap_to_p2p_cells`).

The eigenproblem ``W phi = lambda A phi`` is solved in the span of m << n locally
supported functions, as in Nasikun, Brandt & Hildebrandt, "Fast approximation of
Laplace-Beltrami eigenproblems" (SGP 2018), in the partition-of-unity form used by Magnet &
Ovsjanikov, "Scalable and efficient functional map computations on dense meshes"
(EG 2023):

1. m farthest-point samples s_j of the vertices (Euclidean, `farthest_samples`);
2. ``U`` (n, m) sparse, ``U_ij = chi(|x_i - s_j| / rho) / sum_l chi(|x_i - s_l| / rho)``
   with the compactly supported ``chi(t) = 1 - 3 t^2 + 2 t^3`` on [0, 1) (C^1, zero from
   t = 1): a partition of unity, each row summing to 1, so constants are in the span;
3. the reduced pencil ``(U^T W U, U^T A U)``, m x m sparse, and its first k eigenpairs
   ``(lambda, x)`` (shift-invert Lanczos);
4. the prolonged eigenvectors ``phi = U x``;
5. one step of inverse iteration on the full mesh with a Rayleigh-Ritz projection
   (`refine_eigenpairs`): ``Y = (W - sigma A)^-1 A Phi`` by a sparse Cholesky
   factorisation (CHOLMOD through cholespy), then the k lowest Ritz pairs of the pencil
   in the span of ``[Phi, Y]``. The partition of unity alone leaves eigenvalue errors of
   1.5% (median over the first 100 on the 28k TOSCA cat, 7% at most) and mixes
   neighbouring eigenvectors; the step removes most of it (0.02% median) for the price
   of one factorisation and k + `REFINE_EXTRA` solves (bench/RESULTS.md, "Dense meshes").

Every basis above is in the span of functions on the full mesh, so ``Phi^T A Phi = I``
holds under the full lumped mass (up to round-off), and each eigenvalue is the Rayleigh
quotient of its vector: by Courant-Fischer an upper bound of the exact eigenvalue of the
same index.

The radius is ``rho = RADIUS_RATIO * sqrt(area / (pi m))`` (the radius of a disk of the
area per sample, times 3, as in Magnet & Ovsjanikov), raised where needed so that every
vertex lies within the support of some sample (at least 1.5 times the farthest distance
of a vertex to its nearest sample). Distances are Euclidean, not geodesic: where two
parts of a surface come closer than rho (fingers, touching legs), their functions bleed
across the gap; more samples shrink rho.

`vertex_cells` groups the vertices in cells of equal size by median bisection (a 3D
KD-tree's leaves) for the coarse-to-fine point-map search.
"""

from __future__ import annotations

import threading

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.spatial import cKDTree

from jfmaps.mesh.sampling import farthest_samples

DEFAULT_SAMPLES = 2_000  # samples of the reduced basis by default (bench/RESULTS.md, "Dense meshes")


RADIUS_RATIO = 3.0  # support radius in units of sqrt(area per sample / pi)


_COVER_MARGIN = 1.5  # rho >= this times the largest vertex-to-nearest-sample distance


_DENSE_MAX_M = 600  # reduced pencils up to this size are solved densely


REFINE_EXTRA = 20  # reduced eigenpairs beyond k that enter the refinement (its top ones converge slower)


_ROW_BLOCK = 16_384  # rows per block of the refinement's projections (one reused buffer)


# bytes of each of the solve's right-hand-side blocks (CHOLMOD copies them in and out): few
# columns at a time, in buffers reused from block to block (fresh memory is the cost here:
# its first touch is slow; measured: bench/RESULTS.md, Dense meshes)
_SOLVE_BYTES = 8 * 2**20


# one factorisation at a time: cholespy holds the GIL while it factorises and solves, so two
# threads (`jfmaps.match` prepares both shapes at once) gain nothing by overlapping them,
# and one factorisation and its temporaries at a time bound the memory (446k vertices)
_REFINE_LOCK = threading.Lock()


_PROJECT_LOCK = threading.Lock()  # the refinement's projections under their BLAS limit (`refine_eigenpairs`)


def _chi(t: np.ndarray) -> np.ndarray:
    """``1 - 3 t^2 + 2 t^3`` on [0, 1): 1 at 0, 0 with zero slope at 1."""
    return 1.0 - t * t * (3.0 - 2.0 * t)


def partition_of_unity(vertices: np.ndarray, area: float, n_samples: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """The locally supported functions of the reduced basis (module docstring).

    Args:
        vertices: (n, 3) float vertex positions (units: length).
        area: total surface area (units: length^2), for the support radius.
        n_samples: m, the number of samples, 1 <= m <= n.

    Returns:
        ``(U, samples)``: U (n, m) CSR float64 with rows summing to 1 and column j
        supported within rho of sample j; samples (m,) int vertex indices
        (`farthest_samples`).

    Raises:
        ValueError: n_samples out of range.

    Example:
        >>> U, samples = partition_of_unity(mesh.vertices, mesh.area, 3000)  # doctest: +SKIP
        >>> U.shape  # doctest: +SKIP
        (445848, 3000)
    """
    v = np.asarray(vertices, dtype=np.float64)
    n = v.shape[0]
    samples = farthest_samples(v, area, n_samples)
    sample_tree = cKDTree(v[samples])
    cover = float(sample_tree.query(v, k=1)[0].max())
    rho = max(RADIUS_RATIO * np.sqrt(area / (np.pi * n_samples)), _COVER_MARGIN * cover)
    # (m, n) distances up to rho; the COO output keeps zero distances (each sample itself)
    D = sample_tree.sparse_distance_matrix(cKDTree(v), rho, output_type="coo_matrix")
    U = sp.csr_matrix((_chi(np.minimum(D.data / rho, 1.0)), (D.col, D.row)), shape=(n, n_samples))
    U = sp.diags(1.0 / np.asarray(U.sum(axis=1)).ravel()) @ U
    return U.tocsr(), samples


def reduced_eigsh(W: sp.spmatrix, A: np.ndarray, U: sp.spmatrix, k: int, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """First k eigenpairs of ``W phi = lambda A phi`` restricted to the span of U's columns.

    Args:
        W: (n, n) sparse stiffness (PSD).
        A: (n,) lumped mass.
        U: (n, m) sparse basis of the subspace (`partition_of_unity`), k <= m.
        k: number of eigenpairs.
        sigma: shift of the shift-invert Lanczos iteration (< 0, so that
            ``U^T (W - sigma A) U`` is positive definite).

    Returns:
        ``(evals, evecs)``: (k,) eigenvalues (unsorted) and (n, k) prolonged
        eigenvectors ``U x``, A-orthonormal.
    """
    Wr = (U.T @ W @ U).tocsc()
    Ar = (U.T @ sp.diags(A) @ U).tocsc()
    m = Wr.shape[0]
    if m <= _DENSE_MAX_M or k >= m - 1:
        evals, x = scipy.linalg.eigh(Wr.toarray(), Ar.toarray(), subset_by_index=(0, k - 1))
    else:
        from threadpoolctl import threadpool_limits

        lu = sla.splu((Wr - sigma * Ar).tocsc())
        op_inv = sla.LinearOperator((m, m), matvec=lu.solve, dtype=np.float64)
        v0 = np.full(m, 1.0 / np.sqrt(m))  # deterministic start vector
        # one BLAS thread: ARPACK's level-2 BLAS calls on m-vectors are too small to share;
        # threaded, they cost several times the CPU time (measured: bench/RESULTS.md, Dense
        # meshes)
        with threadpool_limits(limits=1, user_api="blas"):
            evals, x = sla.eigsh(Wr, k=k, M=Ar, sigma=sigma, which="LM", OPinv=op_inv, v0=v0)
    return evals, np.asarray(U @ x)


def refine_eigenpairs(
    W: sp.spmatrix, A: np.ndarray, evals: np.ndarray, evecs: np.ndarray, k: int, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """One inverse-iteration step with Rayleigh-Ritz for ``W phi = lambda A phi``.

    ``Y = (W - sigma A)^-1 A Phi`` (a sparse Cholesky factorisation of the full n x n
    matrix by CHOLMOD, through cholespy, and p right-hand sides), then the k lowest Ritz
    pairs of the pencil ``(W, A)`` in the span of ``[Phi, Y]`` (dimension up to 2p).
    Components of an approximate eigenvector along eigenvectors of higher eigenvalues
    ``lambda_j`` shrink by ``(lambda_i - sigma) / (lambda_j - sigma)``: the partition of
    unity's errors live at the sample spacing's frequencies, far above the first k.

    The projections use ``Phi^T A Phi = I`` and ``Phi^T W Phi = diag(evals)`` (Ritz
    pairs of a subspace, as `reduced_eigsh` returns) and ``W Y = A Phi + sigma A Y``
    (`_ritz_pairs`): two (p, p) Gram products over blocks of rows, no (n, 2p) array
    and no product with W; Y is made A-orthogonal to Phi in the small projected problem
    (``Y' = Y - Phi C``), where directions of Y within 1e-10 of Phi's span are dropped.

    Args:
        W: (n, n) sparse stiffness (PSD).
        A: (n,) lumped mass.
        evals: (p,) Ritz values of evecs, ascending or not.
        evecs: (n, p) A-orthonormal Ritz vectors, p >= k.
        k: number of refined pairs.
        sigma: shift (< 0, so that ``W - sigma A`` is positive definite).

    Returns:
        ``(evals, evecs)``: (k,) ascending Ritz values and (n, k) A-orthonormal vectors.

    Raises:
        ValueError: the factorisation failed (``W - sigma A`` not positive definite).
    """
    from threadpoolctl import threadpool_limits

    with _REFINE_LOCK:  # (no BLAS limit needed: CHOLMOD runs on cholespy's own BLAS)
        Y = _inverse_iterate(W, A, evecs, sigma)
    # the projections outside the factorisation lock: their BLAS calls release the GIL, so
    # one shape's projections run while the other shape factorises. One BLAS thread:
    # OpenBLAS's threads make the tall (n, p) x (p, k) products several times slower (measured
    # at n = 111,500, p = 120, k = 100); a lock of their own, since
    # threadpoolctl's limits are process-wide and two threads' save-and-restore would
    # otherwise interleave and leave the limit set
    with _PROJECT_LOCK, threadpool_limits(limits=1, user_api="blas"):
        return _ritz_pairs(A, np.asarray(evals, dtype=np.float64), evecs, Y, sigma, k)


def _inverse_iterate(W: sp.spmatrix, A: np.ndarray, X: np.ndarray, sigma: float) -> np.ndarray:
    """``(W - sigma A)^-1 A X`` (n, p) by CHOLMOD's supernodal Cholesky (cholespy)."""
    from cholespy import CholeskySolverD, MatrixType

    n = X.shape[0]
    K = sp.tril(W - sigma * sp.diags(A)).tocsr()  # CHOLMOD reads the lower triangle
    K.sort_indices()
    try:
        chol = CholeskySolverD(n, K.indptr.astype(np.int32), K.indices.astype(np.int32), K.data, MatrixType.CSR)
    except Exception as exc:  # CHOLMOD's own message (not positive definite, out of memory)
        raise ValueError(f"sparse Cholesky factorisation failed: {exc}") from exc
    del K
    Y = np.empty(X.shape)
    cols = max(1, min(X.shape[1], _SOLVE_BYTES // (8 * n)))
    rhs, part = np.empty((n, cols)), np.empty((n, cols))
    for c in range(0, X.shape[1], cols):
        w = min(cols, X.shape[1] - c)
        if w < cols:  # the last, narrower block
            rhs, part = np.empty((n, w)), np.empty((n, w))
        np.multiply(A[:, None], X[:, c : c + w], out=rhs)
        chol.solve(rhs, part)
        Y[:, c : c + w] = part
    return Y


def _ritz_pairs(A, lam, Phi, Y, sigma, k):
    """The k lowest Ritz pairs of ``(W, A)`` in span[Phi, Y] (`refine_eigenpairs`).

    W is not needed: ``(W - sigma A) Y = A Phi`` gives ``W Y = A Phi + sigma A Y``, so
    ``Phi^T W Y = I + sigma C`` and ``Y^T W Y = C^T + sigma Y^T A Y`` with
    ``C = Phi^T A Y``: two Gram products, accumulated over blocks of rows."""
    n, p = Phi.shape
    C, Gyy = np.zeros((p, p)), np.zeros((p, p))
    buf = np.empty((min(n, _ROW_BLOCK), p))
    for s in range(0, n, _ROW_BLOCK):
        rows = slice(s, s + _ROW_BLOCK)
        AY = np.multiply(A[rows, None], Y[rows], out=buf[: Y[rows].shape[0]])
        C += Phi[rows].T @ AY
        Gyy += Y[rows].T @ AY
    Hpy, Hyy = np.eye(p) + sigma * C, C.T + sigma * Gyy
    scale = 1.0 / np.sqrt(np.diag(Gyy))  # unit-mass columns of Y
    C, Hpy = C * scale, Hpy * scale
    Gyy, Hyy = Gyy * np.outer(scale, scale), Hyy * np.outer(scale, scale)
    # Y' = Y - Phi C is A-orthogonal to Phi: its Gram matrix and stiffness blocks
    G2 = Gyy - C.T @ C
    H12 = Hpy - lam[:, None] * C
    H22 = Hyy - C.T @ Hpy - Hpy.T @ C + C.T @ (lam[:, None] * C)
    w, V = np.linalg.eigh((G2 + G2.T) / 2)
    keep = w > 1e-10
    T = V[:, keep] / np.sqrt(w[keep])  # Y' T is A-orthonormal
    H = np.block([[np.diag(lam), H12 @ T], [T.T @ H12.T, T.T @ H22 @ T]])
    theta, Z = scipy.linalg.eigh((H + H.T) / 2, subset_by_index=(0, k - 1))
    X2 = T @ Z[p:]  # coefficients of the unit-mass Y
    X1 = Z[:p] - C @ X2  # and of Phi
    X2 *= scale[:, None]
    out = Phi @ X1
    for s in range(0, n, _ROW_BLOCK):
        rows = slice(s, s + _ROW_BLOCK)
        m = out[rows].shape[0]
        out[rows] += np.matmul(Y[rows], X2, out=buf.reshape(-1)[: m * k].reshape(m, k))
    return theta, out
