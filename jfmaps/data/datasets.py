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
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Literal, cast, get_args

from jfmaps.evaluate.errors import Correspondence
from jfmaps.mesh.record import Mesh


@dataclasses.dataclass(frozen=True)
class ShapePair:
    """Two meshes and their ground truth; shape 1 is the source, shape 2 the target."""

    name: str
    mesh1: Mesh
    mesh2: Mesh
    gt: Correspondence


GtKind = Literal["identity", "vts_common"]


_SPLIT_HINT = "give it with --split (API: split=...)"


@dataclasses.dataclass(frozen=True)
class PairSpec:
    """One pair of a collection, by file (nothing is loaded until `load_pair`).

    Shape 1 (``path1``) is the source, shape 2 (``path2``) the target; the point map to
    evaluate is ``p2p_21`` (n2,).

    Attributes:
        name: ``"SET:A-B"``.
        set_name: the set the pair belongs to.
        path1, path2: the mesh files.
        gt: ``"identity"`` (shared vertex order) or ``"vts_common"`` (``vts1[k] <-> vts2[k]``).
        vts1, vts2: the 1-based ``.vts`` files of the shapes (``vts_common``).
        sym1, sym2: the mirrored ``.vts`` lists (``X.sym.vts``) of shape 1 or 2, or None.
        mirror: for ``identity``, a 1-based per-vertex mirror map of shape 1 (line i: the
            mirror of vertex i), or None.
    """

    name: str
    set_name: str
    path1: Path
    path2: Path
    gt: GtKind
    vts1: Path | None = None
    vts2: Path | None = None
    sym1: Path | None = None
    sym2: Path | None = None
    mirror: Path | None = None

    @property
    def has_sym(self) -> bool:
        """Whether a mirrored (symmetry-aware) ground truth exists."""
        return any(p is not None for p in (self.sym1, self.sym2, self.mirror))


@dataclasses.dataclass(frozen=True)
class Dataset:
    """A collection of shape pairs with ground truth (`read_manifest`, `read_folder`).

    Attributes:
        source: the manifest file or folder read.
        pairs: the pairs, in the order listed.
    """

    source: Path
    pairs: tuple[PairSpec, ...]

    @property
    def meshes(self) -> tuple[Path, ...]:
        """The distinct mesh files of all pairs (resolved), in first-use order: each is
        loaded and its basis computed once however many pairs use it."""
        return tuple(dict.fromkeys(p.resolve() for s in self.pairs for p in (s.path1, s.path2)))

    @property
    def inputs(self) -> tuple[Path, ...]:
        """Every file the collection reads (meshes and ground truth), for output checks."""
        files = [self.source] if self.source.is_file() else []
        for s in self.pairs:
            files += [p for p in (s.path1, s.path2, s.vts1, s.vts2, s.sym1, s.sym2, s.mirror) if p is not None]
        return tuple(dict.fromkeys(Path(p).resolve() for p in files))


def _gt_kind(text, where: str) -> GtKind:
    """The ground-truth kind of a manifest ``gt`` entry: its first word (the shared
    manifest adds explanations, e.g. ``"vts_common (k = FAUST template vertex)"``)."""
    first = re.match(r"\s*([A-Za-z_]+)", text) if isinstance(text, str) else None
    word = first.group(1) if first is not None else ""
    if word not in get_args(GtKind):
        raise ValueError(
            f"{where}: gt {text!r} is not one of {get_args(GtKind)}; write gt as "
            "'identity' (shared vertex order) or 'vts_common' (corres/X.vts lists)"
        )
    return cast(GtKind, word)  # one of GtKind (checked above)


def _vts_of(mesh: Path, set_dir: Path, suffix: str = ".vts") -> Path | None:
    """The ``.vts`` file of a mesh: ``corres/X.vts`` beside it, else ``X.vts`` beside it;
    a mesh from another folder than its set's (the FAUST remeshings' original shapes)
    also looks for the set's ``sampleID.vts``. None when absent."""
    for cand in (mesh.parent / "corres" / f"{mesh.stem}{suffix}", mesh.parent / f"{mesh.stem}{suffix}"):
        if cand.is_file():
            return cand
    if suffix == ".vts" and mesh.parent.resolve() != set_dir.resolve() and (set_dir / "sampleID.vts").is_file():
        return set_dir / "sampleID.vts"
    return None


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such manifest; give a manifest.json or a folder of meshes")
    try:
        with open(path) as fh:
            data = json.load(fh)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a manifest is a JSON object of splits (or of sets)")
    return data


def _is_set(entry) -> bool:
    return isinstance(entry, dict) and "pairs" in entry


def manifest_splits(path: str | os.PathLike) -> dict[str, list[str]]:
    """The splits of a manifest and their sets: ``{split: [set, ...]}`` (``""`` for a
    manifest whose top level is the sets themselves)."""
    data = _read_json(Path(path))
    if any(_is_set(v) for v in data.values()):
        return {"": [k for k, v in data.items() if _is_set(v)]}
    return {
        k: [s for s, e in v.items() if _is_set(e)]
        for k, v in data.items()
        if isinstance(v, dict) and any(_is_set(e) for e in v.values())
    }


