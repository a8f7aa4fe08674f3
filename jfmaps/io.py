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

import dataclasses
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from .mesh import atomic_write

__all__ = [
    "read_indices",
    "read_vts",
    "read_p2p",
    "write_p2p",
    "read_landmarks",
    "read_functions",
    "save_functions",
    "WeightsFile",
    "save_weights",
    "load_weights",
]

WEIGHTS_FORMAT = "jfmaps-weights"
WEIGHTS_VERSION = 2  # 2: optional learned WKS scales (wks_positions, wks_log_sigma)
WEIGHTS_READABLE = (1, 2)


def _read_int_table(path: str | os.PathLike, what: str, n_cols: int, *, with_lines: bool = False):
    """(m, n_cols) int64 rows of an integer table; with ``with_lines`` also the (m,) 1-based
    line number of each row (blank and ``#`` comment lines are skipped), for messages."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such {what} file")
    rows, linenos = [], []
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
            linenos.append(lineno)
    if not rows:
        raise ValueError(f"{p}: the {what} file is empty")
    table = np.asarray(rows, dtype=np.int64).reshape(-1, n_cols)
    return (table, np.asarray(linenos, dtype=np.int64)) if with_lines else table


def _check_range(idx: np.ndarray, n: int | None, path, what: str, lines: np.ndarray | None = None,
                 offset: int = 0) -> None:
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
            raise ValueError(f"{path}:{int(lines[i])}: index {int(idx[i])} in a 1-based {what} file "
                             "(indices start at 1)")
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


@dataclasses.dataclass(frozen=True)
class WeightsFile:
    """Learned weights and the recipe they belong to (`save_weights`, `load_weights`).

    Attributes:
        config: the `jfmaps.recipe.MatchConfig` the weights were learned with
            (uncompressed operators, no weight candidates).
        weights: `jfmaps.fmap.FmapWeights` of NumPy float64 arrays: desc (p,), comm (p,),
            lap and orient scalars, and ``wks`` (`jfmaps.WksParams`: positions (p,),
            log_sigma ()) or None; p = ``config.descriptors.count``.
        training: what produced them (pairs, steps, losses, ...): JSON-able dict.
    """

    config: object
    weights: object
    training: dict


def _check_weights_recipe(config, weights, where: str) -> None:
    p = config.descriptors.count
    for name in ("desc", "comm"):
        shape = np.shape(getattr(weights, name))
        if shape != (p,):
            raise ValueError(f"{where}: {name} weights have shape {shape}, the recipe has {p} descriptors")
    for name in ("lap", "orient"):
        if np.shape(getattr(weights, name)) != ():
            raise ValueError(f"{where}: the {name} weight must be a scalar")
    if config.fit.compressed(p) or config.extra_candidates:
        raise ValueError(f"{where}: per-descriptor weights need compress=False and candidates=() in the recipe")
    if weights.wks is not None:
        if config.descriptors.kind != "wks":
            raise ValueError(f"{where}: learned WKS scales need descriptor 'wks', the recipe has "
                             f"{config.descriptors.kind!r}")
        for name, shape in (("positions", (p,)), ("log_sigma", ())):
            if np.shape(getattr(weights.wks, name)) != shape:
                raise ValueError(f"{where}: the WKS {name} have shape {np.shape(getattr(weights.wks, name))}, "
                                 f"the recipe needs {shape}")


def save_weights(path: str | os.PathLike, config, weights, training: dict | None = None) -> None:
    """Write learned weights with their recipe to an ``.npz`` archive, atomically.

    Keys: ``format`` ("jfmaps-weights"), ``version``, ``recipe`` (JSON of
    ``config.to_flat()``), ``training`` (JSON), and float64 ``desc`` (p,), ``comm`` (p,),
    ``lap`` (), ``orient`` (), and with learned WKS scales ``wks_positions`` (p,) and
    ``wks_log_sigma`` (); no pickled objects.

    Args:
        path: output path, ending in ``.npz``.
        config: `jfmaps.recipe.MatchConfig` (compress=False, candidates=()).
        weights: `jfmaps.fmap.FmapWeights` with per-descriptor desc and comm (and
            optionally ``wks``).
        training: optional JSON-able description of the training run.

    Raises:
        ValueError: the path does not end in .npz, or the weights do not fit the recipe.
    """
    from .recipe import check_weights

    p = Path(path)
    if p.suffix != ".npz":
        raise ValueError(f"{p}: learned weights are written as .npz; name the file *.npz")
    _check_weights_recipe(config, weights, str(p))
    check_weights(weights)
    arrays = {
        "format": np.asarray(WEIGHTS_FORMAT),
        "version": np.asarray(WEIGHTS_VERSION),
        "recipe": np.asarray(json.dumps(config.to_flat())),
        "training": np.asarray(json.dumps(training or {})),
        **{name: np.asarray(getattr(weights, name), dtype=np.float64) for name in ("desc", "comm", "lap", "orient")},
    }
    if weights.wks is not None:
        arrays |= {f"wks_{name}": np.asarray(getattr(weights.wks, name), dtype=np.float64)
                   for name in ("positions", "log_sigma")}

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    atomic_write(p, write)


def load_weights(path: str | os.PathLike) -> WeightsFile:
    """Read a file written by `save_weights` (no pickles), checking that it is one; files
    of version 1 (no WKS scales) load with ``weights.wks = None``.

    Returns:
        `WeightsFile`.

    Raises:
        ValueError: a missing, unreadable, corrupt or foreign file, or weights that do not
            fit their recipe; the message names the file.
    """
    from .descriptors import WksParams
    from .fmap import FmapWeights
    from .recipe import MatchConfig, check_weights

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such weights file")
    try:
        with np.load(p, allow_pickle=False) as z:
            if "format" not in z.files or str(z["format"]) != WEIGHTS_FORMAT:
                raise ValueError(f"{p}: not a jfmaps weights file (write one with `jfmaps learn`)")
            if int(z["version"]) not in WEIGHTS_READABLE:
                raise ValueError(f"{p}: weights file version {int(z['version'])}; this jfmaps reads "
                                 f"versions {', '.join(map(str, WEIGHTS_READABLE))}")
            flat = json.loads(str(z["recipe"]))
            training = json.loads(str(z["training"]))
            arrays = {name: np.asarray(z[name], dtype=np.float64) for name in ("desc", "comm", "lap", "orient")}
            if "wks_positions" in z.files:
                arrays["wks"] = WksParams(positions=np.asarray(z["wks_positions"], dtype=np.float64),
                                          log_sigma=np.asarray(z["wks_log_sigma"], dtype=np.float64))
    except (OSError, EOFError, KeyError, zipfile.BadZipFile, json.JSONDecodeError, TypeError) as exc:
        raise ValueError(f"{p}: not a readable jfmaps weights file ({type(exc).__name__}: {exc})") from None
    except ValueError as exc:
        if str(exc).startswith(str(p)):
            raise
        raise ValueError(f"{p}: not a readable jfmaps weights file ({exc})") from None
    if not isinstance(flat, dict) or not isinstance(training, dict):
        raise ValueError(f"{p}: the recipe or training record is not a JSON object")
    if flat.get("candidates") is not None:
        flat["candidates"] = tuple(tuple(c) for c in flat["candidates"])
    try:
        config = MatchConfig.from_flat(**flat)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{p}: the stored recipe is invalid ({exc})") from None
    weights = FmapWeights(**arrays)
    _check_weights_recipe(config, weights, str(p))
    try:
        check_weights(weights)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
    return WeightsFile(config=config, weights=weights, training=training)
