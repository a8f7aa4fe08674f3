"""Non-linear (MLP) transfer (thesis ch. 4): the projection as the starting point, the
best-parameter rule, vmap == loop, determinism, the reported loss, the stopping rule, the
robust option, units and input checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jfmaps
from jfmaps.spectral.basis import project, truncate
from jfmaps.transfer import (
    apply_mlp,
    fit_mlp,
    init_mlp,
    map_uncertainty,
    mlp_transfer,
    standard_transfer,
)

K1, K2 = 8, 20
STEPS, CHUNK = 200, 100


@pytest.fixture(scope="module")
def setup(sample_bases, sample_pair):
    b1, b2 = (jax.tree_util.tree_map(jnp.asarray, b) for b in sample_bases)
    C = jfmaps.p2p_to_fmap(jnp.arange(b2.n), b1, b2, K1, K2)  # the identity map, (K2, K1)
    xyz = jnp.asarray(jfmaps.normalize_mesh(sample_pair.mesh1, center=True).vertices)
    part = (xyz[:, 0] > 0).astype(xyz.dtype)  # an indicator: far from the span of 8 functions
    return b1, b2, C, jnp.concatenate([xyz, part[:, None]], axis=1)


@pytest.mark.slow
def test_projection_start_is_standard_transfer(setup):
    b1, b2, C, f = setup
    a = project(truncate(b1, K1), f)
    params = init_mlp(jax.random.key(3), a, 11)
    g = apply_mlp(params, b2.evecs[:, :K2] @ C)
    want = standard_transfer(C, b1, b2, f)
    np.testing.assert_allclose(g, want, rtol=0, atol=1e-10 * float(jnp.max(jnp.abs(want))))
    # one network alone, and one step of training (the update is never evaluated, so the
    # best parameters are the projection's)
    np.testing.assert_allclose(
        apply_mlp(init_mlp(jax.random.key(3), a[:, 1], 11), b1.evecs[:, :K1]), b1.evecs[:, :K1] @ a[:, 1], atol=1e-12
    )
    g1, fit = mlp_transfer(C, b1, b2, f, steps=1)
    np.testing.assert_allclose(g1, want, rtol=0, atol=1e-10 * float(jnp.max(jnp.abs(want))))
    np.testing.assert_array_equal(fit.loss, fit.projection_loss)


def test_never_above_projection(setup):
    b1, b2, C, f = setup
    _, fit = mlp_transfer(C, b1, b2, f, steps=STEPS, chunk=CHUNK, tol=0)
    assert np.all(fit.loss < fit.projection_loss)
    # the projection's loss is that of Phi1 Phi1^+ f
    b = truncate(b1, K1)
    proj = jfmaps.transfer_error(b.evecs @ project(b, f), f, b1.mass) ** 2
    np.testing.assert_allclose(fit.projection_loss, proj, rtol=1e-10)
    # a learning rate that makes Adam diverge: the best parameters are still returned
    _, wild = mlp_transfer(C, b1, b2, f, steps=STEPS, chunk=CHUNK, tol=0, lr=3.0)
    assert float(jnp.max(wild.history)) > 10 * float(jnp.max(wild.projection_loss))
    assert np.all(wild.loss <= wild.projection_loss)
    np.testing.assert_array_equal(wild.loss, jnp.min(wild.history, axis=0))


def test_reported_loss_is_the_networks(setup):
    b1, b2, C, f = setup
    _, fit = mlp_transfer(C, b1, b2, f, steps=STEPS, chunk=CHUNK, tol=0)
    on_source = apply_mlp(fit.params, b1.evecs[:, :K1])
    np.testing.assert_allclose(jfmaps.transfer_error(on_source, f, b1.mass) ** 2, fit.loss, rtol=1e-9)
    assert fit.history.shape == (STEPS, f.shape[1])
    np.testing.assert_array_equal(fit.history[0], fit.projection_loss)


@pytest.mark.slow
def test_vmap_equals_separate_trainings(setup):
    b1, b2, C, f = setup
    # a tolerance at which the functions stop after different numbers of steps (50, 100)
    g, fit = mlp_transfer(C, b1, b2, f, steps=100, chunk=50, tol=0.1)
    assert len(set(np.asarray(fit.steps).tolist())) > 1
    for j in range(f.shape[1]):
        gj, fj = mlp_transfer(C, b1, b2, f[:, j], steps=100, chunk=50, tol=0.1)
        assert gj.shape == (b2.n,) and fj.loss.shape == (1,)
        assert int(fj.steps[0]) == int(fit.steps[j])
        # batched and single matrix products round differently (1e-16), and training
        # amplifies it: 1e-9 in the loss after 100 steps, 1e-5 after 300 (a ReLU kink
        # crossing vertices), hence 100 steps
        np.testing.assert_allclose(fj.loss[0], fit.loss[j], rtol=1e-8)
        np.testing.assert_allclose(gj, g[:, j], rtol=0, atol=1e-8 * float(jnp.max(jnp.abs(g[:, j]))))
        for got, want in zip(jax.tree_util.tree_leaves(fj.params), jax.tree_util.tree_leaves(fit.params)):
            np.testing.assert_allclose(got[0], want[j], rtol=0, atol=1e-7 * float(jnp.max(jnp.abs(want[j]))))


def test_seeded_runs_repeat_bit_for_bit(setup):
    b1, b2, C, f = setup
    runs = [mlp_transfer(C, b1, b2, f, steps=STEPS, chunk=CHUNK, seed=s) for s in (7, 7, 8)]
    (g, a), (h, b), (k, c) = runs
    np.testing.assert_array_equal(g, h)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(g, k)  # the seed matters


@pytest.mark.slow
def test_stopping_rule(setup):
    b1, b2, C, f = setup
    # a function in the span of the inputs: the projection is exact, nothing to improve
    exact = b1.evecs[:, 2] + 0.5 * b1.evecs[:, 5]
    fit = fit_mlp(b1.evecs[:, :K1], jnp.stack([exact, f[:, 3]], 1), b1.mass, steps=10 * CHUNK, chunk=CHUNK, tol=1e-3)
    assert int(fit.steps[0]) == CHUNK < int(fit.steps[1])
    assert fit.history.shape[0] == int(fit.steps[1])
    np.testing.assert_allclose(fit.loss[0], 0.0, atol=1e-20)


def test_mlp_beats_standard_with_the_true_map(setup):
    """The thesis' claim on a ground-truth map, on the coordinates and the indicator."""
    b1, b2, C, f = setup
    g, fit = mlp_transfer(C, b1, b2, f, steps=2 * STEPS, chunk=CHUNK, tol=0)
    err_mlp = jfmaps.transfer_error(g, f, b2.mass)
    err_std = jfmaps.transfer_error(standard_transfer(C, b1, b2, f), f, b2.mass)
    assert np.all(err_mlp < err_std)


