"""Functional map energies and solvers (device: pure jax.numpy).

Convention: ``C_12`` has shape (k2, k1) and maps coefficients on shape 1 to shape 2,
``a2 = C_12 @ a1``. Descriptors enter projected: ``F = Phi1^+ f`` (k1, p) and
``G = Phi2^+ g`` (k2, p).
"""

from .energies import (
    MaskKind,
    descriptor_term,
    laplacian_mask,
    laplacian_term,
    standard_energy,
)
from .solve import solve_standard

__all__ = [
    "MaskKind",
    "descriptor_term",
    "laplacian_mask",
    "laplacian_term",
    "standard_energy",
    "solve_standard",
]
