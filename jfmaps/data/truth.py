"""Ground truth of a pair (host-only): `.vts` files and mirror maps read and checked
against the meshes (`vts_ground_truth`, `identity_ground_truth`, `load_ground_truth` for a
`PairSpec`), and a pair loaded with its truth (`load_pair`).
"""

from __future__ import annotations

import os

import numpy as np

from jfmaps.data.datasets import PairSpec, ShapePair
from jfmaps.data.formats import read_indices, read_vts
from jfmaps.evaluate.errors import Correspondence
from jfmaps.mesh.io import load_mesh


def load_ground_truth(spec: PairSpec, n1: int, n2: int) -> Correspondence:
    """The `Correspondence` of a pair, its files checked against the meshes' sizes.

    Raises:
        ValueError: a malformed ``.vts`` or mirror file (non-integer, out of range: file
            and line named), lists of different lengths (both files named), or a
            ``vts_common`` spec without its ``.vts`` files.
    """
    if spec.gt == "identity":
        if n1 != n2:
            raise ValueError(
                f"{spec.name}: gt 'identity' needs meshes of equal size, got {n1} and {n2} "
                f"vertices ({spec.path1}, {spec.path2}); use 'vts_common' ground truth"
            )
        return identity_ground_truth(n1, spec.mirror)
    if spec.vts1 is None or spec.vts2 is None:
        raise ValueError(f"{spec.name}: gt {spec.gt!r} needs the .vts files of both meshes (vts1, vts2)")
    return vts_ground_truth(spec.vts1, spec.vts2, n1, n2, sym1=spec.sym1, sym2=spec.sym2)


def identity_ground_truth(n: int, mirror: str | os.PathLike | None = None) -> Correspondence:
    """The `Correspondence` of two shapes of ``n`` vertices sharing vertex order, with the
    1-based per-vertex mirror map ``mirror`` of shape 1 (line i: the mirror of vertex i).

    Raises:
        ValueError: a malformed mirror map (file and line named) or one of another length.
    """
    if mirror is None:
        return Correspondence.identity(n)
    sym = read_indices(mirror, one_based=True, n=n, what="mirror map")
    if sym.shape[0] != n:
        raise ValueError(
            f"{mirror}: the mirror map has {sym.shape[0]} lines for a mesh of {n} "
            "vertices (line i: the mirror of vertex i)"
        )
    return Correspondence.identity(n, sym=sym)


def vts_ground_truth(
    vts1: str | os.PathLike,
    vts2: str | os.PathLike,
    n1: int,
    n2: int,
    *,
    sym1: str | os.PathLike | None = None,
    sym2: str | os.PathLike | None = None,
) -> Correspondence:
    """The `Correspondence` of 1-based ``.vts`` files (``vts1[k] <-> vts2[k]``) on meshes
    of ``n1`` and ``n2`` vertices, with the mirrored lists ``sym1`` / ``sym2`` (``X.sym.vts``)
    where given.

    Raises:
        ValueError: a malformed file (non-integer, out of range: file and line named) or
            lists of different lengths (both files named).
    """
    idx1, idx2 = read_vts(vts1, n=n1), read_vts(vts2, n=n2)
    _same_length(vts1, idx1, vts2, idx2)
    s1 = s2 = None
    if sym1 is not None:
        s1 = read_vts(sym1, n=n1)
        _same_length(vts1, idx1, sym1, s1)
    if sym2 is not None:
        s2 = read_vts(sym2, n=n2)
        _same_length(vts2, idx2, sym2, s2)
    return Correspondence(idx1=idx1, idx2=idx2, idx1_sym=s1, idx2_sym=s2)


def _same_length(p1: str | os.PathLike, a: np.ndarray, p2: str | os.PathLike, b: np.ndarray) -> None:
    if a.shape[0] != b.shape[0]:
        raise ValueError(
            f"{p2}: {b.shape[0]} lines where {p1} has {a.shape[0]}; the k-th lines of a pair of .vts "
            "files must name the same template point (wrong length)"
        )


def load_pair(spec: PairSpec) -> ShapePair:
    """Load the meshes and ground truth of a pair (`load_ground_truth`)."""
    m1, m2 = load_mesh(spec.path1), load_mesh(spec.path2)
    return ShapePair(name=spec.name, mesh1=m1, mesh2=m2, gt=load_ground_truth(spec, m1.n_vertices, m2.n_vertices))
