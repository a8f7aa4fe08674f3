"""Function transfer (thesis ch. 3): the extended basis, lemma 3.4.2, coefficients,
canonical distances, jit, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jfmaps
from jfmaps.transfer import (
    canonical_coefficients,
    extended_basis,
    extended_fmap,
    extended_size,
    heat_p2p,
    p2p_transfer,
    product_coefficients,
    product_expand,
    product_pairs,
    product_transfer,
    standard_transfer,
    transfer,
)

K1, K2 = 8, 14


@pytest.fixture(scope="module")
def setup(sample_bases):
    b1, b2 = (jax.tree_util.tree_map(jnp.asarray, b) for b in sample_bases)
    C = jfmaps.p2p_to_fmap(jnp.arange(b2.n), b1, b2, K1, K2)  # the identity map, (K2, K1)
    return b1, b2, C, extended_basis(b1, K1, decompose=True), extended_basis(b2, K2, decompose=True)


def _column(k, l, m):
    L, M = product_pairs(k)
    return k + int(np.flatnonzero((L == l) & (M == m))[0])


def test_extended_basis_columns(setup):
    b1, _, _, e1, _ = setup
    assert e1.K == extended_size(K1) == K1 + K1 * (K1 - 1) // 2
    assert e1.k == K1
    np.testing.assert_allclose(e1.functions[:, :K1], b1.evecs[:, :K1])
    j = _column(K1, 2, 5)
    np.testing.assert_array_equal(e1.functions[:, j], b1.evecs[:, 2] * b1.evecs[:, 5])
    np.testing.assert_allclose(e1.const * jnp.sqrt(jnp.sum(b1.mass)), 1.0, rtol=1e-12)


@pytest.mark.parametrize("which", ["identity", "random"])
def test_lemma_3_4_2(setup, which):
    """The transfer of phi_l phi_m is (Phi2 C e_l) (Phi2 C e_m), exactly, for any C."""
    b1, b2, C, e1, e2 = setup
    if which == "random":
        C = jnp.asarray(np.random.default_rng(0).normal(size=C.shape))
    Ct = extended_fmap(C, e2.const)
    assert Ct.shape == (extended_size(K2), extended_size(K1))
    psi = b2.evecs[:, :K2] @ C
    for l, m in [(1, 1), (2, 5), (3, 7), (7, 7)]:
        lhs = e2.functions @ Ct[:, _column(K1, l, m)]
        scale = float(jnp.max(jnp.abs(psi[:, l] * psi[:, m])))
        np.testing.assert_allclose(lhs, psi[:, l] * psi[:, m], atol=1e-8 * scale, rtol=0)
    for l in range(K1):  # and the basis functions themselves
        np.testing.assert_allclose(e2.functions @ Ct[:, l], psi[:, l], atol=1e-10, rtol=0)


def test_product_expand_of_two_functions(setup):
    b1, _, _, e1, _ = setup
    rng = np.random.default_rng(1)
    u, v = rng.normal(size=(2, K1))
    got = e1.functions @ product_expand(jnp.asarray(u), jnp.asarray(v), e1.const)
    want = (b1.evecs[:, :K1] @ u) * (b1.evecs[:, :K1] @ v)
    np.testing.assert_allclose(got, want, atol=1e-10)


def _hks_wks(b, k):
    hks = jfmaps.hks(jfmaps.truncate(b, k), jfmaps.hks_times(b.evals[:k], 5))
    wks = jfmaps.wks(jfmaps.truncate(b, k), *jfmaps.wks_energies(b.evals[:k], 5))
    return jnp.concatenate([hks, wks], axis=1)


def test_hks_wks_represented_exactly(setup):
    """HKS and WKS of the first k eigenpairs are sums of phi_i^2: in the extended basis."""
    b1, _, _, e1, _ = setup
    f = _hks_wks(b1, K1)
    a = product_coefficients(e1, f, "svd", cut=1e-9)
    err = jfmaps.transfer_error(e1.functions @ a, f, b1.mass)
    assert float(jnp.max(err)) < 1e-8
    # but not in the basis itself
    b = jfmaps.truncate(b1, K1)
    assert float(jnp.max(jfmaps.transfer_error(jfmaps.reconstruct(b, jfmaps.project(b, f)), f, b1.mass))) > 0.1


def test_svd_approach_equals_dense_pseudo_inverse(setup):
    b1, _, _, e1, _ = setup
    f = jnp.asarray(np.random.default_rng(2).normal(size=(b1.n, 3)))
    sq = jnp.sqrt(b1.mass)[:, None]
    M = np.asarray(sq * e1.functions)
    U, S, Vt = np.linalg.svd(M, full_matrices=False)
    keep = S > 1e-3 * S[0]
    want = Vt[keep].T @ ((U[:, keep].T @ np.asarray(sq * f)) / S[keep, None])
    got = product_coefficients(e1, f, "svd", cut=1e-3)
    np.testing.assert_allclose(got, want, atol=1e-9 * np.abs(want).max())
    np.testing.assert_allclose(e1.s, S, rtol=1e-8, atol=1e-9 * S[0])


def test_ridge_closed_form_and_lasso_optimality(setup):
    b1, _, _, e1, _ = setup
    f = jnp.asarray(b1.evecs[:, 3] * b1.evecs[:, 4] + 0.1 * np.random.default_rng(3).normal(size=b1.n))
    B, A = np.asarray(e1.functions), np.asarray(b1.mass)
    G, rhs = B.T @ (A[:, None] * B), B.T @ (A * np.asarray(f))
    lam = 1e-3 * np.linalg.eigvalsh(G)[-1]
    np.testing.assert_allclose(
        product_coefficients(e1, f, "ridge", eps=1e-3),
        np.linalg.solve(G + lam * np.eye(len(G)), rhs),
        rtol=1e-7,
        atol=1e-9,
    )
    a = np.asarray(product_coefficients(e1, f, "lasso", eps=0.05))
    lam1 = 0.05 * 2 * np.abs(rhs).max()
    grad = 2 * (G @ a - rhs)  # KKT: grad = -lam sign(a) on the support, |grad| <= lam off it
    on = np.abs(a) > 1e-10
    assert on.any() and (~on).any()
    np.testing.assert_allclose(grad[on], -lam1 * np.sign(a[on]), atol=1e-4 * lam1)
    assert np.all(np.abs(grad[~on]) <= lam1 * (1 + 1e-4))


def test_canonical_distance_is_l2(setup):
    b1, _, _, e1, _ = setup
    np.testing.assert_allclose(e1.gram, (e1.V * e1.s**2) @ e1.V.T, atol=1e-10 * float(e1.s[0]) ** 2)
    a, c = np.random.default_rng(4).normal(size=(2, e1.K))
    d_can = jnp.linalg.norm(canonical_coefficients(e1, jnp.asarray(a - c)))
    diff = e1.functions @ jnp.asarray(a - c)
    np.testing.assert_allclose(d_can, jnp.sqrt(jnp.sum(b1.mass * diff**2)), rtol=1e-10)


@pytest.mark.slow
def test_symmetric_form_equals_both_orders(setup):
    """The thesis' basis with both orders (l, m), (m, l) gives the same transfer."""
    b1, b2, C, e1, e2 = setup
    f = jnp.asarray(b1.evecs[:, :K1] ** 2 @ np.linspace(1, 2, K1) + b1.evecs[:, 2] * b1.evecs[:, 3])
    got = product_transfer(C, e1, e2, f, "svd", cut=1e-9)

    # the full extended basis: all ordered products phi_l phi_m, 1 <= l, m < k
    def full(b, k):
        phi = b.evecs[:, :k]
        return jnp.concatenate([phi, (phi[:, 1:, None] * phi[:, None, 1:]).reshape(b.n, -1)], 1)

    B1, B2 = full(b1, K1), full(b2, K2)
    c2 = e2.const
    Cp = C[1:, 1:]
    # image of phi_l phi_m (ordered): sum_ab C_al C_bm phi_a phi_b in the full basis of shape 2
    lin = c2 * (C[0][None, 1:, None] * C[:, None, 1:] + C[0][None, None, 1:] * C[:, 1:, None])
    lin = lin.at[0].multiply(0.5).reshape(K2, -1)
    quad = jnp.einsum("al,bm->ablm", Cp, Cp).reshape((K2 - 1) ** 2, (K1 - 1) ** 2)
    Ct = jnp.block([[C, lin], [jnp.zeros(((K2 - 1) ** 2, K1)), quad]])
    sq = jnp.sqrt(b1.mass)[:, None]
    a = jnp.linalg.pinv(sq * B1, rtol=1e-9) @ (sq[:, 0] * f)
    want = B2 @ (Ct @ a)
    np.testing.assert_allclose(got, want, atol=1e-7 * float(jnp.max(jnp.abs(want))))


