"""A folder of exported match programs, so that a warm `jfmaps match` neither traces nor
lowers its device program (host side of `jfmaps.matching.program.match_pair`).

In a new process JAX traces and lowers a jitted function before its persistent compilation
cache can be looked up (the cache's key is the lowered module): for the default match of a
5k pair that is 1.2 s of a 4.8 s warm call (bench/RESULTS.md, "the warm call's device
program"). `exported_match_pair` keeps the lowered program itself, serialized by
`jax.export` (StableHLO with a versioned calling convention; no pickles), in a folder, one
file per key of everything the lowering depends on (this jfmaps' source, the JAX and jaxlib
versions, the backend, the static recipe, the shapes and dtypes of the inputs). A later
process reads it back (about 0.01 s), lowers the call to it (about 0.1 s) and then finds the
compiled executable in JAX's persistent cache as before. The maps are `match_pair`'s bit for
bit (tests/test_exported.py).

A file starts with a line naming its key; it is written atomically, and a file that is
unreadable or holds another key's program is rewritten, never run.

A warm call's program load (reading, lowering the call, and the executable's load from the
persistent cache: about 0.35 s on a 5k pair) needs the prepared shapes' sizes, which are
known only after the host preparation (about 0.3 s). `prefetch_program` starts it before:
a *hint* file, named by what is known before the preparation (`pair_hint`: the recipe and
the meshes' sizes), holds the key of the program the last call with that hint ran; a
thread loads that program while the shapes are prepared, and `exported_match_pair` runs it
when the prepared pair's key is the hinted one (else it loads its own as without a hint,
not waiting for the thread, and the hint then names its program: the hint is a guess,
never trusted for the program's inputs). `jfmaps.match` loads ahead only where JAX's
persistent compilation cache is on (the thread then loads, not compiles) and on the exact
path (the dense path's preparation holds both cores).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import re
import warnings
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jfmaps.files import atomic_write
from jfmaps.fmap import FmapWeights, SolveInfo
from jfmaps.matching.config import MatchConfig
from jfmaps.matching.program import CandidateScores, PairMatch, host_pair_is_far, match_pair
from jfmaps.matching.shape import Shape

SUFFIX = ".jaxexport"

# The records a match program returns, named for `jax.export`'s calling convention (their
# pytree nodes carry no auxiliary data: `jax.tree_util.register_dataclass`).
for _record in (PairMatch, CandidateScores, SolveInfo):
    jax.export.register_pytree_node_serialization(
        _record,
        serialized_name=f"jfmaps.{_record.__name__}",
        serialize_auxdata=lambda aux: b"",
        deserialize_auxdata=lambda data: (),
    )


@functools.cache
def source_digest() -> str:
    """SHA-256 of this jfmaps' Python sources (every ``.py`` file of the package, by relative
    path): a program exported by other code is never loaded."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@functools.cache
def initialize_lapack() -> None:
    """Initialise jaxlib's LAPACK kernels, which the lowering rules of the linear-algebra
    primitives do and a deserialized program skips: without it its first run crashes the
    process on the CPU (jaxlib 0.9.2; jax-ml/jax#29610). Lowering one small ``eigh`` does it
    (about 0.07 s, once per process)."""
    if jax.default_backend() == "cpu":
        jax.jit(jnp.linalg.eigh).lower(np.eye(2))


def program_file(folder: str | os.PathLike, key: str) -> Path:
    """The file of the program of ``key`` in ``folder``."""
    return Path(folder) / f"match-{key}{SUFFIX}"


def _environment() -> list[str]:
    """What every key of this module hashes first: this jfmaps' sources, the JAX and jaxlib
    versions, the backend and its device kind, the 64-bit flag."""
    return [
        source_digest(),
        jax.__version__,
        jax.lib.__version__,
        jax.default_backend(),
        jax.devices()[0].device_kind,
        str(jax.config.read("jax_enable_x64")),
    ]


def _digest(parts: list[str]) -> str:
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def program_key(config: MatchConfig, leaves: list, in_tree, far: bool | None = None) -> str:
    """The file key of a match program: a hash of `_environment`, the static recipe and
    branch (``far``), the inputs' tree and their shapes and dtypes."""
    inputs = repr([(tuple(np.shape(x)), str(jnp.result_type(x))) for x in leaves])
    return _digest([*_environment(), repr(config), f"far={far}", str(in_tree), inputs])


