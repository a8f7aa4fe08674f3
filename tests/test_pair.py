"""The pure per-pair program: prepare_shape / match_pair, traced weights,
padding, vmap, the recipe records and their flat names."""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import icosphere, without_x64

from jfmaps import (
    DEFAULT_WEIGHTS,
    FmapWeights,
    MatchConfig,
    Shape,
    WksParams,
    compute_descriptors,
    match,
    match_pair,
    normalize_mesh,
    pad_shape,
    prepare_shape,
    wks_default_params,
)
from jfmaps.matching import PairPlan
from jfmaps.matching.config import FLAT_NAMES, ZoomOut
from jfmaps.matching.shape import prepare_pair
from jfmaps.mesh.record import make_mesh
from jfmaps.spectral.basis import Basis

# small recipes: 4 WKS (no compression), exact dense solves (k^2 <= 1024)
GRAD_CFG = MatchConfig.from_flat(
    k=12, k_descr=30, n_descr=20, subsample=5, refine="none", orient="preserve", compress=False, candidates=()
)
PAD_CFG = MatchConfig.from_flat(k=16, k_descr=30, n_descr=20, subsample=5, refine="zoomout", k_final=30, zoomout_step=7)


@pytest.fixture(scope="module")
def grad_shapes(sample_pair):
    return tuple(prepare_shape(m, GRAD_CFG) for m in (sample_pair.mesh1, sample_pair.mesh2))


@pytest.fixture(scope="module")
def pad_shapes(sample_pair):
    return tuple(
        prepare_shape(m, PAD_CFG, plan=PairPlan(method="exact", samples=400))
        for m in (sample_pair.mesh1, sample_pair.mesh2)
    )


@pytest.mark.slow
def test_match_is_prepare_plus_match_pair(sample_pair, pad_shapes):
    """`match` is the two halves: the same map from the same shapes."""
    res = match(sample_pair.mesh1, sample_pair.mesh2, PAD_CFG, zoomout_subsample=400)
    out = match_pair(*pad_shapes, PAD_CFG, DEFAULT_WEIGHTS)
    np.testing.assert_array_equal(res.p2p_21, np.asarray(out.p2p_21))
    np.testing.assert_allclose(res.C_12, np.asarray(out.C_12), atol=1e-12)
    assert res.C_12.shape == (30, 30) and out.C_fit.shape == (16, 16)
    # two fits, 64 slots of sign seeds (16 on these near-isometric shapes, then the same
    # screened with ZoomOut's coarse step, three times: the far pairs' coarse slots) and 2
    # repaired starts, screened up to k_final
    assert out.scores.C_12.shape == (2 + 64 + 2, 30, 30)
    assert np.all(np.isfinite(np.asarray(out.scores.defect)[18:34]))


@pytest.mark.slow
def test_the_program_names_its_stages_for_profilers(sample_pair):
    """Each stage of the default program runs under a named scope ``stage:NAME``, which the
    lowered module carries in its locations (and a profile's operations in their names)."""
    s1, s2, cfg = prepare_pair(sample_pair.mesh1, sample_pair.mesh2, MatchConfig())
    text = match_pair.trace(s1, s2, cfg, DEFAULT_WEIGHTS, None, False).lower().as_text(debug_info=True)
    stages = ("problem", "fits", "screening", "repairs", "choice", "finalists", "finish", "point_map")
    assert all(f"stage:{name}/" in text for name in stages), [n for n in stages if f"stage:{n}/" not in text]


@pytest.mark.slow
def test_pairs_of_similar_sizes_share_one_program(sample_pair, tmp_path):
    """`match` pads a pair to `padded_size`: a pair of other vertex and face counts in the
    same size step reads back the program the first one exported, and its map is that of
    its unpadded shapes."""
    from jfmaps.matching.shape import padded_size
    from jfmaps.mesh.perturb import cut_holes

    m1, m2 = sample_pair.mesh1, sample_pair.mesh2
    extent = [float(np.ptp(np.asarray(m.vertices), axis=0).max()) for m in (m1, m2)]
    small = [cut_holes(m, [0], 0.1 * e).mesh for m, e in zip((m1, m2), extent)]  # (some 30 vertices fewer)
    n, f = max(m.n_vertices for m in small), max(m.faces.shape[0] for m in small)
    assert n < m1.n_vertices and padded_size(n) == padded_size(m1.n_vertices)
    assert f < m1.faces.shape[0] and padded_size(f) == padded_size(m1.faces.shape[0])
    from jfmaps.matching import exported

    match(m1, m2, PAD_CFG, zoomout_subsample=400, program_cache=tmp_path)
    exported._PROGRAMS.clear()  # (read back from the folder, as a later process does)
    res = match(*small, PAD_CFG, zoomout_subsample=400, program_cache=tmp_path)
    assert len(list(tmp_path.glob(f"match-*{exported.SUFFIX}"))) == 1  # (beside it, hint files)
    s1, s2, cfg = prepare_pair(*small, PAD_CFG.replace(zoomout_subsample=400))
    np.testing.assert_array_equal(res.p2p_21, np.asarray(match_pair(s1, s2, cfg, DEFAULT_WEIGHTS).p2p_21))


@pytest.mark.slow
def test_grad_through_match_pair_matches_finite_differences(grad_shapes):
    """d loss / d weights through descriptors, operators and the exact solve (implicit
    differentiation) equals central differences, per-descriptor weights included."""
    s1, s2 = grad_shapes
    target = jnp.eye(12)

    def loss(w):
        return jnp.sum((match_pair(s1, s2, GRAD_CFG, w).C_fit - target) ** 2)

    w0 = FmapWeights(
        desc=jnp.array([1.0, 0.5, 2.0, 1.0]),
        lap=jnp.asarray(1e-3),
        comm=jnp.array([1.0, 0.3, 0.7, 1.5]),
        orient=jnp.asarray(1e-3),
    )
    g = jax.grad(loss)(w0)
    for name, index, h in (("desc", 1, 1e-5), ("comm", 2, 1e-5), ("lap", None, 1e-7), ("orient", None, 1e-5)):
        base = getattr(w0, name)

        def bumped(delta, base=base, name=name, index=index):
            value = base + delta if index is None else base.at[index].add(delta)
            return loss(FmapWeights(**{**w0.__dict__, name: value}))

        fd = (bumped(h) - bumped(-h)) / (2 * h)
        an = getattr(g, name) if index is None else getattr(g, name)[index]
        np.testing.assert_allclose(float(an), float(fd), rtol=2e-4, atol=1e-9)


