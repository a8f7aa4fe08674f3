"""Index files: ``.vts`` ground truth, point maps, landmarks (host-only).

Formats:
    ``.vts``: one 1-based vertex index per line (as distributed with FAUST/TOSCA remeshes).
    point map: one 0-based index per line; line i is the vertex of shape 1 (SRC) matched to
    vertex i of shape 2 (TGT), the ``p2p_21`` convention.
    landmarks: one pair ``src_index tgt_index`` of 0-based indices per line.
    functions: a NumPy ``.npy`` array, (n,) or (n, q) (no pickles).
    learned weights: a NumPy ``.npz`` archive written by `save_weights` (no pickles): the
    per-descriptor weights and the recipe they belong to.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from jfmaps.files import atomic_write


def _read_int_table(path: str | os.PathLike, what: str, n_cols: int, *, with_lines: bool = False):
    """(m, n_cols) int64 rows of an integer table; with ``with_lines`` also the (m,) 1-based
    line number of each row (blank and ``#`` comment lines are skipped), for messages."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such {what} file")
    rows, linenos = [], []
    with open(p, errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            parts = text.replace(",", " ").split()
            if len(parts) != n_cols:
                raise ValueError(f"{p}:{lineno}: expected {n_cols} integer(s) per line in a {what} file, got {text!r}")
            try:
                vals = [float(x) for x in parts]
            except ValueError:
                raise ValueError(f"{p}:{lineno}: not an integer: {text!r}") from None
            if not all(np.isfinite(v) and v == int(v) for v in vals):
                raise ValueError(f"{p}:{lineno}: not an integer: {text!r}")
            rows.append([int(v) for v in vals])
            linenos.append(lineno)
    if not rows:
        raise ValueError(f"{p}: the {what} file is empty")
    table = np.asarray(rows, dtype=np.int64).reshape(-1, n_cols)
    return (table, np.asarray(linenos, dtype=np.int64)) if with_lines else table


def _check_range(
    idx: np.ndarray, n: int | None, path, what: str, lines: np.ndarray | None = None, offset: int = 0
) -> None:
    """Every index in [0, n); the message names the first offending line (``lines``: the
    line of each entry) and shows the index as written (``offset`` added back)."""

    def where(i: int) -> str:
        return f"{path}:{int(lines[i])}" if lines is not None else f"{path}"

    neg = np.flatnonzero(idx < 0)
    if neg.size:
        i = int(neg[0])
        raise ValueError(f"{where(i)}: negative index {int(idx[i]) + offset} in the {what} file")
    if n is not None:
        big = np.flatnonzero(idx >= n)
        if big.size:
            i = int(big[0])
            raise ValueError(
                f"{where(i)}: index {int(idx[i]) + offset} in the {what} file is out of range for "
                f"a mesh of {n} vertices" + (" (the file is 1-based: 1..n)" if offset else "")
            )


def read_indices(path: str | os.PathLike, *, one_based: bool, n: int | None = None, what: str = "index") -> np.ndarray:
    """Read one integer per line, returned 0-based, (m,) int64; checked against ``n``.

    Raises:
        ValueError: missing or empty file, a line that is not one integer, or an index out
            of range (below 1 in a 1-based file, or >= ``n`` 0-based), naming file and line.
    """
    table, lines = _read_int_table(path, what, 1, with_lines=True)
    idx = table[:, 0]
    if one_based:
        low = np.flatnonzero(idx < 1)
        if low.size:
            i = int(low[0])
            raise ValueError(
                f"{path}:{int(lines[i])}: index {int(idx[i])} in a 1-based {what} file (indices start at 1)"
            )
        idx = idx - 1
    _check_range(idx, n, path, what, lines, offset=1 if one_based else 0)
    return idx


def read_vts(path: str | os.PathLike, n: int | None = None) -> np.ndarray:
    """Read a 1-based ``.vts`` file, returned 0-based (m,) int64."""
    return read_indices(path, one_based=True, n=n, what=".vts")


def read_p2p(path: str | os.PathLike, n2: int | None = None, n1: int | None = None) -> np.ndarray:
    """Read a point map file (0-based), (n2,) int64; its length must be ``n2`` if given."""
    p2p = read_indices(path, one_based=False, n=n1, what="point map")
    if n2 is not None and p2p.shape[0] != n2:
        raise ValueError(
            f"{path}: the point map has {p2p.shape[0]} lines but the target mesh has {n2} "
            "vertices (line i must give the source vertex of target vertex i)"
        )
    return p2p


def write_p2p(path: str | os.PathLike, p2p_21) -> None:
    """Write a point map, one 0-based index per line, atomically."""
    arr = np.asarray(p2p_21, dtype=np.int64).ravel()
    atomic_write(path, lambda tmp: np.savetxt(tmp, arr, fmt="%d"))


def read_pair_list(path: str | os.PathLike) -> list[tuple[Path, Path, Path]]:
    """Read a list of pairs to match (``jfmaps match --pairs``): one ``SRC TGT OUT`` line
    per pair (whitespace-separated paths; relative ones are relative to the list's own
    folder; blank lines and ``#`` comments skipped), checked before any work: every SRC
    and TGT exists, no OUT is an input or another pair's OUT, every OUT's folder exists.

    Raises:
        ValueError: naming the file, the line and the remedy.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the pair list ({exc.strerror or exc})") from None
    base = path.parent
    pairs = []
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.split()
        if len(fields) != 3:
            raise ValueError(f"{path}:{no}: expected 'SRC TGT OUT' (three paths), got {len(fields)} fields")
        src, tgt, out = (base / f for f in fields)
        for p in (src, tgt):
            if not p.is_file():
                raise ValueError(f"{path}:{no}: {p} is not a file; fix the path (relative to {base})")
        if not out.parent.is_dir():
            raise ValueError(f"{path}:{no}: the folder of {out} does not exist; create it first")
        pairs.append((src, tgt, out))
    if not pairs:
        raise ValueError(f"{path}: no pairs; write one 'SRC TGT OUT' line per pair")
    inputs = {p.resolve() for src, tgt, _ in pairs for p in (src, tgt)}
    seen: set[Path] = set()
    for _, _, out in pairs:
        r = out.resolve()
        if r in inputs:
            raise ValueError(f"{path}: the output {out} is one of the input meshes; choose another output path")
        if r in seen:
            raise ValueError(f"{path}: the output {out} appears twice; give each pair its own output")
        seen.add(r)
    return pairs


def read_landmarks(path: str | os.PathLike, n1: int | None = None, n2: int | None = None) -> np.ndarray:
    """Read landmark pairs ``src tgt`` (0-based), (L, 2) int64, checked against n1, n2."""
    lm = _read_int_table(path, "landmark", 2)
    _check_range(lm[:, 0], n1, path, "landmark (source column)")
    _check_range(lm[:, 1], n2, path, "landmark (target column)")
    return lm


def read_functions(path: str | os.PathLike) -> np.ndarray:
    """Read functions from a ``.npy`` file (no pickles); shape and values are checked by
    the caller (`jfmaps.transfer.meshes.check_functions`)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such function file")
    try:
        return np.load(p, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ValueError(f"{p}: not a readable .npy array ({exc}); save it with numpy.save") from None


def save_functions(path: str | os.PathLike, g) -> None:
    """Write functions to a ``.npy`` file, atomically."""
    arr = np.asarray(g)
    atomic_write(path, lambda tmp: np.save(tmp, arr, allow_pickle=False))
