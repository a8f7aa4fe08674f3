"""Whole-dataset evaluation: every pair of a `Dataset` matched and scored in one process
(host orchestration; the device stages are `jfmaps.matching.batch`).

Steps (`evaluate_dataset`):

1. each distinct mesh is loaded and prepared once (`jfmaps.matching.shape.prepare_shape`: unit area,
   basis from the cache or the eigensolver, face geometry, samples), however many pairs
   use it, in parallel worker processes;
2. the ground truth of every pair is read and checked against the meshes
   (`jfmaps.data.truth.load_ground_truth`) before any device work;
3. the device stages of all pairs run in few compiled calls (`jfmaps.matching.batch.iter_match_pairs`:
   pairs bucketed by size, padded, stacked, sharded over the local devices);
4. geodesic errors (`jfmaps.evaluate.geodesic_errors`, on the meshes as loaded, as
   ``jfmaps eval`` does) in the worker processes, each bucket's as soon as its maps are
   ready.

Worker processes are started with the ``spawn`` method (JAX is not fork-safe). Under
JAX's multi-process runtime (`jax.distributed.initialize`, one process per machine) each
process takes every ``process_count``-th pair and the results are gathered on every
process (`jax.experimental.multihost_utils.process_allgather`); process 0 reports.

Host-only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import multiprocessing
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from jfmaps.data.datasets import Dataset, PairSpec
from jfmaps.data.truth import load_ground_truth
from jfmaps.evaluate.errors import Correspondence, GeodesicErrors, geodesic_errors
from jfmaps.evaluate.geodesic import GEODESIC_METHOD
from jfmaps.mesh.io import load_mesh

if TYPE_CHECKING:
    from jfmaps.matching.batch import PairResult, Strategy
    from jfmaps.matching.config import MatchConfig
    from jfmaps.matching.shape import PairPlan, Shape

ERROR_UNITS = "geodesic distance / sqrt(source area)"


@dataclasses.dataclass(frozen=True)
class PairEvaluation:
    """One evaluated pair.

    Attributes:
        name: ``"SET:A-B"``; ``set_name`` its set.
        n1, n2: vertex counts of shape 1 (source) and shape 2 (target).
        p2p_21: (n2,) int64 point map, target vertex -> source vertex.
        errors: `GeodesicErrors` at the ground-truth points, in units of
            sqrt(area(shape 1)) (``errors.direct`` (m,), ``errors.mirrored`` (m,) or None).
        has_sym: whether a mirrored ground truth exists (``mean_sym`` is then meaningful).
        converged, iterations: the map solver's `SolveInfo`.
    """

    name: str
    set_name: str
    n1: int
    n2: int
    p2p_21: np.ndarray
    errors: GeodesicErrors
    has_sym: bool
    converged: bool
    iterations: int

    @property
    def mean(self) -> float:
        """Mean direct geodesic error."""
        return self.errors.mean

    @property
    def mean_sym(self) -> float | None:
        """Symmetry-aware mean error (`GeodesicErrors.mean_sym`), None without mirrored truth."""
        return self.errors.mean_sym if self.has_sym else None

    def row(self) -> dict:
        """The pair as a JSON-ready dict (no per-point arrays)."""
        return {
            "pair": self.name,
            "set": self.set_name,
            "n1": self.n1,
            "n2": self.n2,
            "mean": self.mean,
            "mean_sym": self.mean_sym,
            "flipped": self.errors.flipped,
            "n_points": int(self.errors.direct.size),
            "converged": self.converged,
            "iterations": self.iterations,
        }


@dataclasses.dataclass(frozen=True)
class DatasetEvaluation:
    """The evaluation of a dataset.

    Attributes:
        pairs: per-pair results, in the dataset's order.
        timings: wall seconds: ``prepare_s`` (meshes and bases), ``match_s`` (device
            stages, compilation included), ``errors_s`` (geodesic errors not hidden behind
            the device stages), ``total_s``.
        config: the `MatchConfig` used; weights: the `FmapWeights`.
        n_processes: JAX processes that shared the pairs.
    """

    pairs: tuple[PairEvaluation, ...]
    timings: dict
    config: object
    weights: object
    n_processes: int = 1

    @property
    def mean(self) -> float:
        """Mean over pairs of the per-pair mean direct error."""
        return float(np.mean([p.mean for p in self.pairs]))

    @property
    def mean_sym(self) -> float:
        """Mean over pairs of the symmetry-aware mean error (the direct one for a pair
        without mirrored truth, as `GeodesicErrors.mean_sym` defines it)."""
        return float(np.mean([p.errors.mean_sym for p in self.pairs]))

    def set_means(self) -> dict[str, dict]:
        """Per set: ``{"n_pairs", "mean", "mean_sym"}``."""
        out = {}
        for s in dict.fromkeys(p.set_name for p in self.pairs):
            sel = [p for p in self.pairs if p.set_name == s]
            out[s] = {
                "n_pairs": len(sel),
                "mean": float(np.mean([p.mean for p in sel])),
                "mean_sym": float(np.mean([p.errors.mean_sym for p in sel])),
            }
        return out

    def report(self) -> dict:
        """One JSON-ready object: per-pair rows, ``mean``, ``mean_sym``, per-set means,
        units, geodesic method and timings."""
        return {
            "pairs": [p.row() for p in self.pairs],
            "mean": self.mean,
            "mean_sym": self.mean_sym,
            "sets": self.set_means(),
            "n_pairs": len(self.pairs),
            "units": ERROR_UNITS,
            "method": ", ".join(sorted({p.errors.method for p in self.pairs})) or GEODESIC_METHOD,
            "n_processes": self.n_processes,
            **self.timings,
        }


def default_workers() -> int:
    """Worker processes for the host work: the CPUs this process may use, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, 8))