@pytest.mark.slow
def test_wks_scales_in_the_weights_reach_the_descriptors(grad_shapes):
    """``FmapWeights.wks`` at the automatic scales gives the map of no scales; its
    gradient through descriptors, operators and the solve equals central differences."""
    s1, s2 = grad_shapes
    default = wks_default_params(20, 5)
    w0 = FmapWeights(desc=1.0, lap=1e-3, comm=1.0, orient=1e-3)
    ref, out = (match_pair(s1, s2, GRAD_CFG, FmapWeights(**{**w0.__dict__, "wks": wks})) for wks in (None, default))
    np.testing.assert_allclose(np.asarray(out.C_fit), np.asarray(ref.C_fit), atol=1e-10)
    np.testing.assert_array_equal(np.asarray(out.p2p_21), np.asarray(ref.p2p_21))
    target = jnp.eye(12)

    def loss(positions, log_sigma):
        w = FmapWeights(**{**w0.__dict__, "wks": WksParams(positions, log_sigma)})
        return jnp.sum((match_pair(s1, s2, GRAD_CFG, w).C_fit - target) ** 2)

    t, ls = jnp.asarray(default.positions) + jnp.array([0.01, -0.02, 0.0, 0.03]), jnp.asarray(0.2)
    g_t, g_s = jax.grad(loss, argnums=(0, 1))(t, ls)
    h = 1e-6
    for i in (0, 2):
        dt = jnp.zeros(4).at[i].set(h)
        np.testing.assert_allclose(
            float(g_t[i]), float((loss(t + dt, ls) - loss(t - dt, ls)) / (2 * h)), rtol=2e-4, atol=1e-8
        )
    np.testing.assert_allclose(float(g_s), float((loss(t, ls + h) - loss(t, ls - h)) / (2 * h)), rtol=2e-4, atol=1e-8)
    assert float(jnp.abs(g_s)) > 1e-6


def test_changing_a_weight_does_not_recompile(grad_shapes):
    s1, s2 = grad_shapes
    match_pair(*grad_shapes, GRAD_CFG, FmapWeights(comm=0.5))
    compiled = match_pair._cache_size()
    maps = [match_pair(s1, s2, GRAD_CFG, FmapWeights(comm=c, orient=o)).C_fit for c, o in ((0.1, 0.0), (2.0, 1e-2))]
    assert match_pair._cache_size() == compiled
    assert not np.allclose(maps[0], maps[1])  # the weights do reach the solve


@pytest.mark.slow
def test_padded_equals_unpadded(pad_shapes):
    """Zero mass, zero rows and zero-area faces change nothing: the same map on the real
    vertices (fast ZoomOut on samples included), never a padded source vertex."""
    s1, s2 = pad_shapes
    ref = match_pair(s1, s2, PAD_CFG)
    n1, n2 = s1.n, s2.n
    p1 = pad_shape(s1, n1 + 37, s1.geom.faces.shape[0] + 11)
    p2 = pad_shape(s2, n2 + 5, s2.geom.faces.shape[0] + 3)
    out = match_pair(p1, p2, PAD_CFG)
    np.testing.assert_array_equal(np.asarray(out.p2p_21)[:n2], np.asarray(ref.p2p_21))
    assert int(jnp.max(out.p2p_21)) < n1
    np.testing.assert_allclose(np.asarray(out.C_12), np.asarray(ref.C_12), atol=1e-9)
    np.testing.assert_allclose(np.asarray(out.C_fit), np.asarray(ref.C_fit), atol=1e-9)


@pytest.mark.slow
def test_vmap_over_padded_pairs_equals_single_calls(sample_pair, pad_shapes):
    """Two pairs of different sizes, padded to one size and stacked: vmap(match_pair)
    gives each pair's own map."""
    sphere = icosphere(3)
    rng = np.random.default_rng(0)
    bumpy = make_mesh(sphere.vertices * (1 + 0.05 * rng.standard_normal((sphere.n_vertices, 1))), sphere.faces)
    small = tuple(prepare_shape(m, PAD_CFG, plan=PairPlan(method="exact", samples=400)) for m in (sphere, bumpy))
    pairs = [pad_shapes, small]
    n = max(s.n for p in pairs for s in p)
    m = max(s.geom.faces.shape[0] for p in pairs for s in p)
    padded = [[pad_shape(s, n, m) for s in p] for p in pairs]
    stack = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *padded)  # [shape1s, shape2s] stacked per pair
    weights = FmapWeights(
        desc=jnp.array([1.0, 1.0]),
        lap=jnp.array([1e-3, 1e-3]),
        comm=jnp.array([1.0, 0.5]),
        orient=jnp.array([1e-3, 1e-3]),
    )
    batched = jax.vmap(lambda a, b, w: match_pair(a, b, PAD_CFG, w))(stack[0], stack[1], weights)
    for i, (a, b) in enumerate(pairs):
        w = jax.tree_util.tree_map(lambda x: x[i], weights)
        single = match_pair(a, b, PAD_CFG, w)
        np.testing.assert_array_equal(np.asarray(batched.p2p_21[i, : b.n]), np.asarray(single.p2p_21))
        np.testing.assert_allclose(np.asarray(batched.C_12[i]), np.asarray(single.C_12), atol=1e-9)


def test_float32_bases_are_refused_with_the_remedy(grad_shapes):
    s1, s2 = grad_shapes
    b = s1.basis
    f32 = Shape(
        basis=Basis(
            evecs=b.evecs.astype(jnp.float32), evals=b.evals.astype(jnp.float32), mass=b.mass.astype(jnp.float32)
        ),
        geom=s1.geom,
    )
    with pytest.raises(TypeError, match="jax_enable_x64"):
        match_pair(f32, s2, GRAD_CFG)


@pytest.mark.slow
def test_x64_off_is_a_clear_error_and_import_is_light():
    """Without 64-bit JAX, prepare_shape names the remedy; `import jfmaps` loads none of
    the optional dependencies (matplotlib, plotly, optax)."""
    lines, _ = without_x64(
        "import sys, jfmaps\n"
        "heavy = [m for m in ('matplotlib', 'plotly', 'optax', 'nbformat') if m in sys.modules]\n"
        "assert not heavy, heavy\n",
        ["jfmaps.prepare_shape(jfmaps.load_sample_pair().mesh1)"],
    )
    assert len(lines) == 1 and lines[0].startswith("refused:") and "jax_enable_x64" in lines[0], lines


