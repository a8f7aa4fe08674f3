"""Evaluation against ground truth: geodesic errors and curves, geodesic distances (host), and
whole-dataset evaluation (`jfmaps.evaluate.dataset`, loaded on first use).
"""

from jfmaps.evaluate.errors import (
    Correspondence,
    GeodesicErrors,
    dense_p2p,
    error_curve,
    geodesic_errors,
    transfer_error,
)
from jfmaps.evaluate.geodesic import GEODESIC_METHOD, edge_graph, geodesics_from, pair_geodesics
from jfmaps.lazy import lazy_submodules

# submodules loaded on first use (their dependencies load only then)
__getattr__ = lazy_submodules(__name__, {"dataset": "jfmaps.evaluate.dataset"})
