"""Matching a pair: the recipe records, prepared shapes, the pure device program of a pair
(fit, refinement, start selection, point-map search), the host wrapper `match`, and batches.

Shape 1 is the source, shape 2 the target: ``p2p_21`` gives for each target vertex its source
vertex, ``C_12`` maps coefficients of shape 1 to shape 2.
"""

from jfmaps.lazy import lazy_submodules
from jfmaps.matching.api import MatchResult, check_landmarks, match
from jfmaps.matching.cells import CELL_NEIGHBOURS, CELL_REPS_LOG2, CELL_SIZE, Cells, vertex_cells
from jfmaps.matching.checks import check_match
from jfmaps.matching.config import (
    DEFAULT_CANDIDATES,
    DEFAULT_WEIGHTS,
    DENSE_MIN_VERTICES,
    ICP,
    BasisConfig,
    BasisMethodKind,
    DescriptorConfig,
    FitConfig,
    MatchConfig,
    NoRefine,
    OrientKind,
    PrecisionKind,
    RefineKind,
    Refinement,
    SolverKind,
    ZoomOut,
    check_weights,
    parse_candidates,
)
from jfmaps.matching.convert import NN_BLOCK_ELEMS, SEARCH_CELLS, fmap_to_p2p, fmap_to_p2p_cells, nn_search, p2p_to_fmap
from jfmaps.matching.program import (
    CandidateScores,
    PairMatch,
    build_problem,
    constant_column,
    fit_fmap,
    match_pair,
    pair_problem,
    refine_fmap,
    screen_starts,
)
from jfmaps.matching.refine import (
    WIDTH_BUCKETS_BY_PAIRS,
    icp_refine,
    orthonormal_projection,
    sign_seeds,
    zoomout_refine,
)
from jfmaps.matching.select import ORIENT_SLACK, SWAP_THRESHOLD, orientation_score, select_candidate, spectral_defect
from jfmaps.matching.shape import (
    PairPlan,
    Shape,
    pad_pair,
    pad_shape,
    padded_size,
    plan_pair,
    prepare_pair,
    prepare_shape,
    require_x64,
    shape_basis,
)

# submodules loaded on first use (their dependencies load only then)
__getattr__ = lazy_submodules(__name__, {"batch": "jfmaps.matching.batch"})