def test_flat_names_round_trip_and_generate_the_cli_flags():
    from jfmaps.cli.main import build_parser

    cfg = MatchConfig.from_flat(k=40, refine="icp", icp_iters=4, solver="std", mass="voronoi", compress=False)
    assert cfg.fit.orient == "none" and cfg.refine.icp_iters == 4
    assert MatchConfig.from_flat(**cfg.to_flat()) == cfg
    assert cfg.replace(refine="zoomout").refine == ZoomOut()
    help_text = build_parser()._subparsers._group_actions[0].choices["match"].format_help()
    for name in FLAT_NAMES:
        assert "--" + name.replace("_", "-") in help_text


@pytest.mark.slow
def test_screening_keeps_the_best_start_and_refines_it_in_full(sample_pair):
    """ZoomOut from many starts: the screened maps are the fast ZoomOut of each start (the
    fits, then the sign seeds), the selection is `select_candidate` on their scores (the
    coverage of the shortlist's point maps on the ZoomOut samples), and the returned map
    is the full ZoomOut from the chosen screened map's (k, k) block."""
    from jfmaps.matching.convert import fmap_to_p2p
    from jfmaps.matching.program import constant_column, fit_fmap, pair_problem, refine_fmap, screen_starts
    from jfmaps.matching.refine import zoomout_refine
    from jfmaps.matching.select import (
        orientation_score,
        point_map_coverage,
        select_candidate,
        shortlist,
        spectral_defect,
    )
    from jfmaps.spectral.basis import subsample, truncate

    # (no repairs: test_reversed_starts_are_repaired_and_join_the_starts covers them)
    cfg = PAD_CFG.replace(
        seeds=3, screen_samples=150, screen_k=24, candidates=((0.1, 1e-3),), repairs=0, wide_seeds=False
    )
    s1, s2 = (
        prepare_shape(m, cfg, plan=PairPlan(method="exact", samples=400))
        for m in (sample_pair.mesh1, sample_pair.mesh2)
    )
    assert s1.screen.shape == (150,) and cfg.screens and cfg.n_seeds == 4
    out = match_pair(s1, s2, cfg)
    problem = pair_problem(s1, s2, cfg)
    fits = jnp.stack(
        [fit_fmap(problem, FmapWeights(comm=wc, orient=wo), cfg.fit)[0] for wc, wo in ((1.0, 1e-3), (0.1, 1e-3))]
    )
    screened = screen_starts(fits, s1.basis, s2.basis, cfg, s1.screen, s2.screen)
    assert screened.shape == (2 + 4, 24, 24)
    np.testing.assert_allclose(out.scores.C_12, screened, atol=1e-9)
    b1, b2 = truncate(s1.basis, 24), truncate(s2.basis, 24)
    seed = jnp.diag(jnp.asarray([constant_column(s1.basis, s2.basis)[0], 1.0, -1.0]))  # pattern 1: "+-"
    np.testing.assert_allclose(
        screened[3],
        zoomout_refine(seed, b1, b2, k_final=24, step=1, nn_dtype=jnp.float32, sub1=s1.screen, sub2=s2.screen),
        atol=1e-9,
    )
    orient = [float(orientation_score(C, problem.O1, problem.O2)) for C in screened]
    defect = [float(spectral_defect(C, b1.evals, b2.evals)) for C in screened]
    short = np.asarray(shortlist(jnp.asarray(orient), jnp.asarray(defect), cfg.shortlist)[0])
    coverage = np.full(len(orient), np.nan)
    c1, c2 = subsample(s1.basis, s1.samples), subsample(s2.basis, s2.samples)
    for i in short:
        coverage[i] = float(point_map_coverage(fmap_to_p2p(screened[i], c1, c2, nn_dtype=jnp.float32), c1.mass))
    np.testing.assert_allclose(out.scores.coverage, coverage, atol=1e-12)
    assert np.isnan(coverage).sum() == len(orient) - cfg.shortlist
    chosen = int(select_candidate(jnp.asarray(orient), jnp.asarray(defect), jnp.asarray(coverage)))
    assert int(out.scores.chosen) == chosen
    np.testing.assert_allclose(
        out.C_12, refine_fmap(screened[chosen][:16, :16], s1.basis, s2.basis, cfg, s1.samples, s2.samples), atol=1e-9
    )
    np.testing.assert_allclose(out.C_fit, fits[chosen if chosen < 2 else 0], atol=1e-9)


