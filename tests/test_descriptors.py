import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jfmaps import (
    WksParams,
    compute_basis,
    compute_descriptors,
    heat_kernel_landmarks,
    hks,
    hks_times,
    normalize_descriptors,
    wave_kernel_landmarks,
    wks,
    wks_default_params,
    wks_energies,
    wks_scales,
)


@pytest.fixture(scope="module")
def basis(sphere):
    from conftest import icosphere

    from jfmaps import normalize_mesh

    return jax.device_put(compute_basis(normalize_mesh(icosphere(3)), 40))


def test_hks_closed_form(basis):
    t = hks_times(basis.evals, 5)
    out = np.asarray(hks(basis, t))
    ev, phi = np.asarray(basis.evals), np.asarray(basis.evecs)
    for j, tj in enumerate(np.asarray(t)):
        ref = sum(np.exp(-tj * ev[i]) * phi[:, i] ** 2 for i in range(len(ev)))
        np.testing.assert_allclose(out[:, j], ref, rtol=1e-12)


def test_auto_scales(basis):
    ev = np.asarray(basis.evals)
    t = np.asarray(hks_times(basis.evals, 10))
    np.testing.assert_allclose([t[0], t[-1]], [4 * np.log(10) / ev[-1], 4 * np.log(10) / ev[1]])
    assert np.allclose(np.diff(np.log(t)), np.log(t[1] / t[0]))
    e, sigma = wks_energies(basis.evals, 10)
    lo, hi = np.log(ev[1]), np.log(ev[-1])
    assert float(sigma) == pytest.approx(7 * (hi - lo) / 10)
    np.testing.assert_allclose([e[0], e[-1]], [lo + 2 * sigma, hi - 2 * sigma])


def test_wks_filters_sum_to_one_and_skip_zero(basis):
    e, sigma = wks_energies(basis.evals, 8)
    # constant function phi_0^2 = 1/area: a filter that touched lambda_0 would add to it
    w = np.asarray(wks(basis, e, sigma))
    assert np.all(np.isfinite(w)) and np.all(w > 0)
    from jfmaps.descriptors import _wks_coefs

    c = np.asarray(_wks_coefs(basis.evals, e, sigma))
    np.testing.assert_allclose(c.sum(1), 1.0)
    assert np.all(c[:, 0] == 0)


@pytest.mark.slow
def test_jit_equals_nojit(basis):
    for kind in ("wks", "hks"):
        with jax.disable_jit():
            ref = compute_descriptors(basis, kind, 20, subsample=2)
        out = compute_descriptors(basis, kind, 20, subsample=2)
        np.testing.assert_allclose(out, ref, rtol=1e-10, atol=1e-14)
        assert out.shape == (basis.n, 10)


@pytest.mark.slow
def test_grad_wrt_scale_matches_finite_differences(basis):
    w = jnp.linspace(0.5, 1.5, basis.n)

    def loss_t(t):
        return jnp.sum(w * hks(basis, jnp.array([t]))[:, 0])

    def loss_sigma(s):
        e, _ = wks_energies(basis.evals, 6)
        return jnp.sum(w[:, None] * wks(basis, e, s))

    t0 = float(hks_times(basis.evals, 3)[1])
    s0 = float(wks_energies(basis.evals, 6)[1])
    e0 = float(wks_energies(basis.evals, 6)[0][2])

    def loss_e(e):
        _, s = wks_energies(basis.evals, 6)
        return jnp.sum(w * wks(basis, jnp.array([e]), s)[:, 0])

    for f, x in ((loss_t, t0), (loss_sigma, s0), (loss_e, e0)):
        h = 1e-5 * abs(x)
        fd = (f(x + h) - f(x - h)) / (2 * h)
        assert float(jax.grad(f)(x)) == pytest.approx(float(fd), rel=1e-6)


