import jax.numpy as jnp
import numpy as np
import pytest

from jfmaps import MatchConfig, ZoomOut, geodesic_errors
from jfmaps.matching.api import match


@pytest.mark.slow
def test_match_sample_pair(sample_pair):
    res = match(sample_pair.mesh1, sample_pair.mesh2, k=30, refine="none")
    assert res.p2p_21.shape == (4344,) and res.C_12.shape == (30, 30)
    err = geodesic_errors(sample_pair.mesh1, res.p2p_21, sample_pair.gt)
    assert err.mean < 0.05 and not err.flipped  # measured 0.038 with these settings


@pytest.mark.slow
def test_default_recipe_sample_pair(sample_pair):
    res = match(sample_pair.mesh1, sample_pair.mesh2)  # comm + orientation, ZoomOut 30 -> 100
    assert res.C_12.shape == (100, 100)
    err = geodesic_errors(sample_pair.mesh1, res.p2p_21, sample_pair.gt)
    assert err.mean < 0.01 and not err.flipped  # measured 0.0022
    assert set(res.timings) == {"basis_s", "match_s", "total_s"}


@pytest.mark.parametrize(
    "kw, match_",
    [
        ({"k": 0}, "k must be an integer >= 1"),
        ({"descriptor": "shot"}, "descriptor"),
        ({"mask": "x"}, "mask"),
        ({"solver": "x"}, "solver"),
        ({"orient": "x"}, "orient"),
        ({"solver": "std", "orient": "preserve"}, "needs solver"),
        ({"refine": "x"}, "refine"),
        ({"refine": "zoomout", "k": 50, "k_final": 40}, "k_final"),
        ({"search": "float16"}, "search"),
        ({"zoomout_subsample": -1}, "zoomout_subsample"),
        ({"zoomout_subsample": True}, "zoomout_subsample"),
        ({"refine": "icp", "k_final": 60}, "belongs to refine"),
        ({"kk": 3}, "unknown recipe settings"),
    ],
)
def test_bad_settings(kw, match_):
    with pytest.raises(ValueError, match=match_):
        MatchConfig.from_flat(**kw)


@pytest.mark.parametrize(
    "kw", [{"w_desc": -1.0}, {"w_comm": float("nan")}, {"w_desc": 0.0, "w_lap": 0.0, "w_comm": 0.0}]
)
def test_bad_weights(sample_pair, kw):
    with pytest.raises(ValueError, match="weight"):
        match(sample_pair.mesh1, sample_pair.mesh2, **kw)


@pytest.mark.slow
def test_icp_refine_in_pipeline(sample_pair):
    res = match(sample_pair.mesh1, sample_pair.mesh2, k=30, refine="icp", icp_iters=5)
    np.testing.assert_allclose(res.C_12.T @ res.C_12, np.eye(30), atol=1e-8)
    assert bool(res.info.converged)


@pytest.mark.slow
def test_zoomout_in_pipeline(sample_pair):
    res = match(sample_pair.mesh1, sample_pair.mesh2, k=20, refine="zoomout", k_final=60, zoomout_step=10)
    assert res.C_12.shape == (60, 60) and res.basis1.k >= 60
    err = geodesic_errors(sample_pair.mesh1, res.p2p_21, sample_pair.gt)
    base = geodesic_errors(
        sample_pair.mesh1,
        match(sample_pair.mesh1, sample_pair.mesh2, k=20, refine="none").p2p_21,
        sample_pair.gt,
    )
    assert err.mean < base.mean


@pytest.mark.slow
def test_fast_zoomout_in_pipeline(sample_pair):
    res = match(sample_pair.mesh1, sample_pair.mesh2, zoomout_subsample=1500)
    err = geodesic_errors(sample_pair.mesh1, res.p2p_21, sample_pair.gt)
    assert res.p2p_21.shape == (4344,) and err.mean < 0.01 and not err.flipped


@pytest.mark.slow
def test_intrinsic_delaunay_recipe(sample_pair):
    res = match(sample_pair.mesh1, sample_pair.mesh2, triangulation="intrinsic_delaunay")
    err = geodesic_errors(sample_pair.mesh1, res.p2p_21, sample_pair.gt)
    assert err.mean < 0.01 and not err.flipped


def test_zoomout_samples_by_size():
    from jfmaps.matching.config import FAST_ZOOMOUT_SAMPLES, FULL_ZOOMOUT_MAX_VERTICES

    big = FULL_ZOOMOUT_MAX_VERTICES + 1
    assert ZoomOut().samples_for(5000, FULL_ZOOMOUT_MAX_VERTICES) == 0
    assert ZoomOut().samples_for(5000, big) == FAST_ZOOMOUT_SAMPLES
    assert (
        ZoomOut(zoomout_subsample=0).samples_for(big, big) == 0
        and ZoomOut(zoomout_subsample=300).samples_for(10, 10) == 300
    )


@pytest.mark.slow
def test_float32_search_matches_float64(sample_pair):
    # the same candidate (shortlist=1: by the defect; the coverages of the two weight
    # candidates here tie to 1e-4, and the search's precision decides between them)
    kw = dict(k=20, refine="icp", icp_iters=3, orient="none", shortlist=1)
    r32 = match(sample_pair.mesh1, sample_pair.mesh2, **kw)
    r64 = match(sample_pair.mesh1, sample_pair.mesh2, search="float64", **kw)
    e32, e64 = (geodesic_errors(sample_pair.mesh1, r.p2p_21, sample_pair.gt).mean for r in (r32, r64))
    assert np.mean(r32.p2p_21 == r64.p2p_21) > 0.95  # measured 0.990 (ICP compounds near-ties)
    assert abs(e32 - e64) < 0.05 * e64
    # with the coverage's choice the maps may differ, their errors not
    kw.pop("shortlist")
    e32, e64 = (
        geodesic_errors(
            sample_pair.mesh1, match(sample_pair.mesh1, sample_pair.mesh2, search=s, **kw).p2p_21, sample_pair.gt
        ).mean
        for s in ("float32", "float64")
    )
    assert abs(e32 - e64) < 0.05 * e64


