"""Point clouds as shapes (jfmaps.mesh.cloud): the oriented local triangles, the readers
and writers of faceless files, their refusals, the downstream stages on a cloud (Laplacian,
geodesics, pictures) and a mixed mesh / cloud pair through the CLI."""

import json

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import assert_picture, digest, icosphere, run_cli
from scipy.sparse.linalg import eigsh

from jfmaps.evaluate.errors import Correspondence, geodesic_errors
from jfmaps.evaluate.geodesic import CLOUD_GEODESIC_METHOD, pair_geodesics
from jfmaps.mesh.cloud import COVER, as_point_cloud, orient_normals, point_cloud
from jfmaps.mesh.io import load_mesh, save_mesh
from jfmaps.mesh.record import MeshError, MeshWarning, make_mesh
from jfmaps.spectral.laplacian import laplacian
from jfmaps.spectral.pointcloud import point_cloud_laplacian


def _sphere(n, seed=0):
    x = np.random.default_rng(seed).normal(size=(n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _outward(cloud):
    """The fraction of a centred convex cloud's triangles that face away from its centre."""
    v, f = cloud.vertices, cloud.faces
    g = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return np.mean(np.einsum("md,md->m", g, v[f].mean(axis=1)) > 0)


def _spectrum(W, A, k=16):
    return np.sort(eigsh(W, k, M=sp.diags(A), sigma=-1e-3)[0])


def test_a_cloud_is_its_oriented_local_triangles():
    """A sampled sphere: cover 3, the area of the sphere (faces divided by the cover), every
    triangle turned outwards, and the spectrum that of the bare points' Laplacian to 1e-3
    (not to round-off: the tufted cover glues the coincident copies of a triangle in index
    order, which the turning changes, so the intrinsic flips end elsewhere; 1e-4 seen)."""
    x = _sphere(1500)
    cloud = point_cloud(x)
    assert cloud.is_cloud and cloud.cover == COVER and cloud.n_vertices == 1500
    assert cloud.area == pytest.approx(4 * np.pi, rel=0.01)
    assert _outward(cloud) == 1.0
    np.testing.assert_allclose(_spectrum(*laplacian(cloud)), _spectrum(*point_cloud_laplacian(x)), rtol=1e-3, atol=1e-9)
    assert not make_mesh(x[:3], [[0, 1, 2]]).is_cloud


def test_normals_are_made_consistent_and_outward():
    """Random signs on an ellipsoid's true normals are undone (each normal outwards), and
    a cloud built from the file's normals follows them (inward normals: inward triangles)."""
    x = _sphere(800, seed=1) * [1.0, 1.5, 0.7]
    true = x / np.array([1.0, 1.5, 0.7]) ** 2
    true /= np.linalg.norm(true, axis=1, keepdims=True)
    signs = np.random.default_rng(2).choice([-1.0, 1.0], size=(800, 1))
    fixed = orient_normals(x, signs * true)
    np.testing.assert_allclose(fixed, true, atol=1e-12)
    assert _outward(point_cloud(x, normals=-true)) == 0.0


def test_given_normals_keep_each_triangulation_on_its_side_of_a_gap():
    """Two sheets facing each other across a gap narrower than a neighbourhood (a hand by a
    thigh): with their normals (each facing the other sheet) no local triangle bridges the
    gap and the Laplacian has two zero eigenvalues, one per sheet; without normals the
    neighbourhoods span both sheets and join them (one zero eigenvalue)."""
    rng = np.random.default_rng(3)
    lower = np.c_[rng.random((600, 2)), np.zeros(600)]
    upper = np.c_[rng.random((600, 2)), np.full(600, 0.03)]
    x = np.vstack([lower, upper])
    side = np.r_[np.zeros(600, dtype=bool), np.ones(600, dtype=bool)]
    normals = np.where(side[:, None], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0])
    bridges = lambda cloud: int((side[cloud.faces].any(axis=1) & ~side[cloud.faces].all(axis=1)).sum())  # noqa: E731
    kept, joined = point_cloud(x, normals=normals), point_cloud(x)
    assert bridges(kept) == 0 and bridges(joined) > 100
    assert np.sum(_spectrum(*laplacian(kept), k=4) < 1e-8) == 2
    assert np.sum(_spectrum(*laplacian(joined), k=4) < 1e-8) == 1
    # each sheet's triangles face its normal
    v, f = kept.vertices, kept.faces
    g = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])[:, 2]
    assert np.all((g < 0) == side[f[:, 0]])