def pair_map_path(out_dir: str | os.PathLike, spec: PairSpec) -> Path:
    """Where ``--out DIR`` keeps a pair's point map: ``DIR/SET/A-B.txt``."""
    return Path(out_dir) / spec.set_name / f"{spec.path1.stem}-{spec.path2.stem}.txt"


_BLAS_LIMITS: list[object] = []  # the workers' one-thread BLAS limit, kept for the process's life


def _init_worker(jax_options: dict) -> None:
    """Worker start: x64, the parent's compilation cache settings, and one BLAS thread.

    The workers share the machine's cores (one each): with OpenBLAS's own threads besides,
    they spin against each other, and the eigensolves (ARPACK's level-2 BLAS calls) take
    several times as long (measured: bench/RESULTS.md, Whole datasets: `jfmaps evaluate`).
    """
    import jax
    import scipy.linalg  # noqa: F401  (loads SciPy's BLAS, so that the limit reaches it)
    from threadpoolctl import threadpool_limits

    _BLAS_LIMITS.append(threadpool_limits(limits=1, user_api="blas"))
    jax.config.update("jax_enable_x64", True)
    for k, v in jax_options.items():
        jax.config.update(k, v)


def _jax_options() -> dict:
    import jax

    names = (
        "jax_compilation_cache_dir",
        "jax_persistent_cache_min_compile_time_secs",
        "jax_persistent_cache_min_entry_size_bytes",
    )
    return {n: getattr(jax.config, n) for n in names if getattr(jax.config, n, None) is not None}


@functools.lru_cache(maxsize=8)
def _mesh(path: str, points: bool = False):
    return load_mesh(path, points=points)


@functools.lru_cache(maxsize=2)
def _model(path: str | None):
    """A learned-descriptor model read once per process (None: none)."""
    if path is None:
        return None
    from jfmaps.features.model import load_model

    return load_model(path)


def _prepare(
    path: str, config, cache_dir: str, plan, points: bool = False, features: str | None = None
) -> tuple[int, object, list[str]]:
    """Load (``points``: as a point cloud) and prepare one mesh for a
    `jfmaps.matching.PairPlan` (None: the plan of the mesh alone) by
    `jfmaps.matching.prepare_shape` (``features``: a model file's learned descriptors too);
    its vertex count, the `Shape` as NumPy arrays (sent
    back to the parent by pickling) and the mesh warnings as lines."""
    import warnings

    import jax

    from jfmaps.matching.shape import prepare_shape

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mesh = _mesh(path, points)
        shape = prepare_shape(mesh, config, cache_dir=cache_dir, plan=plan, features=_model(features))
    notes = sorted({f"{path}: {w.message}" for w in caught})
    return mesh.n_vertices, jax.tree_util.tree_map(np.asarray, shape), notes