def read_manifest(path: str | os.PathLike, split: str | None = None, sets: Sequence[str] | None = None) -> Dataset:
    """The pairs of a manifest in the format of the shared data's ``manifest.json``.

    The manifest maps split -> set -> ``{"files": {name: path}, "gt": "identity" |
    "vts_common", "sym": ..., "pairs": [[a, b], ...]}`` (or set -> ... directly, with no
    splits). Paths are relative to the manifest's folder; a pair name that is not in
    ``files`` is ``<set folder>/<name>.off``. Ground truth: ``identity`` (shared vertex
    order; ``sym`` may name a 1-based per-vertex mirror file, as its first word) or
    ``vts_common`` (``corres/X.vts`` beside each mesh, 1-based, ``A.vts[k] <-> B.vts[k]``;
    mirrored truth from ``corres/X.sym.vts`` where present, required when ``sym`` is
    given). Only paths are read here; `load_pair` reads the files.

    Args:
        path: the manifest file, or a folder holding ``manifest.json``.
        split: the split to read; may be omitted when the manifest has one.
        sets: the sets to read (default: all of the split), in this order.

    Returns:
        `Dataset`.

    Raises:
        FileNotFoundError: no manifest, or a listed mesh file is missing.
        ValueError: unknown split or set, or a malformed entry (named, with the remedy).

    Example:
        >>> ds = read_manifest("../shared/data/manifest.json", "bench", ["tosca_5k"])  # doctest: +SKIP
        >>> len(ds.pairs)  # doctest: +SKIP
        7
    """
    path = Path(path)
    if path.is_dir():
        path = path / "manifest.json"
    data = _read_json(path)
    root = path.parent
    splits = manifest_splits(path)
    if not splits or not any(splits.values()):
        raise ValueError(f"{path}: no sets found (a set is an object with 'files', 'gt' and 'pairs')")
    if "" in splits:
        if split:
            raise ValueError(f"{path}: the manifest has no splits, only sets; drop --split {split}")
        entries = data
    elif split is None:
        if len(splits) > 1:
            raise ValueError(f"{path}: the manifest has splits {', '.join(splits)}; {_SPLIT_HINT}")
        split = next(iter(splits))
        entries = data[split]
    elif split not in splits:
        raise ValueError(f"{path}: no split {split!r}; choose one of {', '.join(splits)}")
    else:
        entries = data[split]
    available = splits[split or ""]
    chosen = list(available) if not sets else list(sets)
    unknown = [s for s in chosen if s not in available]
    if unknown:
        raise ValueError(
            f"{path}: unknown set {unknown[0]!r}"
            + (f" in split {split!r}" if split else "")
            + f"; choose among {', '.join(available)}"
        )
    pairs = []
    for set_name in chosen:
        pairs += _manifest_set(entries[set_name], set_name, root, split or "", path)
    return Dataset(source=path, pairs=tuple(pairs))


def _manifest_set(info: dict, set_name: str, root: Path, split: str, manifest: Path) -> list[PairSpec]:
    where = f"{manifest}: set {set_name!r}"
    files = info.get("files", {})
    if not isinstance(files, dict):
        raise ValueError(f"{where}: 'files' must map shape names to paths")
    kind = _gt_kind(info.get("gt"), where)
    set_dir = root / split / set_name
    if files:
        parents = {(root / f).parent for f in files.values()}
        if len(parents) == 1:
            set_dir = parents.pop()
    raw_pairs = info.get("pairs")
    if not isinstance(raw_pairs, list) or not all(isinstance(p, (list, tuple)) and len(p) == 2 for p in raw_pairs):
        raise ValueError(f"{where}: 'pairs' must be a list of [source, target] names")

    def mesh_path(name: str) -> Path:
        p = root / files[name] if name in files else (set_dir / f"{name}.off")
        if not p.is_file():
            raise FileNotFoundError(f"{where}: mesh {name!r}: no such file {p}")
        return p

    mirror = None
    if kind == "identity" and isinstance(info.get("sym"), str):
        # e.g. "tests/tosca_wolf/wolf.sym.txt: line i (1-based) holds ..."
        mirror = root / info["sym"].split(":", 1)[0].strip()
        if not mirror.is_file():
            raise FileNotFoundError(f"{where}: no such mirror file {mirror} (named by 'sym')")
    out = []
    for a, b in raw_pairs:
        pa, pb = mesh_path(a), mesh_path(b)
        name = f"{set_name}:{Path(a).name}-{Path(b).name}"
        if kind == "identity":
            out.append(PairSpec(name, set_name, pa, pb, kind, mirror=mirror))
            continue
        vts: list[Path] = []
        for p in (pa, pb):
            v = _vts_of(p, set_dir)
            if v is None:
                raise FileNotFoundError(
                    f"{where}: no ground truth for {p}: expected {p.parent / 'corres' / (p.stem + '.vts')}"
                )
            vts.append(v)
        sym = [_vts_of(p, set_dir, ".sym.vts") for p in (pa, pb)]
        if "sym" in info and sym == [None, None]:
            raise FileNotFoundError(
                f"{where}: 'sym' is given but neither {pa.stem}.sym.vts nor {pb.stem}.sym.vts exists in corres/"
            )
        # the mirrored truth on one side only: A.vts[k] <-> B.sym.vts[k] (or A.sym <-> B)
        sym1 = sym[0] if sym[0] is not None and vts[0].name != "sampleID.vts" else None
        sym2 = sym[1] if sym1 is None else None
        out.append(PairSpec(name, set_name, pa, pb, kind, vts1=vts[0], vts2=vts[1], sym1=sym1, sym2=sym2))
    return out