@pytest.mark.slow
def test_finalists_are_refined_on_the_final_samples_and_compared_by_coverage(sample_pair):
    """With finalists: the two shortlisted starts of largest screened coverage are each
    ZoomOut-ed from their screened maps to k_final on the final samples, the one whose
    point map there covers more is kept, and its map is finished by the last
    ``finish_steps`` steps of the final ZoomOut (all of them: refined as without finalists;
    none: the finalist's map as it is)."""
    from jfmaps.matching.convert import fmap_to_p2p
    from jfmaps.matching.program import refine_fmap
    from jfmaps.matching.select import point_map_coverage, ranked_by_coverage, spectral_defect
    from jfmaps.spectral.basis import subsample
    from jfmaps.spectral.curvature import CLIP_PERCENTILES, mean_curvature

    cfg = PAD_CFG.replace(seeds=3, screen_samples=150, screen_k=24, repairs=0, finalists=2, finish_steps=1)
    s1, s2 = (
        prepare_shape(m, cfg, plan=PairPlan(method="exact", samples=400, finals=300))
        for m in (sample_pair.mesh1, sample_pair.mesh2)
    )
    assert cfg.compares_finalists and s1.finals.shape == (300,)
    np.testing.assert_array_equal(s1.finals[:150], s1.screen)  # prefixes of one farthest-point sequence
    out = match_pair(s1, s2, cfg)
    sc = out.scores
    idx, _ = ranked_by_coverage(sc.orientation, sc.defect, sc.coverage, 2)
    f1, f2 = subsample(s1.basis, s1.finals), subsample(s2.basis, s2.finals)
    final, defect, refined = {}, {}, {}
    k = cfg.k_out
    for i in np.asarray(idx):
        C = refined[int(i)] = refine_fmap(sc.C_12[i], s1.basis, s2.basis, cfg, s1.finals, s2.finals)
        assert C.shape == (k, k)
        final[int(i)] = float(point_map_coverage(fmap_to_p2p(C, f1, f2, nn_dtype=jnp.float32), f1.mass))
        defect[int(i)] = float(spectral_defect(C, s1.basis.evals[:k], s2.basis.evals[:k]))
    fc, fd = np.asarray(sc.final_coverage), np.asarray(sc.final_defect)
    assert sorted(np.flatnonzero(~np.isnan(fc)).tolist()) == sorted(final)
    for i, c in final.items():
        assert fc[i] == pytest.approx(c, abs=1e-12) and fd[i] == pytest.approx(defect[i], rel=1e-9)
    # the coverage less finalist_defect times the defect decides, near ties broken by the
    # residuals of the fine signals (a NumPy reference of each step)
    assert cfg.finalist_defect > 0 and cfg.breaks_ties
    unit = [normalize_mesh(m, center=False) for m in (sample_pair.mesh1, sample_pair.mesh2)]
    signals = []
    for shape, m, fin in ((s1, unit[0], s1.finals), (s2, unit[1], s2.finals)):
        h = mean_curvature(m, CLIP_PERCENTILES)
        np.testing.assert_allclose(shape.curvature, h, rtol=1e-12)
        E, M = np.asarray(shape.basis.evecs), np.asarray(shape.basis.mass)
        wks = np.asarray(compute_descriptors(shape.basis, "wks", 100))[:, 75:]
        signals.append(((E @ (E.T @ (M * h)))[fin], wks[fin]))
    (h1, w1), (h2, w2) = signals
    residual = {}
    for i, C in refined.items():
        p = np.asarray(fmap_to_p2p(C, f1, f2, nn_dtype=jnp.float32))
        rh = np.mean((h1[p] - h2) ** 2) / np.mean(h2**2)
        rw = np.mean(np.sum((w1[p] - w2) ** 2, 1)) / np.mean(np.sum(w2**2, 1))
        residual[i] = rh * rw
        assert float(sc.final_residual[i]) == pytest.approx(residual[i], rel=1e-6)
    score = {i: final[i] - cfg.finalist_defect * defect[i] for i in final}
    best = max(final, key=lambda i: (score[i], -list(final).index(i)))
    ev1, ev2 = np.asarray(s1.basis.evals)[1:51], np.asarray(s2.basis.evals)[1:51]
    near = np.mean(np.abs(np.log(ev2 / ev1))) < cfg.isometry_gap
    close = [i for i in final if near and score[i] >= score[best] - cfg.finalist_margin]
    better = [i for i in close if residual[i] < cfg.finalist_residual * residual[best]]
    chosen = min(better, key=lambda i: residual[i]) if better else best
    assert int(sc.chosen) == chosen
    assert int(match_pair(s1, s2, cfg.replace(finalist_residual=0.0)).scores.chosen) == best
    # the last step (30 - 7 = 23 -> 30) on ZoomOut's own samples, from the finalist's map
    assert cfg.finish_size == 23
    C_kept = refined[chosen]
    np.testing.assert_allclose(
        out.C_12, refine_fmap(C_kept[:23, :23], s1.basis, s2.basis, cfg, s1.samples, s2.samples), atol=1e-9
    )
    # no finishing steps: the finalist's map; all of them: the whole ZoomOut from the (k, k) block
    np.testing.assert_allclose(match_pair(s1, s2, cfg.replace(finish_steps=0)).C_12, C_kept, atol=1e-9)
    whole = match_pair(s1, s2, cfg.replace(finish_steps=2))
    assert cfg.replace(finish_steps=2).finish_size == 16 and int(whole.scores.chosen) == chosen
    np.testing.assert_allclose(
        whole.C_12, refine_fmap(sc.C_12[chosen][:16, :16], s1.basis, s2.basis, cfg, s1.samples, s2.samples), atol=1e-9
    )
    # one finalist: the screened coverage decides, no final coverage
    single = match_pair(s1, s2, cfg.replace(finalists=1))
    assert int(single.scores.chosen) == int(idx[0]) and bool(np.all(np.isnan(single.scores.final_coverage)))


@pytest.mark.slow
def test_the_start_of_most_consensus_joins_the_finalists_on_pairs_far_from_an_isometry(sample_pair):
    """Consensus (``consensus_finalists``): on the near-isometric wolves the match is the one
    without it, bit for bit, and every consensus is 0; against the wolf stretched 1.6 times
    along x (far from an isometry) each start's consensus is that of its screened point map
    on the final samples (a NumPy reference), the two starts of most consensus among those
    the orientation filter keeps are finalists, and the kept finalist has the largest
    coverage less the weighted defect."""
    import dataclasses

    from jfmaps.matching.convert import fmap_to_p2p
    from jfmaps.matching.program import pair_is_far
    from jfmaps.matching.select import CONSENSUS_RADIUS, orientation_allowed
    from jfmaps.spectral.basis import subsample, truncate

    cfg = PAD_CFG.replace(seeds=3, screen_samples=150, screen_k=24, repairs=0, finalists=2, consensus_finalists=2)
    off = cfg.replace(consensus_finalists=0)
    assert cfg.nominates_by_consensus and not off.nominates_by_consensus and MatchConfig().consensus_finalists == 1
    plan = PairPlan(method="exact", samples=400, finals=300)
    s1, s2 = (prepare_shape(m, cfg, plan=plan) for m in (sample_pair.mesh1, sample_pair.mesh2))
    assert s1.final_points.shape == (300, 3) and prepare_shape(sample_pair.mesh1, off, plan=plan).final_points is None
    assert not bool(pair_is_far(s1.basis, s2.basis, cfg))
    a = match_pair(s1, s2, cfg)
    b = match_pair(*(dataclasses.replace(s, final_points=None) for s in (s1, s2)), off)
    np.testing.assert_array_equal(a.p2p_21, b.p2p_21)
    np.testing.assert_array_equal(a.C_12, b.C_12)
    for field in ("chosen", "final_coverage", "final_defect", "final_residual"):
        np.testing.assert_array_equal(getattr(a.scores, field), getattr(b.scores, field))
    assert np.all(np.asarray(a.scores.consensus) == 0) and np.all(np.isnan(np.asarray(b.scores.consensus)))
    assert not bool(a.scores.far) and not bool(b.scores.far)

    unit = normalize_mesh(sample_pair.mesh1, center=False)
    v = np.asarray(sample_pair.mesh2.vertices) * np.array([1.6, 1.0, 1.0])
    s3 = prepare_shape(make_mesh(v, sample_pair.mesh2.faces), cfg, plan=plan)
    assert bool(pair_is_far(s1.basis, s3.basis, cfg))
    sc = match_pair(s1, s3, cfg).scores
    assert bool(sc.far)
    t1, t3 = (subsample(truncate(s.basis, 24), s.finals) for s in (s1, s3))
    x = np.asarray(unit.vertices)[np.asarray(s1.finals)]
    np.testing.assert_allclose(s1.final_points, x, rtol=1e-12)
    maps = [x[np.asarray(fmap_to_p2p(C, t1, t3, nn_dtype=jnp.float32))] for C in sc.C_12]
    agree = np.array([[np.mean(np.linalg.norm(p - q, axis=1) < CONSENSUS_RADIUS) for q in maps] for p in maps])
    votes = np.asarray(orientation_allowed(sc.orientation) & jnp.isfinite(sc.defect)).astype(float)
    cons = (agree @ votes - votes) / np.maximum(votes.sum() - votes, 1)
    np.testing.assert_allclose(sc.consensus, cons, atol=1e-12)
    picks = np.argsort(-np.where(votes > 0, cons, -np.inf), kind="stable")[:2]
    fc, fd = np.asarray(sc.final_coverage), np.asarray(sc.final_defect)
    # the finalists are those without the consensus and the two picks
    s1_, s3_ = (dataclasses.replace(s, final_points=None) for s in (s1, s3))
    before = np.flatnonzero(~np.isnan(np.asarray(match_pair(s1_, s3_, off).scores.final_coverage)))
    assert set(np.flatnonzero(~np.isnan(fc))) == set(before) | set(picks.tolist())
    assert np.all(np.isfinite(fc[picks]))
    score = np.where(np.isfinite(fc), fc - cfg.finalist_defect * fd, -np.inf)
    assert score[int(sc.chosen)] == pytest.approx(np.max(score), abs=1e-12)
    with pytest.raises(ValueError, match="final_points"):
        match_pair(dataclasses.replace(s1, final_points=s1.final_points[:10]), s3, cfg)


