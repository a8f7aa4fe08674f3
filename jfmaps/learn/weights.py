"""The learned-weights file (``.npz``, host): what the learned numbers mean (basis size,
descriptors, the fit's energy) and the numbers themselves; `save_weights`, `load_weights`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from jfmaps.files import atomic_write

WEIGHTS_FORMAT = "jfmaps-weights"


WEIGHTS_VERSION = 2  # 2: optional learned WKS scales (wks_positions, wks_log_sigma)


WEIGHTS_READABLE = (1, 2)


@dataclasses.dataclass(frozen=True)
class WeightsFile:
    """Learned weights and the recipe they belong to (`save_weights`, `load_weights`).

    Attributes:
        config: the `jfmaps.matching.config.MatchConfig` the weights were learned with
            (uncompressed operators, no weight candidates).
        weights: `jfmaps.fmap.FmapWeights` of NumPy float64 arrays: desc (p,), comm (p,),
            lap and orient scalars, and ``wks`` (`jfmaps.WksParams`: positions (p,),
            log_sigma ()) or None; p = ``config.descriptors.count``.
        training: what produced them (pairs, steps, losses, ...): JSON-able dict.
    """

    config: object
    weights: object
    training: dict


def pinned_settings(config) -> dict:
    """The flat recipe settings a weights file pins: what its numbers mean, and nothing
    else. The descriptors (kind, scales, subsampling, eigenpairs) and the fit's energy
    (k, solver, orientation, mask, constant column, compression) are pinned, and so are
    the weight candidates (per-descriptor weights fit one start); the basis settings, the
    refinement (none, ICP or ZoomOut and its fields, the seeds and the screening) and the
    point-map search may be changed on top of a file.

    Example:
        >>> from jfmaps.matching.config import MatchConfig
        >>> sorted(pinned_settings(MatchConfig()))[:4]
        ['candidates', 'compress', 'descriptor', 'fix_constant']
    """
    from jfmaps.matching.config import FLAT_NAMES, DescriptorConfig, FitConfig

    flat = config.to_flat()
    names = [n for n, (cls, _) in FLAT_NAMES.items() if cls in (DescriptorConfig, FitConfig)] + ["candidates"]
    return {n: flat[n] for n in names}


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
        if config.descriptors.descriptor != "wks":
            raise ValueError(
                f"{where}: learned WKS scales need descriptor 'wks', the recipe has {config.descriptors.descriptor!r}"
            )
        for name, shape in (("positions", (p,)), ("log_sigma", ())):
            if np.shape(getattr(weights.wks, name)) != shape:
                raise ValueError(
                    f"{where}: the WKS {name} have shape {np.shape(getattr(weights.wks, name))}, "
                    f"the recipe needs {shape}"
                )


def save_weights(path: str | os.PathLike, config, weights, training: dict | None = None) -> None:
    """Write learned weights with their recipe to an ``.npz`` archive, atomically.

    Keys: ``format`` ("jfmaps-weights"), ``version``, ``recipe`` (JSON of
    ``config.to_flat()``), ``training`` (JSON), and float64 ``desc`` (p,), ``comm`` (p,),
    ``lap`` (), ``orient`` (), and with learned WKS scales ``wks_positions`` (p,) and
    ``wks_log_sigma`` (); no pickled objects.

    Args:
        path: output path, ending in ``.npz``.
        config: `jfmaps.matching.config.MatchConfig` (compress=False, candidates=()).
        weights: `jfmaps.fmap.FmapWeights` with per-descriptor desc and comm (and
            optionally ``wks``).
        training: optional JSON-able description of the training run.

    Raises:
        ValueError: the path does not end in .npz, or the weights do not fit the recipe.
    """
    from jfmaps.matching.config import check_weights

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
        arrays |= {
            f"wks_{name}": np.asarray(getattr(weights.wks, name), dtype=np.float64)
            for name in ("positions", "log_sigma")
        }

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
    from jfmaps.descriptors import WksParams
    from jfmaps.fmap import FmapWeights
    from jfmaps.matching.config import MatchConfig, check_weights

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such weights file")
    try:
        with np.load(p, allow_pickle=False) as z:
            if "format" not in z.files or str(z["format"]) != WEIGHTS_FORMAT:
                raise ValueError(f"{p}: not a jfmaps weights file (write one with `jfmaps learn`)")
            if int(z["version"]) not in WEIGHTS_READABLE:
                raise ValueError(
                    f"{p}: weights file version {int(z['version'])}; this jfmaps reads "
                    f"versions {', '.join(map(str, WEIGHTS_READABLE))}"
                )
            flat = json.loads(str(z["recipe"]))
            training = json.loads(str(z["training"]))
            arrays = {name: np.asarray(z[name], dtype=np.float64) for name in ("desc", "comm", "lap", "orient")}
            wks = None
            if "wks_positions" in z.files:
                wks = WksParams(
                    positions=np.asarray(z["wks_positions"], dtype=np.float64),
                    log_sigma=np.asarray(z["wks_log_sigma"], dtype=np.float64),
                )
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
    weights = FmapWeights(**arrays, wks=wks)
    _check_weights_recipe(config, weights, str(p))
    try:
        check_weights(weights)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
    return WeightsFile(config=config, weights=weights, training=training)
