"""The dense path: reduced basis, vertex cells, coarse-to-fine point map, the
--basis switch."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import icosphere

from jfmaps import compute_basis, normalize_mesh
from jfmaps.matching.cells import vertex_cells
from jfmaps.matching.config import DENSE_MIN_VERTICES, BasisConfig, MatchConfig
from jfmaps.matching.convert import fmap_to_p2p, fmap_to_p2p_cells, p2p_to_fmap
from jfmaps.mesh.sampling import farthest_samples
from jfmaps.spectral.reduced import partition_of_unity


@pytest.fixture(scope="module")
def sphere4():
    return icosphere(4)  # 2562 vertices


def test_partition_of_unity(sphere4):
    U, samples = partition_of_unity(sphere4.vertices, sphere4.area, 200)
    assert U.shape == (sphere4.n_vertices, 200) and len(set(samples.tolist())) == 200
    np.testing.assert_allclose(np.asarray(U.sum(axis=1)).ravel(), 1.0, rtol=1e-12)
    assert U.min() >= 0
    # each function peaks at its own sample
    assert np.all(np.asarray(U[samples].argmax(axis=1)).ravel() == np.arange(200))


def test_reduced_basis_is_mass_orthonormal_and_bounds_the_spectrum(sphere4):
    exact = compute_basis(sphere4, 25)
    red = compute_basis(sphere4, 25, method="reduced", samples=500)
    gram = red.evecs.T @ (red.mass[:, None] * red.evecs)
    np.testing.assert_allclose(gram, np.eye(25), atol=1e-10)
    np.testing.assert_array_equal(red.mass, exact.mass)
    assert np.all(np.diff(red.evals) >= 0) and red.evals[0] == pytest.approx(0, abs=1e-8)
    # Rayleigh-Ritz: upper bounds of the exact eigenvalues, with the refinement within
    # 1e-4 (measured 5e-6; the partition of unity alone: 1.5%, see the next test)
    assert np.all(red.evals[1:] >= exact.evals[1:] * (1 - 1e-9))
    np.testing.assert_allclose(red.evals[1:], exact.evals[1:], rtol=1e-4)
    # the span: each exact eigenspace of the sphere (degree l = 1..4) is kept
    M = exact.evecs.T @ (exact.mass[:, None] * red.evecs)
    for lo, hi in ((1, 4), (4, 9), (9, 16), (16, 25)):
        s = np.linalg.svd(M[lo:hi, lo:hi], compute_uv=False)
        assert s.min() > 0.9999
    # deterministic signs, as the exact basis
    idx = np.argmax(np.abs(red.evecs), axis=0)
    assert np.all(red.evecs[idx, np.arange(25)] > 0)


def test_refinement_step_against_the_dense_solve(sphere4):
    """One inverse-iteration step with Rayleigh-Ritz takes the partition of unity's
    eigenvalue errors from ~1.5% to ~3e-5 (dense float64 reference), keeps A-orthonormality
    and the Courant-Fischer upper bounds."""
    import scipy.linalg

    from jfmaps.spectral.laplacian import laplacian
    from jfmaps.spectral.reduced import reduced_eigsh, refine_eigenpairs

    W, A = laplacian(sphere4, "barycentric", "mesh")
    exact = scipy.linalg.eigh(W.toarray(), np.diag(A), eigvals_only=True, subset_by_index=(0, 24))
    U, _ = partition_of_unity(sphere4.vertices, sphere4.area, 200)
    evals, evecs = reduced_eigsh(W, A, U, 30, -1e-2 / sphere4.area)
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]
    theta, phi = refine_eigenpairs(W, A, evals, evecs, 25, -1e-2 / sphere4.area)
    before = np.abs(evals[1:25] / exact[1:] - 1).max()
    after = np.abs(theta[1:] / exact[1:] - 1).max()
    assert before > 5e-3 and after < 2e-4 and after < before / 50
    assert np.all(theta[1:] >= exact[1:] * (1 - 1e-9)) and np.all(np.diff(theta) >= 0)
    np.testing.assert_allclose(phi.T @ (A[:, None] * phi), np.eye(25), atol=1e-10)
    # each column is an approximate eigenvector: small residual relative to its eigenvalue
    resid = W @ phi - (A[:, None] * phi) * theta
    scale = np.linalg.norm((A[:, None] * phi) * theta, axis=0)
    assert np.all(np.linalg.norm(resid, axis=0)[1:] < 0.05 * scale[1:])


def test_refinement_blocks_do_not_change_the_result(sphere4, monkeypatch):
    """The solves in several right-hand-side blocks (the last one narrower) and the
    projections in several row blocks (the last one shorter) give the one-block result."""
    import jfmaps.spectral.reduced as reduced
    from jfmaps.spectral.laplacian import laplacian

    W, A = laplacian(sphere4, "barycentric", "mesh")
    U, _ = partition_of_unity(sphere4.vertices, sphere4.area, 200)
    sigma = -1e-2 / sphere4.area
    evals, evecs = reduced.reduced_eigsh(W, A, U, 30, sigma)
    n = sphere4.n_vertices
    assert 30 * 8 * n <= reduced._SOLVE_BYTES and n <= reduced._ROW_BLOCK  # one block each
    theta, phi = reduced.refine_eigenpairs(W, A, evals, evecs, 25, sigma)
    monkeypatch.setattr(reduced, "_SOLVE_BYTES", 8 * n * 7)  # 7 + 7 + 7 + 7 + 2 columns
    monkeypatch.setattr(reduced, "_ROW_BLOCK", n // 3 + 1)  # 3 row blocks
    theta_b, phi_b = reduced.refine_eigenpairs(W, A, evals, evecs, 25, sigma)
    np.testing.assert_allclose(theta_b, theta, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.abs(phi.T @ (A[:, None] * phi_b)).diagonal(), 1.0, atol=1e-8)


def test_refinement_rejects_an_indefinite_matrix(sphere4):
    from jfmaps.spectral.laplacian import laplacian
    from jfmaps.spectral.reduced import reduced_eigsh, refine_eigenpairs

    W, A = laplacian(sphere4, "barycentric", "mesh")
    U, _ = partition_of_unity(sphere4.vertices, sphere4.area, 100)
    evals, evecs = reduced_eigsh(W, A, U, 12, -1e-2 / sphere4.area)
    with pytest.raises(ValueError, match="sparse Cholesky factorisation failed"):
        refine_eigenpairs(-W, A, evals, evecs, 10, -1e-2 / sphere4.area)


def test_reduced_basis_is_cached_under_its_own_key(tmp_path, sphere4):
    a = compute_basis(sphere4, 10, method="reduced", samples=300, cache_dir=tmp_path)
    b = compute_basis(sphere4, 10, method="reduced", samples=300, cache_dir=tmp_path)
    compute_basis(sphere4, 10, method="reduced", samples=400, cache_dir=tmp_path)
    compute_basis(sphere4, 10, cache_dir=tmp_path)
    np.testing.assert_array_equal(a.evecs, b.evecs)
    assert len(list(tmp_path.glob("basis-*.npz"))) == 3


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(method="reduced", samples=10**6), "samples must be an integer with k=10 <= samples <= 2562"),
        (dict(method="reduced", samples=5), "samples must be an integer with k=10"),
        (dict(method="reduced", samples=2.5), "samples must be an integer"),
        (dict(samples=100), "samples applies to method='reduced' only"),
        (dict(method="fast"), "method must be 'exact' or 'reduced'"),
    ],
)
def test_bad_reduced_settings(sphere4, kwargs, message):
    with pytest.raises(ValueError, match=message):
        compute_basis(sphere4, 10, **kwargs)


def test_farthest_samples_thinned_grid(sphere4, monkeypatch):
    import jfmaps.mesh.sampling as sampling

    full = farthest_samples(sphere4.vertices, sphere4.area, 50)
    monkeypatch.setattr(sampling, "THIN_POINTS", 1000)  # thin the 2562 vertices to a grid
    thin = farthest_samples(sphere4.vertices, sphere4.area, 50)
    assert len(set(full.tolist())) == len(set(thin.tolist())) == 50
    # the first samples of a longer run are the shorter run's
    np.testing.assert_array_equal(farthest_samples(sphere4.vertices, sphere4.area, 80)[:50], thin)
    # coverage stays close to that of sampling all vertices
    from scipy.spatial import cKDTree

    cover = [cKDTree(sphere4.vertices[s]).query(sphere4.vertices)[0].max() for s in (full, thin)]
    assert cover[1] < 1.5 * cover[0]
    n_grid = 1000  # about THIN_POINTS candidates, fewer than the 2562 vertices
    with pytest.raises(ValueError, match="exceeds the .* grid candidates"):
        farthest_samples(sphere4.vertices, sphere4.area, 2 * n_grid)


def test_vertex_cells_partition_the_vertices(sphere4):
    cells = vertex_cells(sphere4.vertices, cell_size=40, n_neighbours=3)
    L, c = cells.members.shape
    assert L == 2 ** int(np.ceil(np.log2(sphere4.n_vertices / 40))) and c <= 40
    real = cells.members[cells.members >= 0]
    np.testing.assert_array_equal(np.sort(real), np.arange(sphere4.n_vertices))
    sizes = (cells.members >= 0).sum(axis=1)
    assert sizes.max() - sizes.min() <= 1
    np.testing.assert_array_equal(cells.cell_of[cells.members[0, : sizes[0]]], 0)
    np.testing.assert_array_equal(cells.neighbours[:, 0], np.arange(L))
    assert cells.reps.shape == (L, 8) and np.all(cells.cell_of[cells.reps] == np.arange(L)[:, None])
    assert np.all(cells.cell_of[cells.centre] == np.arange(L))
    with pytest.raises(ValueError, match="cell_size must be an integer >= 1"):
        vertex_cells(sphere4.vertices, cell_size=0)


@pytest.fixture(scope="module")
def pair_maps(sample_pair, sample_bases):
    b1, b2 = (jax.device_put(b) for b in sample_bases)
    p2p_gt = jnp.arange(sample_pair.mesh2.n_vertices)
    C = p2p_to_fmap(p2p_gt, b1, b2, 40, 40)
    return b1, b2, C


@pytest.mark.slow
@pytest.mark.parametrize("adjoint", [False, True])
def test_cells_search_equals_exact_when_the_candidates_cover_the_shape(sample_pair, pair_maps, adjoint):
    """With K = L and no cap on the cells searched every source vertex is a candidate: the
    search is exact by construction; with the default cap it is not."""
    b1, b2, C = pair_maps
    c1 = jax.device_put(vertex_cells(sample_pair.mesh1.vertices, cell_size=256, n_neighbours=10**6))
    c2 = jax.device_put(vertex_cells(sample_pair.mesh2.vertices, cell_size=256))
    exact = np.asarray(fmap_to_p2p(C, b1, b2, adjoint=adjoint))
    cells = fmap_to_p2p_cells(C, b1, b2, c1, c2, adjoint=adjoint, n_cells=10**6)
    np.testing.assert_array_equal(np.asarray(cells), exact)
    capped = np.asarray(fmap_to_p2p_cells(C, b1, b2, c1, c2, adjoint=adjoint, n_cells=1))
    assert np.mean(capped != exact) > 0.01  # one cell: the first representative's image cell only


@pytest.mark.slow
def test_first_unique_keeps_the_order_of_first_occurrence():
    from jfmaps.matching.convert import _first_unique

    ids = jnp.array([[3, 1, 3, 2, 1], [0, 0, 0, 0, 0], [4, 3, 2, 1, 0]])
    np.testing.assert_array_equal(_first_unique(ids, 3), [[3, 1, 2], [0, -1, -1], [4, 3, 2]])
    np.testing.assert_array_equal(_first_unique(ids, 5)[0], [3, 1, 2, -1, -1])


@pytest.mark.slow
def test_cells_search_with_the_default_cells_is_close_to_exact(sample_pair, pair_maps):
    b1, b2, C = pair_maps
    c1, c2 = (jax.device_put(vertex_cells(m.vertices)) for m in (sample_pair.mesh1, sample_pair.mesh2))
    exact = np.asarray(fmap_to_p2p(C, b1, b2))
    cells = np.asarray(fmap_to_p2p_cells(C, b1, b2, c1, c2))
    assert np.mean(cells != exact) < 0.05


def test_basis_method_switch():
    cfg = BasisConfig()
    assert cfg.basis == "auto"
    assert cfg.method_for(DENSE_MIN_VERTICES) == "exact" and cfg.method_for(DENSE_MIN_VERTICES + 1) == "reduced"
    assert BasisConfig(basis="exact").method_for(10**7) == "exact"
    assert MatchConfig.from_flat(basis="reduced").basis.basis == "reduced"
    with pytest.raises(ValueError, match="basis must be one of"):
        BasisConfig(basis="fast")


@pytest.mark.slow
def test_match_on_the_dense_path(sample_pair):
    import jfmaps
    from jfmaps.matching.shape import prepare_shape

    res = jfmaps.match(sample_pair.mesh1, sample_pair.mesh2, basis="reduced", candidates=())
    assert res.config.basis.basis == "reduced" and res.p2p_21.shape == (sample_pair.mesh2.n_vertices,)
    err = jfmaps.geodesic_errors(sample_pair.mesh1, res.p2p_21, sample_pair.gt)
    assert err.mean < 0.01
    # match prepares the two shapes of the dense path in two threads: same as one by one
    from jfmaps.matching import DEFAULT_WEIGHTS, match_pair, plan_pair

    plan = plan_pair(res.config, sample_pair.mesh1.n_vertices, sample_pair.mesh2.n_vertices)[1]
    s1, s2 = (prepare_shape(m, res.config, plan=plan) for m in (sample_pair.mesh1, sample_pair.mesh2))
    one_by_one = match_pair(s1, s2, res.config, DEFAULT_WEIGHTS)
    np.testing.assert_array_equal(np.asarray(one_by_one.p2p_21), res.p2p_21)
    np.testing.assert_array_equal(np.asarray(one_by_one.C_12), res.C_12)
    auto = jfmaps.match(sample_pair.mesh1, sample_pair.mesh2, candidates=(), refine="none")
    assert auto.config.basis.basis == "exact"  # 4344 vertices: below the switch
    shape = prepare_shape(normalize_mesh(sample_pair.mesh1), MatchConfig.from_flat(basis="reduced"))
    assert shape.cells is not None and shape.samples is None  # the wolf is below the fast-ZoomOut size


@pytest.mark.slow
@pytest.mark.parametrize("compressed", [False, True])
def test_row_blocked_operators_equal_the_descriptor_chunked_ones(sample_pair, sample_bases, monkeypatch, compressed):
    """Dense meshes build the operators in blocks of rows, all descriptors at once; the
    same operators as the per-descriptor build (here forced on the 4,344-vertex wolf,
    blocks of a few hundred rows, so several blocks and a padded last one)."""
    import jfmaps.fmap.operators as ops
    from jfmaps import compute_descriptors
    from jfmaps.fmap import compress_descriptor_pairs, multiplication_operators, orientation_operators
    from jfmaps.fmap.geometry import compute_face_geometry
    from jfmaps.spectral.basis import truncate

    b1, b2 = (truncate(jax.device_put(b), 20) for b in sample_bases)
    geom = jax.device_put(compute_face_geometry(normalize_mesh(sample_pair.mesh1, center=False)))
    f = compute_descriptors(b1, "wks", 10)
    n_active = None
    if compressed:
        f, _, n_active = compress_descriptor_pairs(f, b1.mass, compute_descriptors(b2, "wks", 10), b2.mass, rtol=1e-3)
        assert 0 < int(n_active) < 9  # some chunks of OP_CHUNK slots are zero
    X, O = multiplication_operators(b1, f, n_active), orientation_operators(geom, b1, f, n_active=n_active)
    monkeypatch.setattr(ops, "BLOCKED_MIN_VERTICES", 0)
    monkeypatch.setattr(ops, "_BLOCK_ELEMENTS", 37 * 10 * 20)  # blocks of 37 rows
    Xb, Ob = multiplication_operators(b1, f, n_active), orientation_operators(geom, b1, f, n_active=n_active)
    np.testing.assert_allclose(Xb, X, rtol=0, atol=1e-12 * float(jnp.abs(X).max()))
    np.testing.assert_allclose(Ob, O, rtol=0, atol=1e-12 * float(jnp.abs(O).max()))
    assert float(jnp.abs(O).max()) > 0
    Or = orientation_operators(geom, b1, f, reversing=True, n_active=n_active)
    np.testing.assert_array_equal(Or, -Ob)