@pytest.mark.slow
def test_landmark_kernels(basis):
    lm = jnp.array([0, 7, 11])
    t = hks_times(basis.evals, 4)
    k = np.asarray(heat_kernel_landmarks(basis, lm, t))
    assert k.shape == (basis.n, 12)
    # the heat kernel at the landmark itself is the HKS there
    h = np.asarray(hks(basis, t))
    np.testing.assert_allclose(k[7, 4:8], h[7], rtol=1e-12)
    e, s = wks_energies(basis.evals, 4)
    wk = np.asarray(wave_kernel_landmarks(basis, lm, e, s))
    np.testing.assert_allclose(wk[11, 8:12], np.asarray(wks(basis, e, s))[11], rtol=1e-12)
    full = compute_descriptors(basis, "wks", 10, landmarks=lm, n_landmark_scales=4)
    assert full.shape == (basis.n, 10 + 12)


def test_normalization(basis):
    f = compute_descriptors(basis, "hks", 7, normalize=False)
    g = normalize_descriptors(f, basis.mass)
    np.testing.assert_allclose(jnp.sum(basis.mass[:, None] * g**2, axis=0), 1.0)


def test_default_wks_params_are_the_automatic_scales(basis):
    """`wks_default_params` puts the energies and bandwidth of `wks_energies` (every
    subsample-th kept) on any spectrum, so compute_descriptors gives the same columns with
    and without them; positions move the energies within the log range, log_sigma scales
    the bandwidth."""
    params = wks_default_params(20, 3)
    e, s = wks_energies(basis.evals, 20)
    e2, s2 = wks_scales(basis.evals, 20, params)
    np.testing.assert_allclose(e2, e[::3], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(s2, s, rtol=1e-14)
    np.testing.assert_allclose(
        compute_descriptors(basis, "wks", 20, subsample=3, wks_params=params),
        compute_descriptors(basis, "wks", 20, subsample=3),
        rtol=1e-12,
        atol=1e-12,
    )
    lo, hi = np.log(np.asarray(basis.evals)[1]), np.log(np.asarray(basis.evals)[-1])
    ends = wks_scales(basis.evals, 20, WksParams(positions=jnp.array([0.0, 1.0]), log_sigma=jnp.log(2.0)))
    np.testing.assert_allclose(ends[0], [lo, hi], rtol=1e-12)
    np.testing.assert_allclose(ends[1], 2 * s, rtol=1e-12)


@pytest.mark.slow
def test_grad_wrt_wks_params_matches_finite_differences(basis):
    def f(positions, log_sigma):
        d = compute_descriptors(basis, "wks", 12, subsample=4, wks_params=WksParams(positions, log_sigma))
        return jnp.sum(basis.mass[:, None] * d * jnp.arange(1.0, 4.0))

    params = wks_default_params(12, 4)
    t, ls = jnp.asarray(params.positions), jnp.asarray(0.1)
    g_t, g_s = jax.grad(f, argnums=(0, 1))(t, ls)
    h = 1e-6
    for i in range(3):
        dt = jnp.zeros(3).at[i].set(h)
        np.testing.assert_allclose(g_t[i], (f(t + dt, ls) - f(t - dt, ls)) / (2 * h), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(g_s, (f(t, ls + h) - f(t, ls - h)) / (2 * h), rtol=1e-6, atol=1e-9)
    assert float(jnp.abs(g_s)) > 1e-6


def test_wks_params_of_the_wrong_size_or_kind_are_refused(basis):
    with pytest.raises(ValueError, match="3 positions"):
        compute_descriptors(basis, "wks", 12, subsample=4, wks_params=wks_default_params(12, 3))
    with pytest.raises(ValueError, match="descriptor 'wks'"):
        compute_descriptors(basis, "hks", 12, subsample=4, wks_params=wks_default_params(12, 4))


def test_bad_kind(basis):
    with pytest.raises(ValueError, match="unknown descriptor kind"):
        compute_descriptors(basis, "shot", 10)
