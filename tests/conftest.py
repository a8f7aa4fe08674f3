"""Shared fixtures: x64 on, synthetic meshes, the embedded pair, the shared data (skipped
cleanly when absent)."""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from jfmaps import Mesh, load_sample_pair  # noqa: E402
from jfmaps.data.shared import find_shared_data  # noqa: E402
from jfmaps.mesh.record import make_mesh  # noqa: E402

SHARED = find_shared_data() or find_shared_data(Path(__file__).parent)


def without_x64(setup: str, calls: list[str]) -> tuple[list[str], str]:
    """In a fresh Python (JAX's 64-bit mode off, as after a bare ``import jfmaps``): run
    ``setup``, then each expression of ``calls``; returns one stdout line per call,
    ``accepted`` or ``refused: MESSAGE`` (a RuntimeError), and stderr."""
    code = (
        setup
        + "for call in ("
        + "".join(f"lambda: {c}, " for c in calls)
        + "):\n    try:\n        call()\n        print('accepted')\n"
        + "    except RuntimeError as e:\n        print('refused:', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines(), out.stderr


def shared_path(rel: str) -> Path:
    """Path inside the shared data, skipping the test when it is absent."""
    if SHARED is None or not (SHARED / rel).exists():
        pytest.skip(f"shared data {rel} not available")
    return SHARED / rel


def icosphere(subdivisions: int = 3) -> Mesh:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return make_mesh(s.vertices, s.faces)


def grid(nx: int = 6, ny: int = 5, h: float = 1.0) -> Mesh:
    """Flat (nx x ny) vertex grid of spacing h, triangulated along one diagonal."""
    x, y = np.meshgrid(np.arange(nx) * h, np.arange(ny) * h, indexing="ij")
    v = np.stack([x.ravel(), y.ravel(), np.zeros(nx * ny)], axis=1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return make_mesh(v, f)


@pytest.fixture(scope="session")
def sample_pair():
    return load_sample_pair()


@pytest.fixture(scope="session")
def sphere():
    return icosphere(3)


@pytest.fixture(scope="session")
def sample_bases(sample_pair):
    from jfmaps import compute_basis, normalize_mesh

    return tuple(compute_basis(normalize_mesh(m, center=False), 60) for m in (sample_pair.mesh1, sample_pair.mesh2))


@pytest.fixture(autouse=True)
def numpy_huge_pages_restored():
    """An in-process `jfmaps.cli.main` turns NumPy's huge-page advice off for its process
    and sets ``NUMPY_MADVISE_HUGEPAGE`` (`jfmaps.hostmem`): both as before after each test."""
    from jfmaps.hostmem import HUGEPAGE_ENV, _switches

    get, set_ = _switches()
    before, env = get(), os.environ.get(HUGEPAGE_ENV)
    yield
    set_(before)
    if env is None:
        os.environ.pop(HUGEPAGE_ENV, None)
    else:
        os.environ[HUGEPAGE_ENV] = env


@pytest.fixture(scope="module", autouse=True)
def compiled_programs_released():
    """After each test module, JAX's compiled programs are dropped where the process holds
    more than a quarter of the kernel's limit of memory mappings
    (`jfmaps.hostmem.release_compiled_programs`): the whole suite in one process would
    otherwise reach the limit, where XLA's JIT fails to allocate and the process dies."""
    from jfmaps.hostmem import release_compiled_programs

    yield
    release_compiled_programs(share=0.25)


_PERSISTENT_CACHE_OPTIONS = (
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
)


def _persistent_cache_restored():
    """JAX's persistent-cache options as they were before, and its cache object dropped
    when they changed (the body of the two fixtures below)."""
    from jax._src import compilation_cache

    before = {name: getattr(jax.config, name) for name in _PERSISTENT_CACHE_OPTIONS}
    yield
    after = {name: getattr(jax.config, name) for name in _PERSISTENT_CACHE_OPTIONS}
    if after != before:
        for name, value in before.items():
            jax.config.update(name, value)
        compilation_cache.reset_cache()


@pytest.fixture(autouse=True)
def jax_persistent_cache_restored():
    """An in-process `jfmaps.cli.main` turns JAX's persistent compilation cache on for its
    process, in the test's own folder (`jfmaps.cli.common.setup_jax`): after each test the
    options are as before and JAX's cache object is dropped, so that no later test
    compiles into (or loads from) a folder that another test made."""
    yield from _persistent_cache_restored()


@pytest.fixture(scope="module", autouse=True)
def jax_persistent_cache_restored_per_module():
    """The same around each module, for the CLI calls of module-scoped fixtures (a model
    trained once for a module's tests), which the per-test fixture does not see."""
    yield from _persistent_cache_restored()


@pytest.fixture
def cache_in_tmp(tmp_path, monkeypatch):
    """The basis and compilation caches of a CLI call in the test's own folder."""
    monkeypatch.setenv("JFMAPS_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def pair_files(tmp_path_factory, sample_pair):
    """The embedded pair as files: wolf0.off, wolf1.off, the mirror map, the identity point
    map id.txt, and the source coordinates as xyz.npy (n, 3) and x.npy (n,)."""
    from jfmaps import save_mesh

    d = tmp_path_factory.mktemp("pair")
    save_mesh(sample_pair.mesh1, d / "wolf0.off")
    save_mesh(sample_pair.mesh2, d / "wolf1.off")
    np.savetxt(d / "wolf.sym.txt", sample_pair.gt.idx1_sym + 1, fmt="%d")
    np.savetxt(d / "id.txt", np.arange(sample_pair.mesh2.n_vertices), fmt="%d")
    np.save(d / "xyz.npy", sample_pair.mesh1.vertices)
    np.save(d / "x.npy", sample_pair.mesh1.vertices[:, 0])
    return d


def read_png(path: Path) -> np.ndarray:
    """A PNG file as an (h, w, channels) float array in [0, 1], after checking that it is
    one (signature and IHDR chunk)."""
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", f"{path} is not a PNG"
    import matplotlib.image

    img = matplotlib.image.imread(path)
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert img.shape[:2] == (h, w)
    return img


def assert_picture(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """``path`` is a PNG of ``size`` = (width, height) pixels with a drawing on it: many
    pixels neither white nor grey (the shapes are in colour)."""
    img = read_png(path)
    if size is not None:
        assert img.shape[1::-1] == size
    rgb = img[..., :3]
    colourful = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 0.1
    assert colourful.mean() > 0.02, f"{path} looks blank"
    return img


def digest(p: Path) -> str:
    """The SHA-256 of a file's bytes (to show that a command left it as it was)."""
    return hashlib.sha256(p.read_bytes()).hexdigest()


def run_cli(*args) -> int:
    """``jfmaps.cli.main`` on the given arguments (paths and numbers as strings)."""
    from jfmaps.cli import main

    return main([str(a) for a in args])
