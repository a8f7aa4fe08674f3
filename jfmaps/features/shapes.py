"""Shapes prepared for learned descriptors (host preparation, device arrays): a shape's
`DiffusionOps`, its network inputs and the samples of its soft point maps, in one record
that pads and stacks, so that a training step gathers the shapes of its pairs from one
stacked array set (`stack_feature_shapes`).

Inputs (``FeatureSettings.input``): ``"xyz"``, the unit-area shape's coordinates about its
area-weighted centroid (turned by a random rotation at each training step:
`jfmaps.features.diffusionnet.random_rotation`), or ``"wks"``, ``n_input`` wave kernel
signatures of the eigenbasis (`jfmaps.compute_descriptors`, intrinsic).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.features.operators import DiffusionOps, diffusion_ops, pad_ops
from jfmaps.mesh.record import Mesh, normalize_mesh
from jfmaps.mesh.sampling import farthest_point_sampling
from jfmaps.records import check_choices, check_int, replace_flat, setting

__all__ = ["FeatureSettings", "FeatureShape", "feature_inputs", "prepare_feature_shape", "stack_feature_shapes"]

InputKind = Literal["xyz", "wks"]


@dataclasses.dataclass(frozen=True)
class FeatureSettings:
    """What a learned-descriptor model is and how shapes are prepared for it (static;
    stored in the model file).

    Attributes:
        input: network inputs, ``"xyz"`` or ``"wks"`` (module docstring).
        n_input: WKS descriptors (``input="wks"``; the reference uses 128).
        k_diffusion: eigenpairs of the spectral diffusion (the reference: 128).
        k: size of the functional maps of the loss (ULRSSM: 50 on FAUST).
        c_out: descriptor channels (ULRSSM: 256).
        width: channels inside the blocks (128); blocks: DiffusionNet blocks (4).
        samples: farthest-point samples per shape, the rows of the soft point maps.
    """

    input: InputKind = setting("xyz", "input", "network inputs: XYZ coordinates (turned at random in training) or WKS")
    n_input: int = setting(128, "n_input", "WKS descriptors of the inputs (--input wks)")
    k_diffusion: int = setting(128, "k_diffusion", "eigenpairs of the learned diffusion")
    k: int = setting(50, "k", "size of the functional maps of the loss")
    c_out: int = setting(128, "c_out", "descriptor channels")
    width: int = setting(128, "width", "channels inside the DiffusionNet blocks")
    blocks: int = setting(4, "blocks", "DiffusionNet blocks")
    samples: int = setting(1000, "samples", "farthest-point samples per shape (rows of the soft point maps)")

    def __post_init__(self):
        check_choices(self)
        check_int(self, "n_input", "k_diffusion", "k", "c_out", "width", "blocks", "samples")
        if self.k > self.k_diffusion:
            raise ValueError(f"k ({self.k}) must not exceed k_diffusion ({self.k_diffusion})")

    def replace(self, **flat: Any) -> FeatureSettings:
        """These settings with some replaced by flat name (ValueError for an unknown name or
        an invalid value)."""
        return replace_flat(self, **flat)

    @property
    def c_in(self) -> int:
        """Input channels of the network."""
        return 3 if self.input == "xyz" else self.n_input


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FeatureShape:
    """One shape prepared for learned descriptors (device arrays; pads and stacks).

    Attributes:
        ops: `DiffusionOps` (eigenbasis of ``k_diffusion`` pairs, gradient operator).
        x: (n, c_in) network inputs; 0 on padded vertices.
        samples: (s,) int32 farthest-point samples (real vertices).
    """

    ops: DiffusionOps
    x: jax.Array
    samples: jax.Array

    @property
    def n(self) -> int:
        return self.ops.n


def feature_inputs(unit: Mesh, ops: DiffusionOps, settings: FeatureSettings) -> jax.Array:
    """The network inputs (n, c_in) of a unit-area shape (module docstring)."""
    if settings.input == "xyz":
        v = np.asarray(unit.vertices)
        mass = np.asarray(ops.basis.mass)
        return jnp.asarray(v - (mass[:, None] * v).sum(axis=0) / mass.sum())
    from jfmaps.descriptors import compute_descriptors

    return compute_descriptors(ops.basis, "wks", settings.n_input)


def prepare_feature_shape(mesh: Mesh, settings: FeatureSettings, *, cache_dir=None) -> FeatureShape:
    """Host preparation of one shape (mesh or point cloud): unit area, its eigenbasis of
    ``k_diffusion`` pairs (`jfmaps.compute_basis`, cached in ``cache_dir``), its
    `DiffusionOps`, inputs and samples.

    Raises:
        ValueError: fewer vertices than ``k_diffusion`` or ``samples``.
        RuntimeError: JAX's 64-bit mode is off, with the remedy.
    """
    from jfmaps.matching.shape import require_x64
    from jfmaps.spectral.eigensolve import compute_basis

    require_x64()

    if mesh.n_vertices <= max(settings.k_diffusion, settings.samples):
        raise ValueError(
            f"a shape of {mesh.n_vertices} vertices is too small for k_diffusion={settings.k_diffusion} "
            f"and samples={settings.samples}; lower them"
        )
    unit = normalize_mesh(mesh, center=False)
    basis = compute_basis(unit, settings.k_diffusion, cache_dir=cache_dir)
    ops = diffusion_ops(unit, jax.device_put(basis))
    samples = farthest_point_sampling(jnp.asarray(unit.vertices), settings.samples)
    return FeatureShape(ops=ops, x=feature_inputs(unit, ops, settings), samples=samples)


def stack_feature_shapes(shapes: Sequence[FeatureShape]) -> FeatureShape:
    """Shapes padded to the largest vertex and gradient-entry counts (`pad_ops`; zero
    inputs) and stacked on a leading axis."""
    if not shapes:
        raise ValueError("no shapes given")
    n = max(s.n for s in shapes)
    e = max(int(s.ops.rows.shape[0]) for s in shapes)
    padded = [
        FeatureShape(ops=pad_ops(s.ops, n, e), x=jnp.pad(s.x, ((0, n - s.n), (0, 0))), samples=s.samples)
        for s in shapes
    ]
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *padded)
