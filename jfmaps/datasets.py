"""Shape pairs with ground truth: the embedded sample pair and the shared benchmark data
(host-only).

The embedded pair is TOSCA wolf0 / wolf1 (Bronstein, Bronstein & Kimmel, "Numerical
geometry of non-rigid shapes", Springer 2008; 4,344 vertices, shared connectivity, so the
ground truth is the identity; a per-vertex left-right mirror map is included).

The shared data (``../shared/data``, or ``$JFMAPS_DATA``) is described by its
``manifest.json``: ``gt`` is ``identity`` or ``vts_common`` (``corres/X.vts``, 1-based,
``A.vts[k] <-> B.vts[k]``), with mirrored truth from ``corres/X.sym.vts`` or a per-vertex
mirror file.
"""

from __future__ import annotations

import dataclasses
import json
import os
from importlib import resources
from pathlib import Path

import numpy as np

from .evaluate import Correspondence
from .io import read_indices, read_vts
from .mesh import Mesh, load_mesh, make_mesh

__all__ = ["ShapePair", "load_sample_pair", "find_shared_data", "load_shared_pair", "shared_pairs", "manifest_pairs"]


@dataclasses.dataclass(frozen=True)
class ShapePair:
    """Two meshes and their ground truth; shape 1 is the source, shape 2 the target."""

    name: str
    mesh1: Mesh
    mesh2: Mesh
    gt: Correspondence


def load_sample_pair() -> ShapePair:
    """The embedded TOSCA wolf0 (shape 1) / wolf1 (shape 2) pair, identity ground truth
    with the mirror map.

    Example:
        >>> pair = load_sample_pair()
        >>> pair.mesh1.n_vertices
        4344
    """
    with resources.files("jfmaps").joinpath("data", "tosca_wolf.npz").open("rb") as fh:
        z = np.load(fh)
        v1, v2, faces, sym = z["vertices1"], z["vertices2"], z["faces"], z["sym"]
    return ShapePair(
        name="tosca_wolf0-wolf1",
        mesh1=make_mesh(v1, faces),
        mesh2=make_mesh(v2, faces),
        gt=Correspondence.identity(v1.shape[0], sym=sym.astype(np.int64)),
    )


def find_shared_data(start: str | os.PathLike | None = None) -> Path | None:
    """The shared data folder: ``$JFMAPS_DATA``, else the first ``shared/data`` holding a
    ``manifest.json`` in ``start`` (default: the working directory) or above it; None when
    absent."""
    env = os.environ.get("JFMAPS_DATA")
    if env:
        p = Path(env)
        return p if (p / "manifest.json").is_file() else None
    here = Path.cwd() if start is None else Path(start)
    for d in (here.resolve(), *here.resolve().parents):
        if (d / "shared" / "data" / "manifest.json").is_file():
            return d / "shared" / "data"
    return None


def _manifest(root: Path) -> dict:
    with open(root / "manifest.json") as fh:
        return json.load(fh)


def load_shared_pair(split: str, set_name: str, a: str, b: str, *, root: Path | None = None) -> ShapePair:
    """Load pair (a, b) of set ``set_name`` in ``split`` ('tests' or 'bench') of the shared
    data, a being shape 1 (source) and b shape 2 (target).

    Raises:
        FileNotFoundError: no shared data found.
        KeyError: unknown set or shape.
    """
    root = find_shared_data() if root is None else Path(root)
    if root is None:
        raise FileNotFoundError("shared data not found; set JFMAPS_DATA to its folder")
    info = _manifest(root)[split][set_name]
    base = root / split / set_name

    def path_of(name: str) -> Path:
        if name in info["files"]:
            return root / info["files"][name]
        return (base / f"{name}.off").resolve()

    pa, pb = path_of(a), path_of(b)
    m1, m2 = load_mesh(pa), load_mesh(pb)
    gt_kind = info["gt"]
    if gt_kind == "identity":
        sym = None
        # e.g. "tests/tosca_wolf/wolf.sym.txt: line i (1-based) holds ..."
        sym_file = root / info.get("sym", "").split(":", 1)[0].strip()
        if "sym" in info and sym_file.is_file():
            sym = read_indices(sym_file, one_based=True, n=m1.n_vertices, what="mirror map")
        gt = Correspondence.identity(m1.n_vertices, sym=sym)
    else:
        ca, cb = (p.parent / "corres" if (p.parent / "corres").is_dir() else p.parent for p in (pa, pb))
        if set_name == "faust_cross":  # the original shape's samples are listed apart
            ca, idx1 = None, read_vts(base / "sampleID.vts", n=m1.n_vertices)
        else:
            idx1 = read_vts(ca / f"{a}.vts", n=m1.n_vertices)
        idx2 = read_vts(cb / f"{pb.stem}.vts", n=m2.n_vertices)
        sym1 = sym2 = None
        if ca is not None and (ca / f"{a}.sym.vts").is_file():
            sym1 = read_vts(ca / f"{a}.sym.vts", n=m1.n_vertices)
        elif (cb / f"{pb.stem}.sym.vts").is_file():
            sym2 = read_vts(cb / f"{pb.stem}.sym.vts", n=m2.n_vertices)
        gt = Correspondence(idx1=idx1, idx2=idx2, idx1_sym=sym1, idx2_sym=sym2)
    return ShapePair(name=f"{set_name}:{Path(a).name}-{Path(b).name}", mesh1=m1, mesh2=m2, gt=gt)


def shared_pairs(split: str, set_name: str, *, root: Path | None = None) -> list[tuple[str, str]]:
    """The (a, b) pair names listed for a set in the manifest."""
    root = find_shared_data() if root is None else Path(root)
    if root is None:
        raise FileNotFoundError("shared data not found; set JFMAPS_DATA to its folder")
    return [tuple(p) for p in _manifest(root)[split][set_name]["pairs"]]


def manifest_pairs(manifest: str | os.PathLike, split: str, sets: list[str] | None = None) -> list[ShapePair]:
    """Every pair listed by a manifest (the format of the shared data's ``manifest.json``)
    for a split, in the manifest's order: the sets ``sets`` (default: all of the split).

    Args:
        manifest: the ``manifest.json`` file or its folder.
        split: e.g. ``"bench"``.
        sets: set names of the split.

    Returns:
        `ShapePair` s with their ground truth (`load_shared_pair`).

    Raises:
        ValueError: no manifest there, or an unknown split or set (the message lists the
            known ones).
    """
    path = Path(manifest)
    root = path if path.is_dir() else path.parent
    if path.name != "manifest.json" and not path.is_dir() or not (root / "manifest.json").is_file():
        raise ValueError(f"{path}: no manifest.json there; give the manifest.json of a dataset or its folder")
    try:
        info = _manifest(root)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{root / 'manifest.json'}: not valid JSON ({exc})") from None
    splits = [k for k, v in info.items() if isinstance(v, dict) and k != "format"]
    if split not in splits:
        raise ValueError(f"{root / 'manifest.json'} has no split {split!r}; it has {splits}")
    known = list(info[split])
    chosen = known if sets is None else sets
    unknown = [s for s in chosen if s not in known]
    if unknown or not chosen:
        raise ValueError(f"split {split!r} of {root / 'manifest.json'} has no set(s) {unknown}; it has {known}")
    return [load_shared_pair(split, s, a, b, root=root) for s in chosen for a, b in shared_pairs(split, s, root=root)]
