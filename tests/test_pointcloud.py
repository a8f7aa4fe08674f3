"""The point-cloud Laplacian (jfmaps.spectral.pointcloud): closed forms on the sphere, the
mesh Laplacian on the same points, the operator's identities, and bad clouds refused."""

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import icosphere
from scipy.sparse.linalg import eigsh

from jfmaps.mesh.record import make_mesh
from jfmaps.spectral.laplacian import laplacian
from jfmaps.spectral.pointcloud import local_triangles, point_cloud_laplacian


def _spectrum(W, A, k):
    return np.sort(eigsh(W, k, M=sp.diags(A), sigma=-1e-3)[0])


def _random_sphere(n, seed=0):
    x = np.random.default_rng(seed).normal(size=(n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_sampled_sphere_has_the_multiplicities_1_3_5_7():
    """The unit sphere's eigenvalues are l (l + 1) with multiplicity 2 l + 1; 2,000 random
    points give them within 2.5%, and its area within 1%."""
    W, A = point_cloud_laplacian(_random_sphere(2000))
    assert A.sum() == pytest.approx(4 * np.pi, rel=0.01)
    ev = _spectrum(W, A, 16)
    exact = np.repeat([0.0, 2.0, 6.0, 12.0], [1, 3, 5, 7])
    assert abs(ev[0]) < 1e-8
    np.testing.assert_allclose(ev[1:], exact[1:], rtol=0.025)
    # the gaps between the groups are far larger than the spread inside them
    assert ev[4] - ev[3] > 20 * (ev[3] - ev[1]) and ev[9] - ev[8] > 10 * (ev[8] - ev[4])


def test_the_cloud_of_a_mesh_has_the_mesh_spectrum():
    """A bumpy ellipsoid's 2,562 vertices as a cloud (faces dropped): its first 30
    eigenvalues within 3% of the mesh Laplacian's, and the same area within 1%. (Parts
    that come close in space, a wolf's legs, are bridged by the neighbourhoods and lower
    the spectrum: up to 32% on the TOSCA wolf at k = 30.)"""
    s = icosphere(4)
    v = np.asarray(s.vertices) * [1.0, 1.6, 0.8]
    v[:, 2] += 0.1 * np.sin(3 * v[:, 0]) * np.cos(2 * v[:, 1])
    mesh = make_mesh(v, s.faces)
    Wm, Am = laplacian(mesh)
    Wc, Ac = point_cloud_laplacian(v)
    assert Ac.sum() == pytest.approx(Am.sum(), rel=0.01)
    em, ec = _spectrum(Wm, Am, 30), _spectrum(Wc, Ac, 30)
    np.testing.assert_allclose(ec[1:], em[1:], rtol=0.03)


def test_the_operator_is_a_laplacian():
    W, A = point_cloud_laplacian(_random_sphere(500, seed=1), k=20)
    n = W.shape[0]
    assert abs(W @ np.ones(n)).max() < 1e-10
    assert abs(W - W.T).max() < 1e-12
    assert (A > 0).all()
    assert _spectrum(W, A, 2)[0] > -1e-8  # positive semi-definite


def test_each_point_keeps_its_fan():
    x = _random_sphere(300, seed=2)
    tri = local_triangles(x, k=12)
    assert tri.shape[1] == 3 and tri.min() >= 0 and tri.max() < 300
    # every point is a corner of its own fan, about six triangles on average
    counts = np.bincount(tri.ravel(), minlength=300)
    assert counts.min() >= 3 and 12 < counts.mean() < 24  # a fan of ~6, kept by ~3 corners


@pytest.mark.parametrize(
    "points, k, match",
    [
        (np.zeros((10, 2)), 5, r"\(n, 3\)"),
        (np.r_[_random_sphere(50), [[np.nan, 0, 0]]], 10, "non-finite"),
        (_random_sphere(8), 10, "more than k=10 points"),
        (_random_sphere(50), 2, "k >= 3"),
    ],
)
def test_bad_clouds_are_refused(points, k, match):
    with pytest.raises(ValueError, match=match):
        point_cloud_laplacian(points, k=k)


def test_duplicate_points_are_named():
    x = _random_sphere(200, seed=3)
    with pytest.raises(ValueError, match="duplicates"):
        point_cloud_laplacian(np.r_[x, x[:5]], k=10)


def test_the_pointcloud_triangulation_is_the_point_cloud_laplacian(sample_pair):
    """``triangulation="pointcloud"`` (the recipe's ``--triangulation pointcloud``) builds
    the Laplacian of the vertices alone: the mesh's faces do not enter."""
    mesh = sample_pair.mesh1
    W, A = laplacian(mesh, triangulation="pointcloud")
    Wc, Ac = point_cloud_laplacian(mesh.vertices)
    np.testing.assert_allclose(A, Ac, rtol=1e-12)
    assert abs(W - Wc).max() <= 1e-12 * abs(Wc).max()
    scrambled = make_mesh(mesh.vertices, mesh.faces[::-1][:100])  # other faces, same points
    np.testing.assert_allclose(laplacian(scrambled, triangulation="pointcloud")[1], Ac, rtol=1e-12)


def test_coincident_vertices_are_merged_and_tied():
    """A mesh's seam (vertices duplicated in place): the merged Laplacian has the spectrum
    of the distinct points, and its eigenfunctions agree on the copies."""
    import scipy.linalg

    v = np.asarray(icosphere(3).vertices)  # 642 distinct points
    seam = np.r_[v, v[[3, 50, 51, 400]], v[[50]]]  # five copies, one point three times
    with pytest.raises(ValueError, match="duplicate points"):
        point_cloud_laplacian(seam)
    W, A = laplacian(make_mesh(seam, icosphere(3).faces), triangulation="pointcloud")
    Wu, Au = point_cloud_laplacian(v)
    np.testing.assert_allclose(A.sum(), Au.sum(), rtol=1e-12)
    lam, phi = scipy.linalg.eigh(W.toarray(), np.diag(A), subset_by_index=(0, 15))
    lam_u = scipy.linalg.eigh(Wu.toarray(), np.diag(Au), eigvals_only=True, subset_by_index=(0, 15))
    np.testing.assert_allclose(lam, lam_u, rtol=1e-6, atol=1e-9)
    for copy, original in ((642, 3), (643, 50), (644, 51), (645, 400), (646, 50)):
        np.testing.assert_allclose(phi[copy], phi[original], atol=1e-5 * np.abs(phi).max())
