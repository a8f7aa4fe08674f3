"""Batched device stages (`jfmaps.matching.batch`): buckets, padded batch == per-pair results for
every strategy, sharded == unsharded (two CPU devices in a subprocess)."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import grid

from jfmaps import MatchConfig
from jfmaps.matching.batch import bucket_pairs, match_pairs
from jfmaps.matching.program import match_pair
from jfmaps.matching.shape import prepare_shape
from jfmaps.mesh.record import make_mesh

# small and fast: 20 eigenpairs for the descriptors, a map of 10, ZoomOut to 20, two candidates
CONFIG = MatchConfig.from_flat(k=10, k_descr=20, n_descr=20, subsample=2, k_final=20, zoomout_step=5)


def bumpy(nx: int, ny: int, amp: float, seed: int = 0):
    """A bumpy, asymmetric (nx x ny) grid surface."""
    m = grid(nx, ny, h=1.0 / max(nx, ny))
    v = np.array(m.vertices)
    x, y = v[:, 0], v[:, 1]
    v[:, 2] = amp * (np.sin(3 * x + 1) * np.cos(2 * y) + 0.5 * x**2 + 0.3 * x * y)
    return make_mesh(v, m.faces)


@pytest.fixture(scope="module")
def pairs():
    """Three pairs of three sizes (300, 300 and 352 vertices)."""
    a, b = bumpy(20, 15, 0.20), bumpy(20, 15, 0.25)
    c, d = bumpy(22, 16, 0.20), bumpy(22, 16, 0.30)
    shapes = {n: prepare_shape(m, CONFIG) for n, m in zip("abcd", (a, b, c, d))}
    return [(shapes["a"], shapes["b"]), (shapes["b"], shapes["a"]), (shapes["c"], shapes["d"])]


def test_buckets_cover_every_pair_and_bound_the_padding():
    rng = np.random.default_rng(0)
    sizes = [tuple(int(x) for x in rng.integers(3000, 30000, 2)) for _ in range(40)]
    buckets = bucket_pairs(sizes, max_waste=0.1, max_bucket=8)
    assert sorted(i for b in buckets for i in b) == list(range(40))
    for b in buckets:
        assert len(b) <= 8
        real = sum(sum(sizes[i]) for i in b)
        assert len(b) == 1 or 2 * len(b) * max(max(sizes[i]) for i in b) <= 1.1 * real
    assert bucket_pairs([(5000, 5001), (27894, 27894), (4999, 5000)]) == [[2, 0], [1]]


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["loop", "map", "vmap"])
def test_padded_batch_equals_per_pair(pairs, strategy):
    # one bucket for the three pairs: the 300-vertex ones padded to 352 vertices
    batched = match_pairs(pairs, CONFIG, strategy=strategy, max_waste=1.0)
    for (s1, s2), res in zip(pairs, batched):
        one = match_pair(s1, s2, CONFIG)
        assert res.p2p_21.shape == (s2.n,)
        np.testing.assert_array_equal(res.p2p_21, np.asarray(one.p2p_21))
        np.testing.assert_allclose(res.C_12, np.asarray(one.C_12), atol=1e-10)
        assert res.converged and res.iterations == int(one.info.iterations)


@pytest.mark.slow
def test_a_stacked_bucket_runs_its_pairs_branch(pairs, monkeypatch):
    """Near and far pairs of one padded size stack in buckets of their own, each compiled
    with its static branch (`host_pair_is_far`), with the maps of the branch taken in the
    program (``jax.lax.cond``, both branches run under ``jax.vmap``)."""
    from jfmaps.matching import batch
    from jfmaps.matching.program import host_pair_is_far

    b = bumpy(20, 15, 0.25)
    stretched = prepare_shape(make_mesh(np.asarray(b.vertices) * np.array([1.6, 1.0, 1.0]), b.faces), CONFIG)
    mixed = [pairs[0], (pairs[0][0], stretched)]
    assert [host_pair_is_far(s1.basis, s2.basis, CONFIG) for s1, s2 in mixed] == [False, True]
    seen, program = [], batch._program
    monkeypatch.setattr(batch, "_program", lambda c, s, far=None: seen.append(far) or program(c, s, far))
    res = match_pairs(mixed, CONFIG, strategy="vmap", max_waste=1.0)
    assert sorted(seen) == [False, True]
    for (s1, s2), r in zip(mixed, res):
        np.testing.assert_array_equal(r.p2p_21, np.asarray(match_pair(s1, s2, CONFIG).p2p_21))


SHARDED = textwrap.dedent("""
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, {tests!r})
    from test_batch import CONFIG, bumpy
    from jfmaps.matching.batch import match_pairs
    from jfmaps.matching.shape import prepare_shape
    assert len(jax.local_devices()) == 2, jax.local_devices()
    a, b, c = bumpy(20, 15, 0.20), bumpy(20, 15, 0.25), bumpy(20, 15, 0.30)
    s = [prepare_shape(m, CONFIG) for m in (a, b, c)]
    pairs = [(s[0], s[1]), (s[1], s[2]), (s[2], s[0])]  # three: one filler pair on the 2nd device
    out = {{}}
    for devices in (1, 2):
        for strategy in ("map", "vmap"):
            res = match_pairs(pairs, CONFIG, strategy=strategy, devices=devices)
            out[f"{{strategy}}{{devices}}"] = [r.p2p_21.tolist() for r in res]
    print(json.dumps(out))
""")


@pytest.mark.slow
def test_sharded_equals_unsharded(tmp_path):
    script = tmp_path / "sharded.py"
    script.write_text(SHARDED.format(tests=str(Path(__file__).parent)))
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["map2"] == out["map1"] and out["vmap2"] == out["vmap1"] == out["map1"]


@pytest.mark.slow
def test_evaluate_settles_the_path_per_pair(tmp_path, monkeypatch):
    """A dataset with meshes on both sides of the dense switch: each pair takes its larger
    mesh's path, as `jfmaps.match` does (the smaller mesh is prepared on both paths)."""
    from jfmaps import match, save_mesh
    from jfmaps.data.datasets import read_folder
    from jfmaps.evaluate.dataset import evaluate_dataset
    from jfmaps.matching import config as recipe

    meshes = {"a": bumpy(20, 15, 0.20), "b": bumpy(20, 15, 0.25), "c": bumpy(22, 16, 0.30)}  # 300, 300, 352
    (tmp_path / "corres").mkdir()
    for name, mesh in meshes.items():
        save_mesh(mesh, tmp_path / f"{name}.off")
        np.savetxt(tmp_path / "corres" / f"{name}.vts", np.arange(1, 301), fmt="%d")
    (tmp_path / "pairs.txt").write_text("a b\na c\n")
    monkeypatch.setattr(recipe, "DENSE_MIN_VERTICES", 320)  # "c" is dense, "a" and "b" are not
    cfg = MatchConfig.from_flat(k=10, k_descr=20, n_descr=20, subsample=2, refine="none", candidates=())
    ev = evaluate_dataset(read_folder(tmp_path), cfg, workers=0, progress=False)
    for pair, (x, y) in zip(ev.pairs, ("ab", "ac")):
        single = match(meshes[x], meshes[y], cfg)
        assert single.config.basis.basis == ("reduced" if y == "c" else "exact")
        np.testing.assert_array_equal(pair.p2p_21, single.p2p_21)
