import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jfmaps.matching.convert as convert
from jfmaps import (
    Correspondence,
    fmap_to_p2p,
    geodesic_errors,
    nn_search,
    p2p_to_fmap,
    pad_basis,
    truncate,
)
from jfmaps.spectral.basis import Basis


def test_chunked_nn_equals_brute_force(monkeypatch):
    rng = np.random.default_rng(0)
    q, db = rng.normal(size=(1003, 6)), rng.normal(size=(517, 6))
    ref = np.argmin(((q[:, None, :] - db[None]) ** 2).sum(-1), axis=1)
    monkeypatch.setattr(convert, "NN_BLOCK_ELEMS", 517 * 37)  # force 28 chunks, ragged end
    np.testing.assert_array_equal(nn_search(jnp.array(q), jnp.array(db)), ref)
    valid = np.ones(517, bool)
    valid[ref[:10]] = False
    d = ((q[:, None, :] - db[None]) ** 2).sum(-1)
    d[:, ~valid] = np.inf
    np.testing.assert_array_equal(nn_search(jnp.array(q), jnp.array(db), jnp.array(valid)), d.argmin(1))


def test_nn_ties_go_to_the_lowest_index_across_argmin_blocks():
    """Duplicated database rows in different blocks of the two-level argmin: the lowest
    index wins, as with a plain argmin; a database size that is not a block multiple."""
    rng = np.random.default_rng(1)
    db = rng.normal(size=(300, 4))
    db[250] = db[3]  # same point in the first and the third block of 128
    db[200] = db[140]  # same point twice in the second block
    q = np.vstack([db[[3, 140, 250, 200]] + 1e-9, rng.normal(size=(50, 4))])
    ref = np.argmin(((q[:, None, :] - db[None]) ** 2).sum(-1), axis=1)
    got = np.asarray(nn_search(jnp.array(q), jnp.array(db)))
    np.testing.assert_array_equal(got, ref)
    assert got[:4].tolist() == [3, 140, 3, 140]


def test_self_map_round_trip_is_exact(sample_bases):
    b = jax.device_put(truncate(sample_bases[0], 40))
    perm = np.random.default_rng(1).permutation(b.n)
    # shape 2 = shape 1 with vertices permuted: vertex i of shape 2 is vertex perm[i] of shape 1
    b2 = Basis(evecs=b.evecs[perm], evals=b.evals, mass=b.mass[perm])
    C = p2p_to_fmap(jnp.array(perm), b, b2)
    np.testing.assert_allclose(C, np.eye(40), atol=1e-8)
    for adjoint in (False, True):
        np.testing.assert_array_equal(fmap_to_p2p(C, b, b2, adjoint=adjoint), perm)


def test_ground_truth_round_trip_on_sample_pair(sample_pair, sample_bases):
    b1, b2 = (jax.device_put(b) for b in sample_bases)
    gt = np.arange(b2.n)
    C = p2p_to_fmap(jnp.array(gt), b1, b2)
    p2p = np.asarray(fmap_to_p2p(C, b1, b2))
    err = geodesic_errors(sample_pair.mesh1, p2p, Correspondence.identity(b1.n))
    # k = 60 reproduces the identity up to a fraction of an edge (mean edge ~0.023 here);
    # exactness holds for a self-map (test above), not across two different embeddings.
    assert err.mean < 0.012


def test_rectangular_and_truncated(sample_bases):
    b1, b2 = (jax.device_put(b) for b in sample_bases)
    C = p2p_to_fmap(jnp.arange(b2.n), b1, b2, k1=20, k2=35)
    assert C.shape == (35, 20)
    assert fmap_to_p2p(C, b1, b2).shape == (b2.n,)
    assert fmap_to_p2p(C, b1, b2, adjoint=True).shape == (b2.n,)


def test_padded_equals_unpadded(sample_bases):
    b1, b2 = (jax.device_put(truncate(b, 30)) for b in sample_bases)
    C = p2p_to_fmap(jnp.arange(b2.n), b1, b2)
    ref = np.asarray(fmap_to_p2p(C, b1, b2))
    p1, p2 = pad_basis(b1, b1.n + 57), pad_basis(b2, b2.n + 13)
    pad_p2p = jnp.concatenate([jnp.arange(b2.n), jnp.zeros(13, int)])
    np.testing.assert_allclose(p2p_to_fmap(pad_p2p, p1, p2), C, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(fmap_to_p2p(C, p1, p2))[: b2.n], ref)
    with pytest.raises(ValueError):
        pad_basis(b1, 3)


def test_float32_search_agrees_when_separated():
    rng = np.random.default_rng(3)
    db = rng.normal(size=(300, 5))
    q = db[rng.integers(0, 300, 500)] + 1e-3 * rng.normal(size=(500, 5))
    exact = nn_search(jnp.array(q), jnp.array(db))
    np.testing.assert_array_equal(nn_search(jnp.array(q), jnp.array(db), dtype=jnp.float32), exact)
