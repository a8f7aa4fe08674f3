import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jfmaps import Correspondence, fmap_to_p2p, geodesic_errors, p2p_to_fmap, truncate
from jfmaps.matching.refine import icp_refine, orthonormal_projection


def test_orthonormal_projection():
    C = np.random.default_rng(0).normal(size=(12, 8))
    Q = orthonormal_projection(jnp.asarray(C))
    np.testing.assert_allclose(Q.T @ Q, np.eye(8), atol=1e-12)


@pytest.mark.slow
def test_icp_output_orthonormal_and_improves_a_noisy_map(sample_pair, sample_bases):
    b1, b2 = (jax.device_put(truncate(b, 30)) for b in sample_bases)
    C_gt = p2p_to_fmap(jnp.arange(b2.n), b1, b2)
    noisy = C_gt + 0.08 * jnp.asarray(np.random.default_rng(1).normal(size=C_gt.shape))
    C = icp_refine(noisy, b1, b2, n_iter=15)
    np.testing.assert_allclose(C.T @ C, np.eye(30), atol=1e-8)
    gt = Correspondence.identity(b1.n)
    before = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(noisy, b1, b2), gt).mean
    after = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(C, b1, b2), gt).mean
    assert after < before


def test_icp_no_recompilation(sample_bases):
    b1, b2 = (jax.device_put(truncate(b, 20)) for b in sample_bases)
    C = p2p_to_fmap(jnp.arange(b2.n), b1, b2)
    icp_refine(C, b1, b2, n_iter=3)
    size = icp_refine._cache_size()
    icp_refine(C * 0.9, b1, b2, n_iter=3)
    assert icp_refine._cache_size() == size


def zoomout_reference(C, b1, b2, k_final, step):
    """Growing-shape ZoomOut, written independently of the masked implementation."""
    k = C.shape[0]
    while k < k_final:
        k_next = min(k + step, k_final)
        t1, t2 = truncate(b1, k), truncate(b2, k)
        p2p = fmap_to_p2p(C, t1, t2)
        C = p2p_to_fmap(p2p, truncate(b1, k_next), truncate(b2, k_next))
        k = k_next
    return C


@pytest.mark.slow
def test_masked_zoomout_equals_growing_reference(sample_bases):
    from jfmaps.matching.refine import zoomout_refine

    b1, b2 = (jax.device_put(truncate(b, 40)) for b in sample_bases)
    C0 = p2p_to_fmap(jnp.asarray(np.random.default_rng(2).integers(0, b1.n, b2.n)), truncate(b1, 10), truncate(b2, 10))
    C0 = 0.5 * C0 + 0.5 * p2p_to_fmap(jnp.arange(b2.n), truncate(b1, 10), truncate(b2, 10))
    for step in (1, 4, 7):
        ref = zoomout_reference(C0, b1, b2, 40, step)
        np.testing.assert_allclose(zoomout_refine(C0, b1, b2, k_final=40, step=step), ref, atol=1e-10)
        # searches at bucketed widths (each run of sizes at its largest): the same maps
        bucketed = zoomout_refine(C0, b1, b2, k_final=40, step=step, width_buckets=3)
        np.testing.assert_allclose(bucketed, ref, atol=1e-10)


def test_search_widths_cover_every_size():
    from jfmaps.matching.refine import _search_widths

    sizes = list(range(30, 100, 5))  # the iterations of 30 -> 100 by 5
    for buckets in (1, 2, 4, 6):
        widths = _search_widths(30, 5, 100, buckets)
        assert len(widths) <= buckets and widths[-1] == 95  # every size below a width
        # minimal total width: no split into as many runs is cheaper (brute force)
        import itertools

        best = min(
            sum(min(w for w in cuts if w >= k) for k in sizes)
            for r in range(1, buckets + 1)
            for cuts in itertools.combinations(sizes, r)
            if cuts[-1] == 95
        )
        assert sum(min(w for w in widths if w >= k) for k in sizes) == best
    assert _search_widths(10, 7, 40, 9) == (10, 17, 24, 31, 38)  # at most one per size


