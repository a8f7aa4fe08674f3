"""The folder of exported match programs (`jfmaps.matching.exported`): the same maps as
`match_pair`, read back by a later process without tracing, corrupt files rewritten."""

import subprocess
import sys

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


def test_a_hinted_program_is_loaded_ahead_and_run(shapes, tmp_path, fresh_process, monkeypatch):
    """A call with a hint records its program's key under it; a later process loads that
    program in a thread (`prefetch_program`) and the call runs it, reading nothing itself."""
    ref = match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None)
    hint = exported.pair_hint(CFG, "sizes")
    assert exported.prefetch_program(tmp_path, hint) is None  # no hint file yet
    exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint)
    (path,) = program_files(tmp_path)
    assert [f.read_text().strip() for f in hint_files(tmp_path)] == [path.name[len("match-") : -len(exported.SUFFIX)]]

    monkeypatch.setattr(exported, "_PROGRAMS", {})
    ahead = exported.prefetch_program(tmp_path, hint)
    assert ahead is not None and ahead.result()[0] in path.name
    monkeypatch.setattr(exported, "read_program", lambda *a: pytest.fail("read again instead of prefetched"))
    monkeypatch.setattr(exported, "_export", lambda *a: pytest.fail("exported again instead of prefetched"))
    out = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint, prefetched=ahead)
    assert_same(out, ref)
    assert exported.prefetch_program(tmp_path, hint) is None  # this process holds it now


def test_a_wrong_or_broken_hint_costs_nothing_but_time(shapes, tmp_path, fresh_process, monkeypatch):
    """A hint naming another inputs' program: the call runs its own and the hint is
    rewritten to it; an unreadable hint or one naming no program loads nothing."""
    other = CFG.replace(k_final=23)
    hint = exported.pair_hint(CFG, "sizes")
    exported.exported_match_pair(*shapes, other, DEFAULT_WEIGHTS, None, tmp_path, hint=hint)
    (wrong,) = hint_files(tmp_path)
    wrong_key = wrong.read_text()
    monkeypatch.setattr(exported, "_PROGRAMS", {})
    ahead = exported.prefetch_program(tmp_path, hint)
    out = exported.exported_match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None, tmp_path, hint=hint, prefetched=ahead)
    assert_same(out, match_pair(*shapes, CFG, DEFAULT_WEIGHTS, None))
    assert ahead.result() is not None and wrong.read_text() != wrong_key

    monkeypatch.setattr(exported, "_PROGRAMS", {})
    for content in ("not a key", "0" * 32, ""):
        wrong.write_text(content)
        ahead = exported.prefetch_program(tmp_path, hint)
        assert ahead is None or ahead.result() is None


def test_match_loads_the_program_of_its_last_call_ahead(sample_pair, tmp_path, fresh_process, monkeypatch):
    """`jfmaps.match` with a program folder: a second process's call of the same recipe and
    sizes prefetches the program while it prepares the meshes; the same maps."""
    from jfmaps import match

    meshes = (sample_pair.mesh1, sample_pair.mesh2)
    first = match(*meshes, CFG, program_cache=tmp_path)
    calls = []
    real = exported._load_compiled
    monkeypatch.setattr(exported, "_PROGRAMS", {})
    monkeypatch.setattr(exported, "_load_compiled", lambda *a: calls.append(a) or real(*a))
    again = match(*meshes, CFG, program_cache=tmp_path)
    assert len(calls) == 1
    np.testing.assert_array_equal(again.p2p_21, first.p2p_21)
    np.testing.assert_array_equal(again.C_12, first.C_12)