def test_the_repaired_start_of_smallest_defect_joins_the_finalists(sample_pair):
    """With repairs, `repair_finalists` repaired starts join the ranked finalists: they are
    refined and compared with them, and the one that covers the most on the final samples
    is kept; with none, the ranked finalists alone, as before."""
    from jfmaps.matching.select import ranked_by_coverage, repaired_finalists

    cfg = PAD_CFG.replace(seeds=3, screen_samples=150, screen_k=24, repairs=2, finalists=2, finish_steps=1)
    s1, s2 = (
        prepare_shape(m, cfg, plan=PairPlan(method="exact", samples=400, finals=300))
        for m in (sample_pair.mesh1, sample_pair.mesh2)
    )
    sc = match_pair(s1, s2, cfg).scores
    ranked, _ = ranked_by_coverage(sc.orientation, sc.defect, sc.coverage, 2)
    rep, kept = repaired_finalists(sc.orientation, sc.defect, 2, 1)
    assert bool(kept[0]), "the wolf pair has a repaired start the orientation filter keeps"
    expected = set(np.asarray(ranked).tolist()) | {int(rep[0])}
    fc = np.asarray(sc.final_coverage)
    assert set(np.flatnonzero(np.isfinite(fc)).tolist()) == expected
    assert int(sc.chosen) in expected
    score = fc - cfg.finalist_defect * np.asarray(sc.final_defect)
    plain = match_pair(s1, s2, cfg.replace(finalist_residual=0.0)).scores
    assert score[int(plain.chosen)] == np.nanmax(score)
    # any margin and ratio: the finalist of smallest residual
    loose = match_pair(s1, s2, cfg.replace(finalist_residual=1e6, finalist_margin=1e6)).scores
    res = np.asarray(loose.final_residual)
    assert int(loose.chosen) == int(np.nanargmin(np.where(np.isfinite(fc), res, np.nan)))
    without = match_pair(s1, s2, cfg.replace(repair_finalists=0)).scores
    assert set(np.flatnonzero(~np.isnan(np.asarray(without.final_coverage))).tolist()) == set(
        np.asarray(ranked).tolist()
    )


@pytest.mark.parametrize("method", ["exact", "reduced"])
def test_zoomout_and_screen_samples_are_their_own_farthest_point_draws(sample_pair, method):
    # prepare_shape draws the larger count once and slices both from it (the farthest-point
    # sequence from one start is its own prefix): each must equal its own draw
    from jfmaps import normalize_mesh
    from jfmaps.mesh.sampling import farthest_point_sampling, farthest_samples

    mesh = sample_pair.mesh1
    cfg = PAD_CFG.replace(basis=method, screen_samples=60, seeds=3)
    shape = prepare_shape(mesh, cfg, plan=PairPlan(method=cfg.basis.method_for(mesh.n_vertices), samples=150))
    unit = normalize_mesh(mesh, center=False)
    for got, count in ((shape.samples, 150), (shape.screen, 60)):
        if method == "reduced":
            want = farthest_samples(unit.vertices, unit.area, count)
        else:
            want = farthest_point_sampling(jax.device_put(unit.vertices), count)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


