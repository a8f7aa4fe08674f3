import numpy as np
import pytest
from conftest import grid, icosphere, shared_path

from jfmaps import BasisError, compute_basis, load_mesh, project, reconstruct, truncate
from jfmaps.spectral.eigensolve import sign_fix


def test_orthonormal_ascending_constant_first(sphere):
    b = compute_basis(sphere, 30)
    gram = b.evecs.T @ (b.mass[:, None] * b.evecs)
    np.testing.assert_allclose(gram, np.eye(30), atol=1e-8)
    assert np.all(np.diff(b.evals) >= 0) and b.evals[0] == pytest.approx(0, abs=1e-10)
    assert np.all(b.evals >= 0)
    np.testing.assert_allclose(b.evecs[:, 0], 1 / np.sqrt(sphere.area), rtol=1e-8)


def test_sphere_spectrum_multiplicities():
    b = compute_basis(icosphere(4), 25)
    expected = np.concatenate([[l * (l + 1)] * (2 * l + 1) for l in range(5)])
    np.testing.assert_allclose(b.evals[1:], expected[1:], rtol=0.03)


@pytest.mark.slow
def test_matches_matlab_reference_spectrum():
    mesh = load_mesh(shared_path("tests/faust_orig/tr_reg_000.off"))
    ref = np.load(shared_path("tests/faust_orig/tr_reg_000_matlab_ref.npz"))
    b = compute_basis(mesh, 50, mass="voronoi")
    np.testing.assert_allclose(b.evals[1:], ref["evals"][1:], rtol=1e-6)
    assert abs(b.evals[0]) < 1e-8


def test_sparse_equals_dense_solver(sphere):
    import jfmaps.spectral.eigensolve as basis_mod

    sparse = compute_basis(sphere, 12)
    old = basis_mod._DENSE_MAX_N
    basis_mod._DENSE_MAX_N = 10**9
    try:
        dense = compute_basis(sphere, 12)
    finally:
        basis_mod._DENSE_MAX_N = old
    np.testing.assert_allclose(sparse.evals, dense.evals, rtol=1e-9, atol=1e-10)


def test_sign_rule_is_deterministic():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 4))
    fixed = sign_fix(v)
    np.testing.assert_array_equal(sign_fix(-v), fixed)
    assert np.all(fixed[np.argmax(np.abs(fixed), axis=0), range(4)] > 0)


def test_project_reconstruct(sphere):
    b = compute_basis(sphere, 20)
    a = np.random.default_rng(1).normal(size=(20, 3))
    np.testing.assert_allclose(project(b, reconstruct(b, a)), a, atol=1e-10)
    t = truncate(b, 5)
    assert t.evecs.shape == (sphere.n_vertices, 5) and t.evals.shape == (5,)


def test_bad_k(sphere):
    with pytest.raises(ValueError, match="exceeds the number of vertices"):
        compute_basis(sphere, sphere.n_vertices + 1)
    with pytest.raises(ValueError, match="positive integer"):
        compute_basis(sphere, 0)


@pytest.mark.parametrize("scale", [1e-8, 1e8])
def test_basis_scales_with_the_coordinates(sphere, scale):
    """Eigenvalues scale as 1/s^2 and mass-orthonormal eigenvectors as 1/s (tiny and huge units)."""
    from jfmaps.mesh.record import make_mesh

    b0 = compute_basis(sphere, 9)  # l <= 2: complete eigenspaces (1 + 3 + 5)
    b = compute_basis(make_mesh(sphere.vertices * scale, sphere.faces), 9)
    np.testing.assert_allclose(b.evals[1:] * scale**2, b0.evals[1:], rtol=1e-8)
    np.testing.assert_allclose(b.mass / scale**2, b0.mass, rtol=1e-12)
    # the sphere's eigenspaces are degenerate: compare the spanned subspaces (projectors)
    P0 = b0.evecs @ (b0.mass[:, None] * b0.evecs).T
    P = (b.evecs * scale) @ (b0.mass[:, None] * b.evecs * scale).T
    assert np.abs(P - P0).max() < 1e-6


