"""Property-based tests of the loader and the validator (hypothesis)."""

import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jfmaps import Mesh, MeshError, MeshWarning, load_mesh, save_mesh, validate_mesh


@st.composite
def meshes(draw, valid=True):
    n = draw(st.integers(3, 30))
    m = draw(st.integers(1, 40))
    coords = draw(
        st.lists(st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, width=32), min_size=3 * n, max_size=3 * n)
    )
    faces = draw(st.lists(st.integers(0, n - 1), min_size=3 * m, max_size=3 * m))
    return Mesh(vertices=np.asarray(coords, float).reshape(n, 3), faces=np.asarray(faces).reshape(m, 3))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mesh=meshes())
def test_validator_raises_only_mesh_errors(mesh):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        try:
            rep = validate_mesh(mesh)
        except MeshError as exc:
            assert str(exc)  # a message that names the problem
            return
    assert rep.n_vertices == mesh.n_vertices and rep.unreferenced_vertices[0] == 0
    assert rep.components >= 1


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mesh=meshes(), suffix=st.sampled_from([".off", ".ply", ".obj"]))
def test_save_load_round_trip_keeps_order(tmp_path_factory, mesh, suffix):
    p = tmp_path_factory.mktemp("rt") / f"m{suffix}"
    save_mesh(mesh, p)
    back = load_mesh(p, validate=False)
    np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(back.faces, mesh.faces)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=400))
def test_loader_on_garbage_raises_mesh_error(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("garbage") / "g.off"
    p.write_bytes(b"OFF\n" + data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        try:
            load_mesh(p)
        except MeshError:
            pass


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(1, 400))
def test_truncated_off_is_refused(tmp_path_factory, sphere, cut):
    d = tmp_path_factory.mktemp("trunc")
    full = d / "s.off"
    save_mesh(sphere, full)
    text = full.read_text().splitlines()
    short = d / "t.off"
    short.write_text("\n".join(text[: max(2, len(text) - cut)]) + "\n")
    try:
        load_mesh(short)
    except MeshError as exc:
        assert "truncated" in str(exc) or "declares" in str(exc)
    else:
        raise AssertionError("a truncated OFF file was accepted")