@pytest.mark.slow
def test_product_transfer_many_columns_and_jit(setup):
    b1, b2, C, e1, e2 = setup
    f = jnp.asarray(jfmaps.normalize_mesh(jfmaps.load_sample_pair().mesh1, center=True).vertices)
    g = product_transfer(C, e1, e2, f)
    assert g.shape == (b2.n, 3)
    for i in range(3):
        np.testing.assert_allclose(g[:, i], product_transfer(C, e1, e2, f[:, i]), atol=1e-12)
    with jax.disable_jit():
        np.testing.assert_allclose(product_transfer(C, e1, e2, f[:, 0]), g[:, 0], atol=1e-10)
    # the identity map transfers the coordinates better with products than without
    err_p = jfmaps.transfer_error(g, f, b2.mass)
    err_s = jfmaps.transfer_error(standard_transfer(C, b1, b2, f), f, b2.mass)
    assert float(jnp.mean(err_p)) < float(jnp.mean(err_s))
    np.testing.assert_allclose(transfer(C, b1, b2, f, "product"), g, atol=1e-12)
    np.testing.assert_array_equal(p2p_transfer(jnp.arange(b2.n), f), f)


@pytest.mark.slow
def test_gradient_in_C_and_f(setup):
    b1, b2, C, e1, e2 = setup
    f = b1.evecs[:, 2] * b1.evecs[:, 3] + b1.evecs[:, 1]
    w = jnp.asarray(np.random.default_rng(5).normal(size=b2.n))

    def loss(C, f):
        return jnp.sum(w * b2.mass * product_transfer(C, e1, e2, f) ** 2)

    gC, gf = jax.grad(loss, argnums=(0, 1))(C, f)
    rng = np.random.default_rng(6)
    for arg, g, x in ((0, gC, C), (1, gf, f)):
        d = jnp.asarray(rng.normal(size=x.shape))
        h = 1e-6
        args_p = [C, f]
        args_m = [C, f]
        args_p[arg] = x + h * d
        args_m[arg] = x - h * d
        fd = (loss(*args_p) - loss(*args_m)) / (2 * h)
        np.testing.assert_allclose(jnp.vdot(g, d), fd, rtol=1e-5)


