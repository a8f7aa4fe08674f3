"""Learned per-vertex descriptors: DiffusionNet in JAX (Sharp et al., ToG 2022).

`jfmaps.features.operators` (host) builds a shape's `DiffusionOps` (eigenbasis and tangent
gradient operator, paddable); `jfmaps.features.diffusionnet` (device) is the network: pure
functions of a parameter pytree, jittable, vmappable over padded shapes, differentiable.
"""

from jfmaps.features.diffusionnet import (
    DiffusionNetConfig,
    diffusionnet,
    init_diffusionnet,
    project_params,
    random_rotation,
    spatial_gradient_features,
    spectral_diffusion,
)
from jfmaps.features.operators import (
    DiffusionOps,
    apply_gradient,
    diffusion_ops,
    gradient_entries,
    pad_ops,
    tangent_frames,
)

__all__ = [
    "DiffusionNetConfig",
    "DiffusionOps",
    "apply_gradient",
    "diffusion_ops",
    "diffusionnet",
    "gradient_entries",
    "init_diffusionnet",
    "pad_ops",
    "project_params",
    "random_rotation",
    "spatial_gradient_features",
    "spectral_diffusion",
    "tangent_frames",
]