def test_column_orders_agree(sphere, monkeypatch):
    """The large-mesh COLAMD order gives the eigenpairs of the minimum-degree one."""
    import jfmaps.spectral.eigensolve as jb

    ref = compute_basis(sphere, 9)
    monkeypatch.setattr(jb, "_MMD_MAX_N", 0)
    other = compute_basis(sphere, 9)
    np.testing.assert_allclose(other.evals, ref.evals, rtol=1e-9, atol=1e-9)
    P0 = ref.evecs @ (ref.mass[:, None] * ref.evecs).T
    P1 = other.evecs @ (other.mass[:, None] * other.evecs).T
    assert np.abs(P1 - P0).max() < 1e-8


def test_single_triangle_basis():
    from jfmaps.mesh.record import make_mesh

    b = compute_basis(make_mesh(np.eye(3), np.array([[0, 1, 2]])), 3)
    assert b.evals[0] == pytest.approx(0.0, abs=1e-12) and np.all(b.evals[1:] > 0)
    np.testing.assert_allclose(b.evecs.T @ (b.mass[:, None] * b.evecs), np.eye(3), atol=1e-12)


def test_small_mesh_full_spectrum():
    g = grid(4, 3)
    b = compute_basis(g, g.n_vertices)
    assert b.evals.shape == (12,)


def test_cache_round_trip_and_corruption(tmp_path, sphere):
    b = compute_basis(sphere, 10, cache_dir=tmp_path)
    files = list(tmp_path.glob("basis-*.npz"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp*"))
    again = compute_basis(sphere, 10, cache_dir=tmp_path)
    np.testing.assert_array_equal(again.evecs, b.evecs)
    files[0].write_bytes(files[0].read_bytes()[:100])  # truncate the entry
    with pytest.warns(UserWarning, match="corrupt basis cache"):
        fixed = compute_basis(sphere, 10, cache_dir=tmp_path)
    np.testing.assert_allclose(fixed.evals, b.evals)
    np.load(files[0])  # rewritten, readable
    other = compute_basis(sphere, 10, mass="voronoi", cache_dir=tmp_path)
    assert len(list(tmp_path.glob("basis-*.npz"))) == 2 and not np.array_equal(other.mass, b.mass)


def test_solver_failure_is_reported(sphere, monkeypatch):
    import scipy.sparse.linalg as sla

    import jfmaps.spectral.eigensolve as basis_mod

    def fail(*a, **k):
        raise sla.ArpackNoConvergence("no convergence", np.zeros(0), np.zeros((0, 0)))

    monkeypatch.setattr(basis_mod.sla, "eigsh", fail)
    with pytest.raises(BasisError, match="eigensolver failed"):
        compute_basis(icosphere(3), 10)


def test_sign_rule_ties_and_zero_columns():
    # column 0: +3 at row 2 and -3 at row 1 tie: the first (row 1, negative) is made positive;
    # column 1: the tie the other way round; column 2: all zero (kept); column 3: plain
    v = np.zeros((4, 4))
    v[[2, 1], 0] = [3.0, -3.0]
    v[[0, 3], 1] = [3.0, -3.0]
    v[:, 3] = [1.0, -2.0, 0.5, 0.0]
    fixed = sign_fix(v)
    np.testing.assert_array_equal(fixed[:, 0], -v[:, 0])
    np.testing.assert_array_equal(fixed[:, 1], v[:, 1])
    np.testing.assert_array_equal(fixed[:, 2], v[:, 2])
    np.testing.assert_array_equal(fixed[:, 3], -v[:, 3])
    # the same signs as the rule written out with argmax over |v| (first index of ties)
    rng = np.random.default_rng(3)
    w = np.round(rng.normal(size=(200, 30)), 1)  # rounded: many ties
    idx = np.argmax(np.abs(w), axis=0)
    ref = np.sign(w[idx, np.arange(30)])
    np.testing.assert_array_equal(sign_fix(w), w * np.where(ref == 0, 1.0, ref))
