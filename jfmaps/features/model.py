"""Learned-descriptor model files (host): the network's parameters, its `FeatureSettings`
and how it was trained, in one ``.npz`` without pickles (arrays, and JSON text), written
atomically; and the descriptors of a shape under a model.

Layout: ``format`` ("jfmaps-features"), ``version``, ``settings`` (JSON of
`FeatureSettings`), ``training`` (JSON: command, data, steps, losses), and the parameter
arrays ``param_000 ...`` in the order of the pytree of `init_diffusionnet` for those
settings (which gives the tree back on reading, its shapes checked).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.features.diffusionnet import DiffusionNetConfig, diffusionnet, init_diffusionnet
from jfmaps.features.shapes import FeatureSettings, prepare_feature_shape
from jfmaps.files import atomic_write
from jfmaps.mesh.record import Mesh

__all__ = ["FORMAT", "PRETRAINED", "VERSION", "FeatureModel", "learned_descriptors", "load_model", "save_model"]

FORMAT = "jfmaps-features"
VERSION = 1
# the name of the model that ships in the package (`load_model`)
PRETRAINED = "pretrained"
PRETRAINED_FILE = Path(__file__).resolve().parents[1] / "data" / "features_pretrained.npz"


@dataclasses.dataclass(frozen=True)
class FeatureModel:
    """A learned-descriptor model: parameters, settings and its training record."""

    params: dict
    settings: FeatureSettings
    training: dict


def network_config(settings: FeatureSettings) -> DiffusionNetConfig:
    """The architecture of a model's settings."""
    return DiffusionNetConfig(c_in=settings.c_in, c_out=settings.c_out, width=settings.width, blocks=settings.blocks)


def save_model(path: str | os.PathLike, model: FeatureModel, *, overwrite: bool = False) -> Path:
    """Write a model file (module docstring), atomically.

    Raises:
        FileExistsError: ``path`` exists and not ``overwrite``.
    """
    p = Path(path)
    if p.exists() and not overwrite:
        raise FileExistsError(f"{p} exists; choose another name or remove it")
    leaves = jax.tree_util.tree_leaves(model.params)
    arrays = {f"param_{i:03d}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
    meta = {
        "format": np.array(FORMAT),
        "version": np.array(VERSION),
        "settings": np.array(json.dumps(dataclasses.asdict(model.settings))),
        "training": np.array(json.dumps(model.training)),
    }

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, **meta, **arrays)

    atomic_write(p, write)
    return p


def load_model(path: str | os.PathLike) -> FeatureModel:
    """Read a model file, checking its format, version, settings and every array's shape.
    ``"pretrained"`` (`PRETRAINED`) is the model that ships in the package
    (``jfmaps/data/features_pretrained.npz``; its ``training`` record names the command and
    the data that made it: bench/RESULTS.md, "Learned descriptors").

    Raises:
        ValueError: missing, foreign, corrupt or incompatible file (one line, naming it).
        RuntimeError: JAX's 64-bit mode is off (the parameters are float64), with the remedy.

    Example:
        >>> load_model("pretrained").settings.input
        'wks'
    """
    from jfmaps.matching.shape import require_x64

    require_x64()
    p = PRETRAINED_FILE if str(path) == PRETRAINED else Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such model file; train one with `jfmaps train` or check the path")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {key: z[key] for key in z.files}
    except Exception as exc:  # numpy raises several types on a damaged file
        raise ValueError(f"{p}: not a readable .npz model file ({type(exc).__name__})") from None
    if str(data.get("format", "")) != FORMAT:
        raise ValueError(f"{p}: not a jfmaps learned-descriptor model (no format {FORMAT!r})")
    if int(data["version"]) != VERSION:
        raise ValueError(f"{p}: model format version {int(data['version'])}; this jfmaps reads version {VERSION}")
    try:
        settings = FeatureSettings(**json.loads(str(data["settings"])))
        training = json.loads(str(data["training"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{p}: damaged model settings ({exc})") from None
    template = init_diffusionnet(jax.random.key(0), network_config(settings))
    leaves, treedef = jax.tree_util.tree_flatten(template)
    stored = [data.get(f"param_{i:03d}") for i in range(len(leaves))]
    for i, (want, got) in enumerate(zip(leaves, stored)):
        if got is None or got.shape != want.shape:
            raise ValueError(f"{p}: parameter {i} is missing or has the wrong shape; the file is damaged")
    params = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(a, dtype=jnp.float64) for a in stored])
    return FeatureModel(params=params, settings=settings, training=training)


def learned_descriptors(model: FeatureModel, mesh: Mesh, *, cache_dir=None) -> jax.Array:
    """The model's descriptors (n, c_out) of a mesh or point cloud (any resolution):
    its `FeatureShape` (`prepare_feature_shape`) through the network, no augmentation.

    Example:
        >>> d = learned_descriptors(load_model("model.npz"), load_mesh("a.off"))  # doctest: +SKIP
    """
    shape = prepare_feature_shape(mesh, model.settings, cache_dir=cache_dir)
    return _network(model.params, shape.ops, shape.x)


_network = jax.jit(diffusionnet)  # one compiled program per input size, shared by every call
