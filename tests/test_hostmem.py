import threading

import numpy as np
import pytest

from jfmaps import hostmem, load_sample_pair


@pytest.fixture
def numpy_switch(monkeypatch):
    """NumPy's getter and setter, no NUMPY_MADVISE_HUGEPAGE (conftest restores both after)."""
    monkeypatch.delenv(hostmem.HUGEPAGE_ENV, raising=False)
    return hostmem._switches()


def test_no_huge_pages_inside_and_restored_after(numpy_switch):
    get, set_ = numpy_switch
    for outside in (True, False):
        set_(outside)
        with hostmem.no_numpy_huge_pages():
            assert get() is False
            np.ones(2**20)
        assert get() is outside


def test_restored_when_the_last_of_two_threads_leaves(numpy_switch):
    get, set_ = numpy_switch
    set_(True)
    inside, release = threading.Event(), threading.Event()

    def inner():
        with hostmem.no_numpy_huge_pages():
            inside.set()
            release.wait(30)

    t = threading.Thread(target=inner, daemon=True)
    try:
        with hostmem.no_numpy_huge_pages():  # the first to enter leaves first
            t.start()
            assert inside.wait(30)
        assert get() is False  # the other thread is still inside
    finally:
        release.set()
        t.join(30)
    assert get() is True


def test_cli_setting_survives_a_match_in_flight(numpy_switch, monkeypatch):
    get, set_ = numpy_switch
    set_(True)
    with hostmem.no_numpy_huge_pages():
        hostmem.disable_numpy_huge_pages()  # (sets the variable: undone by monkeypatch below)
    monkeypatch.setenv(hostmem.HUGEPAGE_ENV, "0")
    assert get() is False


def test_explicit_environment_wins(numpy_switch, monkeypatch):
    get, set_ = numpy_switch
    set_(True)
    monkeypatch.setenv(hostmem.HUGEPAGE_ENV, "1")
    with hostmem.no_numpy_huge_pages():
        assert get() is True
    hostmem.disable_numpy_huge_pages()
    assert get() is True


def test_match_runs_without_huge_pages(numpy_switch, monkeypatch):
    import jfmaps.matching.api as api
    import jfmaps.matching.shape as shape

    get, set_ = numpy_switch
    set_(True)
    seen = []

    def prepare_shape(*args, **kwargs):
        seen.append(get())
        raise RuntimeError("stop here")

    monkeypatch.setattr(shape, "prepare_shape", prepare_shape)
    pair = load_sample_pair()
    with pytest.raises(RuntimeError, match="stop here"):
        api.match(pair.mesh1, pair.mesh2)
    assert seen == [False] and get() is True


def test_compiled_programs_are_dropped_near_the_map_limit(monkeypatch):
    """Above the share of vm.max_map_count, JAX's caches are dropped (a jitted function
    compiles again); below it, nothing is dropped."""
    import jax
    import jax.numpy as jnp

    f = jax.jit(lambda x: jnp.sin(x) + 1.0)
    f(jnp.ones(3))
    assert f._cache_size() == 1
    monkeypatch.setattr(hostmem, "memory_mappings", lambda: (30_000, 65_530))
    assert not hostmem.release_compiled_programs() and f._cache_size() == 1
    monkeypatch.setattr(hostmem, "memory_mappings", lambda: (40_000, 65_530))
    assert hostmem.release_compiled_programs() and f._cache_size() == 0
    monkeypatch.setattr(hostmem, "memory_mappings", lambda: None)
    f(jnp.ones(3))
    assert not hostmem.release_compiled_programs() and f._cache_size() == 1


def test_memory_mappings_are_counted_on_linux():
    used = hostmem.memory_mappings()
    if used is None:
        pytest.skip("no /proc")
    count, limit = used
    assert 10 < count < limit