def test_heat_p2p_identity_pair(setup):
    b1, b2, _, _, e2 = setup
    C = jnp.eye(K2)  # same mesh twice: the identity map is recovered exactly
    p = heat_p2p(C, b2, b2, 0.01, e2, kind="extended")
    np.testing.assert_array_equal(p, np.arange(b2.n))
    p = heat_p2p(C, b2, b2, 0.01, kind="standard")
    assert float(jnp.mean(p == jnp.arange(b2.n))) > 0.5
    with pytest.raises(ValueError, match="extended basis"):
        heat_p2p(C, b2, b2, 0.01, kind="extended")


def test_shapes_checked(setup):
    b1, b2, C, e1, e2 = setup
    with pytest.raises(ValueError, match="build them with"):
        product_transfer(C, e2, e1, b1.evecs[:, 1])
    with pytest.raises(ValueError, match="2 <= k"):
        extended_basis(b1, 1)


def test_uncertainty_weights(setup):
    b1, b2, C, e1, e2 = setup
    from jfmaps.transfer import product_uncertainty

    w = product_uncertainty(C, gamma=1.0, floor=0.0)
    assert w.shape == (e1.K,)
    assert float(jnp.min(w)) >= 0 and float(jnp.max(jnp.abs(w[:K1]))) == 0.0
    # an exact map of a shape to itself loses nothing: no penalty on any product
    I = jnp.eye(K2, K1)
    np.testing.assert_allclose(product_uncertainty(I, 1.0, 0.0), 0.0, atol=1e-14)
    # a column that lost energy penalises exactly its products
    Cd = I.at[:, 3].multiply(0.5)
    wd = product_uncertainty(Cd, 1.0, 0.0)
    L, M = product_pairs(K1)
    touched = (L == 3) | (M == 3)
    assert np.all(np.asarray(wd[K1:])[touched] > 0) and np.all(np.asarray(wd[K1:])[~touched] == 0)


