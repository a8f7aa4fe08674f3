"""The full map energy (thesis ch. 2) and its exact solver."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jfmaps import FitConfig, build_problem, compute_descriptors, normalize_mesh, truncate
from jfmaps.fmap import (
    FmapWeights,
    commutator_term,
    compress_descriptor_pairs,
    fmap_energy,
    multiplication_operators,
    solve_fmap,
)
from jfmaps.fmap.geometry import compute_face_geometry
from jfmaps.fmap.operators import OP_CHUNK


@pytest.fixture(scope="module")
def pair_data(sample_pair, sample_bases):
    b1, b2 = (jax.device_put(b) for b in sample_bases)
    d1 = compute_descriptors(b1, "wks", 30, subsample=6)
    d2 = compute_descriptors(b2, "wks", 30, subsample=6)
    geoms = [
        jax.device_put(compute_face_geometry(normalize_mesh(m, center=False)))
        for m in (sample_pair.mesh1, sample_pair.mesh2)
    ]
    return b1, b2, d1, d2, geoms


def problem_at(pair_data, k, orient="preserve", fix_constant=True, compress=False):
    """One operator per descriptor by default (per-descriptor weights, theorem 2.4.2)."""
    b1, b2, d1, d2, geoms = pair_data
    s = FitConfig(k=k, orient=orient, fix_constant=fix_constant, compress=compress)
    return build_problem(b1, b2, d1, d2, s, *geoms)


def kron_reference(P, W):
    """Independent dense float64 solve of the vectorised energy (column-major vec)."""
    F, G, M = (np.asarray(a) for a in (P.F, P.G, P.mask))
    k2, k1 = M.shape
    wd = np.broadcast_to(np.asarray(W.desc, float), (F.shape[1],))
    rows, rhs = [], []
    I1, I2 = np.eye(k1), np.eye(k2)
    # ||C F - G||^2: vec(C F) = (F^T kron I2) vec(C)
    rows.append(np.sqrt(wd)[:, None].repeat(k2, 1).reshape(-1, 1) * np.kron(F.T, I2))
    rhs.append((np.sqrt(wd)[None, :] * G).ravel(order="F"))
    rows.append(np.diag(np.sqrt(W.lap * M.ravel(order="F"))))
    rhs.append(np.zeros(k1 * k2))
    pairs = [(np.asarray(P.X), np.asarray(P.Y), W.comm), (np.asarray(P.O1), np.asarray(P.O2), W.orient)]
    for ops1, ops2, w in pairs:
        for a, b in zip(ops1, ops2):
            # vec(C A - B C) = (A^T kron I2 - I1 kron B) vec(C)
            rows.append(np.sqrt(w) * (np.kron(a.T, I2) - np.kron(I1, b)))
            rhs.append(np.zeros(k1 * k2))
    A, y = np.vstack(rows), np.concatenate(rhs)
    if P.c0 is not None:
        c0 = np.asarray(P.c0)
        x = np.linalg.lstsq(A[:, k2:], y - A[:, :k2] @ c0, rcond=None)[0]
        return np.concatenate([c0, x]).reshape((k2, k1), order="F")
    return np.linalg.lstsq(A, y, rcond=None)[0].reshape((k2, k1), order="F")


@pytest.mark.parametrize("method", ["cg", "dense"])
@pytest.mark.parametrize(
    "k, orient, fix, compress", [(12, "preserve", True, False), (16, "none", False, True), (20, "reverse", True, True)]
)
@pytest.mark.slow
def test_equals_dense_kronecker_solve(pair_data, method, k, orient, fix, compress):
    P = problem_at(pair_data, k, orient, fix, compress)
    W = FmapWeights(desc=1.0, lap=1e-3, comm=0.5, orient=0.05)
    C, info = solve_fmap(P, W, method=method)
    ref = kron_reference(P, W)
    assert bool(info.converged)
    np.testing.assert_allclose(C, ref, rtol=1e-6, atol=1e-6 * np.abs(ref).max())


@pytest.mark.slow
def test_solution_beats_random_perturbations(pair_data):
    P = problem_at(pair_data, 15)
    W = FmapWeights(comm=1.0, orient=1e-2)
    C, _ = solve_fmap(P, W, method="cg")
    e0 = fmap_energy(C, P, W)
    rng = np.random.default_rng(0)
    for _ in range(20):
        D = rng.normal(size=C.shape) * 1e-3
        D[:, 0] = 0  # stay on the constraint C e_1 = c0
        assert fmap_energy(C + D, P, W) > e0


def test_theorem_2_4_2_commutativity_implies_preservation(pair_data):
    # With C e_1 = e_1 (unit areas), (C X_p - Y_p C) e_1 = C F_p - G_p (phi_1 is constant):
    # the descriptor residual is one column of the commutator residual.
    P = problem_at(pair_data, 20, orient="none")
    np.testing.assert_allclose(P.c0, np.eye(20)[0], atol=1e-9)
    C, _ = solve_fmap(P, FmapWeights(desc=0.0, lap=1e-3, comm=1.0))  # commutativity only
    comm = jnp.einsum("ab,qbc->qac", C, P.X) - jnp.einsum("qab,bc->qac", P.Y, C)
    desc = C @ P.F - P.G  # (k2, p)
    np.testing.assert_allclose(comm[:, :, 0].T, desc, atol=1e-8)
    assert float(jnp.sum(desc**2)) <= float(jnp.sum(comm**2))
    # and the commutativity-only map preserves the descriptors far better than zero does
    assert float(jnp.sum(desc**2)) < 0.05 * float(jnp.sum((P.G - P.G[:, :1] * 0) ** 2))


@pytest.mark.slow
def test_vmap_over_pairs_equals_loop(pair_data):
    b1, b2, d1, d2, geoms = pair_data
    s = FitConfig(k=18, orient="preserve")
    probs = [build_problem(b1, b2, d1[:, i : i + 2], d2[:, i : i + 2], s, *geoms) for i in range(4)]
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *probs)
    W = FmapWeights(comm=1.0, orient=1e-2)
    for method in ("cg", "dense"):
        batched, info = jax.vmap(lambda p: solve_fmap(p, W, method=method))(stacked)
        for i, p in enumerate(probs):
            np.testing.assert_allclose(batched[i], solve_fmap(p, W, method=method)[0], atol=1e-9)
        assert bool(jnp.all(info.converged))


@pytest.mark.slow
@pytest.mark.parametrize("method", ["cg", "dense"])
def test_grad_wrt_weights_matches_finite_differences(pair_data, method):
    P = problem_at(pair_data, 14)
    R = jnp.asarray(np.random.default_rng(1).normal(size=(14, 14)))
    p = P.X.shape[0]

    def loss(wd, wc, wo):
        C, _ = solve_fmap(P, FmapWeights(desc=wd, lap=1e-3, comm=wc, orient=wo), method=method)
        return jnp.sum(R * C)

    wd0, wc0, wo0 = 1.0, jnp.linspace(0.5, 1.5, p), 0.02
    grads = jax.grad(loss, argnums=(0, 1, 2))(wd0, wc0, wo0)
    h = 1e-5
    fd_d = (loss(wd0 + h, wc0, wo0) - loss(wd0 - h, wc0, wo0)) / (2 * h)
    e2 = jnp.zeros(p).at[2].set(h)
    fd_c2 = (loss(wd0, wc0 + e2, wo0) - loss(wd0, wc0 - e2, wo0)) / (2 * h)
    fd_o = (loss(wd0, wc0, wo0 + h) - loss(wd0, wc0, wo0 - h)) / (2 * h)
    assert float(grads[0]) == pytest.approx(float(fd_d), rel=1e-5)
    assert float(grads[1][2]) == pytest.approx(float(fd_c2), rel=1e-5)
    assert float(grads[2]) == pytest.approx(float(fd_o), rel=1e-5)


@pytest.fixture(scope="module")
def many_descriptors(pair_data):
    """40 WKS: several chunks of operators, of which the compression keeps fewer."""
    b1, b2 = pair_data[:2]
    return compute_descriptors(b1, "wks", 40, subsample=1), compute_descriptors(b2, "wks", 40, subsample=1)


@pytest.mark.slow
@pytest.mark.parametrize("compress", [False, True])
def test_grad_wrt_descriptors_flows(pair_data, many_descriptors, compress):
    b1, b2, _, _, geoms = pair_data
    d1, d2 = many_descriptors

    def loss(scale):
        s = FitConfig(k=12, orient="preserve", compress=compress)
        P = build_problem(b1, b2, d1 * scale, d2, s, *geoms)
        return jnp.sum(solve_fmap(P, FmapWeights(orient=1e-2), method="cg")[0] ** 2)

    g = jax.grad(loss)(1.0)
    h = 1e-5
    assert float(g) == pytest.approx(float((loss(1 + h) - loss(1 - h)) / (2 * h)), rel=1e-5)


def test_compressed_pairs_have_the_same_commutativity_energy(pair_data, many_descriptors):
    """sum_p ||C X(f_p) - Y(g_p) C||^2 is unchanged for every C (exact identity, rtol 0)."""
    b1, b2 = (truncate(b, 15) for b in pair_data[:2])
    d1, d2 = many_descriptors
    g1, g2, n = compress_descriptor_pairs(d1, b1.mass, d2, b2.mass, rtol=0.0)
    ops = [multiplication_operators(b, f) for b, f in ((b1, d1), (b2, d2), (b1, g1), (b2, g2))]
    w = jnp.ones(d1.shape[1])
    rng = np.random.default_rng(3)
    for _ in range(3):
        C = jnp.asarray(rng.normal(size=(15, 15)))
        np.testing.assert_allclose(
            commutator_term(C, ops[2], ops[3], w), commutator_term(C, ops[0], ops[1], w), rtol=1e-10
        )


@pytest.mark.slow
def test_compression_skips_chunks_and_keeps_the_minimiser(pair_data, many_descriptors):
    b1, b2, _, _, geoms = pair_data
    d1, d2 = many_descriptors
    s = FitConfig(k=20, orient="preserve")
    P = build_problem(b1, b2, d1, d2, dataclasses.replace(s, compress=False), *geoms)
    Pc = build_problem(b1, b2, d1, d2, s, *geoms)  # compressed by default from 32 descriptors
    assert problem_at(pair_data, 12, compress=None).n_active is None  # 5 descriptors: not
    n = int(Pc.n_active)
    live = -(-n // OP_CHUNK) * OP_CHUNK
    assert live < d1.shape[1] - OP_CHUNK  # at least one chunk of the 5 is skipped
    for ops in (Pc.X, Pc.Y, Pc.O1, Pc.O2):
        assert not np.any(np.asarray(ops[live:]))  # never built
    W = FmapWeights(comm=1.0, orient=1e-2)
    rng = np.random.default_rng(4)
    C_rand = jnp.asarray(rng.normal(size=(20, 20)))
    assert float(fmap_energy(C_rand, Pc, W)) == pytest.approx(float(fmap_energy(C_rand, P, W)), rel=1e-9)
    for method in ("cg", "dense"):
        C, info = solve_fmap(P, W, method=method)
        Cc, info_c = solve_fmap(Pc, W, method=method)
        assert bool(info_c.converged)
        np.testing.assert_allclose(Cc, C, atol=1e-7 * float(jnp.abs(C).max()))
        with pytest.raises(ValueError, match="compress=False"):  # weights per descriptor
            solve_fmap(Pc, FmapWeights(comm=jnp.ones(d1.shape[1])), method=method)
        # the solver skips the zero chunks: same map as the problem cut to its live slots
        cut = dataclasses.replace(Pc, X=Pc.X[:live], Y=Pc.Y[:live], O1=Pc.O1[:live], O2=Pc.O2[:live], n_active=None)
        np.testing.assert_allclose(Cc, solve_fmap(cut, W, method=method)[0], atol=1e-12)


@pytest.mark.slow
def test_no_recompilation_on_second_call(pair_data):
    P = problem_at(pair_data, 22)
    W = FmapWeights(comm=1.0, orient=1e-2)
    solve_fmap(P, W, method="cg")
    size = solve_fmap._cache_size()
    P2 = jax.tree_util.tree_map(lambda a: a * 1.01, P)
    solve_fmap(P2, FmapWeights(comm=0.7, orient=2e-2), method="cg")
    assert solve_fmap._cache_size() == size


def test_multiplication_operator_of_constant_is_scaled_identity(pair_data):
    b1 = truncate(pair_data[0], 10)
    X = multiplication_operators(b1, jnp.full((b1.n, 1), 2.5))
    np.testing.assert_allclose(X[0], 2.5 * np.eye(10), atol=1e-10)


def test_orientation_distinguishes_mirror(sample_pair, sample_bases):
    """The ground-truth map of wolf0 -> wolf1 nearly commutes with the orientation-preserving
    operators; onto a mirrored wolf1 it commutes with the reversing ones instead."""
    from jfmaps import Mesh, compute_basis, p2p_to_fmap
    from jfmaps.fmap import orientation_operators

    m1 = normalize_mesh(sample_pair.mesh1, center=False)
    m2 = normalize_mesh(sample_pair.mesh2, center=False)
    mirror = Mesh(vertices=m2.vertices * np.array([-1.0, 1.0, 1.0]), faces=m2.faces[:, ::-1])
    b1 = jax.device_put(truncate(sample_bases[0], 20))
    g1 = jax.device_put(compute_face_geometry(m1))
    d1 = compute_descriptors(jax.device_put(sample_bases[0]), "wks", 30, subsample=6)
    O1 = orientation_operators(g1, b1, d1)
    ratios = {}
    for name, m in (("same", m2), ("mirror", mirror)):
        full = jax.device_put(compute_basis(m, 60))
        b2 = truncate(full, 20)
        d2 = compute_descriptors(full, "wks", 30, subsample=6)
        C = p2p_to_fmap(jnp.arange(m.n_vertices), b1, b2)
        g2 = jax.device_put(compute_face_geometry(m))
        O2 = orientation_operators(g2, b2, d2)
        pres = jnp.sum((jnp.einsum("ab,qbc->qac", C, O1) - jnp.einsum("qab,bc->qac", O2, C)) ** 2)
        rev = jnp.sum((jnp.einsum("ab,qbc->qac", C, O1) + jnp.einsum("qab,bc->qac", O2, C)) ** 2)
        ratios[name] = float(pres / rev)
    assert ratios["same"] < 0.2 and ratios["mirror"] > 5.0


@pytest.mark.parametrize("compress", [False, True])
def test_map_prior_adds_its_term_and_pulls_the_minimiser(pair_data, compress):
    """with_map_prior: E'(C) = E(C) + s ||C - C_prior||^2 for any C; its minimiser is the
    dense Kronecker solve of the augmented energy, and tends to C_prior as s grows."""
    from jfmaps.fmap import with_map_prior

    P = problem_at(pair_data, 12, compress=compress)
    W = FmapWeights(desc=1.0, lap=1e-3, comm=0.5, orient=1e-2)
    rng = np.random.default_rng(0)
    C_prior = jnp.asarray(rng.normal(size=(12, 12)))
    C_prior = C_prior.at[:, 0].set(P.c0)  # the fixed constant column agrees with the prior
    C = jnp.asarray(rng.normal(size=(12, 12)))
    for s in (0.0, 0.3, 2.0):
        Pp, Wp = with_map_prior(P, W, C_prior, s)
        np.testing.assert_allclose(
            fmap_energy(C, Pp, Wp), fmap_energy(C, P, W) + s * jnp.sum((C - C_prior) ** 2), rtol=1e-12
        )
    Pp, Wp = with_map_prior(P, W, C_prior, 0.3)
    C_star, info = solve_fmap(Pp, Wp)
    assert bool(info.converged)
    np.testing.assert_allclose(C_star, kron_reference(Pp, Wp), atol=1e-7)
    gaps = [
        float(jnp.linalg.norm(solve_fmap(*with_map_prior(P, W, C_prior, s))[0] - C_prior)) for s in (0.01, 1.0, 100.0)
    ]
    assert gaps[0] > gaps[1] > gaps[2] and gaps[2] < 0.05 * gaps[0]