def test_zoomout_keeps_ground_truth(sample_pair, sample_bases):
    from jfmaps.matching.refine import zoomout_refine

    b1, b2 = (jax.device_put(b) for b in sample_bases)
    gt = Correspondence.identity(b1.n)
    C0 = p2p_to_fmap(jnp.arange(b2.n), truncate(b1, 20), truncate(b2, 20))
    C = zoomout_refine(C0, b1, b2, k_final=60, step=5)
    err0 = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(p2p_to_fmap(jnp.arange(b2.n), b1, b2), b1, b2), gt).mean
    err = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(C, b1, b2), gt).mean
    assert err <= err0 + 1e-3  # as good as the ground truth's own round trip at k = 60


def test_zoomout_no_recompilation(sample_bases):
    from jfmaps.matching.refine import zoomout_refine

    b1, b2 = (jax.device_put(truncate(b, 30)) for b in sample_bases)
    C0 = p2p_to_fmap(jnp.arange(b2.n), truncate(b1, 10), truncate(b2, 10))
    zoomout_refine(C0, b1, b2, k_final=30, step=5)
    size = zoomout_refine._cache_size()
    zoomout_refine(C0 * 0.9, b1, b2, k_final=30, step=5)
    assert zoomout_refine._cache_size() == size


def test_farthest_point_sampling_properties():
    from jfmaps.mesh.sampling import farthest_point_sampling

    rng = np.random.default_rng(4)
    pts = rng.normal(size=(400, 3))
    idx = np.asarray(farthest_point_sampling(jnp.asarray(pts), 30, start=5))
    assert idx[0] == 5 and len(set(idx.tolist())) == 30
    for i in range(1, 30):  # each sample is the farthest from the previous ones
        d = ((pts[:, None] - pts[idx[:i]][None]) ** 2).sum(-1).min(1)
        assert d[idx[i]] == d.max()


@pytest.mark.slow
def test_subsampled_zoomout_close_to_full(sample_pair, sample_bases):
    from jfmaps.matching.refine import zoomout_refine
    from jfmaps.mesh.sampling import farthest_point_sampling

    b1, b2 = (jax.device_put(b) for b in sample_bases)
    gt = Correspondence.identity(b1.n)
    C0 = p2p_to_fmap(jnp.arange(b2.n), truncate(b1, 15), truncate(b2, 15))
    C0 = C0 + 0.05 * jnp.asarray(np.random.default_rng(5).normal(size=C0.shape))
    full = zoomout_refine(C0, b1, b2, k_final=60, step=5)
    s1 = farthest_point_sampling(jnp.asarray(sample_pair.mesh1.vertices), 1000)
    s2 = farthest_point_sampling(jnp.asarray(sample_pair.mesh2.vertices), 1000)
    fast = zoomout_refine(C0, b1, b2, k_final=60, step=5, sub1=s1, sub2=s2)
    e_full = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(full, b1, b2), gt).mean
    e_fast = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(fast, b1, b2), gt).mean
    e_init = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(C0, truncate(b1, 15), truncate(b2, 15)), gt).mean
    assert e_fast < e_init and e_fast < 1.5 * e_full + 0.005


def test_sign_seeds_enumerate_the_sign_patterns():
    import itertools

    from jfmaps.matching.refine import sign_seeds

    seeds = np.asarray(sign_seeds(jnp.asarray(-1.0), 4))
    expected = [np.diag((-1.0,) + s) for s in itertools.product([1.0, -1.0], repeat=3)]
    np.testing.assert_array_equal(seeds, np.array(expected))


