"""Spectral bases: cotangent Laplacians (intrinsic Delaunay, tufted), eigenbases and their cache,
the reduced basis of dense meshes (host); the `Basis` record and its operations (device).
"""

from jfmaps.spectral.basis import Basis, pad_basis, project, reconstruct, truncate
from jfmaps.spectral.eigensolve import BasisError, BasisMethod, compute_basis, default_cache_dir, sign_fix
from jfmaps.spectral.laplacian import (
    IntrinsicTriangulation,
    MassType,
    TriangulationKind,
    cotangent_stiffness,
    intrinsic_delaunay,
    laplacian,
    lumped_mass,
    tufted_delaunay,
)
from jfmaps.spectral.reduced import (
    DEFAULT_SAMPLES,
    RADIUS_RATIO,
    REFINE_EXTRA,
    partition_of_unity,
    reduced_eigsh,
    refine_eigenpairs,
)
