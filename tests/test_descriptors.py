import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jfmaps import (
    compute_basis,
    compute_descriptors,
    heat_kernel_landmarks,
    hks,
    hks_times,
    normalize_descriptors,
    wave_kernel_landmarks,
    wks,
    wks_energies,
)


@pytest.fixture(scope="module")
def basis(sphere):
    from jfmaps import normalize_mesh
    from conftest import icosphere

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


def test_jit_equals_nojit(basis):
    for kind in ("wks", "hks"):
        with jax.disable_jit():
            ref = compute_descriptors(basis, kind, 20, subsample=2)
        out = compute_descriptors(basis, kind, 20, subsample=2)
        np.testing.assert_allclose(out, ref, rtol=1e-10, atol=1e-14)
        assert out.shape == (basis.n, 10)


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


def test_bad_kind(basis):
    with pytest.raises(ValueError, match="unknown descriptor kind"):
        compute_descriptors(basis, "shot", 10)