def test_uncertainty_closed_form_and_square_map(setup):
    """The default fit solves (G + diag(w)) a = B^T A f; on a square map (k2 = k1) it is not
    worse than standard transfer on the coordinates (approach B is, measured)."""
    b1, b2, _, e1, _ = setup
    from jfmaps.transfer import product_uncertainty

    C = jfmaps.p2p_to_fmap(jnp.arange(b2.n), b1, b2, K1, K1)
    e1s, e2s = e1, extended_basis(b2, K1)
    f = jnp.asarray(jfmaps.load_sample_pair().mesh1.vertices)
    a = product_coefficients(e1s, f, "uncertainty", C_12=C, gamma=1.0, floor=0.02)
    B, A = np.asarray(e1s.functions), np.asarray(b1.mass)
    G = B.T @ (A[:, None] * B)
    w = np.asarray(product_uncertainty(C, 1.0, 0.02)) + 1e-6 * np.diag(G).max()
    np.testing.assert_allclose(
        a, np.linalg.solve(G + np.diag(w), B.T @ (A[:, None] * np.asarray(f))), rtol=1e-6, atol=1e-8
    )
    err = lambda g: float(jnp.mean(jfmaps.transfer_error(g - f.mean(0), f - f.mean(0), b2.mass)))
    std = err(standard_transfer(C, b1, b2, f))
    assert err(product_transfer(C, e1s, e2s, f, "uncertainty")) <= 1.05 * std
    with pytest.raises(ValueError, match="needs the map"):
        product_coefficients(e1s, f, "uncertainty")
    # without the SVD: the default fit works and is the same; approach B is refused by name
    e1n = extended_basis(b1, K1)
    assert e1n.V is None and e1n.s is None
    np.testing.assert_allclose(e1n.gram, e1s.gram, rtol=0, atol=0)
    np.testing.assert_allclose(product_coefficients(e1n, f, "uncertainty", C_12=C, gamma=1.0, floor=0.02), a)
    with pytest.raises(ValueError, match="decompose=True"):
        product_coefficients(e1n, f, "svd")


def test_transfer_config_one_name_per_setting(sample_pair):
    """The record, the keyword of `transfer_meshes` and the error share one name."""
    from jfmaps import TransferConfig, transfer_meshes

    with pytest.raises(ValueError, match="k1 must be an integer >= 2"):
        TransferConfig(k1=1)
    with pytest.raises(ValueError, match=r"unknown settings \['k3'\]"):
        TransferConfig().replace(k3=4)
    with pytest.raises(ValueError, match="approach must be one of"):
        TransferConfig().replace(approach="magic")
    m1, m2 = sample_pair.mesh1, sample_pair.mesh2
    p2p = np.arange(m2.n_vertices) % m1.n_vertices
    settings = TransferConfig(method="standard", k1=8, k2=10)
    a = transfer_meshes(m1, m2, m1.vertices, settings, p2p_21=p2p)
    b = transfer_meshes(m1, m2, m1.vertices, method="standard", k1=8, k2=10, p2p_21=p2p)
    np.testing.assert_array_equal(a.g, b.g)
    assert a.C_12.shape == (10, 8)
