import numpy as np
import pytest
import scipy.sparse as sp

from conftest import grid, shared_path
from jfmaps import cotangent_stiffness, load_mesh, lumped_mass


@pytest.mark.parametrize("kind", ["barycentric", "voronoi"])
def test_stiffness_and_mass_identities(sphere, kind):
    W = cotangent_stiffness(sphere)
    assert abs(W - W.T).max() < 1e-12
    assert np.abs(W @ np.ones(sphere.n_vertices)).max() < 1e-12
    assert np.linalg.eigvalsh(W.toarray()).min() > -1e-10  # PSD
    A = lumped_mass(sphere, kind)
    assert A.min() > 0
    assert abs(A.sum() - sphere.area) < 1e-12 * sphere.area


def test_dirichlet_energy_of_linear_function_on_flat_grid():
    # For a linear f on a flat mesh, f^T W f = |grad f|^2 * area exactly.
    g = grid(7, 5, h=0.5)
    W = cotangent_stiffness(g)
    f = 2.0 * g.vertices[:, 0] - 3.0 * g.vertices[:, 1]
    assert f @ W @ f == pytest.approx(13.0 * g.area, rel=1e-12)


def test_voronoi_mass_matches_matlab_reference():
    path = shared_path("tests/faust_orig/tr_reg_000.off")
    ref = np.load(shared_path("tests/faust_orig/tr_reg_000_matlab_ref.npz"))
    mass = lumped_mass(load_mesh(path), "voronoi")
    np.testing.assert_allclose(mass, ref["mass_diag"], rtol=1e-10)


def test_unknown_mass_kind(sphere):
    with pytest.raises(ValueError, match="unknown mass kind"):
        lumped_mass(sphere, "fem")


def test_degenerate_faces_are_ignored():
    g = grid(4, 4)
    f = np.vstack([g.faces, [[0, 1, 1]]])
    from jfmaps import Mesh

    W = cotangent_stiffness(Mesh(vertices=g.vertices, faces=f))
    assert np.all(np.isfinite(W.data))
    assert abs(W - cotangent_stiffness(g)).max() == 0
    assert isinstance(W, sp.csr_matrix)