def test_k_too_large(sample_pair):
    from conftest import icosphere

    m = icosphere(1)
    with pytest.raises(ValueError, match="needs 100 eigenpairs .* only 42 vertices"):
        match(m, m, k=50)


def test_single_triangle_is_refused_with_the_remedy():
    from jfmaps.mesh.record import make_mesh

    tri = make_mesh(np.eye(3), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="only 3 vertices; lower them to at most 3"):
        match(tri, tri)


@pytest.mark.slow
@pytest.mark.parametrize("scale", [1e-8, 1e8])
def test_tiny_and_huge_coordinates_give_the_same_map(sample_pair, scale):
    """Meshes are scaled to unit area first: the map does not depend on the units."""
    from jfmaps.mesh.record import make_mesh

    kw = dict(k=20, refine="none", orient="none")
    ref = match(sample_pair.mesh1, sample_pair.mesh2, **kw).p2p_21
    scaled = [make_mesh(m.vertices * scale, m.faces) for m in (sample_pair.mesh1, sample_pair.mesh2)]
    assert np.mean(match(*scaled, **kw).p2p_21 == ref) > 0.999


@pytest.mark.slow
def test_landmarks_feed_descriptors(sample_pair):
    lm = np.array([[0, 0], [1000, 1000], [2000, 2000], [3000, 3000]])
    res = match(sample_pair.mesh1, sample_pair.mesh2, k=20, refine="none", orient="none", landmarks=lm)
    base = match(sample_pair.mesh1, sample_pair.mesh2, k=20, refine="none", orient="none")
    e_lm = geodesic_errors(sample_pair.mesh1, res.p2p_21, sample_pair.gt).mean
    e_0 = geodesic_errors(sample_pair.mesh1, base.p2p_21, sample_pair.gt).mean
    assert e_lm < e_0


@pytest.mark.parametrize(
    "lm, msg",
    [
        (np.array([[0, 5000]]), "target vertex 5000"),
        (np.array([0, 1, 2]), "(L, 2)"),
        (np.array([[-1, 0]]), "source vertex -1"),
        (np.zeros((0, 2), int), "(L, 2)"),
    ],
)
def test_bad_landmarks(sample_pair, lm, msg):
    with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        match(sample_pair.mesh1, sample_pair.mesh2, k=20, landmarks=lm)


def test_non_finite_stage_output_is_refused(sample_pair, monkeypatch):
    import jfmaps.matching.program as pair

    # a recipe no other test compiles, so that the patched descriptors are traced
    monkeypatch.setattr(pair, "compute_descriptors", lambda b, *a, **kw: jnp.full((b.n, 3), jnp.nan))
    with pytest.raises(RuntimeError, match="non-finite entries|did not converge"):
        match(sample_pair.mesh1, sample_pair.mesh2, k=19, refine="none", orient="none", candidates=())


@pytest.mark.slow
def test_weight_candidates_equal_their_single_runs(sample_pair):
    """The vmapped fit and refinement of two weight candidates give each candidate's own
    map (vmap == loop); the selection keeps one and reports both scores."""
    m1, m2 = sample_pair.mesh1, sample_pair.mesh2
    cands = ((0.1, 1e-2),)
    res = match(m1, m2, refine="none", candidates=cands)
    sel = res.selection
    assert sel["starts"] == ["w_comm=1 w_orient=0.001", "w_comm=0.1 w_orient=0.01"]
    assert sel["C_12"].shape == (2, 30, 30) and len(sel["orientation"]) == len(sel["defect"]) == 2
    for i, (wc, wo) in enumerate([(1.0, 1e-3), (0.1, 1e-2)]):
        single = match(m1, m2, refine="none", candidates=(), w_comm=wc, w_orient=wo)
        np.testing.assert_allclose(sel["C_12"][i], single.C_12, atol=1e-8)
    np.testing.assert_allclose(res.C_12, sel["C_12"][sel["chosen"]])
    assert match(m1, m2, refine="none", candidates=()).selection is None


@pytest.mark.slow
def test_per_descriptor_weights_with_sign_seeds(sample_pair):
    # learned (per-descriptor) weights with ZoomOut's sign seeds: the screening runs and
    # labels the fit (a float() of the weight arrays used to raise here)
    import dataclasses

    from jfmaps import DEFAULT_WEIGHTS

    cfg = MatchConfig.from_flat(
        k=20, k_descr=30, n_descr=20, subsample=5, compress=False, candidates=(), k_final=30, zoomout_step=5, seeds=3
    )
    p = cfg.descriptors.count
    w = dataclasses.replace(DEFAULT_WEIGHTS, desc=np.linspace(0.5, 1.5, p), comm=np.linspace(1.5, 0.5, p))
    res = match(sample_pair.mesh1, sample_pair.mesh2, config=cfg, weights=w)
    starts = res.selection["starts"]
    # the fit, 4 seeds and the same with ZoomOut's coarse step (near-isometric shapes, wide
    # seeds), the 8 slots of a far pair's coarse seeds, 2 repairs
    assert starts[0] == "w_comm=per-descriptor w_orient=0.001" and len(starts) == 1 + 16 + 2
    assert starts[5:9] == [f"{x} (step 5)" for x in starts[1:5]] and starts[9:17] == ["seed (spare)"] * 8
    assert starts[1].startswith("seed ")
