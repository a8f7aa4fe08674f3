"""The shared benchmark data (``../shared/data`` or ``$JFMAPS_DATA``) and the embedded
sample pair (a TOSCA wolf pair shipped with the package), host-only.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import numpy as np

from jfmaps.data.datasets import ShapePair, _is_set, _manifest_set, _read_json, read_manifest
from jfmaps.data.truth import load_pair
from jfmaps.evaluate.errors import Correspondence
from jfmaps.mesh.record import make_mesh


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


def _shared_root(root) -> Path:
    root = find_shared_data() if root is None else Path(root)
    if root is None:
        raise FileNotFoundError("shared data not found; set JFMAPS_DATA to its folder")
    return root


def load_shared_pair(split: str, set_name: str, a: str, b: str, *, root: Path | None = None) -> ShapePair:
    """Load pair (a, b) of set ``set_name`` in ``split`` ('tests' or 'bench') of the shared
    data, a being shape 1 (source) and b shape 2 (target) (`read_manifest`, `load_pair`).

    Raises:
        FileNotFoundError: no shared data found.
        KeyError: unknown set or pair.
    """
    root = _shared_root(root)
    manifest = root / "manifest.json"
    info = _read_json(manifest).get(split, {}).get(set_name)
    if not _is_set(info):
        raise KeyError(f"{manifest}: no set {set_name!r} in split {split!r}")
    return load_pair(_manifest_set(dict(info, pairs=[[a, b]]), set_name, root, split, manifest)[0])


def shared_pairs(split: str, set_name: str, *, root: Path | None = None) -> list[tuple[str, str]]:
    """The (a, b) pair names listed for a set in the manifest."""
    root = _shared_root(root)
    return [tuple(p) for p in _read_json(root / "manifest.json")[split][set_name]["pairs"]]


def manifest_pairs(manifest: str | os.PathLike, split: str, sets: list[str] | None = None) -> list[ShapePair]:
    """Every pair listed by a manifest (the format of the shared data's ``manifest.json``)
    for a split, in the manifest's order, loaded with their ground truth: the sets ``sets``
    (default: all of the split). `read_manifest` then `load_pair` on each.

    Args:
        manifest: the ``manifest.json`` file or its folder.
        split: e.g. ``"bench"``.
        sets: set names of the split.

    Returns:
        `ShapePair` s.

    Raises:
        FileNotFoundError: no manifest there, or a listed mesh is missing.
        ValueError: an unknown split or set (the message lists the known ones).
    """
    return [load_pair(spec) for spec in read_manifest(manifest, split, sets).pairs]