@pytest.mark.slow
def test_reversed_starts_are_repaired_and_join_the_starts(sample_pair):
    """ZoomOut's repairs: the reversed screened starts of smallest defect are fitted again
    toward themselves with the stronger orientation weight (`repair_starts`), screened, and
    appended to the starts with their scores; the selection runs over all of them (the
    coarse seeds in the spare slots are never repaired)."""
    from jfmaps.matching.api import start_labels
    from jfmaps.matching.program import pair_problem, repair_starts, screen_starts, spare_seeds, without_spare
    from jfmaps.matching.select import orientation_allowed, orientation_score, spectral_defect
    from jfmaps.spectral.basis import truncate

    cfg = PAD_CFG.replace(seeds=3, screen_samples=150, screen_k=24, candidates=((0.1, 1e-3),), repairs=2)
    assert cfg.n_repairs == 2 and cfg.replace(repairs=0).n_repairs == 0
    assert cfg.replace(orient="none", seeds=3).n_repairs == 0  # nothing to repair toward
    s1, s2 = (
        prepare_shape(m, cfg, plan=PairPlan(method="exact", samples=400))
        for m in (sample_pair.mesh1, sample_pair.mesh2)
    )
    out = match_pair(s1, s2, cfg)
    plain = match_pair(s1, s2, cfg.replace(repairs=0))
    c = plain.scores.C_12.shape[0]
    assert out.scores.C_12.shape[0] == c + 2
    np.testing.assert_allclose(out.scores.C_12[:c], plain.scores.C_12, atol=1e-12)
    np.testing.assert_allclose(out.scores.defect[:c], plain.scores.defect, atol=1e-12)
    spare = spare_seeds(s1.basis, s2.basis, cfg, 2)
    # (a near pair's spare slots: all but its 4 diagonal seeds, `far_coarse` doubling them)
    assert cfg.coarse_seeds and np.asarray(spare).sum() == cfg.n_seeds - 4 == 12
    orient, defect = (np.asarray(x) for x in without_spare(spare, plain.scores.orientation, plain.scores.defect))
    dropped = ~np.asarray(orientation_allowed(orient)) & np.isfinite(defect)
    source = np.asarray(out.scores.repaired)
    expected = np.argsort(np.where(dropped, defect, np.inf), kind="stable")[:2]
    np.testing.assert_array_equal(source, np.where(dropped[expected], expected, -1))
    problem = pair_problem(s1, s2, cfg)
    valid = source >= 0
    assert valid.any()
    refits = repair_starts(problem, DEFAULT_WEIGHTS, plain.scores.C_12[np.maximum(source, 0)], cfg)
    fixed = screen_starts(refits, s1.basis, s2.basis, cfg, s1.screen, s2.screen, seeds=False)
    np.testing.assert_allclose(out.scores.C_12[c:][valid], fixed[valid], atol=1e-9)
    b1, b2 = truncate(s1.basis, 24), truncate(s2.basis, 24)
    for j in np.flatnonzero(valid):
        assert float(out.scores.orientation[c + j]) == pytest.approx(
            float(orientation_score(fixed[j], problem.O1, problem.O2)), abs=1e-9
        )
        assert float(out.scores.defect[c + j]) == pytest.approx(
            float(spectral_defect(fixed[j], b1.evals, b2.evals)), abs=1e-9
        )
    assert np.isinf(np.asarray(out.scores.defect[c:])[~valid]).all()
    labels = start_labels(cfg, DEFAULT_WEIGHTS, source)
    assert len(labels) == c + 2 and all(x.startswith("repair") for x in labels[c:])


def assert_screened(maps, seeds, picks, shape1, shape2, step: int) -> None:
    """``maps[j]`` is ``seeds[j]`` screened by the fast ZoomOut on the shapes' screening
    samples up to k = 24 in steps of ``step``, for each j of ``picks``."""
    from jfmaps.matching.refine import zoomout_refine
    from jfmaps.spectral.basis import truncate

    b1, b2 = truncate(shape1.basis, 24), truncate(shape2.basis, 24)
    for j in picks:
        np.testing.assert_allclose(
            maps[j],
            zoomout_refine(
                seeds[j], b1, b2, k_final=24, step=step, nn_dtype=jnp.float32, sub1=shape1.screen, sub2=shape2.screen
            ),
            atol=1e-9,
        )


@pytest.mark.slow
def test_wide_seeds_span_one_more_eigenfunction_on_pairs_far_from_an_isometry(sample_pair):
    """Wide seeds (``wide_seeds``): on the near-isometric wolves the match is that of the
    permuted seeds, bit for bit, the spare slots repeat the seeds with infinite defect and
    are never chosen; against the wolf stretched 1.6 times along x (far from an isometry)
    the seeds are the 2^K sign patterns of the first K + 1 eigenfunctions in the order the
    screened fits carry, each screened by the fast ZoomOut, and no slot is spare."""
    from jfmaps.matching.api import start_labels
    from jfmaps.matching.program import constant_column, pair_is_far, spare_seeds
    from jfmaps.matching.refine import seed_permutation, sign_seeds

    cfg = PAD_CFG.replace(
        seeds=4, screen_samples=150, screen_k=24, candidates=((0.1, 1e-3),), repairs=0, wide_seeds=False, coarse_step=0
    )
    wide = cfg.replace(wide_seeds=True)
    assert (cfg.n_seeds, wide.n_seeds) == (8, 16) and wide.widens_seeds
    assert not cfg.replace(permute_seeds=False, wide_seeds=True).widens_seeds
    plan = PairPlan(method="exact", samples=400)
    s1, s2 = (prepare_shape(m, cfg, plan=plan) for m in (sample_pair.mesh1, sample_pair.mesh2))
    assert not bool(pair_is_far(s1.basis, s2.basis, cfg))
    a, b = match_pair(s1, s2, cfg), match_pair(s1, s2, wide)
    np.testing.assert_array_equal(a.p2p_21, b.p2p_21)
    np.testing.assert_array_equal(a.C_12, b.C_12)
    sa, sb = a.scores, b.scores
    assert sb.C_12.shape == (2 + 16, 24, 24)
    np.testing.assert_array_equal(sb.C_12[:10], sa.C_12)
    np.testing.assert_array_equal(sb.C_12[10:], sb.C_12[2:10])
    np.testing.assert_array_equal(np.asarray(sb.defect)[:10], np.asarray(sa.defect))
    assert np.all(np.isinf(np.asarray(sb.defect)[10:])) and int(sb.chosen) == int(sa.chosen) < 10
    np.testing.assert_array_equal(spare_seeds(s1.basis, s2.basis, wide, 2), np.arange(18) >= 10)
    labels = start_labels(wide, DEFAULT_WEIGHTS, far=False)
    assert labels[2:10] == start_labels(cfg, DEFAULT_WEIGHTS)[2:] and labels[10:] == ["seed (spare)"] * 8

    v = np.asarray(sample_pair.mesh2.vertices) * np.array([1.6, 1.0, 1.0])
    s3 = prepare_shape(make_mesh(v, sample_pair.mesh2.faces), cfg, plan=plan)
    assert bool(pair_is_far(s1.basis, s3.basis, cfg))
    far = match_pair(s1, s3, wide).scores
    assert not np.any(np.asarray(spare_seeds(s1.basis, s3.basis, wide, 2)))
    assert np.all(np.isfinite(np.asarray(far.defect)))
    q = seed_permutation(far.C_12[:2], 5)
    seeds = sign_seeds(constant_column(s1.basis, s3.basis)[0], 5) @ jnp.eye(5)[q]
    assert_screened(far.C_12[2:], seeds, (0, 5, 15), s1, s3, step=1)
    labels = start_labels(wide, DEFAULT_WEIGHTS, far=True)
    assert len(labels) == 18 and labels[2] == "seed ++++" and labels[17] == "seed ----"


