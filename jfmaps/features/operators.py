"""The operators DiffusionNet needs on a shape (host, NumPy / SciPy; Sharp et al.,
"DiffusionNet: Discretization agnostic learning on surfaces", ToG 2022, sec. 3-4):
its eigenbasis for the spectral diffusion and a gradient operator in per-vertex tangent
frames, gathered in `DiffusionOps` (a pytree of device arrays, paddable for batches of
ragged shapes).

Tangent frames: each vertex's normal is the area-weighted mean of its faces' normals (a
point cloud's oriented local triangles, `jfmaps.mesh.cloud`, give it the same way), and
its frame ``(X, Y)`` is the world axis least aligned with the normal, projected on the
tangent plane and normalised, and ``Y = n x X``. The gradient of a function f at vertex i
is the weighted least-squares fit of ``g . e_ij = f_j - f_i`` over the vertex's edges
``e_ij`` expressed in its frame (2D), ``(E^T E + eps tr(E^T E) I)^-1 E^T (f_j - f_i)``, as
in the reference code; the operator is stored as the (row, column, value) entries of its
two real components, applied on the device by a segment sum (`apply_gradient`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.mesh.record import Mesh, area_weighted_normals
from jfmaps.spectral.basis import Basis, pad_basis

__all__ = ["DiffusionOps", "apply_gradient", "diffusion_ops", "gradient_entries", "pad_ops", "tangent_frames"]

GRAD_EPS = 1e-5  # Tikhonov weight of each vertex's least-squares fit, relative to its trace


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DiffusionOps:
    """The operators of one shape for `jfmaps.features.diffusionnet` (device arrays).

    Attributes:
        basis: `Basis` (evecs (n, K), evals (K,), mass (n,)) of the unit-area shape.
        rows, cols: (E,) int32 entries of the gradient operator (vertex i's gradient
            reads vertex j); padded entries are (0, 0).
        grad: (E, 2) float the entries' values, the X and Y components of the gradient in
            the row vertex's tangent frame; 0 on padded entries.
    """

    basis: Basis
    rows: jax.Array
    cols: jax.Array
    grad: jax.Array

    @property
    def n(self) -> int:
        return self.basis.n


def tangent_frames(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-vertex unit normals and tangent frames (module docstring).

    Returns:
        normals, X, Y: (n, 3) float64 each, orthonormal at every vertex; a vertex in no
        face (a merged copy of a cloud) gets the world z axis as its normal.
    """
    normals = area_weighted_normals(mesh)
    length = np.linalg.norm(normals, axis=1)
    normals = np.where((length > 0)[:, None], normals / np.where(length > 0, length, 1.0)[:, None], [0.0, 0.0, 1.0])
    axis = np.eye(3)[np.argmin(np.abs(normals), axis=1)]  # the world axis least aligned with n
    x = axis - np.einsum("nd,nd->n", axis, normals)[:, None] * normals
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return normals, x, np.cross(normals, x)


def gradient_entries(mesh: Mesh, eps: float = GRAD_EPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The gradient operator's entries (module docstring): for vertex i and its edge to j,
    ``w_ij = (E_i^T E_i + eps tr I)^-1 e_ij`` at (i, j) and ``-sum_j w_ij`` at (i, i).

    Returns:
        rows (E,), cols (E,) int64 and values (E, 2) float64: ``(G f)_i = sum over the
        entries of row i of values * f[cols]``, the gradient's components along X_i, Y_i.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    n = len(v)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.unique(np.concatenate([e, e[:, ::-1]]), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    i, j = e[:, 0], e[:, 1]
    _, X, Y = tangent_frames(mesh)
    d = v[j] - v[i]
    local = np.stack([np.einsum("ed,ed->e", d, X[i]), np.einsum("ed,ed->e", d, Y[i])], axis=1)  # (E, 2)
    gram = np.zeros((n, 2, 2))
    np.add.at(gram, i, local[:, :, None] * local[:, None, :])
    trace = np.trace(gram, axis1=1, axis2=2)
    gram += np.where(trace > 0, eps * trace, 1.0)[:, None, None] * np.eye(2)  # (1: a vertex without edges)
    w = np.einsum("eab,eb->ea", np.linalg.inv(gram)[i], local)  # (E, 2)
    diag = np.zeros((n, 2))
    np.add.at(diag, i, -w)
    rows = np.concatenate([i, np.arange(n)])
    cols = np.concatenate([j, np.arange(n)])
    return rows, cols, np.concatenate([w, diag])


def diffusion_ops(unit: Mesh, basis: Basis, k: int | None = None) -> DiffusionOps:
    """`DiffusionOps` of a unit-area shape and its eigenbasis (the first ``k`` pairs; all
    by default).

    Example:
        >>> ops = diffusion_ops(unit, compute_basis(unit, 128))  # doctest: +SKIP
    """
    k = basis.k if k is None else k
    if not 1 <= k <= basis.k:
        raise ValueError(f"k must be in [1, {basis.k}] (the basis' size), got {k}")
    rows, cols, values = gradient_entries(unit)
    truncated = Basis(evecs=basis.evecs[:, :k], evals=basis.evals[:k], mass=basis.mass)
    return DiffusionOps(
        basis=jax.device_put(truncated),
        rows=jnp.asarray(rows, dtype=jnp.int32),
        cols=jnp.asarray(cols, dtype=jnp.int32),
        grad=jnp.asarray(values),
    )


def pad_ops(ops: DiffusionOps, n_vertices: int, n_entries: int) -> DiffusionOps:
    """Pad to ``n_vertices`` (zero mass, zero basis rows: `jfmaps.spectral.basis.pad_basis`)
    and ``n_entries`` gradient entries ((0, 0) with value 0): the features of the real
    vertices are unchanged."""
    pad = n_entries - ops.rows.shape[0]
    if pad < 0:
        raise ValueError(f"cannot pad {ops.rows.shape[0]} gradient entries to {n_entries}")
    return DiffusionOps(
        basis=pad_basis(ops.basis, n_vertices),
        rows=jnp.pad(ops.rows, (0, pad)),
        cols=jnp.pad(ops.cols, (0, pad)),
        grad=jnp.pad(ops.grad, ((0, pad), (0, 0))),
    )


def apply_gradient(ops: DiffusionOps, x: jax.Array) -> jax.Array:
    """The tangent gradients of per-vertex channels: (n, C) -> (n, C, 2), on the device
    (a segment sum over the operator's entries)."""
    contrib = ops.grad[:, None, :] * x[ops.cols][:, :, None]  # (E, C, 2)
    return jax.ops.segment_sum(contrib, ops.rows, num_segments=x.shape[0])
