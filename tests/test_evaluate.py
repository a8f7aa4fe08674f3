import numpy as np
import pytest
from conftest import grid, icosphere
from scipy.sparse import csgraph

from jfmaps import Correspondence, error_curve, geodesic_errors, transfer_error
from jfmaps.evaluate.geodesic import edge_graph, geodesics_from, pair_geodesics


def test_dijkstra_matches_floyd_warshall():
    m = icosphere(2)
    g = edge_graph(m)
    ref = csgraph.floyd_warshall(g.toarray(), directed=False)
    np.testing.assert_allclose(geodesics_from(m, [0, 5, 17]), ref[[0, 5, 17]], rtol=1e-12)
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, m.n_vertices, 300), rng.integers(0, m.n_vertices, 300)
    np.testing.assert_allclose(pair_geodesics(m, a, b, radius=0.3), ref[a, b], rtol=1e-12)


@pytest.mark.parametrize("radius", [1e-3, 0.05, None, 100.0])
def test_pair_geodesics_radius_doubling_is_exact(radius, monkeypatch):
    # a tiny first radius needs many doublings; blocks of a few sources force several
    # Dijkstra calls per pass; a second connected component is never reached (inf)
    import jfmaps.evaluate.geodesic as geo
    from jfmaps.mesh.record import Mesh

    monkeypatch.setattr(geo, "_BLOCK_ELEMS", 7 * 200)
    one = grid(20, 10, h=0.3)
    v = np.concatenate([np.asarray(one.vertices), np.asarray(one.vertices) + [100.0, 0, 0]])
    f = np.concatenate([np.asarray(one.faces), np.asarray(one.faces) + one.n_vertices])
    m = Mesh(v, f)
    ref = csgraph.dijkstra(edge_graph(m), directed=False)
    rng = np.random.default_rng(1)
    a, b = rng.integers(0, m.n_vertices, 500), rng.integers(0, m.n_vertices, 500)
    got = pair_geodesics(m, a, b, radius=radius)
    assert np.isinf(ref[a, b]).any() and np.isfinite(ref[a, b]).any()
    np.testing.assert_array_equal(np.isinf(got), np.isinf(ref[a, b]))
    fin = np.isfinite(got)
    np.testing.assert_allclose(got[fin], ref[a, b][fin], rtol=1e-12)


def test_ground_truth_scores_zero(sample_pair):
    err = geodesic_errors(sample_pair.mesh1, np.arange(sample_pair.mesh2.n_vertices), sample_pair.gt)
    assert err.mean == 0.0 and err.method == "dijkstra-edge-graph"


def test_hand_made_case():
    # 5 x 1 strip of unit squares: vertices (i, j), i in 0..5, j in 0..1, area 5.
    m = grid(6, 2, h=1.0)
    n = m.n_vertices
    p2p = np.arange(n)
    p2p[0] = 4 * 2  # vertex (0, 0) sent to (4, 0): distance 4 along the edges
    p2p[1] = 1 * 2 + 0  # vertex (0, 1) sent to (1, 0): two unit edges
    p2p[3] = 0  # vertex (1, 1) sent to (0, 0): one diagonal edge, length sqrt(2)
    err = geodesic_errors(m, p2p, Correspondence.identity(n))
    expected = np.zeros(n)
    expected[0], expected[1], expected[3] = 4.0, 2.0, np.sqrt(2.0)
    np.testing.assert_allclose(err.direct, expected / np.sqrt(5.0), rtol=1e-12)


def test_symmetric_aware(sample_pair):
    sym = sample_pair.gt.idx1_sym
    err = geodesic_errors(sample_pair.mesh1, sym, sample_pair.gt)  # the flipped map
    assert err.mean > 0.1 and err.mean_sym == 0.0 and err.flipped


def test_error_curve():
    t, frac = error_curve(np.array([0.0, 0.1, 0.2, 0.3]), thresholds=[0, 0.1, 0.25, 1])
    np.testing.assert_allclose(frac, [0.25, 0.5, 0.75, 1.0])
    t, frac = error_curve(np.zeros(3))
    assert np.all(frac == 1) and np.all(np.diff(t) > 0)


def test_transfer_error():
    mass = np.array([1.0, 2.0, 1.0])
    g = np.array([1.0, 1.0, 1.0])
    assert float(transfer_error(g, g, mass)) == 0.0
    f = np.array([1.0, 2.0, 1.0])
    assert float(transfer_error(f, g, mass)) == pytest.approx(np.sqrt(2 / 4))
    two = transfer_error(np.stack([f, g], 1), np.stack([g, g], 1), mass)
    np.testing.assert_allclose(two, [np.sqrt(0.5), 0.0])


def test_bad_point_maps(sample_pair):
    with pytest.raises(ValueError, match="outside"):
        geodesic_errors(sample_pair.mesh1, np.full(4344, 10**6), sample_pair.gt)
    with pytest.raises(ValueError, match="only 10 entries"):
        geodesic_errors(sample_pair.mesh1, np.zeros(10, int), sample_pair.gt)
