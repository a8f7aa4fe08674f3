"""Laplace-Beltrami eigenbases and their on-disk cache (host-only, SciPy, float64)."""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Literal, cast

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from jfmaps.files import atomic_write
from jfmaps.mesh.record import Mesh
from jfmaps.spectral.basis import Basis
from jfmaps.spectral.laplacian import MassType, TriangulationKind, laplacian
from jfmaps.spectral.reduced import DEFAULT_SAMPLES, REFINE_EXTRA, partition_of_unity, reduced_eigsh, refine_eigenpairs

if TYPE_CHECKING:
    import jax
    import numpy.typing as npt

BasisMethod = Literal["exact", "reduced"]


_CACHE_VERSION = "1"


_DENSE_MAX_N = 600


_MMD_MAX_N = 50_000  # minimum-degree column order up to here, COLAMD above (measured)


class BasisError(RuntimeError):
    """The eigensolver failed; the message says what was tried and what to do."""


def default_cache_dir() -> Path:
    """``$JFMAPS_CACHE_DIR``, else ``$XDG_CACHE_HOME/jfmaps``, else ``~/.cache/jfmaps``."""
    env = os.environ.get("JFMAPS_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return Path(xdg) / "jfmaps" if xdg else Path.home() / ".cache" / "jfmaps"


def sign_fix(evecs: np.ndarray) -> np.ndarray:
    """Deterministic eigenvector signs: the entry of largest magnitude is made positive
    (ties go to the lowest vertex index). Applied column-wise, returns a new array."""
    return evecs * _signs(evecs)


def _signs(evecs: np.ndarray) -> np.ndarray:
    """(k,) +-1 of `sign_fix` for an (n, k) array, from each column's largest and smallest
    entries (reductions down the columns, no (n, k) temporary: a fresh (n, k) array of a
    dense mesh costs its page faults; measured: bench/RESULTS.md, Dense meshes); only a column
    whose largest positive and negative magnitudes tie is searched for its first one."""
    hi, lo = evecs.max(axis=0), evecs.min(axis=0)
    signs = np.where(hi >= -lo, 1.0, -1.0)
    for j in np.flatnonzero((hi == -lo) & (hi > 0)):
        col = evecs[:, j]
        signs[j] = 1.0 if np.argmax(col) < np.argmin(col) else -1.0
    return signs


def _cache_key(mesh: Mesh, k: int, mass: str, triangulation: str, method: str, samples: int | None) -> str:
    h = hashlib.sha256()
    h.update(f"jfmaps-basis-v{_CACHE_VERSION}|k={k}|mass={mass}|triangulation={triangulation}|".encode())
    if method != "exact":  # exact keys are unchanged, so existing cache entries stay valid
        h.update(f"method={method}|samples={samples}|refined=1|".encode())
    if mesh.is_cloud:  # a cloud's Laplacian is its own whatever the triangulation
        h.update(f"cover={mesh.cover}|".encode())
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:32]


