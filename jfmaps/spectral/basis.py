"""The `Basis` record and the operations on it that run on the device.

A basis holds the first k eigenpairs of ``W phi = lambda A phi`` (see `jfmaps.spectral.eigensolve`):
eigenvectors are mass-orthonormal, ``Phi^T A Phi = I``, so the pseudo-inverse is
``Phi^+ = Phi^T A`` and projection is exact for functions in the span.

Padding contract (for batching ragged meshes): extra vertices get zero mass and zero
basis rows. Every mass-weighted product is then unchanged; steps that search over
vertices (nearest neighbours) treat ``mass == 0`` as "not a vertex". The vertices a
mesh's largest part carries (`extend_basis`) follow the same contract with copied rows.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Basis:
    """Laplace-Beltrami eigenbasis of one shape.

    Attributes:
        evecs: (n, k) eigenvectors, mass-orthonormal, deterministic signs.
        evals: (k,) eigenvalues, ascending, >= 0 (units: 1 / length^2).
        mass: (n,) lumped vertex areas (units: length^2); 0 on padded vertices.
    """

    evecs: jax.Array
    evals: jax.Array
    mass: jax.Array

    @property
    def k(self) -> int:
        return int(self.evecs.shape[-1])

    @property
    def n(self) -> int:
        return int(self.evecs.shape[-2])


def project(basis: Basis, f: jax.Array) -> jax.Array:
    """Spectral coefficients ``Phi^+ f = Phi^T A f``.

    Args:
        basis: the basis (n, k).
        f: (n,) or (n, p) functions on the vertices.

    Returns:
        (k,) or (k, p) coefficients.
    """
    f = jnp.asarray(f)
    weighted = basis.mass * f if f.ndim == 1 else basis.mass[:, None] * f
    return basis.evecs.T @ weighted


def reconstruct(basis: Basis, a: jax.Array) -> jax.Array:
    """Functions ``Phi a`` from coefficients a of shape (k,) or (k, p)."""
    return basis.evecs @ a


def truncate(basis: Basis, k: int) -> Basis:
    """The first ``k`` eigenpairs of a basis (k is static)."""
    if not 0 < k <= basis.k:
        raise ValueError(f"cannot truncate a basis of size {basis.k} to k={k}")
    return Basis(evecs=basis.evecs[:, :k], evals=basis.evals[:k], mass=basis.mass)


def subsample(basis: Basis, idx: jax.Array) -> Basis:
    """The basis restricted to the vertices ``idx`` (s,) int: evecs (s, k), the same
    evals, mass (s,) (the vertices' own lumped areas; no longer orthonormal)."""
    return Basis(evecs=basis.evecs[idx], evals=basis.evals, mass=basis.mass[idx])


def extend_basis(basis: Basis, rows, inside) -> Basis:
    """A basis of a mesh's part extended to the whole mesh (`jfmaps.mesh.parts.Part`):
    vertex i takes the part's row ``rows[i]`` (n,) and keeps its mass where ``inside[i]``
    (n,) bool (the part's own vertices, in the part's order), zero mass elsewhere; still
    mass-orthonormal, as the extra vertices weigh nothing."""
    return Basis(
        evecs=jnp.asarray(basis.evecs)[rows],
        evals=jnp.asarray(basis.evals),
        mass=jnp.where(jnp.asarray(inside), jnp.asarray(basis.mass)[rows], 0.0),
    )


def pad_rows(x, rows: int) -> jax.Array:
    """``x`` (n, ...) with ``rows`` zero rows appended, on the device: padded on the host,
    in NumPy (no program compiled)."""
    x = np.asarray(x)
    return jax.device_put(np.pad(x, [(0, rows)] + [(0, 0)] * (x.ndim - 1)))


def pad_basis(basis: Basis, n: int) -> Basis:
    """Pad a basis to ``n`` vertices with zero rows and zero mass (see the module doc); a
    host step (`pad_rows`)."""
    extra = n - basis.n
    if extra < 0:
        raise ValueError(f"cannot pad a basis of {basis.n} vertices to n={n}")
    return Basis(
        evecs=pad_rows(basis.evecs, extra),
        evals=jax.device_put(np.asarray(basis.evals)),
        mass=pad_rows(basis.mass, extra),
    )