def test_near_pairs_screen_the_seeds_again_with_a_coarse_step(sample_pair):
    """Coarse seeds (``coarse_step``, under wide seeds): on the near-isometric wolves the
    spare slots hold the diagonal seeds screened with ZoomOut's step ``coarse_step``
    instead of repeats, the other starts, their repairs and the ranked finalists are those
    without them, and the coarse seed of smallest screened defect that the orientation
    filter keeps joins the finalists, its score less ``coarse_margin``; against the wolf
    stretched 1.6 times along x (far from an isometry) the match is the one without them,
    bit for bit."""
    import dataclasses

    from jfmaps.matching.api import start_labels
    from jfmaps.matching.program import compare_finalists, constant_column, spare_seeds
    from jfmaps.matching.refine import sign_seeds
    from jfmaps.matching.select import orientation_allowed

    cfg = PAD_CFG.replace(
        seeds=4, screen_samples=150, screen_k=24, candidates=((0.1, 1e-3),), coarse_step=5, far_coarse=False
    )
    off = cfg.replace(coarse_step=0)
    assert cfg.coarse_seeds and not off.coarse_seeds and MatchConfig().coarse_seeds
    assert not cfg.replace(wide_seeds=False).coarse_seeds and not cfg.replace(finalists=1).coarse_seeds
    plan = PairPlan(method="exact", samples=400, finals=300)
    s1, s2 = (prepare_shape(m, cfg, plan=plan) for m in (sample_pair.mesh1, sample_pair.mesh2))
    a, b = match_pair(s1, s2, cfg).scores, match_pair(s1, s2, off).scores
    n = 2 + cfg.n_seeds
    spare = np.asarray(spare_seeds(s1.basis, s2.basis, cfg, 2))
    assert spare.tolist() == (np.arange(n) >= 10).tolist() and not bool(a.far)
    seeds = sign_seeds(constant_column(s1.basis, s2.basis)[0], 4)
    assert_screened(a.C_12[10:], seeds, (0, 3, 7), s1, s2, step=5)
    # the other starts and their repairs as without
    np.testing.assert_array_equal(a.C_12[:10], b.C_12[:10])
    np.testing.assert_array_equal(a.C_12[n:], b.C_12[n:])
    np.testing.assert_array_equal(a.repaired, b.repaired)
    np.testing.assert_array_equal(np.asarray(a.defect)[:10], np.asarray(b.defect)[:10])
    assert np.all(np.isfinite(np.asarray(a.defect)[10:n])) and np.all(np.isinf(np.asarray(b.defect)[10:n]))
    # the finalists: those without, and perhaps the coarse seed of smallest defect the filter keeps
    among = np.asarray(orientation_allowed(a.orientation) & jnp.isfinite(a.defect)) & np.r_[spare, [False] * 2]
    pick = int(np.argmin(np.where(among, np.asarray(a.defect), np.inf)))
    assert 10 <= pick < n
    spare = np.r_[spare, [False] * 2]
    others = np.asarray(orientation_allowed(a.orientation) & jnp.isfinite(a.defect)) & ~spare
    fa, fb = np.asarray(a.final_coverage), np.asarray(b.final_coverage)
    before = set(np.flatnonzero(~np.isnan(fb)))
    assert np.all(np.asarray(a.consensus) == 0)

    def compare(defect, config):
        return compare_finalists(
            a.C_12,
            a.orientation,
            defect,
            a.coverage,
            s1.basis,
            s2.basis,
            config,
            s1.finals,
            s2.finals,
            s1.curvature,
            s2.curvature,
            s1.final_points,
            jnp.asarray(spare),
        )

    # it joins only when its screened defect is below every other start's the filter keeps
    d = np.asarray(a.defect)
    gate = d[pick] < d[others].min()
    assert set(np.flatnonzero(~np.isnan(fa))) == (before | {pick} if gate else before)
    assert int(compare(a.defect, cfg)[0]) == int(a.chosen)
    lower = d.copy()
    lower[pick] = 0.5 * d[others].min()
    plain = cfg.replace(finalist_residual=0.0)
    for margin in (0.0, plain.coarse_margin, 1.0):
        chosen, fc, fd = (np.asarray(x) for x in compare(jnp.asarray(lower), plain.replace(coarse_margin=margin))[:3])
        assert set(np.flatnonzero(~np.isnan(fc))) == before | {pick} and np.isfinite(fc[pick])
        # its score counts coarse_margin less: kept only when it beats the others by more
        score, ok = np.full(fc.shape, -np.inf), np.isfinite(fc)
        score[ok] = fc[ok] - plain.finalist_defect * fd[ok]
        score[pick] -= margin
        assert score[int(chosen)] == pytest.approx(score.max(), abs=1e-12)
        assert int(chosen) != pick or margin < 1
    raised = d.copy()
    raised[pick] = d[others].min()
    assert set(np.flatnonzero(~np.isnan(np.asarray(compare(jnp.asarray(raised), cfg)[1])))) == before
    labels = start_labels(cfg, DEFAULT_WEIGHTS, far=False)
    assert labels[10:n] == [f"{x} (step 5)" for x in labels[2:10]]

    v = np.asarray(sample_pair.mesh2.vertices) * np.array([1.6, 1.0, 1.0])
    s3 = prepare_shape(make_mesh(v, sample_pair.mesh2.faces), cfg, plan=plan)
    c, d = match_pair(s1, s3, cfg), match_pair(s1, s3, off)
    assert bool(c.scores.far)
    np.testing.assert_array_equal(c.p2p_21, d.p2p_21)
    for field in dataclasses.fields(c.scores):
        np.testing.assert_array_equal(getattr(c.scores, field.name), getattr(d.scores, field.name))