def _checksum(*arrays: npt.ArrayLike) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _load_cached(path: Path, n: int, k: int) -> Basis | None:
    """A cached basis, or None when absent; a corrupt entry is reported and ignored."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            evecs, evals, mass, digest = z["evecs"], z["evals"], z["mass"], str(z["checksum"])
        if evecs.shape != (n, k) or evals.shape != (k,) or mass.shape != (n,):
            raise ValueError("shapes do not match the mesh")
        if digest != _checksum(evecs, evals, mass):
            raise ValueError("checksum mismatch")
    except Exception as exc:  # any unreadable entry is recomputed, never trusted
        warnings.warn(f"corrupt basis cache entry {path} ({exc}); recomputing", stacklevel=3)
        return None
    return Basis(evecs=evecs, evals=evals, mass=mass)


def _save_cached(path: Path, basis: Basis) -> None:
    digest = _checksum(basis.evecs, basis.evals, basis.mass)

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, evecs=basis.evecs, evals=basis.evals, mass=basis.mass, checksum=digest)

    atomic_write(path, write)


def _eigsh(W: sp.csr_matrix, A: np.ndarray, k: int, sigma: float):
    """Smallest k eigenpairs of ``W phi = lambda diag(A) phi``.

    Since A is diagonal the problem is solved in its symmetric standard form
    ``A^-1/2 W A^-1/2 u = lambda u``, ``phi = A^-1/2 u``: ARPACK then needs no mass inner
    products, and ``A^-1/2 W A^-1/2 - sigma I`` (positive definite for sigma < 0) is
    factorised once by SuperLU in symmetric mode (no pivoting) with a fill-reducing
    column order: minimum degree on A^T + A up to `_MMD_MAX_N` vertices (less fill than the
    default; faster than ``eigsh(W, M=A, sigma=sigma)`` on 5k meshes and than COLAMD on the
    28k cat), COLAMD above (faster at 111k vertices; at 446k only COLAMD finishes in
    reasonable time; measured: bench/RESULTS.md, Scale).
    """
    n = W.shape[0]
    if n <= _DENSE_MAX_N or k >= n - 1:
        return scipy.linalg.eigh(W.toarray(), np.diag(A), subset_by_index=(0, k - 1))
    d = 1.0 / np.sqrt(A)
    Ws = sp.diags(d) @ W @ sp.diags(d)
    shifted = (Ws - sigma * sp.identity(n, format="csr")).tocsc()
    order = "MMD_AT_PLUS_A" if n <= _MMD_MAX_N else "COLAMD"
    lu = sla.splu(shifted, permc_spec=order, diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    op_inv = sla.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
    v0 = np.full(n, 1.0 / np.sqrt(n))  # deterministic start vector
    evals, u = sla.eigsh(Ws, k=k, sigma=sigma, which="LM", OPinv=op_inv, v0=v0)
    return evals, d[:, None] * u


def compute_basis(
    mesh: Mesh,
    k: int,
    *,
    mass: MassType = "barycentric",
    triangulation: TriangulationKind = "mesh",
    sigma: float | None = None,
    cache_dir: str | os.PathLike | None = None,
    method: BasisMethod = "exact",
    samples: int | None = None,
) -> Basis:
    """First k eigenpairs of ``W phi = lambda A phi`` (cotangent W, lumped A), float64.

    Solved by SciPy's shift-invert Lanczos (ARPACK) at a small negative shift, so that
    ``W - sigma A`` is positive definite; small meshes use a dense solve. Eigenvalues are
    ascending and clipped at 0; eigenvectors are mass-orthonormal (``Phi^T A Phi = I``)
    with the sign rule of `sign_fix`.

    ``method="reduced"`` solves the same problem in the span of ``samples`` locally
    supported functions (`jfmaps.spectral.reduced`; Nasikun et al. 2018, Magnet & Ovsjanikov 2023),
    prolongs the eigenvectors to all vertices and refines them by one step of inverse
    iteration on the full mesh (`jfmaps.spectral.reduced.refine_eigenpairs`): mass-orthonormal
    under the full lumped mass, eigenvalues upper bounds of the exact ones (accuracy and
    cost in bench/RESULTS.md, "Dense meshes").

    Args:
        mesh: the mesh (validated beforehand, e.g. by `load_mesh`).
        k: number of eigenpairs, 1 <= k <= n.
        mass: ``"barycentric"`` (default, the thesis) or ``"voronoi"`` (original MATLAB).
        triangulation: ``"mesh"`` (default), ``"intrinsic_delaunay"``: the cotangent
            Laplacian of the intrinsic Delaunay triangulation, non-negative weights on
            meshes with obtuse or sliver triangles, or ``"tufted"``: the same on Sharp &
            Crane's tufted cover, which also accepts non-manifold edges
            (`jfmaps.spectral.laplacian`), or ``"pointcloud"``: the Laplacian of the
            vertices alone (`jfmaps.spectral.pointcloud`; the faces are not used).
        sigma: shift; default ``-1e-2 / area`` (scale-invariant). On failure the solver is
            retried once with a shift ten times larger.
        cache_dir: where to keep computed bases, keyed by a hash of the vertices, faces
            and settings (method and samples included); ``None`` (default) disables
            caching. Entries are written atomically and verified by checksum when read.
        method: ``"exact"`` (default) or ``"reduced"``.
        samples: samples of the reduced basis, k <= samples <= n (default
            ``min(DEFAULT_SAMPLES, n)``); only with ``method="reduced"``.

    Returns:
        `Basis` with numpy float64 arrays evecs (n, k), evals (k,), mass (n,).

    Raises:
        ValueError: k out of range, an unknown method, samples out of range (or given
            with the exact method).
        MeshError: a vertex with zero mass.
        BasisError: the eigensolver failed twice.

    Example:
        >>> basis = compute_basis(mesh, 50)  # doctest: +SKIP
        >>> basis.evecs.shape  # doctest: +SKIP
        (4344, 50)
    """
    n = mesh.n_vertices
    if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 1:
        raise ValueError(f"k must be a positive integer, got {k!r}")
    if k > n:
        raise ValueError(f"k={k} exceeds the number of vertices ({n}); use k <= {n}")
    k = int(k)
    if method not in ("exact", "reduced"):
        raise ValueError(f"method must be 'exact' or 'reduced', got {method!r}")
    if method == "exact" and samples is not None:
        raise ValueError("samples applies to method='reduced' only; drop it or use method='reduced'")
    if method == "reduced":
        samples = min(DEFAULT_SAMPLES, n) if samples is None else samples
        if not isinstance(samples, (int, np.integer)) or isinstance(samples, bool) or not k <= samples <= n:
            raise ValueError(
                f"samples must be an integer with k={k} <= samples <= {n} (the number of vertices), got {samples!r}"
            )
        samples = int(samples)
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"basis-{_cache_key(mesh, k, mass, triangulation, method, samples)}.npz"
        cached = _load_cached(path, n, k)
        if cached is not None:
            return cached

    W, A = laplacian(mesh, mass, triangulation)
    area = float(A.sum())
    if sigma is None:
        sigma = -1e-2 / area
    # solved at unit area and scaled back: ARPACK's convergence test has an absolute floor
    # (eps^(2/3) on the Ritz values), which stopped it early at tiny coordinate scales
    A_unit, sigma_unit = A / area, sigma * area
    if method == "reduced":
        U, _ = partition_of_unity(mesh.vertices, area, cast(int, samples))  # an int on this path (checked above)

        def solve(shift):
            evals, evecs = reduced_eigsh(W, A_unit, U, min(k + REFINE_EXTRA, samples), shift)
            return refine_eigenpairs(W, A_unit, evals, evecs, k, shift)
    else:

        def solve(shift):
            return _eigsh(W, A_unit, k, shift)

    try:
        evals, evecs = solve(sigma_unit)
    except (sla.ArpackError, sla.ArpackNoConvergence, RuntimeError, ValueError) as first:
        try:
            evals, evecs = solve(10.0 * sigma_unit)
        except (sla.ArpackError, sla.ArpackNoConvergence, RuntimeError, ValueError) as exc:
            raise BasisError(
                f"eigensolver failed for k={k} at shifts {sigma:g} and {10 * sigma:g} "
                f"({first}; {exc}); try a smaller k, or repair the mesh (degenerate "
                "triangles, disconnected pieces)"
            ) from exc
    evals = evals / area
    order = np.argsort(evals)
    # at most one new (n, k) array (the reordering), the rest in place: the values of scaling,
    # reordering, `sign_fix` and normalising as separate steps, without their temporaries
    if not (np.array_equal(order, np.arange(k)) and evecs.flags.c_contiguous):
        evecs = np.ascontiguousarray(evecs[:, order])  # (the refined pairs come sorted: no copy)
    evecs /= np.sqrt(area)
    if not (np.all(np.isfinite(evals)) and np.all(np.isfinite(evecs))):
        raise BasisError("eigensolver returned non-finite values; repair the mesh")
    evals = np.clip(evals[order], 0.0, None)
    evecs *= _signs(evecs)
    # ARPACK returns M-orthonormal vectors; normalise once more to remove round-off.
    evecs /= np.sqrt(np.einsum("nk,n,nk->k", evecs, A, evecs))
    # host NumPy arrays (`Basis` is annotated with what the device functions see)
    basis = Basis(evecs=evecs, evals=evals, mass=cast("jax.Array", A))
    if path is not None:
        _save_cached(path, basis)
    return basis
