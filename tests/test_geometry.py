import numpy as np
from conftest import grid, icosphere

from jfmaps.fmap.geometry import compute_face_geometry


def test_gradient_of_linear_function_is_exact():
    g = grid(5, 4, h=0.7)
    geom = compute_face_geometry(g)
    f = 2.0 * g.vertices[:, 0] - 0.5 * g.vertices[:, 1]
    grad = np.einsum("mcd,mc->md", geom.grad_bary, f[geom.faces])
    np.testing.assert_allclose(grad, np.tile([2.0, -0.5, 0.0], (g.n_faces, 1)), atol=1e-12)
    np.testing.assert_allclose(geom.areas.sum(), g.area)


def test_hat_gradients_sum_to_zero_and_normals_unit():
    s = icosphere(2)
    geom = compute_face_geometry(s)
    np.testing.assert_allclose(geom.grad_bary.sum(axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(geom.normals, axis=1), 1.0)
    # outward normals on the icosphere
    centroids = s.vertices[s.faces].mean(1)
    assert np.all(np.einsum("md,md->m", geom.normals, centroids) > 0)
