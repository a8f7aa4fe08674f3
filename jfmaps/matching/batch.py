"""Many pairs in few compiled calls: buckets by size, the padding contract, strategies per
device kind, sharding over devices (device side).

`iter_match_pairs` runs `jfmaps.matching.program.match_pair` over prepared pairs:

1. pairs are bucketed by size (`bucket_pairs`: sorted by vertex count, a bucket closes when
   padding would add more than ``max_waste`` of its vertices), so that padding stays small
   and each bucket is one padded size, i.e. one compiled program; a stacked bucket holds
   pairs of one branch, near or far (`jfmaps.matching.program.host_pair_is_far`), and
   compiles and runs that branch only;
2. both shapes of every pair of a bucket are padded to the bucket's size
   (`jfmaps.matching.shape.pad_shape`: zero mass, zero basis rows, zero-area faces; padded vertices
   are never returned by nearest neighbours nor sampled), so every mass-weighted product
   and every map is the unpadded pair's;
3. the bucket runs with one of three strategies: ``"vmap"`` (one vectorised program: the
   pairs advance in lockstep, so iterative solvers run to the slowest pair), ``"map"``
   (`jax.lax.map`: one compiled loop over the pairs) or ``"loop"`` (a Python loop over one
   compiled single-pair program, asynchronous dispatch; the bucket is then not capped at
   ``max_bucket`` pairs, since each compiled call holds one pair). ``"auto"`` picks what measured
   fastest on the device kind (`AUTO_STRATEGY`; measured: bench/RESULTS.md, Whole datasets:
   `jfmaps evaluate`);
4. with several local devices, the stacked pairs are sharded along the pair axis
   (`jax.sharding.NamedSharding` over a 1-D `jax.sharding.Mesh` named ``"pairs"``) and
   each device runs its block with the strategy's one-device program, all devices at
   once; a bucket is padded to a multiple of the device count by repeating its last pair
   (dropped after).

Multi-process runs (`jax.distributed`) split the pairs before this module
(`jfmaps.evaluate.dataset`): each process uses its local devices.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any, Literal, cast

import jax
import numpy as np
from jax.sharding import Mesh as DeviceMesh
from jax.sharding import NamedSharding, PartitionSpec

from jfmaps.hostmem import release_compiled_programs

if TYPE_CHECKING:
    from jfmaps.matching.shape import Shape

Strategy = Literal["auto", "vmap", "map", "loop"]

ResolvedStrategy = Literal["vmap", "map", "loop"]  # a `Strategy` with "auto" settled


# the fastest strategy per device kind (on CPUs measured: bench/RESULTS.md, Whole datasets:
# `jfmaps evaluate`); vmap is the usual choice on GPUs
AUTO_STRATEGY: dict[str, ResolvedStrategy] = {"cpu": "loop", "gpu": "vmap", "tpu": "vmap"}


MAX_WASTE = 0.05  # padding may add at most 5% of a bucket's vertices


MAX_BUCKET = 16  # pairs per compiled call (bounds a vmapped bucket's memory)


@dataclasses.dataclass(frozen=True)
class PairResult:
    """One pair's result, unpadded, on the host.

    Attributes:
        p2p_21: (n2,) int64 point map, target vertex -> source vertex.
        C_12: (k_out, k_out) refined functional map.
        converged, iterations, residual: the solver's `SolveInfo` of the chosen fit.
    """

    p2p_21: np.ndarray
    C_12: np.ndarray
    converged: bool
    iterations: int
    residual: float


def _n_vertices(shape) -> int:
    return int(shape.basis.evecs.shape[0])


def _n_faces(shape) -> int | None:
    return None if shape.geom is None else int(jax.tree_util.tree_leaves(shape.geom)[0].shape[0])


def bucket_pairs(
    sizes: Sequence[tuple[int, int]], *, max_waste: float = MAX_WASTE, max_bucket: int = MAX_BUCKET
) -> list[list[int]]:
    """Group pairs of similar size: each group is padded to one size.

    Args:
        sizes: (n1, n2) vertex counts per pair.
        max_waste: the padded vertices of a group (both shapes of every pair padded to the
            group's largest mesh) may exceed its real vertices by at most this fraction.
        max_bucket: most pairs per group.

    Returns:
        lists of pair indices, the smallest meshes first.

    Example:
        >>> bucket_pairs([(5000, 5001), (27894, 27894), (4999, 5000)])
        [[2, 0], [1]]
    """
    order = sorted(range(len(sizes)), key=lambda i: (max(sizes[i]), i))
    buckets: list[list[int]] = []
    for i in order:
        if buckets and len(buckets[-1]) < max_bucket:
            cand = buckets[-1] + [i]
            real = sum(sizes[j][0] + sizes[j][1] for j in cand)
            padded = 2 * len(cand) * max(max(sizes[j]) for j in cand)
            if padded <= (1.0 + max_waste) * real:
                buckets[-1] = cand
                continue
        buckets.append([i])
    return buckets


def stack_shapes(shapes: Sequence) -> object:
    """Stack `Shape` records of equal (padded) sizes along a new leading pair axis."""
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *shapes)


def resolve_strategy(strategy: Strategy, devices: Sequence | None = None) -> ResolvedStrategy:
    """``"auto"`` -> the measured best of the devices' kind (`AUTO_STRATEGY`)."""
    if strategy != "auto":
        if strategy not in ("vmap", "map", "loop"):
            raise ValueError(f"strategy must be 'auto', 'vmap', 'map' or 'loop', got {strategy!r}")
        return strategy
    platform = (devices or jax.local_devices())[0].platform
    return AUTO_STRATEGY.get(platform, "vmap")


@functools.lru_cache(maxsize=32)
def _program(config, strategy: str, far: bool | None = None):
    """The compiled program of a stacked bucket on one device: (stacked shapes 1, stacked
    shapes 2, weights) -> stacked `PairMatch`, cached per (config, strategy, far): ``far``
    the bucket's pairs' common `jfmaps.matching.program.host_pair_is_far` (only that
    branch compiled and run), None a ``jax.lax.cond`` per pair (under ``jax.vmap`` both
    branches run)."""
    from jfmaps.matching.program import match_pair

    def one(s1, s2, w):
        return match_pair(s1, s2, config, w, far=far)

    if strategy == "vmap":
        return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))
    # "map"; "loop" on several devices too (each device one pair at a time)
    return jax.jit(lambda S1, S2, w: jax.lax.map(lambda s: one(s[0], s[1], w), (S1, S2)))


