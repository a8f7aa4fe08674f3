"""jfmaps.spectral.curvature: the signed mean curvature of a mesh or point cloud against
closed forms (sphere, cylinder, plane)."""

import numpy as np
import pytest
from conftest import grid, icosphere

from jfmaps.mesh.cloud import point_cloud
from jfmaps.mesh.record import make_mesh
from jfmaps.spectral.curvature import mean_curvature, vertex_normals


@pytest.mark.parametrize("radius", [0.5, 3.0])
def test_a_sphere_has_twice_its_mean_curvature(radius):
    s = icosphere(4)
    h = mean_curvature(make_mesh(s.vertices * radius, s.faces))
    # (the 12 vertices of valence 5 are 15% off: barycentric areas there are not the
    # Voronoi areas the closed form assumes)
    assert np.median(h) == pytest.approx(2 / radius, rel=1e-3)
    assert np.mean(np.abs(h * radius / 2 - 1) < 0.02) > 0.99
    # the faces turned inside out: the normals point inwards, the sign flips
    flipped = mean_curvature(make_mesh(s.vertices * radius, s.faces[:, ::-1]))
    np.testing.assert_allclose(flipped, -h, rtol=1e-12)


def test_a_plane_has_none_inside():
    flat = grid(8, 8)
    h = mean_curvature(flat)
    v = np.asarray(flat.vertices)
    interior = (v[:, 0] > 0) & (v[:, 0] < 7) & (v[:, 1] > 0) & (v[:, 1] < 7)
    assert interior.sum() == 36 and np.abs(h[interior]).max() < 1e-12


def test_clipping_keeps_the_percentiles():
    s = icosphere(3)
    v = np.asarray(s.vertices).copy()
    v[0] *= 1.3  # one spike
    h = mean_curvature(make_mesh(v, s.faces))
    clipped = mean_curvature(make_mesh(v, s.faces), clip=(1.0, 99.0))
    lo, hi = np.percentile(h, [1.0, 99.0])
    np.testing.assert_allclose(clipped, np.clip(h, lo, hi))
    assert clipped.max() < h.max()


def test_a_sampled_sphere_cloud_has_its_curvature():
    x = np.random.default_rng(0).normal(size=(3000, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    cloud = point_cloud(2.0 * x)
    h = mean_curvature(cloud, clip=(1.0, 99.0))
    assert np.median(h) == pytest.approx(1.0, rel=0.05)
    n = vertex_normals(cloud)
    assert np.mean(np.einsum("id,id->i", n, x) > 0.9) > 0.95  # outward, as the cloud's faces