def test_seed_permutation_is_the_order_the_fitted_maps_carry():
    """The permutation of eigenfunctions 2..4 that puts most of the maps' summed absolute
    leading block on its entries; signs do not matter; the other eigenfunctions stay."""
    from jfmaps.matching.refine import seed_permutation

    rng = np.random.default_rng(0)
    eye = np.eye(8)
    np.testing.assert_array_equal(np.asarray(seed_permutation(jnp.asarray(eye[None]), 5)), np.arange(5))
    for order in ([0, 1, 3, 4, 2], [0, 1, 4, 3, 2], [0, 1, 2, 4, 3]):
        block = np.zeros((8, 8))
        block[np.arange(5), order] = rng.choice([-1.0, 1.0], size=5)
        block[5:, 5:] = np.eye(3)
        maps = np.stack([block + 0.3 * rng.normal(size=(8, 8)), block + 0.3 * rng.normal(size=(8, 8))])
        np.testing.assert_array_equal(np.asarray(seed_permutation(jnp.asarray(maps), 5)), order)
        # (one map alone: its own order)
        np.testing.assert_array_equal(np.asarray(seed_permutation(jnp.asarray(maps[:1]), 5)), order)
    # seeds of fewer than 5 functions: never moved
    np.testing.assert_array_equal(np.asarray(seed_permutation(jnp.asarray(maps), 4)), np.arange(4))


def _noisy_start(b1, b2, k: int, noise: float, seed: int = 5):
    C0 = p2p_to_fmap(jnp.arange(b2.n), truncate(b1, k), truncate(b2, k))
    return C0 + noise * jnp.asarray(np.random.default_rng(seed).normal(size=C0.shape))


@pytest.mark.slow
def test_bijective_zoomout_without_its_term_is_zoomout(sample_pair, sample_bases):
    from jfmaps.matching.refine import bijective_zoomout_refine, zoomout_refine
    from jfmaps.mesh.sampling import farthest_point_sampling

    b1, b2 = (jax.device_put(truncate(b, 40)) for b in sample_bases)
    C0 = _noisy_start(b1, b2, 10, 0.1)
    for step in (1, 7):
        np.testing.assert_allclose(
            bijective_zoomout_refine(C0, b1, b2, k_final=40, step=step, weight=0.0),
            zoomout_refine(C0, b1, b2, k_final=40, step=step, width_buckets=1),
            atol=1e-10,
        )
    # the fast variant: normal equations on the samples == ZoomOut's QR least squares
    s1 = farthest_point_sampling(jnp.asarray(sample_pair.mesh1.vertices), 500)
    s2 = farthest_point_sampling(jnp.asarray(sample_pair.mesh2.vertices), 500)
    np.testing.assert_allclose(
        bijective_zoomout_refine(C0, b1, b2, k_final=40, step=5, weight=0.0, sub1=s1, sub2=s2),
        zoomout_refine(C0, b1, b2, k_final=40, step=5, sub1=s1, sub2=s2, width_buckets=1),
        atol=1e-8,
    )


@pytest.mark.slow
def test_bijective_zoomout_rescues_a_start_zoomout_loses(sample_pair, sample_bases):
    """From a start too noisy for ZoomOut (its map folds, error ~0.09), the maps both
    ways recover the ground truth's accuracy (~0.01), and keep it from a good start."""
    from jfmaps.matching.refine import bijective_zoomout_refine, zoomout_refine

    b1, b2 = (jax.device_put(b) for b in sample_bases)
    gt = Correspondence.identity(b1.n)

    def error(C):
        return geodesic_errors(sample_pair.mesh1, fmap_to_p2p(C, b1, b2), gt).mean

    truth = error(p2p_to_fmap(jnp.arange(b2.n), b1, b2))
    bad, good = _noisy_start(b1, b2, 15, 0.3), _noisy_start(b1, b2, 15, 0.05)
    assert error(zoomout_refine(bad, b1, b2, k_final=60, step=5)) > 5 * truth
    assert error(bijective_zoomout_refine(bad, b1, b2, k_final=60, step=5, weight=1.0)) < 1.5 * truth
    assert error(bijective_zoomout_refine(good, b1, b2, k_final=60, step=5, weight=1.0)) < 1.5 * truth
