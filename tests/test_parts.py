"""Meshes in several connected parts (`jfmaps.mesh.parts`): prepared on the largest part,
the other parts' vertices following their nearest vertex of it (`prepare_shape`)."""

import warnings

import numpy as np
import pytest
from conftest import grid

import jfmaps
from jfmaps import MatchConfig, normalize_mesh
from jfmaps.matching import prepare_shape
from jfmaps.mesh.parts import largest_part
from jfmaps.mesh.record import make_mesh

SMALL = dict(k=10, k_descr=20, n_descr=20, subsample=2, candidates=(), seeds=0, k_final=20, zoomout_step=2)


def bumpy(nx=14, ny=12, amp=0.2, seed=0):
    m = grid(nx, ny, h=1.0 / max(nx, ny))
    v = np.array(m.vertices)
    rng = np.random.default_rng(seed)
    v[:, 2] = amp * np.sin(3 * v[:, 0] + 1) * np.cos(2 * v[:, 1]) + 0.01 * rng.standard_normal(len(v))
    return make_mesh(v, m.faces)


def with_island(mesh, at=(0.5, 0.5), size=0.08, height=0.05, first=False):
    """``mesh`` and a small flat 3 x 3 patch floating ``height`` above the point ``at``:
    the patch's vertices first (``first``) or last."""
    patch = grid(3, 3, h=size / 2)
    pv = np.array(patch.vertices) + [at[0], at[1], height + 0.3]
    if first:
        return make_mesh(np.vstack([pv, mesh.vertices]), np.vstack([patch.faces, mesh.faces + patch.n_vertices]))
    return make_mesh(np.vstack([mesh.vertices, pv]), np.vstack([mesh.faces, patch.faces + mesh.n_vertices]))


def test_a_connected_mesh_has_no_part_to_take():
    assert largest_part(bumpy()) is None


def test_a_cloud_with_repeated_points_is_one_part():
    """A cloud's merged copies lie in no triangle but join their first occurrence (as in
    its geodesics): no part to take, so the cloud is prepared as before."""
    from jfmaps.mesh.cloud import copies_of, point_cloud

    x = np.random.default_rng(0).standard_normal((300, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cloud = point_cloud(np.vstack([x, x[:3]]))
    assert copies_of(cloud)[0].tolist() == [300, 301, 302]
    assert largest_part(cloud) is None


def test_the_largest_part_is_the_largest_by_area():
    """A fine small patch (more vertices) loses to a coarse large one; every vertex of
    the small one follows the large one's vertex nearest in space."""
    big = grid(3, 3, h=1.0)  # 9 vertices, area 4
    fine = grid(6, 6, h=0.1)  # 36 vertices, area 0.25
    fv = np.array(fine.vertices) + [5.0, 0.0, 0.0]
    two = make_mesh(np.vstack([fv, big.vertices]), np.vstack([fine.faces, big.faces + fine.n_vertices]))
    part = largest_part(two)
    assert part.count == 2 and part.mesh.n_vertices == 9
    np.testing.assert_array_equal(part.vertices, np.arange(36, 45))
    np.testing.assert_allclose(part.mesh.vertices, big.vertices)
    np.testing.assert_array_equal(part.mesh.faces, big.faces)
    assert part.share == pytest.approx(4 / 4.25)
    np.testing.assert_array_equal(part.nearest[36:], np.arange(9))
    want = np.argmin(np.linalg.norm(fv[:, None] - np.asarray(big.vertices)[None], axis=2), axis=1)
    np.testing.assert_array_equal(part.nearest[:36], want)


def test_a_shape_with_an_island_is_prepared_on_its_largest_part():
    """On the largest part's vertices the basis, the samples and the orientation faces are
    those of the part prepared alone; the island's vertices copy their nearest vertex's
    rows with zero mass; ``parts="all"`` keeps the island (and its zero eigenvalue)."""
    main = bumpy()
    mesh = with_island(main, first=True)
    cfg = MatchConfig.from_flat(**SMALL)
    shape, alone = prepare_shape(mesh, cfg), prepare_shape(main, cfg)
    n_island = mesh.n_vertices - main.n_vertices
    real = np.arange(n_island, mesh.n_vertices)
    b, a = shape.basis, alone.basis
    np.testing.assert_allclose(np.asarray(b.evals), np.asarray(a.evals), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(b.evecs)[real], np.asarray(a.evecs), atol=1e-8)
    np.testing.assert_allclose(np.asarray(b.mass)[real], np.asarray(a.mass), rtol=1e-12)
    assert np.all(np.asarray(b.mass)[:n_island] == 0)
    part = largest_part(normalize_mesh(mesh, center=False))
    np.testing.assert_array_equal(np.asarray(b.evecs)[:n_island], np.asarray(b.evecs)[real[part.nearest[:n_island]]])
    screened = MatchConfig.from_flat(**{k: v for k, v in SMALL.items() if k not in ("candidates", "seeds")})
    with_samples, alone_samples = prepare_shape(mesh, screened), prepare_shape(main, screened)
    np.testing.assert_array_equal(np.asarray(with_samples.screen), np.asarray(alone_samples.screen) + n_island)
    np.testing.assert_array_equal(np.asarray(shape.geom.faces), np.asarray(alone.geom.faces) + n_island)

    # learned descriptors too: on the part, the island's vertices copying their nearest's
    import jax

    from jfmaps.features import FeatureModel, FeatureSettings, init_diffusionnet

    settings = FeatureSettings(input="wks", n_input=8, k_diffusion=16, k=8, c_out=4, width=8, blocks=1, samples=50)
    params = init_diffusionnet(jax.random.key(0), c_in=8, c_out=4, width=8, blocks=1)
    model = FeatureModel(params=params, settings=settings, training={})
    learned, learned_alone = (np.asarray(prepare_shape(m, cfg, features=model).features) for m in (mesh, main))
    np.testing.assert_allclose(learned[real], learned_alone, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(learned[:n_island], learned[real[part.nearest[:n_island]]])

    every = prepare_shape(mesh, cfg.replace(parts="all"))
    assert np.all(np.asarray(every.basis.mass) > 0)
    assert np.asarray(every.basis.evals)[1] < 1e-8 < np.asarray(b.evals)[1]


def test_matching_a_shape_with_islands_follows_its_largest_part():
    """Islands on the target: its main vertices map as the main part alone does, the
    island's where their nearest main vertex does. An island on the source: no vertex maps
    onto it."""
    m1, m2 = bumpy(amp=0.2), bumpy(amp=0.25, seed=1)
    island2 = with_island(m2, at=(0.2, 0.7))
    island1 = with_island(m1, at=(0.6, 0.3), first=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        alone = jfmaps.match(m1, m2, **SMALL).p2p_21
        got = jfmaps.match(m1, island2, **SMALL).p2p_21
        source = jfmaps.match(island1, m2, **SMALL).p2p_21
    n2 = m2.n_vertices
    assert np.mean(got[:n2] == alone) > 0.99
    part = largest_part(normalize_mesh(island2, center=False))
    np.testing.assert_array_equal(got[n2:], got[part.nearest[n2:]])
    n_island = island1.n_vertices - m1.n_vertices
    assert source.min() >= n_island
    assert np.mean(source - n_island == alone) > 0.99
