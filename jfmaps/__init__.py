"""jfmaps: a JAX engine for non-rigid 3D shape correspondence with functional maps.

Host side (NumPy/SciPy): meshes, Laplacians, eigenbases, geodesics, datasets, CLI.
Device side (jax.numpy; jittable, vmappable, differentiable): descriptors, energies,
solvers, conversions, function transfer (standard and product-preserving, thesis ch. 3;
the subpackage `jfmaps.transfer`), transfer errors.

Conventions: ``C_12`` (k2, k1) maps coefficients of shape 1 to shape 2; ``p2p_21`` (n2,)
gives for each vertex of shape 2 its vertex on shape 1; bases are mass-orthonormal.
"""

from .basis import BasisError, compute_basis, default_cache_dir
from .convert import fmap_to_p2p, nn_search, p2p_to_fmap
from .datasets import (
    Dataset,
    PairSpec,
    ShapePair,
    find_shared_data,
    load_pair,
    load_sample_pair,
    load_shared_pair,
    open_dataset,
    read_folder,
    read_manifest,
    shared_pairs,
)
from .descriptors import (
    compute_descriptors,
    heat_kernel_landmarks,
    hks,
    hks_times,
    normalize_descriptors,
    wave_kernel_landmarks,
    WksParams,
    wks,
    wks_default_params,
    wks_energies,
    wks_scales,
)
from .evaluate import Correspondence, GeodesicErrors, dense_p2p, error_curve, geodesic_errors, transfer_error
from .fmap import descriptor_term, laplacian_mask, laplacian_term, solve_standard, standard_energy
from .io import read_landmarks, read_p2p, read_vts, write_p2p
from .laplacian import (
    IntrinsicTriangulation,
    cotangent_stiffness,
    intrinsic_delaunay,
    laplacian,
    lumped_mass,
    tufted_delaunay,
)
from .mesh import Mesh, MeshError, MeshReport, MeshWarning, load_mesh, normalize_mesh, save_mesh, validate_mesh
from .fmap import FmapProblem, FmapWeights, SolveInfo, solve_fmap
from .pair import (
    CandidateScores,
    PairMatch,
    Shape,
    build_problem,
    constant_column,
    fit_fmap,
    match_pair,
    pad_shape,
    pair_problem,
    prepare_shape,
)
from .pipeline import MatchResult, match
from .recipe import (
    DEFAULT_WEIGHTS,
    ICP,
    BasisConfig,
    DescriptorConfig,
    FitConfig,
    MatchConfig,
    NoRefine,
    ZoomOut,
)
from .refine import icp_refine, orthonormal_projection, zoomout_refine
from .sampling import farthest_point_sampling
from .spectral import Basis, pad_basis, project, reconstruct, truncate
from .transfer import ExtendedBasis, extended_basis, heat_p2p, p2p_transfer, product_transfer, standard_transfer
from .transfer_pipeline import TransferResult, transfer_meshes

__version__ = "0.1.0"

# optional modules (their dependencies load on first use, not at `import jfmaps`)
_LAZY = {"viz": ".viz", "learn": ".learn", "batch": ".batch", "dataset_eval": ".dataset_eval"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return importlib.import_module(_LAZY[name], __name__)
    raise AttributeError(f"module 'jfmaps' has no attribute {name!r}")


__all__ = [
    "Dataset",
    "PairSpec",
    "load_pair",
    "open_dataset",
    "read_folder",
    "read_manifest",
    "prepare_shape",
    "match_pair",
    "pair_problem",
    "pad_shape",
    "Shape",
    "PairMatch",
    "CandidateScores",
    "build_problem",
    "solve_fmap",
    "FmapProblem",
    "FmapWeights",
    "SolveInfo",
    "DEFAULT_WEIGHTS",
    "MatchConfig",
    "BasisConfig",
    "DescriptorConfig",
    "FitConfig",
    "ZoomOut",
    "ICP",
    "NoRefine",
    "transfer_meshes",
    "standard_transfer",
    "product_transfer",
    "p2p_transfer",
    "heat_p2p",
    "extended_basis",
    "TransferResult",
    "ExtendedBasis",
    "Basis",
    "BasisError",
    "Correspondence",
    "dense_p2p",
    "GeodesicErrors",
    "Mesh",
    "MeshError",
    "MeshReport",
    "MatchResult",
    "MeshWarning",
    "ShapePair",
    "__version__",
    "compute_basis",
    "compute_descriptors",
    "constant_column",
    "cotangent_stiffness",
    "default_cache_dir",
    "descriptor_term",
    "error_curve",
    "farthest_point_sampling",
    "find_shared_data",
    "fit_fmap",
    "fmap_to_p2p",
    "geodesic_errors",
    "heat_kernel_landmarks",
    "hks",
    "hks_times",
    "icp_refine",
    "laplacian",
    "intrinsic_delaunay",
    "tufted_delaunay",
    "IntrinsicTriangulation",
    "laplacian_mask",
    "laplacian_term",
    "load_mesh",
    "load_sample_pair",
    "load_shared_pair",
    "lumped_mass",
    "match",
    "nn_search",
    "normalize_descriptors",
    "normalize_mesh",
    "orthonormal_projection",
    "p2p_to_fmap",
    "pad_basis",
    "project",
    "read_landmarks",
    "read_p2p",
    "read_vts",
    "reconstruct",
    "save_mesh",
    "shared_pairs",
    "solve_standard",
    "standard_energy",
    "transfer_error",
    "truncate",
    "validate_mesh",
    "wave_kernel_landmarks",
    "wks",
    "WksParams",
    "wks_default_params",
    "wks_energies",
    "wks_scales",
    "write_p2p",
    "zoomout_refine",
]