MESH_GLOBS = ("*.off", "*.ply", "*.obj")


def read_folder(path: str | os.PathLike, pairs_file: str | os.PathLike | None = None) -> Dataset:
    """The pairs of a plain folder of meshes with 1-based ``.vts`` ground truth.

    Layout: ``DIR/X.off`` (or .ply, .obj) and ``DIR/corres/X.vts`` for every mesh X
    (``A.vts[k] <-> B.vts[k]``), optionally ``DIR/corres/X.sym.vts`` (mirrored truth), and
    optionally ``DIR/pairs.txt``: one pair ``A B`` of mesh names (no suffix) per line,
    shape A the source; without it, all pairs ``(A, B)`` with A before B in name order.

    Args:
        path: the folder.
        pairs_file: a pairs list other than ``DIR/pairs.txt``.

    Returns:
        `Dataset` (one set, named after the folder).

    Raises:
        FileNotFoundError: no such folder, no meshes, no ``corres/`` folder or a missing
            ``.vts`` file.
        ValueError: a malformed pairs list (file and line named) or an unknown mesh in it.
    """
    d = Path(path)
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: no such folder or manifest")
    meshes: dict[str, Path] = {}
    for pattern in MESH_GLOBS:
        for p in sorted(d.glob(pattern)):
            if p.stem in meshes:
                raise ValueError(f"{d}: two meshes named {p.stem!r} ({meshes[p.stem].name}, {p.name}); keep one")
            meshes[p.stem] = p
    if len(meshes) < 2:
        raise FileNotFoundError(
            f"{d}: fewer than two meshes (.off, .ply, .obj); give a folder of "
            "meshes with corres/X.vts, or a manifest.json"
        )
    corres = d / "corres"
    if not corres.is_dir():
        raise FileNotFoundError(
            f"{d}: no corres/ folder of 1-based .vts ground truth (corres/X.vts per "
            "mesh X); for meshes sharing vertex order write a manifest with gt 'identity'"
        )
    names = sorted(meshes)
    pf = Path(pairs_file) if pairs_file is not None else d / "pairs.txt"
    if pairs_file is not None or pf.is_file():
        listed = _read_pairs(pf, meshes)
    else:
        listed = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    out = []
    for a, b in listed:
        pa, pb = meshes[a], meshes[b]
        vts, sym = [], []
        for p in (pa, pb):
            v = corres / f"{p.stem}.vts"
            if not v.is_file():
                raise FileNotFoundError(f"{d}: no ground truth for {p.name}: expected {v}")
            vts.append(v)
            sym.append(corres / f"{p.stem}.sym.vts" if (corres / f"{p.stem}.sym.vts").is_file() else None)
        sym1, sym2 = (sym[0], None) if sym[0] is not None else (None, sym[1])
        out.append(
            PairSpec(f"{d.name}:{a}-{b}", d.name, pa, pb, "vts_common", vts1=vts[0], vts2=vts[1], sym1=sym1, sym2=sym2)
        )
    return Dataset(source=d, pairs=tuple(out))


def _read_pairs(path: Path, meshes: dict) -> list[tuple[str, str]]:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such pairs file")
    out = []
    with open(path, errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            parts = text.replace(",", " ").split()
            if len(parts) != 2:
                raise ValueError(f"{path}:{lineno}: expected two mesh names 'A B', got {text!r}")
            for n in parts:
                if n not in meshes:
                    raise ValueError(f"{path}:{lineno}: no mesh named {n!r} in {path.parent}")
            out.append((parts[0], parts[1]))
    if not out:
        raise ValueError(f"{path}: the pairs file is empty")
    return out


def open_dataset(path: str | os.PathLike, split: str | None = None, sets: Sequence[str] | None = None) -> Dataset:
    """`read_manifest` for a ``.json`` file or a folder holding ``manifest.json``, else
    `read_folder` (``split`` and ``sets`` then refused)."""
    p = Path(path)
    if p.suffix.lower() == ".json" or (p.is_dir() and (p / "manifest.json").is_file()):
        return read_manifest(p, split, sets)
    if not p.exists():
        raise FileNotFoundError(
            f"{p}: no such manifest or folder; give a manifest.json or a folder of meshes with corres/X.vts"
        )
    if p.is_file():
        raise ValueError(f"{p}: not a manifest (.json) nor a folder of meshes")
    if split or sets:
        raise ValueError(f"{p}: a folder of meshes has no splits or sets; drop --split/--sets or write a manifest")
    return read_folder(p)