def test_coincident_points_are_merged_and_keep_their_indices():
    """Copies stay vertices (the input's indices) in no triangle; the Laplacian ties them
    to their first occurrence, geodesics join them, and validation says so."""
    from jfmaps.mesh.validate import validate_mesh

    v = np.asarray(icosphere(3).vertices)
    seam = np.r_[v, v[[3, 50]]]
    cloud = point_cloud(seam)
    assert cloud.n_vertices == len(seam) and not np.isin([642, 643], cloud.faces).any()
    assert cloud.area == pytest.approx(point_cloud(v).area, rel=1e-12)
    W, A = laplacian(cloud)
    np.testing.assert_allclose(_spectrum(W, A)[:10], _spectrum(*laplacian(point_cloud(v)))[:10], rtol=1e-3, atol=1e-9)
    assert pair_geodesics(cloud, [642, 643], [3, 50]).max() < 1e-9
    with pytest.warns(MeshWarning, match="2 points coincide"):
        validate_mesh(cloud, name="seam")


def test_cloud_geodesics_follow_the_surface():
    """On 3,000 points of the unit sphere, the neighbour-graph distance of antipodes is
    within 8% of pi (paths follow edges), never below the chord."""
    x = _sphere(3000, seed=4)
    cloud = point_cloud(x)
    far = np.argmin(x @ x[0])
    d = pair_geodesics(cloud, [0], [far])[0]
    assert np.linalg.norm(x[0] - x[far]) <= d < 1.08 * np.pi
    errs = geodesic_errors(cloud, np.arange(3000), Correspondence.identity(3000))
    assert errs.mean == 0.0 and errs.method == CLOUD_GEODESIC_METHOD


@pytest.mark.parametrize("suffix", [".xyz", ".xyz6", ".pts", ".npy", ".npy6", ".off", ".ply"])
def test_faceless_files_are_read_as_clouds(tmp_path, suffix):
    """Every point-cloud format reads back the same points in the file's order, with the
    normals where it carries them, and never writes to its input."""
    x = _sphere(400, seed=5)
    n = x.copy()
    path = tmp_path / f"c{suffix[:4]}"
    if suffix == ".xyz":
        np.savetxt(path, x, header="a comment")
    elif suffix == ".xyz6":
        np.savetxt(path, np.c_[x, -n])
    elif suffix == ".pts":
        path.write_text("400\n" + "\n".join(" ".join(map(repr, row.tolist())) + " 17 255 0 0" for row in x) + "\n")
    elif suffix == ".npy":
        np.save(path, x)
    elif suffix == ".npy6":
        np.save(path, np.c_[x, -n])
    elif suffix == ".off":
        path.write_text("OFF\n400 0 0\n" + "\n".join(" ".join(map(repr, row.tolist())) for row in x) + "\n")
    else:
        header = "ply\nformat ascii 1.0\nelement vertex 400\n" + "".join(
            f"property double {c}\n" for c in ("x", "y", "z", "nx", "ny", "nz")
        )
        rows = "\n".join(" ".join(repr(float(t)) for t in row) for row in np.c_[x, -n])
        path.write_text(header + "end_header\n" + rows + "\n")
    before = digest(path)
    cloud = load_mesh(path)
    assert cloud.is_cloud
    np.testing.assert_allclose(cloud.vertices, x, rtol=1e-15 if suffix != ".xyz" else 1e-12)
    inward = suffix in (".xyz6", ".npy6", ".ply")  # the file's normals point inwards
    assert _outward(cloud) == (0.0 if inward else 1.0)
    assert digest(path) == before


def test_a_mesh_read_as_points_drops_its_faces(tmp_path, sphere):
    save_mesh(sphere, tmp_path / "s.off")
    cloud = load_mesh(tmp_path / "s.off", points=True)
    assert cloud.is_cloud and cloud.n_vertices == sphere.n_vertices
    assert as_point_cloud(cloud) is cloud
    assert cloud.area == pytest.approx(sphere.area, rel=0.02)


