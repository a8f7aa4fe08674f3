"""The JAX runtime jfmaps runs on: one compiled program with two independent batched
LAPACK calls finishes on the host's CPU devices; programs read back from the persistent
compilation cache load without XLA's false error lines.

jaxlib 0.10.0-0.10.2 split a batched Cholesky (LU, eigh) over the XLA CPU intra-op pool
and wait for the pieces on a pool thread; two such calls running side by side (the thunk
executor runs independent ops at once) take every thread of a 2-core pool and wait
forever. jfmaps' programs hold several (the descriptor-block preconditioner, the repair
fits, vmapped pairs), so `pyproject.toml` keeps jax below 0.10. This test is what lets that
pin be lifted: it fails (times out) on jaxlib 0.10.2 on the 2-core CI machine."""

import os
import subprocess
import sys
import textwrap

import pytest

TWO_CHOLESKYS = textwrap.dedent("""
    import jax, jax.numpy as jnp
    jax.config.update("jax_enable_x64", True)

    @jax.jit
    def two(a, b):  # two independent batched Cholesky factorisations, 64 blocks of 40 x 40
        eye = 40 * jnp.eye(40)
        A = a @ jnp.swapaxes(a, -1, -2) + eye
        B = b @ jnp.swapaxes(b, -1, -2) + eye
        return jnp.linalg.cholesky(A).sum() + jnp.linalg.cholesky(B).sum()

    a = jax.random.normal(jax.random.key(0), (64, 40, 40))
    for i in range(5):
        two(a + i, a - i).block_until_ready()
    print("finished")
""")


@pytest.mark.slow
def test_two_batched_lapack_calls_finish():
    try:
        res = subprocess.run([sys.executable, "-c", TWO_CHOLESKYS], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("two batched Cholesky factorisations in one program did not finish in 120 s (jaxlib deadlock)")
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "finished"


CACHED_PROGRAM = textwrap.dedent("""
    import sys
    if sys.argv[2] == "jfmaps":
        import jfmaps  # noqa: F401  (what sets XLA's log level)
    import jax, jax.numpy as jnp
    jax.config.update("jax_compilation_cache_dir", sys.argv[1])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    print(jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((8, 8))).sum())
""")


def test_programs_from_the_persistent_cache_load_without_log_lines(tmp_path):
    """jaxlib 0.9 logs two false ERROR lines for every program it reads back from the
    persistent compilation cache (jax-ml/jax#38445); after ``import jfmaps`` a warm
    process writes nothing to stderr. Without jfmaps (level unset) the lines are there, so
    the test sees the cache being read. (This process imported jax before jfmaps, so jax's
    default level is in its environment: the children start without one.)"""
    env = {k: v for k, v in os.environ.items() if k != "TF_CPP_MIN_LOG_LEVEL"}
    env_runs = []
    for who in ("jax", "jax", "jfmaps"):
        cmd = [sys.executable, "-c", CACHED_PROGRAM, str(tmp_path), who]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
        assert res.returncode == 0, res.stderr[-2000:]
        env_runs.append(res.stderr)
    if "cpu_aot_loader" not in env_runs[1]:
        pytest.skip("this jaxlib reads cached programs back without its false errors")
    assert env_runs[2] == ""
