"""Ground truth of a pair (host-only): `.vts` files read and checked against the meshes
(`load_ground_truth`), and a pair loaded with its truth (`load_pair`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jfmaps.data.datasets import PairSpec, ShapePair
from jfmaps.data.formats import read_indices, read_vts
from jfmaps.evaluate.errors import Correspondence
from jfmaps.mesh.io import load_mesh


def load_ground_truth(spec: PairSpec, n1: int, n2: int) -> Correspondence:
    """The `Correspondence` of a pair, its files checked against the meshes' sizes.

    Raises:
        ValueError: a malformed ``.vts`` or mirror file (non-integer, out of range: file
            and line named) or lists of different lengths (both files named).
    """
    if spec.gt == "identity":
        if n1 != n2:
            raise ValueError(
                f"{spec.name}: gt 'identity' needs meshes of equal size, got {n1} and {n2} "
                f"vertices ({spec.path1}, {spec.path2}); use 'vts_common' ground truth"
            )
        sym = None if spec.mirror is None else read_indices(spec.mirror, one_based=True, n=n1, what="mirror map")
        if sym is not None and sym.shape[0] != n1:
            raise ValueError(
                f"{spec.mirror}: the mirror map has {sym.shape[0]} lines for a mesh of {n1} "
                "vertices (line i: the mirror of vertex i)"
            )
        return Correspondence.identity(n1, sym=sym)
    idx1, idx2 = read_vts(spec.vts1, n=n1), read_vts(spec.vts2, n=n2)
    _same_length(spec.vts1, idx1, spec.vts2, idx2)
    sym1 = sym2 = None
    if spec.sym1 is not None:
        sym1 = read_vts(spec.sym1, n=n1)
        _same_length(spec.vts1, idx1, spec.sym1, sym1)
    if spec.sym2 is not None:
        sym2 = read_vts(spec.sym2, n=n2)
        _same_length(spec.vts2, idx2, spec.sym2, sym2)
    return Correspondence(idx1=idx1, idx2=idx2, idx1_sym=sym1, idx2_sym=sym2)


def _same_length(p1: Path, a: np.ndarray, p2: Path, b: np.ndarray) -> None:
    if a.shape[0] != b.shape[0]:
        raise ValueError(
            f"{p2}: {b.shape[0]} lines where {p1} has {a.shape[0]}; the k-th lines of a pair of .vts "
            "files must name the same template point (wrong length)"
        )


def load_pair(spec: PairSpec) -> ShapePair:
    """Load the meshes and ground truth of a pair (`load_ground_truth`)."""
    m1, m2 = load_mesh(spec.path1), load_mesh(spec.path2)
    return ShapePair(name=spec.name, mesh1=m1, mesh2=m2, gt=load_ground_truth(spec, m1.n_vertices, m2.n_vertices))
