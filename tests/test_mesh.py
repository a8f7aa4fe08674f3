import hashlib
import warnings

import numpy as np
import pytest
from conftest import grid, icosphere, shared_path

from jfmaps import Mesh, MeshError, MeshWarning, load_mesh, normalize_mesh, save_mesh, validate_mesh
from jfmaps.mesh.record import make_mesh


def plain_off(path):
    """An independent OFF parser: header counts, then vertices, then faces."""
    tokens = [t for line in open(path) for t in line.split("#")[0].split()]
    assert tokens[0] == "OFF"
    n, m = int(tokens[1]), int(tokens[2])
    vals = tokens[4:]
    v = np.array(vals[: 3 * n], dtype=float).reshape(n, 3)
    f = np.array(vals[3 * n : 3 * n + 4 * m], dtype=int).reshape(m, 4)[:, 1:]
    return v, f


@pytest.mark.parametrize(
    "rel", ["tests/tosca_wolf/wolf0.off", "tests/scape_orig/mesh002.off", "tests/faust_cross/tr_reg_000_5k.off"]
)
def test_load_keeps_file_order(rel):
    path = shared_path(rel)
    v, f = plain_off(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        mesh = load_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, v)
    np.testing.assert_array_equal(mesh.faces, f)
    assert mesh.vertices.dtype == np.float64


def test_formats_round_trip(tmp_path, sphere):
    for suffix in (".off", ".ply", ".obj"):
        p = tmp_path / f"s{suffix}"
        save_mesh(sphere, p)
        back = load_mesh(p)
        np.testing.assert_allclose(back.vertices, sphere.vertices, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(back.faces, sphere.faces)


def test_save_never_overwrites(tmp_path, sphere):
    p = tmp_path / "s.off"
    save_mesh(sphere, p)
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    with pytest.raises(FileExistsError):
        save_mesh(grid(), p)
    assert hashlib.sha256(p.read_bytes()).hexdigest() == digest


def test_valid_mesh_report(sphere):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rep = validate_mesh(sphere)
    assert rep.components == 1 and rep.boundary_loops == 0
    assert rep.degenerate_faces[0] == 0 and rep.nonmanifold_edges[0] == 0


def test_boundary_loops_and_components():
    g = grid()
    assert validate_mesh(g).boundary_loops == 1
    two = make_mesh(
        np.concatenate([g.vertices, g.vertices + [100.0, 0, 0]]),
        np.concatenate([g.faces, g.faces + g.n_vertices]),
    )
    with pytest.warns(MeshWarning, match="2 connected components"):
        rep = validate_mesh(two)
    assert rep.components == 2 and rep.boundary_loops == 2


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda v, f: (np.where(np.arange(len(v))[:, None] == 3, np.nan, v), f), "non-finite"),
        (lambda v, f: (v, np.vstack([f, [[0, 1, len(v)]]])), "outside"),
        (lambda v, f: (v, f[:0]), "at least one triangle"),
        (lambda v, f: (np.vstack([v, [[9.0, 9.0, 9.0]]]), f), "belong to no triangle"),
    ],
)
def test_fatal_defects_raise(mutate, match):
    s = icosphere(1)
    v, f = mutate(s.vertices.copy(), s.faces.copy())
    with pytest.raises(MeshError, match=match):
        validate_mesh(Mesh(vertices=v, faces=f))


def test_degenerate_duplicate_nonmanifold_warn():
    s = icosphere(1)
    f = np.vstack([s.faces, s.faces[:1], [[0, 0, 1]]])  # a duplicate and a degenerate face
    with pytest.warns(MeshWarning) as rec:
        rep = validate_mesh(Mesh(vertices=s.vertices, faces=f))
    text = str(rec[0].message)
    assert "degenerate" in text and "duplicate" in text and "non-manifold" in text
    assert rep.degenerate_faces[0] == 1 and rep.duplicate_faces[0] == 1
    assert rep.nonmanifold_edges[0] >= 1


def test_make_mesh_rejects_non_triangles():
    with pytest.raises(MeshError, match="triangles"):
        make_mesh(np.zeros((4, 3)), np.array([[0, 1, 2, 3]]))


@pytest.mark.parametrize(
    "content, match",
    [
        (b"", "empty"),
        (b"OFF\n10 5 0\n0 0 0\n", "declares 10 vertices and 5 faces"),
        (b"hello world\n", "malformed OFF header"),
        (b"OFF\n", "malformed OFF header"),  # found by the property test: no counts line
        (b"OFF\n# just a comment\n", "malformed OFF header"),
        (b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2 9\n", "outside"),
        (b"OFF\n3 1 0\n0 0 x\n1 0 0\n0 1 0\n3 0 1 2\n", "cannot be read"),  # NumPy 2.3+ raised here
    ],
)
def test_bad_files(tmp_path, content, match):
    p = tmp_path / "bad.off"
    p.write_bytes(content)
    with pytest.raises(MeshError, match=match):
        load_mesh(p)


def test_missing_and_unsupported(tmp_path):
    with pytest.raises(MeshError, match="no such file"):
        load_mesh(tmp_path / "nope.off")
    (tmp_path / "x.stl").write_text("solid")
    with pytest.raises(MeshError, match="unsupported"):
        load_mesh(tmp_path / "x.stl")


def test_normalize(sphere):
    m = normalize_mesh(Mesh(vertices=sphere.vertices * 3 + 5, faces=sphere.faces))
    assert abs(m.area - 1.0) < 1e-12
    assert np.abs(m.vertices.mean(0)).max() < 1e-3


@pytest.mark.parametrize(
    "text",
    [
        "OFF\n4 2 0\n0 0 0 1 0 0\n0 1 0\n0 0 1\n\n3 0 1 2\n3 0 2 3\n",  # two records on a line, a blank one
        "OFF\n4 2 0\n0 0 0 1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n  ",  # the same, blank last line
    ],
)
def test_plain_off_reader_refuses_records_off_their_lines(tmp_path, text):
    """A line count made up by blank lines does not let the fast parser read a file with
    two records on one line: it is refused as a truncated file."""
    from jfmaps.mesh.io import _read_triangle_off

    p = tmp_path / "m.off"
    p.write_text(text)
    assert _read_triangle_off(p) is None
    with pytest.raises(MeshError, match="truncated"):
        load_mesh(p)


def test_nonmanifold_vertex_bow_tie():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0.0]])
    with pytest.warns(MeshWarning, match="1 non-manifold vertices"):
        rep = validate_mesh(make_mesh(v, np.array([[0, 1, 2], [0, 3, 4]])))
    assert rep.nonmanifold_vertices == (1, (0,))
    assert validate_mesh(icosphere(2)).nonmanifold_vertices[0] == 0
    assert validate_mesh(grid()).nonmanifold_vertices[0] == 0  # boundary vertices are fine


