"""The folder of exported match programs (`jfmaps.matching.exported`): the same maps as
`match_pair`, read back by a later process without tracing, corrupt files rewritten."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jfmaps import DEFAULT_WEIGHTS, MatchConfig, match_pair
from jfmaps.matching import PairPlan, exported
from jfmaps.matching.shape import prepare_shape

CFG = MatchConfig.from_flat(k=16, k_descr=30, n_descr=20, subsample=5, refine="zoomout", k_final=30, zoomout_step=7)


@pytest.fixture(scope="module")
def shapes(sample_pair):
    return tuple(
        prepare_shape(m, CFG, plan=PairPlan(method="exact", samples=400))
        for m in (sample_pair.mesh1, sample_pair.mesh2)
    )


@pytest.fixture
def fresh_process(monkeypatch):
    """This process forgets the programs it exported or read, as a new one would."""
    monkeypatch.setattr(exported, "_PROGRAMS", {})


def program_files(folder):
    return sorted(folder.glob(f"match-*{exported.SUFFIX}"))


def assert_same(a, b):
    np.testing.assert_array_equal(np.asarray(a.p2p_21), np.asarray(b.p2p_21))
    np.testing.assert_array_equal(np.asarray(a.C_12), np.asarray(b.C_12))
    np.testing.assert_array_equal(np.asarray(a.scores.chosen), np.asarray(b.scores.chosen))


def test_exported_program_gives_match_pairs_maps_and_is_read_back_without_tracing(
    shapes, tmp_path, fresh_process, monkeypatch
):
    ref = match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None)
    first = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path)
    assert_same(first, ref)
    (path,) = program_files(tmp_path)

    # a later process: no program in memory, and tracing the match would fail
    monkeypatch.setattr(exported, "_PROGRAMS", {})
    monkeypatch.setattr(exported, "_export", lambda *a: pytest.fail("exported again instead of read back"))
    again = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path)
    assert_same(again, ref)
    assert program_files(tmp_path) == [path]


def test_other_recipes_and_inputs_get_their_own_programs(shapes, tmp_path, fresh_process):
    exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path)
    other = CFG.replace(k_final=23)
    out = exported.exported_match_pair(*shapes, other, DEFAULT_WEIGHTS, None, tmp_path)
    assert out.C_12.shape == (23, 23)
    landmarks = np.array([[0, 0], [5, 7]])
    with_lm = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, landmarks, tmp_path)
    assert_same(with_lm, match_pair(*shapes, CFG, DEFAULT_WEIGHTS, landmarks))
    assert len(program_files(tmp_path)) == 3


@pytest.mark.parametrize("content", [b"", b"not a program", None])
def test_a_corrupt_or_foreign_file_is_rewritten(shapes, tmp_path, fresh_process, monkeypatch, content):
    ref = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path)
    (path,) = program_files(tmp_path)
    if content is None:  # a valid program of other inputs under this name
        monkeypatch.setattr(exported, "_PROGRAMS", {})
        exported.exported_match_pair(*shapes, CFG.replace(k_final=23), DEFAULT_WEIGHTS, None, tmp_path)
        (other,) = set(program_files(tmp_path)) - {path}
        content = other.read_bytes()
    path.write_bytes(content)
    monkeypatch.setattr(exported, "_PROGRAMS", {})
    monkeypatch.setattr(exported, "_export", exported._export)
    out = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path)
    assert_same(out, ref)


def test_a_read_program_runs_in_a_new_process(shapes, tmp_path, sample_pair):
    """The first run of a deserialized program in a new process needs jaxlib's LAPACK
    kernels initialised (`exported.initialize_lapack`): without it the process crashes."""
    exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path)
    script = f"""
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
from jfmaps import DEFAULT_WEIGHTS, MatchConfig, load_sample_pair
from jfmaps.matching import PairPlan, exported
from jfmaps.matching.shape import prepare_shape
cfg = MatchConfig.from_flat(k=16, k_descr=30, n_descr=20, subsample=5, refine="zoomout", k_final=30, zoomout_step=7)
pair = load_sample_pair()
s = [prepare_shape(m, cfg, plan=PairPlan(method="exact", samples=400)) for m in (pair.mesh1, pair.mesh2)]
exported._export = None  # must be read back
out = exported.exported_match_pair(*s, cfg, DEFAULT_WEIGHTS, None, {str(tmp_path)!r})
np.save({str(tmp_path / "p2p.npy")!r}, np.asarray(out.p2p_21))
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    ref = match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None)
    np.testing.assert_array_equal(np.load(tmp_path / "p2p.npy"), np.asarray(ref.p2p_21))


def test_a_loop_over_pairs_reads_its_programs_from_the_folder(shapes, tmp_path, fresh_process):
    """`iter_match_pairs` with ``program_cache`` (``jfmaps match --pairs``): the same results
    as without, one program per padded size written to the folder."""
    from jfmaps.matching.batch import match_pairs

    pairs = [shapes, shapes[::-1]]
    ref = match_pairs(pairs, CFG, strategy="loop")
    out = match_pairs(pairs, CFG, strategy="loop", program_cache=tmp_path)
    for a, b in zip(out, ref):
        np.testing.assert_array_equal(a.p2p_21, b.p2p_21)
        np.testing.assert_array_equal(a.C_12, b.C_12)
    assert len(program_files(tmp_path)) == 1  # both pairs pad to one size


def hint_files(folder):
    return sorted(folder.glob("hint-*.txt"))


