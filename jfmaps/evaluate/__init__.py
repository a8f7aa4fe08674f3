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

_LAZY = {"dataset": "jfmaps.evaluate.dataset"}  # loaded on first use


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return importlib.import_module(_LAZY[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Correspondence",
    "dense_p2p",
    "error_curve",
    "geodesic_errors",
    "GeodesicErrors",
    "transfer_error",
    "GEODESIC_METHOD",
    "edge_graph",
    "geodesics_from",
    "pair_geodesics",
]