def _fans_by_search(f, n):
    """Vertices with several edge-connected fans, by a search around each vertex."""
    out = []
    for v in range(n):
        faces = [i for i in range(len(f)) if v in f[i]]
        seen, fans = set(), 0
        for start in faces:
            if start in seen:
                continue
            fans, stack = fans + 1, [start]
            seen.add(start)
            while stack:
                i = stack.pop()
                for j in faces:
                    if j not in seen and len(set(f[i]) & set(f[j]) - {v}) > 0:
                        seen.add(j)
                        stack.append(j)
        if fans > 1:
            out.append(v)
    return np.array(out, dtype=np.int64)


@pytest.mark.parametrize("keep", [0.5, 0.8, 0.95])
def test_nonmanifold_vertices_match_a_search_around_each_vertex(keep):
    """Random face subsets of a sphere (fans split where faces are missing) with some
    faces repeated reversed (edges of 3-4 faces): the same vertices as a plain search."""
    from jfmaps.mesh.validate import _nonmanifold_vertices

    sphere = icosphere(2)
    rng = np.random.default_rng(int(keep * 100))
    f = np.asarray(sphere.faces)
    f = f[rng.random(len(f)) < keep]
    f = np.concatenate([f, f[rng.choice(len(f), 5)][:, ::-1]])[rng.permutation(len(f) + 5)]
    expected = _fans_by_search(f.tolist(), sphere.n_vertices)
    assert len(expected) > 0
    np.testing.assert_array_equal(_nonmanifold_vertices(f, sphere.n_vertices), expected)


def test_nonmanifold_vertices_int32_faces_of_a_large_mesh():
    """Edge ids of int32 faces beyond 46,341 vertices do not wrap (two unrelated edges
    would pair up and split fans that are whole)."""
    from jfmaps.mesh.validate import _nonmanifold_vertices

    f = np.array([[50000, 60000, 1], [7050, 92704, 3], [60000, 50000, 2]])
    for dtype in (np.int64, np.int32):
        assert _nonmanifold_vertices(f.astype(dtype), 100_000).size == 0


def test_scape_nonmanifold_vertex_detected():
    with pytest.warns(MeshWarning, match="non-manifold vertices"):
        rep = validate_mesh(load_mesh(shared_path("tests/scape_orig/mesh002.off"), validate=False))
    assert rep.nonmanifold_vertices[0] == 1  # as the manifest says


def test_polygon_faces_warned(tmp_path):
    p = tmp_path / "quad.off"
    p.write_text("OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    with pytest.warns(MeshWarning, match="1 faces are not triangles"):
        mesh = load_mesh(p)
    assert mesh.faces.shape == (2, 3)


@pytest.mark.parametrize(
    "text, fast",
    [
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n", True),
        ("OFF 4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n", True),  # counts on line 1
        ("OFF\n\n4 2 0\n0 0 0\n1 0 0\n\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3", True),  # blank lines, no last newline
        (
            "OFF\n# comment\n4 2 0\n0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n0 0 1 9 9 9\n"
            "3 0 1 2\n3 0 2 3  # tail\n",
            True,
        ),  # vertex colours, comments
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2 255 0 0\n3 0 2 3 0 255 0\n", False),  # face colours
        ("OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n", False),  # a quad
    ],
)
def test_plain_off_reader_matches_trimesh(tmp_path, text, fast):
    """Plain triangle OFF is parsed with NumPy (no trimesh import on the CLI's path), with
    exactly trimesh's result; anything else goes to trimesh."""
    import trimesh

    from jfmaps.mesh.io import _read_triangle_off

    p = tmp_path / "m.off"
    p.write_text(text)
    assert (_read_triangle_off(p) is not None) == fast
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = load_mesh(p, validate=False)
        tm = trimesh.load(str(p), process=False, force="mesh", maintain_order=True)
    np.testing.assert_array_equal(mesh.vertices, np.asarray(tm.vertices))
    np.testing.assert_array_equal(mesh.faces, np.asarray(tm.faces))


def test_written_files_get_the_usual_permissions(tmp_path):
    """Files written atomically (maps, meshes, caches) get 0o666 less the umask, not the
    0o600 of the temporary file they are written to."""
    import os

    from jfmaps import write_p2p
    from jfmaps.files import _UMASK

    out = tmp_path / "map.txt"
    write_p2p(out, np.arange(5))
    assert os.stat(out).st_mode & 0o777 == 0o666 & ~_UMASK
    assert 0o666 & ~_UMASK != 0o600  # (the test can fail: umask 022 or 002 here)
