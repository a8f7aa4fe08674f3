"""jfmaps: a JAX engine for non-rigid 3D shape correspondence with functional maps.

Host side (NumPy/SciPy): meshes, Laplacians, eigenbases, geodesics, datasets, CLI.
Device side (jax.numpy; jittable, vmappable, differentiable): descriptors, energies,
solvers, conversions, function transfer (standard and product-preserving, thesis ch. 3;
the subpackage `jfmaps.transfer`), transfer errors.

Conventions: ``C_12`` (k2, k1) maps coefficients of shape 1 to shape 2; ``p2p_21`` (n2,)
gives for each vertex of shape 2 its vertex on shape 1; bases are mass-orthonormal.
"""

import os

# XLA's C++ log off, unless the user chose a level: every compiled program loaded from JAX's
# persistent compilation cache logs two false ERROR lines (the tuning flags +prefer-no-gather
# and +prefer-no-scatter taken for missing CPU features, "could lead to SIGILL": jax-ml/jax
# #38445, openxla/xla #44565; the program loads and runs) and a warning, some forty lines on
# every warm `jfmaps match`. XLA's real failures reach Python as exceptions.
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

# (one short import line per group of names: the public API reads as a list)
from jfmaps.lazy import lazy_submodules
from jfmaps.data.datasets import Dataset, PairSpec, ShapePair, open_dataset, read_folder, read_manifest
from jfmaps.data.formats import read_landmarks, read_p2p, read_vts, write_p2p
from jfmaps.data.shared import find_shared_data, load_sample_pair, load_shared_pair, shared_pairs
from jfmaps.data.truth import load_pair
from jfmaps.descriptors import WksParams, compute_descriptors, heat_kernel_landmarks, hks, hks_times
from jfmaps.descriptors import normalize_descriptors, wave_kernel_landmarks, wks, wks_default_params
from jfmaps.descriptors import wks_energies, wks_scales
from jfmaps.evaluate.errors import Correspondence, GeodesicErrors, dense_p2p, error_curve, geodesic_errors
from jfmaps.evaluate.errors import transfer_error
from jfmaps.fmap import FmapProblem, FmapWeights, SolveInfo, descriptor_term, laplacian_mask, laplacian_term
from jfmaps.fmap import solve_fmap, solve_standard, standard_energy
from jfmaps.matching.api import MatchResult, match
from jfmaps.matching.config import DEFAULT_WEIGHTS, ICP, BasisConfig, DescriptorConfig, FitConfig, MatchConfig
from jfmaps.matching.config import NoRefine, ZoomOut
from jfmaps.matching.convert import fmap_to_p2p, nn_search, p2p_to_fmap
from jfmaps.matching.program import CandidateScores, PairMatch, build_problem, constant_column, fit_fmap
from jfmaps.matching.program import match_pair, pair_problem
from jfmaps.matching.refine import icp_refine, orthonormal_projection, zoomout_refine
from jfmaps.matching.shape import Shape, pad_shape, prepare_shape
from jfmaps.mesh.cloud import as_point_cloud, point_cloud
from jfmaps.mesh.io import load_mesh, save_mesh
from jfmaps.mesh.record import Mesh, MeshError, MeshWarning, normalize_mesh
from jfmaps.mesh.sampling import farthest_point_sampling, surface_samples
from jfmaps.mesh.validate import MeshReport, validate_mesh
from jfmaps.spectral.basis import Basis, pad_basis, project, reconstruct, truncate
from jfmaps.spectral.eigensolve import BasisError, compute_basis, default_cache_dir
from jfmaps.spectral.laplacian import IntrinsicTriangulation, cotangent_stiffness, intrinsic_delaunay
from jfmaps.spectral.laplacian import laplacian, lumped_mass, tufted_delaunay
from jfmaps.transfer import ExtendedBasis, extended_basis, heat_p2p, p2p_transfer, product_transfer, standard_transfer
from jfmaps.transfer.config import TransferConfig
from jfmaps.transfer.meshes import TransferResult, transfer_meshes

__version__ = "0.1.0"

# optional modules (their dependencies load on first use, not at `import jfmaps`)
# submodules loaded on first use (their dependencies load only then)
__getattr__ = lazy_submodules(__name__, {"viz": "jfmaps.viz", "learn": "jfmaps.learn"})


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
    "TransferConfig",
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
    "point_cloud",
    "as_point_cloud",
    "surface_samples",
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