def _path(path: str | os.PathLike | None) -> str | None:
    """A model file's resolved path (checked here, before the workers read it), or None."""
    if path is None:
        return None
    _model(str(Path(path).resolve()))  # one line and exit 2 for a bad file, before any work
    return str(Path(path).resolve())


def _errors(path1: str, p2p_21: np.ndarray, gt: Correspondence, points: bool = False) -> GeodesicErrors:
    """Geodesic errors of one pair on shape 1 as loaded (what ``jfmaps eval`` measures)."""
    return geodesic_errors(_mesh(path1, points), p2p_21, gt)


class _InProcess:
    """The executor interface, run in this process (``workers=0``)."""

    def submit(self, fn, *args) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(fn(*args))
        except Exception as exc:  # handed to the caller by fut.result()
            fut.set_exception(exc)
        return fut

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        pass


def _executor(workers: int):
    if workers <= 0:
        return _InProcess()
    ctx = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(_jax_options(),)
    )


def _progress(total: int, enabled: bool | None):
    from tqdm import tqdm  # (tqdm.auto warns in notebooks without ipywidgets)

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, disable=not enabled, file=sys.stderr, unit="step", dynamic_ncols=True, leave=False)


def _default_warn(msg: str) -> None:
    import warnings

    from jfmaps.mesh.record import MeshWarning

    warnings.warn(msg, MeshWarning, stacklevel=4)


@contextlib.contextmanager
def _host(n_paths: int, workers: int | None, cache_dir, steps: int, progress: bool | None):
    """The host side of a many-pair run: the worker pool (at most one per mesh), the basis
    cache folder (without one, a temporary folder for this run: the samples' second
    preparation reads it) and the progress bar of ``steps`` steps; all closed on exit."""
    workers = default_workers() if workers is None else workers
    scratch = tempfile.TemporaryDirectory(prefix="jfmaps-bases-") if cache_dir is None else None
    cache = str(cache_dir) if scratch is None else scratch.name
    pool = _executor(min(workers, n_paths))
    bar = _progress(steps, progress)
    try:
        yield pool, cache, bar
    finally:
        bar.close()
        pool.shutdown(wait=True, cancel_futures=True)
        if scratch is not None:
            scratch.cleanup()


def _prepare_pairs(
    pool, key: list[tuple[str, str]], config, cache: str, bar, warn, points: bool = False, features: str | None = None
) -> tuple[list, dict[str, int]]:
    """Step 1: each distinct mesh of the (resolved path 1, path 2) pairs ``key`` loaded
    (``points``: as point clouds; ``features``: with a model file's learned descriptors)
    and prepared once for the plan of its own size, then for each pair's plan
    (`jfmaps.matching.plan_pair`: the larger mesh's path, the pair's ZoomOut samples), as
    `jfmaps.match` settles it. Returns the (Shape, Shape) of every pair and the vertex
    count of every path."""
    from jfmaps.matching.shape import plan_pair

    paths = list(dict.fromkeys(p for pair in key for p in pair))
    bar.set_description("bases")
    futures = {p: pool.submit(_prepare, p, config, cache, None, points, features) for p in paths}
    shapes: dict[tuple[str, PairPlan | None], Shape] = {}
    sizes: dict[str, int] = {}
    for p, fut in futures.items():
        sizes[p], shape, notes = fut.result()
        shapes[(p, shape.plan)] = shape
        for note in notes:
            warn(note)
        bar.update()
    pair_keys: list[tuple[tuple[str, PairPlan], tuple[str, PairPlan]]] = []
    needed: dict[tuple[str, PairPlan], MatchConfig] = {}
    for a, b in key:
        cfg, plan = plan_pair(config, sizes[a], sizes[b])
        pair_keys.append(((a, plan), (b, plan)))
        needed.update({pk: cfg for pk in pair_keys[-1] if pk not in shapes})
    planned = {pk: pool.submit(_prepare, pk[0], cfg, cache, pk[1], points, features) for pk, cfg in needed.items()}
    for pk, fut in planned.items():  # (a basis computed before comes from the cache)
        shapes[pk] = fut.result()[1]
    return [(shapes[ka], shapes[kb]) for ka, kb in pair_keys], sizes


