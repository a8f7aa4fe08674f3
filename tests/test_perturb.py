"""Topological noise and holes made on purpose (jfmaps.mesh.perturb): what is merged or
removed, the vertex map, and the ground truth carried over."""

import numpy as np
import pytest
from conftest import icosphere
from scipy.sparse import csgraph

from jfmaps.evaluate.errors import Correspondence
from jfmaps.evaluate.geodesic import edge_graph
from jfmaps.mesh.perturb import cut_holes, remap_truth, weld_touching
from jfmaps.mesh.record import make_mesh
from jfmaps.mesh.validate import validate_mesh


def _two_spheres(gap: float):
    """Two unit icospheres side by side along x, ``gap`` apart at their closest points."""
    s = icosphere(3)
    v = np.asarray(s.vertices)
    f = np.asarray(s.faces)
    return make_mesh(np.r_[v, v + [2.0 + gap, 0, 0]], np.r_[f, f + len(v)]), len(v)


def test_weld_glues_touching_parts_vertex_to_vertex():
    mesh, n = _two_spheres(0.01)
    out = weld_touching(mesh, 0.05)
    v = np.asarray(mesh.vertices)
    touching = [(a, b) for a in range(n) for b in range(n, 2 * n) if np.linalg.norm(v[a] - v[b]) <= 0.05]
    assert out.changed > 0 and touching
    # each merge joins one vertex of each sphere, and only touching ones
    vm = out.vertex_map
    assert (vm >= 0).all() and out.mesh.n_vertices == 2 * n - out.changed
    merged = [i for i in range(n) if np.any(vm[n:] == vm[i])]
    assert len(merged) == out.changed
    for a in merged:
        (b,) = n + np.flatnonzero(vm[n:] == vm[a])
        assert (a, b) in touching
        np.testing.assert_allclose(np.asarray(out.mesh.vertices)[vm[a]], 0.5 * (v[a] + v[b]))
    # one surface now, glued along non-manifold edges; every face kept, a face of each
    # sphere whose corners were all merged pairwise counted once (the fused surface)
    assert csgraph.connected_components(edge_graph(out.mesh))[0] == 1
    renamed = np.unique(np.sort(vm[np.asarray(mesh.faces)], axis=1), axis=0)
    assert out.mesh.n_faces == len(renamed) and mesh.n_faces - out.mesh.n_faces < out.changed
    report = validate_mesh(out.mesh, warn=False)
    assert report.nonmanifold_edges[0] + report.nonmanifold_vertices[0] > 0 and report.components == 1


def test_weld_leaves_a_surface_without_contacts_alone():
    mesh, _ = _two_spheres(0.5)
    out = weld_touching(mesh, 0.05)
    assert out.changed == 0
    np.testing.assert_array_equal(out.vertex_map, np.arange(mesh.n_vertices))
    np.testing.assert_array_equal(np.asarray(out.mesh.faces), np.asarray(mesh.faces))
    # neighbours along one surface never touch, however close: a sphere welds nothing
    assert weld_touching(icosphere(3), 0.3, min_geodesic=0.5).changed == 0


def test_cut_holes_removes_a_geodesic_disc():
    s = icosphere(4)
    out = cut_holes(s, [0], 0.5)
    d = csgraph.dijkstra(edge_graph(s), indices=0)
    vm = out.vertex_map
    assert (vm[d < 0.3] == -1).all() and (vm[d > 0.5] >= 0).all()
    assert out.changed == int(np.sum(vm < 0))
    report = validate_mesh(out.mesh, warn=False)
    assert report.boundary_loops == 1 and report.components == 1

    # about the cap of geodesic radius 0.5 on a unit sphere, 2 pi (1 - cos r): less, as
    # edge paths are longer than geodesics and a face goes only with all its corners
    def cap(r):
        return 2 * np.pi * (1 - np.cos(r))

    assert cap(0.4) < s.area - out.mesh.area < cap(0.5)
    # the kept vertices are the old ones, in order
    kept = np.flatnonzero(vm >= 0)
    np.testing.assert_array_equal(vm[kept], np.arange(kept.size))
    np.testing.assert_array_equal(np.asarray(out.mesh.vertices), np.asarray(s.vertices)[kept])


def test_remap_truth_drops_the_removed_and_renames_the_rest():
    gt = Correspondence(idx1=np.array([0, 1, 2, 3]), idx2=np.array([3, 2, 1, 0]), idx1_sym=np.array([1, 0, 3, 2]))
    map2 = np.array([-1, 0, 1, 2])  # vertex 0 of shape 2 removed, the others shifted down
    out = remap_truth(gt, map2=map2)
    np.testing.assert_array_equal(out.idx1, [0, 1, 2])
    np.testing.assert_array_equal(out.idx2, [2, 1, 0])
    np.testing.assert_array_equal(out.idx1_sym, [1, 0, 3])
    map1 = np.array([0, -1, 1, 2])  # and vertex 1 of shape 1: entries 1 (direct) and 0 (mirror) go
    out = remap_truth(gt, map1=map1, map2=map2)
    np.testing.assert_array_equal(out.idx1, [1])
    np.testing.assert_array_equal(out.idx1_sym, [2])
    with pytest.raises(ValueError, match="survives"):
        remap_truth(gt, map2=np.full(4, -1))


def test_bad_perturbations_are_refused():
    s = icosphere(2)
    with pytest.raises(ValueError, match="radius"):
        weld_touching(s, 0.0)
    with pytest.raises(ValueError, match="radius"):
        cut_holes(s, [0], -1.0)
    with pytest.raises(ValueError, match="vertex indices"):
        cut_holes(s, [s.n_vertices], 0.1)
