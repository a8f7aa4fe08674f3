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


# --- intrinsic Delaunay ------------------------------------------------------------


def _planar_delaunay_and_flipped(n_points=150, seed=1):
    """A planar Delaunay triangulation of random points, and the same points with a set of
    its interior edges flipped (face-disjoint, convex quads): no longer Delaunay."""
    from scipy.spatial import Delaunay

    from jfmaps.mesh.record import make_mesh

    rng = np.random.default_rng(seed)
    P = rng.random((n_points, 2))
    F = Delaunay(P).simplices.copy()
    a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
    cw = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0] < 0
    F[cw] = F[cw][:, [0, 2, 1]]
    edges = {}
    for fi, f in enumerate(F):
        for cc in range(3):
            u, v = f[(cc + 1) % 3], f[(cc + 2) % 3]
            edges.setdefault((min(u, v), max(u, v)), []).append((fi, cc))

    def side(p, q, r):
        return np.sign((q - p)[0] * (r - p)[1] - (q - p)[1] * (r - p)[0])

    F2, used = F.copy(), set()
    for (u, v), hs in edges.items():
        if len(hs) != 2 or hs[0][0] in used or hs[1][0] in used:
            continue
        (f1, c1), (f2, c2) = hs
        x, y = F[f1, c1], F[f2, c2]
        if side(P[x], P[y], P[u]) * side(P[x], P[y], P[v]) >= 0:
            continue  # not a convex quad
        F2[f1] = [x, F[f1, (c1 + 1) % 3], y]
        F2[f2] = [x, y, F[f1, (c1 + 2) % 3]]
        used |= {f1, f2}
    V = np.c_[P, np.zeros(n_points)]
    return make_mesh(V, F), make_mesh(V, F2), len(used) // 2


def test_intrinsic_delaunay_recovers_the_planar_delaunay_laplacian():
    from jfmaps import intrinsic_delaunay

    dt, flipped, n_flipped = _planar_delaunay_and_flipped()
    assert n_flipped > 20
    tri = intrinsic_delaunay(flipped)
    assert tri.n_flips >= n_flipped
    W_dt = cotangent_stiffness(dt)
    W_flipped = cotangent_stiffness(flipped)
    W_idt = cotangent_stiffness(flipped, "intrinsic_delaunay")
    assert abs(W_flipped - W_dt).max() > 1.0  # the flips changed the plain Laplacian
    assert abs(W_idt - W_dt).max() < 1e-8 * abs(W_dt).max()
    for kind in ("barycentric", "voronoi"):
        np.testing.assert_allclose(
            lumped_mass(flipped, kind, "intrinsic_delaunay"), lumped_mass(dt, kind), rtol=1e-10, atol=1e-15
        )
    # already Delaunay: no flips, the same operator
    assert intrinsic_delaunay(dt).n_flips == 0
    assert abs(cotangent_stiffness(dt, "intrinsic_delaunay") - W_dt).max() < 1e-12


def test_intrinsic_delaunay_weights_are_non_negative_on_obtuse_meshes(sample_pair):
    """The wolf has about 2,300 negative cotangent weights; intrinsic Delaunay has none, keeps
    the area, W 1 = 0, and the low spectrum moves little."""
    from jfmaps import compute_basis

    mesh = sample_pair.mesh1
    W = sp.triu(cotangent_stiffness(mesh), 1)
    Wi = cotangent_stiffness(mesh, "intrinsic_delaunay")
    assert (W.data > 0).sum() > 1000
    assert (sp.triu(Wi, 1).data > 1e-12 * abs(Wi).max()).sum() == 0
    assert abs(Wi - Wi.T).max() < 1e-12 and abs(Wi @ np.ones(mesh.n_vertices)).max() < 1e-9
    assert lumped_mass(mesh, triangulation="intrinsic_delaunay").sum() == pytest.approx(mesh.area, rel=1e-12)
    ev = compute_basis(mesh, 20).evals[1:]
    ev_i = compute_basis(mesh, 20, triangulation="intrinsic_delaunay").evals[1:]
    assert np.max(np.abs(ev_i - ev) / ev) < 0.05