@pytest.mark.parametrize("suffix", [".off", ".ply"])
def test_a_cloud_is_written_as_its_points(tmp_path, suffix):
    cloud = point_cloud(_sphere(300, seed=6))
    save_mesh(cloud, tmp_path / f"c{suffix}")
    back = load_mesh(tmp_path / f"c{suffix}")
    assert back.is_cloud
    np.testing.assert_allclose(back.vertices, cloud.vertices, rtol=1e-6 if suffix == ".ply" else 0)
    with pytest.raises(MeshError, match="not .obj"):
        save_mesh(cloud, tmp_path / "c.obj")


@pytest.mark.parametrize(
    "name, text, match",
    [
        ("ragged.xyz", "0 0 0\n1 0 0\n1 1\n", "line 3 has 2 values"),
        ("mixed.xyz", "0 0 0\n1 0 0 0 0 1\n", "the same on every line"),
        ("word.xyz", "0 0 0\n1 x 0\n", "not a number"),
        ("empty.pts", "12\n", "holds no points"),
        ("few.xyz", "\n".join(f"{i} 0 {i * i}" for i in range(10)), "more than k=30 points"),
        ("nan.xyz", "\n".join(["nan 0 0"] + [f"{i} {i * i} {i**3}" for i in range(40)]), "non-finite"),
    ],
)
def test_bad_clouds_are_one_line_exit_2(tmp_path, capsys, sphere, name, text, match):
    bad = tmp_path / name
    bad.write_text(text)
    save_mesh(sphere, tmp_path / "s.off")
    before = digest(bad)
    assert run_cli("match", tmp_path / "s.off", bad, "--out", tmp_path / "m.txt") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jfmaps: error:") and match in err and "\n" not in err and name in err
    assert digest(bad) == before and not (tmp_path / "m.txt").exists()


def test_bad_npy_clouds_are_refused(tmp_path):
    np.save(tmp_path / "a.npy", np.zeros((50, 4)))
    with pytest.raises(MeshError, match=r"\(n, 3\) or \(n, 6\)"):
        load_mesh(tmp_path / "a.npy")
    (tmp_path / "b.npy").write_bytes(b"not numpy")
    with pytest.raises(MeshError, match="cannot be read as a NumPy array"):
        load_mesh(tmp_path / "b.npy")


def test_pictures_draw_a_cloud_as_points(tmp_path, sample_pair):
    """A mixed pair's PNG has the cloud drawn as markers; the HTML viewer draws it as a
    3D scatter."""
    from jfmaps.viz import plot_correspondence, write_viewer

    cloud = as_point_cloud(sample_pair.mesh2)
    png = plot_correspondence(sample_pair.mesh1, cloud, np.arange(cloud.n_vertices), tmp_path / "m.png")
    assert_picture(png)
    html = write_viewer(sample_pair.mesh1, cloud, np.arange(cloud.n_vertices), tmp_path / "m.html").read_text()
    assert '"type":"scatter3d"' in html and '"type":"mesh3d"' in html


@pytest.mark.slow
def test_a_mesh_matched_to_its_cloud_from_the_cli(tmp_path, pair_files):
    """The TOSCA wolf against the other pose's vertices as an XYZ cloud: the map's error
    (on the mesh) is that of a good map, and ``--points`` on both meshes as well."""
    x = load_mesh(pair_files / "wolf1.off").vertices
    np.savetxt(tmp_path / "wolf1.xyz", x, fmt="%.17g")
    src = pair_files / "wolf0.off"
    assert run_cli("match", src, tmp_path / "wolf1.xyz", "--out", tmp_path / "m.txt") == 0
    assert run_cli("match", src, pair_files / "wolf1.off", "--points", "--out", tmp_path / "p.txt") == 0
    for name in ("m.txt", "p.txt"):
        p2p = np.loadtxt(tmp_path / name, dtype=int)
        err = geodesic_errors(load_mesh(src), p2p, Correspondence.identity(len(x))).mean
        assert err < 0.04, name


def test_evaluate_reports_the_cloud_geodesics(tmp_path, pair_files, capsys):
    """``jfmaps eval --points`` measures on the cloud's neighbour graph and says so."""
    np.savetxt(tmp_path / "id.txt", np.arange(4344), fmt="%d")
    args = [pair_files / "wolf0.off", pair_files / "wolf1.off", tmp_path / "id.txt", "--gt", "identity", "--json"]
    assert run_cli("eval", *args, "--points") == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["mean"] == 0.0 and rep["method"] == CLOUD_GEODESIC_METHOD