@pytest.mark.slow
def test_far_pairs_screen_their_wide_seeds_again_with_a_coarse_step(sample_pair):
    """Far coarse seeds (``far_coarse``, with coarse seeds): against the wolf stretched 1.6
    times along x (far from an isometry) the wide seeds are screened again with ZoomOut's
    step ``coarse_step`` in slots of their own; the other starts, their repairs, the
    consensus and the ranked finalists are those without, and the coarse seed of smallest
    screened defect that the orientation filter keeps joins the finalists only when that
    defect is below every other start's it keeps. On the near-isometric wolves the match is
    the one without, bit for bit (its coarse seeds repeated in the extra slots)."""
    from jfmaps.matching.api import start_labels
    from jfmaps.matching.program import constant_column, spare_seeds
    from jfmaps.matching.refine import seed_permutation, sign_seeds
    from jfmaps.matching.select import orientation_allowed

    cfg = PAD_CFG.replace(
        seeds=4, screen_samples=150, screen_k=24, candidates=((0.1, 1e-3),), coarse_step=5, far_coarse=False
    )
    fc = cfg.replace(far_coarse=True)
    assert fc.coarse_far and not cfg.coarse_far and not fc.replace(coarse_step=0).coarse_far
    assert (cfg.n_seeds, fc.n_seeds) == (16, 32)
    plan = PairPlan(method="exact", samples=400, finals=300)
    s1, s2 = (prepare_shape(m, cfg, plan=plan) for m in (sample_pair.mesh1, sample_pair.mesh2))
    v = np.asarray(sample_pair.mesh2.vertices) * np.array([1.6, 1.0, 1.0])
    s3 = prepare_shape(make_mesh(v, sample_pair.mesh2.faces), cfg, plan=plan)

    a, b = match_pair(s1, s3, fc).scores, match_pair(s1, s3, cfg).scores
    assert bool(a.far) and a.C_12.shape[0] == 2 + 32 + 2
    spare = np.asarray(spare_seeds(s1.basis, s3.basis, fc, 2))
    assert spare.tolist() == (np.arange(34) >= 18).tolist()
    q = seed_permutation(b.C_12[:2], 5)
    seeds = sign_seeds(constant_column(s1.basis, s3.basis)[0], 5) @ jnp.eye(5)[q]
    assert_screened(a.C_12[18:34], seeds, (0, 7, 15), s1, s3, step=5)
    np.testing.assert_array_equal(a.C_12[:18], b.C_12[:18])
    np.testing.assert_array_equal(a.C_12[34:], b.C_12[18:])  # the repairs
    np.testing.assert_array_equal(a.repaired, b.repaired)
    for x, y in ((a.defect, b.defect), (a.consensus, b.consensus)):
        np.testing.assert_array_equal(np.asarray(x)[:18], np.asarray(y)[:18])
        np.testing.assert_array_equal(np.asarray(x)[34:], np.asarray(y)[18:])
    slots = np.r_[spare, [False] * 2]
    d = np.asarray(a.defect)
    allowed = np.asarray(orientation_allowed(a.orientation)) & np.isfinite(d)
    pick = int(np.argmin(np.where(allowed & slots, d, np.inf)))
    gate = d[pick] < d[allowed & ~slots].min()
    before = {i if i < 18 else i + 16 for i in np.flatnonzero(~np.isnan(np.asarray(b.final_coverage)))}
    assert set(np.flatnonzero(~np.isnan(np.asarray(a.final_coverage)))) == (before | {pick} if gate else before)
    labels = start_labels(fc, DEFAULT_WEIGHTS, far=True)
    assert len(labels) == 34 and labels[18:34] == [f"{x} (step 5)" for x in labels[2:18]]
    assert len(start_labels(cfg, DEFAULT_WEIGHTS, far=True)) == 18  # (no coarse slots on a far pair)

    c, e = match_pair(s1, s2, fc), match_pair(s1, s2, cfg)
    assert not bool(c.scores.far)
    np.testing.assert_array_equal(c.p2p_21, e.p2p_21)
    np.testing.assert_array_equal(c.scores.C_12[:18], e.scores.C_12[:18])
    np.testing.assert_array_equal(c.scores.C_12[18:26], e.scores.C_12[10:18])
    np.testing.assert_array_equal(c.scores.C_12[26:34], e.scores.C_12[10:18])
    labels = start_labels(fc, DEFAULT_WEIGHTS, far=False)
    assert labels[10:18] == [f"{x} (step 5)" for x in labels[2:10]] and labels[18:34] == ["seed (spare)"] * 16


def test_a_static_branch_gives_the_traced_maps(sample_pair):
    """`match_pair` with the host's near / far answer (`host_pair_is_far`, static: only that
    branch is traced) gives the point map and choices of the branch taken in the program
    (``jax.lax.cond``) bit for bit, its maps and scores to round-off (XLA fuses a branch's
    operations differently inside and outside a conditional: 1e-16 seen), on the near
    wolves and against the wolf stretched 1.6 times along x (far); `match_pair_from`,
    what `jfmaps.match` calls, passes it."""
    from jfmaps.matching.exported import match_pair_from
    from jfmaps.matching.program import host_pair_is_far

    cfg = PAD_CFG.replace(seeds=4, screen_samples=150, screen_k=24, candidates=((0.1, 1e-3),), coarse_step=5)
    plan = PairPlan(method="exact", samples=400, finals=300)
    s1, s2 = (prepare_shape(m, cfg, plan=plan) for m in (sample_pair.mesh1, sample_pair.mesh2))
    v = np.asarray(sample_pair.mesh2.vertices) * np.array([1.6, 1.0, 1.0])
    s3 = prepare_shape(make_mesh(v, sample_pair.mesh2.faces), cfg, plan=plan)
    kinds = []
    for target in (s2, s3):
        far = host_pair_is_far(s1.basis, target.basis, cfg)
        traced, static = match_pair(s1, target, cfg), match_pair(s1, target, cfg, far=far)
        assert isinstance(far, bool) and bool(traced.scores.far) == far == bool(static.scores.far)
        for a, b in zip(jax.tree_util.tree_leaves(traced), jax.tree_util.tree_leaves(static)):
            a, b = np.asarray(a), np.asarray(b)
            if np.issubdtype(a.dtype, np.floating):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
            else:
                np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(match_pair_from(None, s1, target, cfg, DEFAULT_WEIGHTS).p2p_21, static.p2p_21)
        kinds.append(far)
    assert kinds == [False, True]
    # a recipe without the branch: no static answer, one program for near and far pairs
    assert host_pair_is_far(s1.basis, s3.basis, cfg.replace(wide_seeds=False, consensus_finalists=0)) is None


COMPILES = """
import logging, sys
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_log_compiles", True)
names = []
class Compiles(logging.Handler):
    def emit(self, record):
        if record.getMessage().startswith("Compiling "):
            names.append(record.getMessage().split()[1])
logging.getLogger("jax").addHandler(Compiles())
import jfmaps
pair = jfmaps.load_sample_pair()
cfg = jfmaps.MatchConfig.from_flat(k=10, k_final=20, seeds=2, screen_samples=100, screen_k=12)
jfmaps.match(pair.mesh1, pair.mesh2, cfg)
print(" ".join(names))
"""


@pytest.mark.slow
def test_a_match_compiles_only_its_programs():
    """A match in a fresh process compiles the farthest-point sampling and its program,
    nothing else: the host steps (samples, the near / far answer, the start labels, the
    checks) stay in NumPy, where each eager jax.numpy operation would compile (and, warm,
    load from the persistent cache) a program of its own."""
    out = subprocess.run([sys.executable, "-c", COMPILES], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["jit(farthest_point_sampling)", "jit(match_pair)"], out.stdout