@pytest.mark.slow
def test_robust_penalty(setup):
    b1, b2, C, f = setup
    u = map_uncertainty(C, b1, b2)
    assert u.shape == (K1,) and float(u[0]) < 1e-20 and np.all(u >= 0)
    assert float(jnp.max(u)) < 1e-2 * float(jnp.sum(b1.mass)) ** -1  # the true map: 1% of phi^2
    noisy = C.at[:, 1:].add(0.05 * jnp.asarray(np.random.default_rng(0).normal(size=(K2, K1 - 1))))
    assert np.all(map_uncertainty(noisy, b1, b2)[1:] > u[1:])  # a noisy map is less certain
    g_std = standard_transfer(C, b1, b2, f)
    g0, fit0 = mlp_transfer(C, b1, b2, f, steps=STEPS, chunk=CHUNK, tol=0)
    g1, fit1 = mlp_transfer(C, b1, b2, f, steps=STEPS, chunk=CHUNK, tol=0, robust=1e4)
    # the penalised fit stays nearer the projection (on the source and on the target)
    assert np.all(fit1.loss >= fit0.loss) and np.all(fit1.loss <= fit1.projection_loss)
    d0, d1 = (jfmaps.transfer_error(g, g_std, b2.mass) for g in (g0, g1))
    assert np.all(d1 < d0)
    with pytest.raises(ValueError, match="robust"):
        mlp_transfer(C, b1, b2, f, robust=-1.0)


def test_units_do_not_matter(setup):
    b1, b2, C, f = setup
    g, fit = mlp_transfer(C, b1, b2, f[:, 0], steps=CHUNK, chunk=CHUNK)
    g_big, fit_big = mlp_transfer(C, b1, b2, 1e3 * f[:, 0], steps=CHUNK, chunk=CHUNK)
    np.testing.assert_allclose(g_big, 1e3 * g, rtol=1e-7, atol=1e-7 * float(jnp.max(jnp.abs(g_big))))
    np.testing.assert_allclose(fit_big.loss, fit.loss, rtol=1e-7)


def test_progress_bar(setup, capsys):
    b1, b2, C, f = setup
    mlp_transfer(C, b1, b2, f[:, 0], steps=2 * CHUNK, chunk=CHUNK, tol=0, progress=True)
    assert "MLP transfer" in capsys.readouterr().err
    mlp_transfer(C, b1, b2, f[:, 0], steps=2 * CHUNK, chunk=CHUNK, tol=0, progress=False)
    assert capsys.readouterr().err == ""


def test_inputs_checked(setup):
    b1, b2, C, f = setup
    with pytest.raises(ValueError, match="function 1 is zero"):
        mlp_transfer(C, b1, b2, jnp.stack([f[:, 0], 0 * f[:, 0]], 1))
    with pytest.raises(ValueError, match="non-finite"):
        mlp_transfer(C, b1, b2, f.at[0, 0].set(jnp.nan))
    with pytest.raises(ValueError, match=r"k2 <= 60"):
        mlp_transfer(jnp.zeros((61, K1)), b1, b2, f)
    with pytest.raises(ValueError, match="same n"):
        mlp_transfer(C, b1, b2, f[:-1])
    for bad in ({"steps": 0}, {"chunk": 2.5}, {"width": True}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            mlp_transfer(C, b1, b2, f, **bad)
    with pytest.raises(ValueError, match="lr"):
        mlp_transfer(C, b1, b2, f, lr=0.0)