def _per_device(tree, devices) -> list:
    """The blocks of a pytree sharded along its leading axis, one per device, in the
    order of ``devices`` (each leaf's addressable shard on that device)."""

    def block(x, d):
        return next(s.data for s in x.addressable_shards if s.device == d)

    return [jax.tree_util.tree_map(lambda x: block(x, d), tree) for d in devices]


def _run_sharded(S1, S2, weights, config, strategy: str, devices, far: bool | None = None) -> object:
    """Shard the stacked pairs along the pair axis (`NamedSharding` over a 1-D mesh
    ``"pairs"``) and run each device's block with the one-device program (of branch
    ``far``, as `_program`); the blocks run
    concurrently (asynchronous dispatch) and are gathered in order on the host.

    (Not one SPMD program over the mesh, by `jax.shard_map` or by jit's partitioner, and on
    CPU devices the blocks run one after the other: on jaxlib 0.10 both hung on two XLA
    CPU devices, as do any two batched LAPACK calls at once there (`tests/test_runtime.py`;
    `pyproject.toml` keeps jax below 0.10); host devices share the same cores anyway.)"""
    mesh = DeviceMesh(np.array(devices), ("pairs",))
    shard = NamedSharding(mesh, PartitionSpec("pairs"))
    S1, S2 = jax.device_put(S1, shard), jax.device_put(S2, shard)
    prog = _program(config, strategy, far)
    wait = jax.block_until_ready if devices[0].platform == "cpu" else (lambda out: out)
    outs = [
        wait(prog(a, b, jax.device_put(weights, d)))
        for a, b, d in zip(_per_device(S1, devices), _per_device(S2, devices), devices)
    ]
    outs = jax.device_get(outs)
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *outs)


def _to_result(m, n2: int) -> PairResult:
    info = m.info
    return PairResult(
        p2p_21=np.asarray(m.p2p_21)[:n2].astype(np.int64),
        C_12=np.asarray(m.C_12),
        converged=bool(np.all(info.converged)),
        iterations=int(np.max(info.iterations)),
        residual=float(np.max(info.residual)),
    )