def pair_hint(config: MatchConfig, sizes: object) -> str:
    """The hint of a pair (module docstring): a hash of `_environment`, the recipe as given
    and ``sizes``.

    Args:
        config: the recipe before it is settled for the pair.
        sizes: whatever else decides the prepared inputs' shapes and is known before the
            preparation, as a value with a faithful ``repr`` (`jfmaps.matching.api` gives
            the meshes' vertex and face counts, the landmarks', weights' and learned
            features' shapes).

    Returns:
        32 hex digits, the name of the hint file (`hint_file`).
    """
    return _digest([*_environment(), repr(config), repr(sizes)])


def hint_file(folder: str | os.PathLike, hint: str) -> Path:
    """The file in ``folder`` that holds the key of the program last run under ``hint``."""
    return Path(folder) / f"hint-{hint}.txt"


@dataclasses.dataclass(frozen=True)
class Prefetch:
    """A program named by a hint file (`prefetch_program`).

    Attributes:
        key: the program's key, as the hint file gives it.
        future: its load in a thread: the jitted call compiled ahead of time for the
            program's inputs and the file's bytes (None: the file is absent or unreadable);
            None when this process held the program already (nothing to load).
    """

    key: str
    future: Future[tuple[Callable[..., PairMatch], bytes] | None] | None


def _load_compiled(folder: str | os.PathLike, key: str) -> tuple[Callable[..., PairMatch], bytes] | None:
    """The program of ``key`` read from ``folder``, its call lowered and compiled (from
    JAX's persistent cache when it holds it), and the file's bytes; None when the file is
    absent or unreadable. (In a thread: JAX context managers of the caller, which are
    per thread, do not reach it; the key does not hold a default device.)"""
    exported = read_program(program_file(folder, key), key)
    if exported is None:
        return None
    initialize_lapack()
    avals = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in exported.in_avals]
    compiled = jax.jit(exported.call).trace(*avals).lower().compile()
    return compiled, _header(key) + exported.serialize()


def _loaded_or_none(future: Future) -> tuple[Callable[..., PairMatch], bytes] | None:
    """A prefetch's program, or None when its load failed (with a warning: the call then
    loads its own, as without a hint)."""
    try:
        return future.result()
    except Exception as exc:  # noqa: BLE001 (a guess that failed costs the time it took, nothing else)
        warnings.warn(f"loading the match program ahead failed ({exc!r}); loading it now", RuntimeWarning, stacklevel=3)
        return None


def prefetch_program(folder: str | os.PathLike, hint: str) -> Prefetch | None:
    """Start loading, in a thread, the program the last call under ``hint`` ran (module
    docstring). The load runs to its end even when the caller raises meanwhile (the
    interpreter waits for it at exit: about 0.3 s from JAX's persistent cache).

    Args:
        folder: the folder of exported programs.
        hint: `pair_hint` of the call to come.

    Returns:
        `Prefetch` (pass it to `exported_match_pair`), or None when no hint file names a
        program (a first call, or an unreadable file).

    Example:
        >>> ahead = prefetch_program("programs", pair_hint(cfg, ((5000, 9996), (5000, 9996))))  # doctest: +SKIP
    """
    try:
        key = hint_file(folder, hint).read_text().strip()
    except (OSError, UnicodeDecodeError):
        return None
    if not re.fullmatch(r"[0-9a-f]{32}", key):
        return None
    if key in _PROGRAMS:
        return Prefetch(key, None)
    pool = ThreadPoolExecutor(1, thread_name_prefix="jfmaps-prefetch")
    future = pool.submit(_load_compiled, folder, key)
    pool.shutdown(wait=False)
    return Prefetch(key, future)


def forget_programs() -> None:
    """Drop the programs this process holds (`_PROGRAMS`): what a prefetch compiled ahead
    of time holds its executable itself, which ``jax.clear_caches()`` does not release
    (`jfmaps.hostmem.release_compiled_programs`); later calls read them back."""
    _PROGRAMS.clear()


def _export(config: MatchConfig, in_tree, avals: list, far: bool | None) -> jax.export.Exported:
    def program(*leaves):
        shape1, shape2, weights, landmarks = jax.tree_util.tree_unflatten(in_tree, leaves)
        return match_pair(shape1, shape2, config, weights, landmarks, far)

    return jax.export.export(jax.jit(program))(*avals)


