"""Functional map energies and solvers (device: pure jax.numpy).

Convention: ``C_12`` has shape (k2, k1) and maps coefficients on shape 1 to shape 2,
``a2 = C_12 @ a1``. Descriptors enter projected: ``F = Phi1^+ f`` (k1, p) and
``G = Phi2^+ g`` (k2, p).
"""

from jfmaps.fmap.energies import (
    MaskKind,
    commutator_term,
    descriptor_term,
    descriptor_term_weighted,
    laplacian_mask,
    laplacian_term,
    standard_energy,
)
from jfmaps.fmap.operators import (
    FaceGeometry,
    compress_descriptor_pairs,
    multiplication_operators,
    orientation_operators,
)
from jfmaps.fmap.problem import (
    FmapProblem,
    FmapWeights,
    SolveInfo,
    SolverMethod,
    fmap_energy,
    solve_fmap,
    with_map_prior,
)
from jfmaps.fmap.solve import solve_standard
