"""Index files: ``.vts`` ground truth, point maps, landmarks (host-only).

Formats:
    ``.vts``: one 1-based vertex index per line (as distributed with FAUST/TOSCA remeshes).
    point map: one 0-based index per line; line i is the vertex of shape 1 (SRC) matched to
    vertex i of shape 2 (TGT), the ``p2p_21`` convention.
    landmarks: one pair ``src_index tgt_index`` of 0-based indices per line.
    functions: a NumPy ``.npy`` array, (n,) or (n, q) (no pickles).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .mesh import atomic_write

__all__ = ["read_indices", "read_vts", "read_p2p", "write_p2p", "read_landmarks", "read_functions", "save_functions"]


def _read_int_table(path: str | os.PathLike, what: str, n_cols: int) -> np.ndarray:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such {what} file")
    rows = []
    with open(p, "r", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            parts = text.replace(",", " ").split()
            if len(parts) != n_cols:
                raise ValueError(
                    f"{p}:{lineno}: expected {n_cols} integer(s) per line in a {what} file, "
                    f"got {text!r}"
                )
            try:
                vals = [float(x) for x in parts]
            except ValueError:
                raise ValueError(f"{p}:{lineno}: not an integer: {text!r}") from None
            if not all(np.isfinite(v) and v == int(v) for v in vals):
                raise ValueError(f"{p}:{lineno}: not an integer: {text!r}")
            rows.append([int(v) for v in vals])
    if not rows:
        raise ValueError(f"{p}: the {what} file is empty")
    return np.asarray(rows, dtype=np.int64).reshape(-1, n_cols)


def _check_range(idx: np.ndarray, n: int | None, path, what: str) -> None:
    if idx.min() < 0:
        raise ValueError(f"{path}: negative index {int(idx.min())} in the {what} file")
    if n is not None and idx.max() >= n:
        raise ValueError(
            f"{path}: index {int(idx.max())} in the {what} file is out of range for a mesh "
            f"of {n} vertices"
        )


def read_indices(path: str | os.PathLike, *, one_based: bool, n: int | None = None, what: str = "index") -> np.ndarray:
    """Read one integer per line, returned 0-based, (m,) int64; checked against ``n``."""
    idx = _read_int_table(path, what, 1)[:, 0]
    if one_based:
        if idx.min() < 1:
            raise ValueError(f"{path}: index {int(idx.min())} in a 1-based {what} file")
        idx = idx - 1
    _check_range(idx, n, path, what)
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


def read_landmarks(path: str | os.PathLike, n1: int | None = None, n2: int | None = None) -> np.ndarray:
    """Read landmark pairs ``src tgt`` (0-based), (L, 2) int64, checked against n1, n2."""
    lm = _read_int_table(path, "landmark", 2)
    _check_range(lm[:, 0], n1, path, "landmark (source column)")
    _check_range(lm[:, 1], n2, path, "landmark (target column)")
    return lm


def read_functions(path: str | os.PathLike) -> np.ndarray:
    """Read functions from a ``.npy`` file (no pickles); shape and values are checked by
    the caller (`jfmaps.transfer_pipeline.check_functions`)."""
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