def _index(tree, i: int):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def iter_match_pairs(
    pairs: Sequence[tuple[Shape, Shape]],
    config,
    weights=None,
    *,
    strategy: Strategy = "auto",
    devices: int | None = None,
    max_waste: float = MAX_WASTE,
    max_bucket: int = MAX_BUCKET,
    program_cache: str | os.PathLike | None = None,
) -> Iterator[tuple[list[int], list[PairResult]]]:
    """Match prepared pairs bucket by bucket; yields results as soon as they are on the
    host: a bucket at a time (``"vmap"``, ``"map"``, sharded), a pair at a time (``"loop"``).

    Args:
        pairs: (shape1, shape2) `jfmaps.matching.shape.Shape` records, unpadded (from `prepare_shape`
            with the same ``config``).
        config: the static `MatchConfig`; weights: traced `FmapWeights` (default
            `DEFAULT_WEIGHTS`), shared by all pairs.
        strategy: ``"auto"``, ``"vmap"``, ``"map"`` or ``"loop"`` (module docstring).
        devices: local devices to shard over (default: all local devices).
        max_waste, max_bucket: see `bucket_pairs`.
        program_cache: a folder of exported match programs (`jfmaps.matching.exported`):
            the ``"loop"`` strategy reads each padded size's program back from it (or
            exports it there) instead of tracing and lowering it, as ``jfmaps match`` does;
            the same maps.

    Yields:
        (indices into ``pairs``, their `PairResult` s).
    """
    from jfmaps.matching.config import DEFAULT_WEIGHTS
    from jfmaps.matching.exported import forget_programs, match_pair_from
    from jfmaps.matching.program import host_pair_is_far
    from jfmaps.matching.shape import pad_shape

    weights = DEFAULT_WEIGHTS if weights is None else weights
    local = jax.local_devices()
    n_dev = len(local) if devices is None else max(1, min(int(devices), len(local)))
    strategy = resolve_strategy(strategy, local)
    sizes = [(_n_vertices(a), _n_vertices(b)) for a, b in pairs]
    # dense pairs (the reduced path's cells) run one at a time, unpadded: their cells do
    # not pad, and batching gains nothing at their size
    dense = [i for i, (a, _) in enumerate(pairs) if a.cells is not None]
    rest = [i for i, (a, _) in enumerate(pairs) if a.cells is None]
    looping = strategy == "loop" and n_dev == 1
    if looping:
        max_bucket = max(len(rest), 1)  # a loop's compiled call is one pair: no memory bound
    # pairs of different plans (ZoomOut's and the finalists' sample counts) never stack,
    # nor near and far pairs: a stacked bucket runs its pairs' branch only (the loop
    # decides each pair's branch itself, `match_pair_from`)
    branch = [None if looping else host_pair_is_far(a.basis, b.basis, config) for a, b in pairs]
    groups: dict = {}
    for i in rest:
        groups.setdefault((pairs[i][0].plan, branch[i]), []).append(i)
    buckets = [
        (far, [group[j] for j in b])
        for (_, far), group in groups.items()
        for b in bucket_pairs([sizes[i] for i in group], max_waste=max_waste, max_bucket=max_bucket)
    ]
    for far, bucket in buckets + [(branch[i], [i]) for i in dense]:
        if release_compiled_programs():  # (each bucket's padded size compiles its own programs)
            forget_programs()
        if pairs[bucket[0]][0].cells is not None:
            padded = [pairs[bucket[0]]]
        else:
            n = max(max(sizes[i]) for i in bucket)
            faces = [f for i in bucket for f in (_n_faces(pairs[i][0]), _n_faces(pairs[i][1])) if f is not None]
            n_faces = max(faces) if faces else None
            padded = [(pad_shape(pairs[i][0], n, n_faces), pad_shape(pairs[i][1], n, n_faces)) for i in bucket]
        if looping:
            # one compiled program per padded size; each pair is dispatched before the one
            # before it is fetched (asynchronous dispatch) and yielded as soon as it is on
            # the host, so that its host work (geodesic errors) starts meanwhile
            pending: tuple[int, Any] | None = None
            for i, (a, b) in zip(bucket, padded):
                dispatched = match_pair_from(program_cache, a, b, config, weights)
                if pending is not None:
                    yield [pending[0]], [_to_result(pending[1], sizes[pending[0]][1])]
                pending = (i, dispatched)
            if pending is not None:  # (a bucket is never empty)
                yield [pending[0]], [_to_result(pending[1], sizes[pending[0]][1])]
            continue
        fill = (-len(padded)) % n_dev
        padded = padded + [padded[-1]] * fill
        S1, S2 = stack_shapes([a for a, _ in padded]), stack_shapes([b for _, b in padded])
        if n_dev > 1:
            out = _run_sharded(S1, S2, weights, config, strategy, local[:n_dev], far)
        else:
            out = jax.device_get(_program(config, strategy, far)(S1, S2, weights))
        yield bucket, [_to_result(_index(out, j), sizes[i][1]) for j, i in enumerate(bucket)]


def match_pairs(pairs: Sequence[tuple[Shape, Shape]], config, weights=None, **kwargs) -> list[PairResult]:
    """`iter_match_pairs` collected in the order of ``pairs``."""
    out: list[PairResult | None] = [None] * len(pairs)
    for idx, res in iter_match_pairs(pairs, config, weights, **kwargs):
        for i, r in zip(idx, res):
            out[i] = r
    return cast(list[PairResult], out)  # iter_match_pairs yields every pair once: no slot is left None