def test_intrinsic_delaunay_refuses_non_manifold_and_misoriented_meshes():
    from jfmaps import MeshError, intrinsic_delaunay
    from jfmaps.mesh.record import make_mesh

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    fin = make_mesh(v, np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]))  # edge 0-1 in three faces
    with pytest.raises(MeshError, match="more than two faces"):
        intrinsic_delaunay(fin)
    misoriented = make_mesh(v[:4], np.array([[0, 1, 2], [0, 1, 3]]))
    with pytest.raises(MeshError, match="consistently oriented"):
        intrinsic_delaunay(misoriented)
    with pytest.raises(ValueError, match="triangulation"):
        cotangent_stiffness(misoriented, "delaunay")


# --- tufted cover (Sharp & Crane 2020) ----------------------------------------------


def _sphere_with_fins(sphere, n_fins=3):
    """The sphere with ``n_fins`` extra triangles, each on an edge of the sphere (which
    then lies in three faces), and one duplicated face."""
    from jfmaps.mesh.record import make_mesh

    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    new_v, new_f = [v], [f, f[:1]]
    for i in range(n_fins):
        a, b, c = f[10 * i + 5]
        tip = 0.5 * (v[a] + v[b]) * 1.3
        new_v.append(tip[None])
        new_f.append(np.array([[a, b, v.shape[0] + i]]))
    return make_mesh(np.vstack(new_v), np.vstack(new_f))


def test_tufted_equals_intrinsic_delaunay_on_a_manifold_mesh(sample_pair):
    """The wolf is edge-manifold: its tufted cover is two sheets, each flipped to the same
    intrinsic Delaunay triangulation (about 2,300 negative weights removed)."""
    from jfmaps import tufted_delaunay

    mesh = sample_pair.mesh1
    Wi = cotangent_stiffness(mesh, "intrinsic_delaunay")
    Wt = cotangent_stiffness(mesh, "tufted")
    assert abs(cotangent_stiffness(mesh) - Wi).max() > 1e-3 * abs(Wi).max()  # flips happened
    assert abs(Wt - Wi).max() < 1e-10 * abs(Wi).max()
    for kind in ("barycentric", "voronoi"):
        np.testing.assert_allclose(
            lumped_mass(mesh, kind, "tufted"), lumped_mass(mesh, kind, "intrinsic_delaunay"), rtol=1e-10
        )
    tri = tufted_delaunay(mesh)
    assert tri.sheets == 2 and tri.faces.shape[0] == 2 * mesh.n_faces


def test_tufted_laplacian_on_non_manifold_edges(sphere):
    from jfmaps import MeshError, compute_basis, intrinsic_delaunay
    from jfmaps.mesh.record import face_areas

    mesh = _sphere_with_fins(sphere)
    with pytest.raises(MeshError, match="more than two faces"):
        intrinsic_delaunay(mesh)
    W = cotangent_stiffness(mesh, "tufted")
    A = lumped_mass(mesh, triangulation="tufted")
    n = mesh.n_vertices
    assert abs(W - W.T).max() < 1e-12 * abs(W).max()
    assert np.abs(W @ np.ones(n)).max() < 1e-10 * abs(W).max()
    assert (sp.triu(W, 1).data <= 1e-12 * abs(W).max()).all()  # Delaunay: no negative weight
    assert A.min() > 0 and A.sum() == pytest.approx(face_areas(mesh).sum(), rel=1e-12)
    basis = compute_basis(mesh, 12, triangulation="tufted")
    assert np.isfinite(basis.evecs).all() and abs(basis.evals[0]) < 1e-8 and basis.evals[1] > 1e-3
    gram = basis.evecs.T @ (basis.mass[:, None] * basis.evecs)
    np.testing.assert_allclose(gram, np.eye(12), atol=1e-8)


def test_tufted_laplacian_on_an_anisotropic_scape_mesh():
    """mesh055 of scape_a has non-manifold edges and a duplicate face: the tufted
    eigenbasis exists and its low spectrum is close to the plain cotangent one."""
    import warnings

    from jfmaps import compute_basis

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = load_mesh(shared_path("bench/scape_a/mesh055.off"))
    W = cotangent_stiffness(mesh, "tufted")
    assert abs(W - W.T).max() < 1e-12 * abs(W).max()
    assert lumped_mass(mesh, triangulation="tufted").sum() == pytest.approx(mesh.area, rel=1e-10)
    ev = compute_basis(mesh, 10, triangulation="tufted").evals[1:]
    ev0 = compute_basis(mesh, 10).evals[1:]
    assert np.max(np.abs(ev - ev0) / ev0) < 0.02
