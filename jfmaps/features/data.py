"""Training data for learned descriptors (host): a dataset's distinct shapes prepared once
(`prepare_feature_shape`), its pairs as indices into them, a seeded validation split and,
for supervised training, the ground-truth functional maps both ways.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jfmaps.features.shapes import FeatureSettings, FeatureShape, prepare_feature_shape

__all__ = ["FeatureData", "prepare_feature_data"]


@dataclasses.dataclass(frozen=True)
class FeatureData:
    """A dataset prepared for `jfmaps.features.train_features`.

    Attributes:
        shapes: one `FeatureShape` per distinct mesh; paths: their files.
        train_pairs, val_pairs: (i, j) indices into ``shapes``; names: the pairs' names,
            training then validation.
        C_gt: ((train + val), 2, k, k) ground-truth (C_12, C_21), or None.
    """

    shapes: list[FeatureShape]
    paths: list[str]
    train_pairs: list[tuple[int, int]]
    val_pairs: list[tuple[int, int]]
    names: list[str]
    C_gt: np.ndarray | None


def prepare_feature_data(
    dataset,
    settings: FeatureSettings,
    *,
    val: int | None = None,
    seed: int = 0,
    supervised: bool = False,
    cache_dir=None,
    load=None,
) -> FeatureData:
    """Prepare a `jfmaps.data.Dataset` (its pairs, each mesh once) for training.

    Args:
        dataset: the pairs (`jfmaps.open_dataset`).
        settings: the model's settings (the shapes' preparation).
        val: validation pairs (None: a tenth, at least one when there are two pairs).
        seed: seed of the split.
        supervised: also build the ground-truth maps (`jfmaps.dense_p2p` both ways,
            `jfmaps.p2p_to_fmap` at size k).
        cache_dir: basis cache folder.
        load: how a path is read (default `jfmaps.load_mesh`).

    Raises:
        ValueError: no pairs; from the shapes' preparation or the ground truth.
    """
    from jfmaps.data.truth import load_ground_truth
    from jfmaps.evaluate.errors import Correspondence, dense_p2p
    from jfmaps.matching.convert import p2p_to_fmap
    from jfmaps.mesh.io import load_mesh
    from jfmaps.spectral.basis import truncate

    load = load_mesh if load is None else load
    if not dataset.pairs:
        raise ValueError("the dataset has no pairs to train on")
    paths = list(dict.fromkeys(str(p) for spec in dataset.pairs for p in (spec.path1, spec.path2)))
    meshes = [load(p) for p in paths]
    shapes = [prepare_feature_shape(m, settings, cache_dir=cache_dir) for m in meshes]
    index = {p: i for i, p in enumerate(paths)}
    pairs = [(index[str(spec.path1)], index[str(spec.path2)]) for spec in dataset.pairs]
    n_val = (len(pairs) // 10 or int(len(pairs) > 1)) if val is None else val
    if not 0 <= n_val < len(pairs):
        raise ValueError(f"val must leave training pairs: 0 <= val < {len(pairs)}, got {n_val}")
    order = np.random.default_rng(seed).permutation(len(pairs))
    val_idx, train_idx = sorted(order[:n_val].tolist()), sorted(order[n_val:].tolist())
    chosen = train_idx + val_idx
    C_gt = None
    if supervised:
        k = settings.k
        maps = []
        for n in chosen:
            spec, (i, j) = dataset.pairs[n], pairs[n]
            gt = load_ground_truth(spec, meshes[i].n_vertices, meshes[j].n_vertices)
            b1, b2 = truncate(shapes[i].ops.basis, k), truncate(shapes[j].ops.basis, k)
            p2p_21 = dense_p2p(gt, meshes[j])
            p2p_12 = dense_p2p(Correspondence(idx1=gt.idx2, idx2=gt.idx1), meshes[i])
            maps.append([np.asarray(p2p_to_fmap(p2p_21, b1, b2)), np.asarray(p2p_to_fmap(p2p_12, b2, b1))])
        C_gt = np.asarray(maps)
    return FeatureData(
        shapes=shapes,
        paths=paths,
        train_pairs=[pairs[n] for n in train_idx],
        val_pairs=[pairs[n] for n in val_idx],
        names=[dataset.pairs[n].name for n in chosen],
        C_gt=C_gt,
    )