@pytest.fixture
def hint_writes(monkeypatch):
    """The hint files `exported_match_pair` writes, in order."""
    written = []
    real = exported.atomic_write

    def spy(path, write):
        if Path(path).name.startswith("hint-"):
            written.append(Path(path).name)
        return real(path, write)

    monkeypatch.setattr(exported, "atomic_write", spy)
    return written


def test_a_hinted_program_is_loaded_ahead_and_run(shapes, tmp_path, fresh_process, monkeypatch, hint_writes):
    """A call with a hint records its program's key under it; a later process loads that
    program in a thread (`prefetch_program`) and the call runs it, reading nothing itself
    and leaving the hint as it is."""
    ref = match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None)
    hint = exported.pair_hint(CFG, "sizes")
    assert exported.prefetch_program(tmp_path, hint) is None  # no hint file yet
    exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint)
    (path,) = program_files(tmp_path)
    key = path.name[len("match-") : -len(exported.SUFFIX)]
    assert [f.read_text().strip() for f in hint_files(tmp_path)] == [key] and len(hint_writes) == 1

    monkeypatch.setattr(exported, "_PROGRAMS", {})
    ahead = exported.prefetch_program(tmp_path, hint)
    assert ahead.key == key and ahead.future.result() is not None
    monkeypatch.setattr(exported, "read_program", lambda *a: pytest.fail("read again instead of prefetched"))
    monkeypatch.setattr(exported, "_export", lambda *a: pytest.fail("exported again instead of prefetched"))
    out = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint, prefetched=ahead)
    assert_same(out, ref)
    held = exported.prefetch_program(tmp_path, hint)  # this process holds it now: nothing to load
    assert held.key == key and held.future is None
    exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint, prefetched=held)
    assert len(hint_writes) == 1  # a right hint is never rewritten


def test_a_wrong_hint_is_rewritten_and_a_broken_one_names_nothing(shapes, tmp_path, fresh_process, hint_writes):
    """A hint naming another inputs' program: the call runs its own and the hint then names
    it; an unreadable hint names nothing, one naming a missing program loads nothing."""
    hint = exported.pair_hint(CFG, "sizes")
    exported.exported_match_pair(*shapes, CFG.replace(k_final=23), DEFAULT_WEIGHTS, None, tmp_path, hint=hint)
    (file,) = hint_files(tmp_path)
    wrong = file.read_text().strip()
    exported._PROGRAMS.clear()
    ahead = exported.prefetch_program(tmp_path, hint)
    assert ahead.key == wrong
    out = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint, prefetched=ahead)
    assert_same(out, match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None))
    assert len(hint_writes) == 2 and file.read_text().strip() not in ("", wrong)

    exported._PROGRAMS.clear()
    for content in ("not a key", "", "\xff"):
        file.write_text(content)
        assert exported.prefetch_program(tmp_path, hint) is None
    file.write_text("0" * 32)
    assert exported.prefetch_program(tmp_path, hint).future.result() is None


def test_a_failed_load_ahead_warns_and_the_call_loads_its_own(shapes, tmp_path, fresh_process, monkeypatch):
    hint = exported.pair_hint(CFG, "sizes")
    ref = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint)
    exported._PROGRAMS.clear()

    def broken(*a):
        raise RuntimeError("no such executable")

    monkeypatch.setattr(exported, "_load_compiled", broken)
    ahead = exported.prefetch_program(tmp_path, hint)
    with pytest.warns(RuntimeWarning, match="loading the match program ahead failed"):
        out = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint, prefetched=ahead)
    assert_same(out, ref)


def test_match_loads_the_program_of_its_last_call_ahead(sample_pair, tmp_path, fresh_process, monkeypatch):
    """`jfmaps.match` with a program folder and JAX's persistent cache on: a later
    process's call of the same recipe and sizes starts loading the program before it
    prepares the meshes, and reads it in the prefetching thread only; the same maps. Without
    the persistent cache it loads nothing ahead."""
    import threading

    import jax

    from jfmaps import match
    from jfmaps.matching import api

    meshes = (sample_pair.mesh1, sample_pair.mesh2)
    jax.config.update("jax_compilation_cache_dir", None)  # (the options are restored after the test)
    assert api._program_hint(CFG, *meshes, None, DEFAULT_WEIGHTS, None) is None  # no persistent cache
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    first = match(*meshes, CFG, program_cache=tmp_path)

    exported._PROGRAMS.clear()
    order, readers = [], []
    real_read, real_prefetch, real_prepare = exported.read_program, api.prefetch_program, api.prepare_pair
    monkeypatch.setattr(
        exported, "read_program", lambda *a: readers.append(threading.current_thread().name) or real_read(*a)
    )
    monkeypatch.setattr(exported, "_export", lambda *a: pytest.fail("exported again instead of prefetched"))
    monkeypatch.setattr(api, "prefetch_program", lambda *a: order.append("prefetch") or real_prefetch(*a))
    monkeypatch.setattr(api, "prepare_pair", lambda *a, **k: order.append("prepare") or real_prepare(*a, **k))
    again = match(*meshes, CFG, program_cache=tmp_path)
    assert order == ["prefetch", "prepare"]
    assert len(readers) == 1 and readers[0].startswith("jfmaps-prefetch")
    np.testing.assert_array_equal(again.p2p_21, first.p2p_21)
    np.testing.assert_array_equal(again.C_12, first.C_12)
