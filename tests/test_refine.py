import jax.numpy as jnp
import numpy as np

from jfmaps import Correspondence, fmap_to_p2p, geodesic_errors, p2p_to_fmap, truncate
from jfmaps.pipeline import _to_device
from jfmaps.refine import icp_refine, orthonormal_projection


def test_orthonormal_projection():
    C = np.random.default_rng(0).normal(size=(12, 8))
    Q = orthonormal_projection(jnp.asarray(C))
    np.testing.assert_allclose(Q.T @ Q, np.eye(8), atol=1e-12)


def test_icp_output_orthonormal_and_improves_a_noisy_map(sample_pair, sample_bases):
    b1, b2 = (_to_device(truncate(b, 30)) for b in sample_bases)
    C_gt = p2p_to_fmap(jnp.arange(b2.n), b1, b2)
    noisy = C_gt + 0.08 * jnp.asarray(np.random.default_rng(1).normal(size=C_gt.shape))
    C = icp_refine(noisy, b1, b2, n_iter=15)
    np.testing.assert_allclose(C.T @ C, np.eye(30), atol=1e-8)
    gt = Correspondence.identity(b1.n)
    before = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(noisy, b1, b2), gt).mean
    after = geodesic_errors(sample_pair.mesh1, fmap_to_p2p(C, b1, b2), gt).mean
    assert after < before


def test_icp_no_recompilation(sample_bases):
    b1, b2 = (_to_device(truncate(b, 20)) for b in sample_bases)
    C = p2p_to_fmap(jnp.arange(b2.n), b1, b2)
    icp_refine(C, b1, b2, n_iter=3)
    size = icp_refine._cache_size()
    icp_refine(C * 0.9, b1, b2, n_iter=3)
    assert icp_refine._cache_size() == size
