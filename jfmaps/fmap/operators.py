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
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ..spectral import Basis

__all__ = ["FaceGeometry", "multiplication_operators", "orientation_operators"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FaceGeometry:
    """Per-face geometry for gradients (built on the host by `jfmaps.geometry`).

    Attributes:
        faces: (m, 3) int vertex indices.
        areas: (m,) face areas (0 on padded faces).
        normals: (m, 3) unit normals.
        grad_bary: (m, 3, 3) gradient of the barycentric (hat) function of each corner,
            ``grad_bary[f, c]`` in R^3, units 1 / length.
    """

    faces: jax.Array
    areas: jax.Array
    normals: jax.Array
    grad_bary: jax.Array


def multiplication_operators(basis: Basis, f: jax.Array) -> jax.Array:
    """Operators ``X_p = Phi^T Diag(A f_p) Phi`` for each column of f, (p, k, k).

    Built one descriptor at a time (never an (n, p, k) or n x n array).

    Args:
        basis: (n, k) basis.
        f: (n, p) functions.
    """
    weighted = basis.mass[:, None] * f  # (n, p)
    return jax.lax.map(lambda w: basis.evecs.T @ (w[:, None] * basis.evecs), weighted.T)


def orientation_operators(
    geom: FaceGeometry, basis: Basis, f: jax.Array, *, reversing: bool = False
) -> jax.Array:
    """Orientation operators ``O_p`` of each column of f, (p, k, k); negated when
    ``reversing`` (so that the energy is always ``||C O1 - O2 C||^2``).

    Args:
        geom: per-face geometry of the shape.
        basis: (n, k) basis of the same shape.
        f: (n, p) functions (descriptors).
        reversing: build the operators for orientation-reversing maps (on shape 2).
    """
    corners = basis.evecs[geom.faces]  # (m, 3, k)
    grad_phi = jnp.einsum("mcd,mck->mdk", geom.grad_bary, corners)  # (m, 3, k)
    phi_face = jnp.mean(corners, axis=1) * geom.areas[:, None]  # (m, k), area-weighted

    def one(fp):
        grad_f = jnp.einsum("mcd,mc->md", geom.grad_bary, fp[geom.faces])  # (m, 3)
        rot = jnp.cross(geom.normals, grad_f)
        s = jnp.einsum("md,mdk->mk", rot, grad_phi)  # (m, k)
        return phi_face.T @ s

    ops = jax.lax.map(one, f.T)
    return -ops if reversing else ops