def match_files(
    pairs: Sequence[tuple[str | os.PathLike, str | os.PathLike]],
    config=None,
    weights=None,
    *,
    cache_dir: str | os.PathLike | None = None,
    workers: int | None = None,
    progress: bool | None = None,
    strategy: Strategy = "auto",
    warn: Callable[[str], None] | None = None,
    points: bool = False,
    features: str | os.PathLike | None = None,
    program_cache: str | os.PathLike | None = None,
) -> tuple[list[PairResult], dict]:
    """Match many pairs of mesh files with one recipe, without ground truth: the steps 1
    and 3 of `evaluate_dataset` (each mesh prepared once in the workers; the device stages
    in few compiled calls), so that start-up and compilation are paid once. Each map is
    the one ``jfmaps.match`` gives the pair (`jfmaps.matching.batch`: padded batches equal
    the pair alone). ``jfmaps match --pairs LIST`` runs it.

    Args:
        pairs: (source path, target path) of each pair.
        config, weights, cache_dir, workers, progress, strategy, warn, points, features:
            as `evaluate_dataset`.
        program_cache: a folder of exported match programs (`jfmaps.matching.batch.iter_match_pairs`).

    Returns:
        (the `jfmaps.matching.batch.PairResult` of each pair in order, timings in seconds:
        ``prepare_s``, ``match_s``, ``total_s``).

    Example:
        >>> results, timings = match_files([("a.off", "b.off"), ("a.off", "c.off")])  # doctest: +SKIP
        >>> results[0].p2p_21  # (n_b,) vertex of a.off of each vertex of b.off  # doctest: +SKIP
    """
    from jfmaps.matching import batch
    from jfmaps.matching.checks import check_match
    from jfmaps.matching.config import DEFAULT_WEIGHTS, MatchConfig

    config = MatchConfig() if config is None else config
    weights = DEFAULT_WEIGHTS if weights is None else weights
    warn = _default_warn if warn is None else warn
    t_start = time.perf_counter()
    key = [(str(Path(a).resolve()), str(Path(b).resolve())) for a, b in pairs]
    n_paths = len({p for pair in key for p in pair})
    slots: list[PairResult | None] = [None] * len(key)
    with _host(n_paths, workers, cache_dir, n_paths + 2 * len(key), progress) as (pool, cache, bar):
        pair_shapes, _ = _prepare_pairs(pool, key, config, cache, bar, warn, points, _path(features))
        t0 = time.perf_counter()
        timings = {"prepare_s": t0 - t_start}
        bar.set_description("matching")
        matched = batch.iter_match_pairs(pair_shapes, config, weights, strategy=strategy, program_cache=program_cache)
        for idx, res in matched:
            for i, r in zip(idx, res):
                check_match(r.converged, r.residual, r.iterations, r.C_12, pair=f"{pairs[i][0]} -> {pairs[i][1]}")
                slots[i] = r
            bar.update(len(idx))
    timings["match_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    return cast("list[PairResult]", slots), timings  # iter_match_pairs yields every pair once


def evaluate_dataset(
    dataset: Dataset,
    config=None,
    weights=None,
    *,
    cache_dir: str | os.PathLike | None = None,
    workers: int | None = None,
    progress: bool | None = None,
    strategy: Strategy = "auto",
    warn: Callable[[str], None] | None = None,
    points: bool = False,
    features: str | os.PathLike | None = None,
    program_cache: str | os.PathLike | None = None,
) -> DatasetEvaluation:
    """Match and evaluate every pair of ``dataset`` with one recipe.

    Args:
        dataset: the pairs (`jfmaps.data.datasets.open_dataset`).
        config: `MatchConfig` (default: the default recipe); weights: `FmapWeights`
            (default `DEFAULT_WEIGHTS`).
        cache_dir: basis cache folder (None: a temporary one for this run).
        workers: worker processes for the host work (bases, geodesic errors); default
            `default_workers`; 0 runs it in this process.
        progress: a progress bar on stderr; None (default): when stderr is a terminal.
        strategy: how a bucket's pairs run on a device (`jfmaps.matching.batch.iter_match_pairs`).
        warn: called with each mesh warning (one line each); default: `warnings.warn`.
        points: take every mesh's vertices as a point cloud (`jfmaps.mesh.cloud`; the
            errors are then measured on the clouds' neighbour graphs, and say so).
        features: a learned-descriptor model file (`jfmaps.features`), read once per
            worker: its descriptors replace or join the WKS (``config.descriptors.learned``).
        program_cache: a folder of exported match programs, read back instead of tracing
            each padded size's program (`jfmaps.matching.batch.iter_match_pairs`).

    Returns:
        `DatasetEvaluation` (per-pair maps, errors and the means), the same on every
        process of a multi-process run.

    Raises:
        ValueError, MeshError, BasisError: bad meshes or ground truth (named), from the
            preparation or `load_ground_truth`, before any device work.
        RuntimeError: a pair's solver did not converge or produced non-finite values.
    """
    import jax

    from jfmaps.matching import batch
    from jfmaps.matching.checks import check_match
    from jfmaps.matching.config import DEFAULT_WEIGHTS, MatchConfig

    config = MatchConfig() if config is None else config
    weights = DEFAULT_WEIGHTS if weights is None else weights
    if not dataset.pairs:
        raise ValueError(f"{dataset.source}: no pairs to evaluate; list them under 'pairs' (or in pairs.txt)")
    warn = _default_warn if warn is None else warn
    t_start = time.perf_counter()
    n_proc, rank = jax.process_count(), jax.process_index()
    mine = list(range(rank, len(dataset.pairs), n_proc))
    specs = [dataset.pairs[i] for i in mine]
    _check_gt_files(specs)
    key = [(str(s.path1.resolve()), str(s.path2.resolve())) for s in specs]
    n_paths = len({p for pair in key for p in pair})
    timings = {}
    with _host(n_paths, workers, cache_dir, n_paths + 2 * len(specs), progress) as (pool, cache, bar):
        # 1. meshes and bases
        pair_shapes, sizes = _prepare_pairs(pool, key, config, cache, bar, warn, points, _path(features))
        timings["prepare_s"] = time.perf_counter() - t_start

        # 2. ground truth, checked before any device work
        gts = [load_ground_truth(s, sizes[a], sizes[b]) for s, (a, b) in zip(specs, key)]

        # 3. device stages, bucket by bucket; 4. each bucket's errors in the workers
        t0 = time.perf_counter()
        bar.set_description("matching")
        slots: list[PairResult | None] = [None] * len(specs)
        err_slots: list[Future[GeodesicErrors] | None] = [None] * len(specs)
        matched = batch.iter_match_pairs(pair_shapes, config, weights, strategy=strategy, program_cache=program_cache)
        for idx, res in matched:
            for i, r in zip(idx, res):
                check_match(r.converged, r.residual, r.iterations, r.C_12, pair=specs[i].name)
                slots[i] = r
                err_slots[i] = pool.submit(_errors, key[i][0], r.p2p_21, gts[i], points)
            bar.update(len(idx))
        # iter_match_pairs yields every pair once: no slot is left None
        results = cast("list[PairResult]", slots)
        err_futs = cast("list[Future[GeodesicErrors]]", err_slots)
        timings["match_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        bar.set_description("errors")
        errors = []
        for fut in err_futs:
            errors.append(fut.result())
            bar.update()
        timings["errors_s"] = time.perf_counter() - t0

    local = [
        PairEvaluation(
            name=s.name,
            set_name=s.set_name,
            n1=sizes[a],
            n2=sizes[b],
            p2p_21=r.p2p_21,
            errors=e,
            has_sym=gt.has_sym,
            converged=r.converged,
            iterations=r.iterations,
        )
        for s, (a, b), r, e, gt in zip(specs, key, results, errors, gts)
    ]
    if n_proc > 1:
        with _stdout_to_stderr():  # gloo announces its connections on stdout
            local = _gather(local, dataset, n_proc)
    timings["total_s"] = time.perf_counter() - t_start
    return DatasetEvaluation(pairs=tuple(local), timings=timings, config=config, weights=weights, n_processes=n_proc)


@contextlib.contextmanager
def _stdout_to_stderr():
    """File descriptor 1 points at stderr inside the block (C and C++ writes included), so
    that stdout keeps only the report (``--json``)."""
    import ctypes

    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        try:
            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):  # no C library to flush: nothing buffered there
            pass
        os.dup2(saved, 1)
        os.close(saved)


def _check_gt_files(specs: Sequence[PairSpec]) -> None:
    """Read every ground-truth file once before any work (malformed lines are named now;
    the ranges are checked against the meshes by `load_ground_truth` later)."""
    from jfmaps.data.formats import read_indices

    files = {p: ".vts" for s in specs for p in (s.vts1, s.vts2, s.sym1, s.sym2) if p is not None}
    files.update({s.mirror: "mirror map" for s in specs if s.mirror is not None})
    for p, what in files.items():
        read_indices(p, one_based=True, what=what)


def _gather(local: Sequence[PairEvaluation], dataset: Dataset, n_proc: int) -> list[PairEvaluation]:
    """All processes' pairs on every process, in the dataset's order (process r holds
    pairs r, r + n_proc, ...): fixed-size padded arrays through
    `jax.experimental.multihost_utils.process_allgather`."""
    from jax.experimental import multihost_utils

    n_pairs = len(dataset.pairs)
    per = -(-n_pairs // n_proc)
    dims = np.array([max([p.n2 for p in local], default=1), max([p.errors.direct.size for p in local], default=1)])
    n2_max, m_max = (int(x) for x in np.max(multihost_utils.process_allgather(dims), axis=0))

    def padded(values, width, fill, dtype):
        out = np.full((per, width), fill, dtype)
        for i, v in enumerate(values):
            out[i, : len(v)] = v
        return out

    mirrored = [p.errors.mirrored if p.errors.mirrored is not None else np.zeros(0) for p in local]
    block = {
        "p2p": padded([p.p2p_21 for p in local], n2_max, -1, np.int64),
        "direct": padded([p.errors.direct for p in local], m_max, np.nan, np.float64),
        "mirrored": padded(mirrored, m_max, np.nan, np.float64),
        "ints": padded(
            [
                [p.n1, p.n2, p.errors.direct.size, len(m), p.has_sym, p.converged, p.iterations]
                for p, m in zip(local, mirrored)
            ],
            7,
            0,
            np.int64,
        ),
    }
    full = multihost_utils.process_allgather(block)  # leaves (n_proc, per, ...)
    out: list[PairEvaluation | None] = [None] * n_pairs
    for r in range(n_proc):
        for j, i in enumerate(range(r, n_pairs, n_proc)):
            n1, n2, m, m_sym, has_sym, conv, iters = (int(x) for x in full["ints"][r, j])
            spec = dataset.pairs[i]
            errs = GeodesicErrors(
                direct=np.asarray(full["direct"][r, j, :m]),
                mirrored=np.asarray(full["mirrored"][r, j, :m_sym]) if m_sym else None,
            )
            out[i] = PairEvaluation(
                name=spec.name,
                set_name=spec.set_name,
                n1=n1,
                n2=n2,
                p2p_21=np.asarray(full["p2p"][r, j, :n2]),
                errors=errs,
                has_sym=bool(has_sym),
                converged=bool(conv),
                iterations=iters,
            )
    return cast(list[PairEvaluation], out)  # process r filled pairs r, r + n_proc, ...: every slot