def _header(key: str) -> bytes:
    """The first line of a program file: what it is and its key."""
    return f"jfmaps exported match program {key}\n".encode()


def read_program(path: Path, key: str) -> jax.export.Exported | None:
    """The exported program of ``key`` in ``path``, or None when it is absent, unreadable or
    another key's."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    header = _header(key)
    if not data.startswith(header):
        return None
    try:
        return jax.export.deserialize(bytearray(data[len(header) :]))
    except Exception:  # noqa: BLE001 (a corrupt file is rewritten, whatever broke in it)
        return None


# The programs this process has read or exported, by key (the last `MAX_CALLS`): their
# jitted calls (or, prefetched, compiled calls: `forget_programs`) and serialized bytes,
# so that a second match of the same sizes in one process runs at once, as with
# `match_pair` (and a new folder gets the file).
_PROGRAMS: dict[str, tuple[Callable[..., PairMatch], bytes]] = {}
MAX_CALLS = 8


def exported_match_pair(
    shape1: Shape,
    shape2: Shape,
    config: MatchConfig,
    weights: FmapWeights,
    landmarks: jax.Array | None,
    folder: str | os.PathLike,
    far: bool | None = None,
    hint: str | None = None,
    prefetched: Prefetch | None = None,
) -> PairMatch:
    """`match_pair` through the exported program kept in ``folder`` (module docstring):
    exported and written there on a first call, read back on later ones (also by later
    processes). Same arguments and result as `match_pair`, whose maps it gives bit for bit;
    not differentiable (call `match_pair` itself for gradients). With ``hint``
    (`pair_hint`) the program's key is recorded under it, unless ``prefetched``
    (`prefetch_program` of that hint) named it already; the prefetched program is run when
    it is this one (waited for only then).

    Example:
        >>> s1, s2, cfg = prepare_pair(mesh1, mesh2, MatchConfig())  # doctest: +SKIP
        >>> out = exported_match_pair(s1, s2, cfg, DEFAULT_WEIGHTS, None, "programs")  # doctest: +SKIP
    """
    leaves, in_tree = jax.tree_util.tree_flatten((shape1, shape2, weights, landmarks))
    leaves = [jnp.asarray(x) for x in leaves]
    avals = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
    key = program_key(config, leaves, in_tree, far)
    path = program_file(folder, key)
    # the prefetched program runs when its key is this one (the same key: the same inputs'
    # shapes); a wrong guess is not waited for
    hinted = prefetched is not None and prefetched.key == key
    if key not in _PROGRAMS:
        loading = prefetched.future if hinted and prefetched is not None else None
        loaded = None if loading is None else _loaded_or_none(loading)
        if loaded is not None:
            entry = loaded
        else:
            exported = read_program(path, key)
            if exported is None:
                exported = _export(config, in_tree, avals, far)
            else:
                initialize_lapack()
            entry = jax.jit(exported.call), _header(key) + exported.serialize()
        if len(_PROGRAMS) >= MAX_CALLS:
            del _PROGRAMS[next(iter(_PROGRAMS))]
        _PROGRAMS[key] = entry
    call, data = _PROGRAMS[key]
    if not path.exists():
        atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
    if hint is not None and not hinted:
        atomic_write(hint_file(folder, hint), lambda tmp: Path(tmp).write_text(key + "\n"))
    return call(*leaves)


def match_pair_from(
    folder: str | os.PathLike | None,
    shape1: Shape,
    shape2: Shape,
    config: MatchConfig,
    weights: FmapWeights,
    landmarks: jax.Array | None = None,
    hint: str | None = None,
    prefetched: Prefetch | None = None,
) -> PairMatch:
    """`match_pair`, through the exported programs of ``folder`` when one is given
    (`exported_match_pair`, with its ``hint`` and ``prefetched``; None: traced as
    ``jax.jit`` does), its near / far branch decided on the host
    (`jfmaps.matching.program.host_pair_is_far`: one branch compiled): what `jfmaps.match`
    and the loop of `jfmaps.matching.batch.iter_match_pairs` call."""
    far = host_pair_is_far(shape1.basis, shape2.basis, config)
    if folder is None:
        return match_pair(shape1, shape2, config, weights, landmarks, far)
    return exported_match_pair(shape1, shape2, config, weights, landmarks, folder, far, hint, prefetched)
