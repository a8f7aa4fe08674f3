"""The ground-truth-free scores of jfmaps.matching.select: the orientation score tells a map from
its left-right mirror, and the selection keeps the unflipped one."""

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import icosphere

from jfmaps import compute_basis, compute_descriptors, normalize_mesh, p2p_to_fmap
from jfmaps.fmap import orientation_operators
from jfmaps.fmap.geometry import compute_face_geometry
from jfmaps.matching.select import (
    SWAP_THRESHOLD,
    orientation_score,
    point_map_coverage,
    residual_tiebreak,
    select_candidate,
    shortlist,
    signal_residual,
    spectral_defect,
    spectral_gap,
)
from jfmaps.mesh.record import make_mesh
from jfmaps.spectral.basis import truncate


def _scores(mesh1, mesh2, maps, k=30):
    """Orientation score and spectral defect of the functional maps (k, k) of point maps
    p2p_21, with orientation operators of 20 WKS."""
    unit = [normalize_mesh(m, center=False) for m in (mesh1, mesh2)]
    bases = [compute_basis(m, 60) for m in unit]
    ops = []
    for m, b in zip(unit, bases):
        f = compute_descriptors(b, "wks", 100, subsample=5)
        ops.append(orientation_operators(compute_face_geometry(m), truncate(b, k), f))
    out = []
    for p2p_21 in maps:
        C = p2p_to_fmap(jnp.asarray(p2p_21), bases[0], bases[1], k1=k, k2=k)
        out.append(
            (float(orientation_score(C, *ops)), float(spectral_defect(C, bases[0].evals[:k], bases[1].evals[:k])))
        )
    return np.array(out)


def _assert_picks_unflipped(scores):
    (o_id, d_id), (o_mir, d_mir) = scores
    assert o_id < SWAP_THRESHOLD < o_mir
    # the mirror is an isometry too: the isometry score alone could not tell them apart
    assert abs(d_mir - d_id) < 0.5 * max(d_id, d_mir) + 1e-3
    for order in ([0, 1], [1, 0]):
        chosen = int(select_candidate(jnp.asarray(scores[order, 0]), jnp.asarray(scores[order, 1])))
        assert order[chosen] == 0


def test_swap_detector_on_the_wolf_pair(sample_pair):
    """wolf0 -> wolf1: the ground-truth map and its left-right mirror (pair.gt's mirror map)."""
    n = sample_pair.mesh2.n_vertices
    identity = np.arange(n)
    mirrored = sample_pair.gt.idx1_sym[identity]
    _assert_picks_unflipped(_scores(sample_pair.mesh1, sample_pair.mesh2, [identity, mirrored]))


def test_swap_detector_on_a_synthetic_mirrored_pair():
    """A bumpy ellipsoid symmetric under x -> -x and a bent copy of it; the identity map
    and its composite with the mirror."""
    s = icosphere(3)
    v = np.asarray(s.vertices) * [1.0, 1.6, 0.8]
    x, y, z = v.T
    v1 = v + np.c_[0 * x, 0 * y, 0.4 * np.exp(-((y - 0.8) ** 2 + x**2) / 0.2)]  # a bump on the mirror plane
    v1[:, 1] += 0.3 * np.exp(-((z - 0.5) ** 2) / 0.1)  # an asymmetry front / back
    v2 = v1.copy()
    v2[:, 2] += 0.25 * v1[:, 1] ** 2  # bend, keeps the mirror symmetry
    m1, m2 = make_mesh(v1, s.faces), make_mesh(v2, s.faces)
    mirror = np.array([np.argmin(np.sum((v - v[i] * [-1, 1, 1]) ** 2, axis=1)) for i in range(len(v))])
    assert np.allclose(v1[mirror] * [-1, 1, 1], v1)
    identity = np.arange(len(v))
    _assert_picks_unflipped(_scores(m1, m2, [identity, mirror]))


def test_orientation_score_without_operators_is_zero():
    C = jnp.eye(5)
    assert float(orientation_score(C, jnp.zeros((0, 5, 5)), jnp.zeros((0, 5, 5)))) == 0.0


def test_select_candidate_falls_back_to_the_defect_when_all_look_swapped():
    assert int(select_candidate(jnp.array([0.9, 0.7]), jnp.array([0.2, 0.3]))) == 0
    assert int(select_candidate(jnp.array([0.9, 0.2, 0.1]), jnp.array([0.0, 0.5, 0.3]))) == 2


@pytest.mark.parametrize("bad", [((1.0,),), (("a", 1.0),), ((1.0, -1.0),), [(1.0, 1e-3)]])
def test_bad_candidates_are_refused(bad):
    from jfmaps import MatchConfig

    with pytest.raises(ValueError, match="candidates"):
        MatchConfig(candidates=bad)


def test_candidates_need_the_comm_solver():
    from jfmaps import MatchConfig

    with pytest.raises(ValueError, match="solver='comm'"):
        MatchConfig.from_flat(solver="std", candidates=((1.0, 0.0),))
    assert MatchConfig.from_flat(solver="std").extra_candidates == ()


def test_select_candidate_drops_partly_reversed_maps():
    """A lower defect does not win when the map preserves orientation clearly worse than
    the best candidate (the scape_orig case: the right fits 0.11, a wrong seed 0.36 with a
    lower defect)."""
    from jfmaps.matching.select import ORIENT_SLACK

    orient = jnp.array([0.113, 0.364, 0.113 + 0.9 * ORIENT_SLACK])
    assert int(select_candidate(orient, jnp.array([0.165, 0.141, 0.170]))) == 0
    assert int(select_candidate(orient, jnp.array([0.165, 0.141, 0.150]))) == 2


def test_point_map_coverage_is_the_area_fraction_hit():
    mass = jnp.array([1.0, 2.0, 3.0, 4.0, 0.0])  # the last vertex is padding
    assert float(point_map_coverage(jnp.array([0, 1, 2, 3, 3]), mass)) == pytest.approx(1.0)
    assert float(point_map_coverage(jnp.array([3, 3, 3]), mass)) == pytest.approx(0.4)
    assert float(point_map_coverage(jnp.array([0, 2, 0, 2]), mass)) == pytest.approx(0.4)
    # padded target vertices (zero mass) hit nothing: a padded map scores as the unpadded one
    p2p, mass2 = jnp.array([0, 2, 0, 2, 3, 3]), jnp.array([1.0, 1.0, 1.0, 1.0, 0.0, 0.0])
    assert float(point_map_coverage(p2p, mass, mass2)) == float(point_map_coverage(p2p[:4], mass))
    assert float(point_map_coverage(p2p, mass)) == pytest.approx(0.8)  # (what the mask removes)


def test_coverage_of_a_bijection_beats_a_folded_map(sample_pair):
    """On the wolf pair the ground-truth map covers more of the source than the same map
    with one half of the body folded onto the other (every vertex sent to its mirror's
    image where x > 0)."""
    mesh1 = normalize_mesh(sample_pair.mesh1, center=False)
    b1 = compute_basis(mesh1, 10)
    identity = np.arange(sample_pair.mesh2.n_vertices)
    x = np.asarray(sample_pair.mesh2.vertices)[:, 0]
    folded = np.where(x > np.median(x), sample_pair.gt.idx1_sym[identity], identity)
    full, half = (float(point_map_coverage(jnp.asarray(p), b1.mass)) for p in (identity, folded))
    assert full == pytest.approx(1.0) and half < 0.75


def test_shortlist_orders_the_allowed_by_defect():
    orient = jnp.array([0.1, 0.9, 0.2, 0.15, 0.12])
    defect = jnp.array([0.5, 0.0, 0.3, 0.4, 0.3])
    order, allowed = shortlist(orient, defect, 3)
    assert order.tolist() == [2, 4, 3] and allowed.tolist() == [True, True, True]
    order, allowed = shortlist(orient, defect, 9)  # longer than the candidates: all of them
    assert order.tolist() == [2, 4, 3, 0, 1] and allowed.tolist() == [True] * 4 + [False]


def test_select_candidate_keeps_the_largest_coverage_of_the_shortlist():
    orient = jnp.array([0.1, 0.9, 0.2, 0.15])
    defect = jnp.array([0.1, 0.0, 0.3, 0.2])
    nan = jnp.nan
    # the swapped candidate 1 covers most but is not allowed; 3 beats the smaller defect 0
    assert int(select_candidate(orient, defect, jnp.array([0.6, 0.99, nan, 0.7]))) == 3
    # ties go to the smaller defect; unmeasured candidates are never chosen
    assert int(select_candidate(orient, defect, jnp.array([0.7, nan, 0.9, 0.7]))) == 2
    assert int(select_candidate(orient, defect, jnp.array([0.7, nan, nan, 0.7]))) == 0
    # nothing measured: the smallest defect, as without coverage
    assert int(select_candidate(orient, defect, jnp.full(4, nan))) == int(select_candidate(orient, defect)) == 0


def test_finalists_are_the_largest_coverages_of_the_shortlist():
    from jfmaps.matching.select import ranked_by_coverage

    orient = jnp.array([0.1, 0.9, 0.2, 0.15, 0.12])
    defect = jnp.array([0.1, 0.0, 0.3, 0.2, jnp.inf])
    nan = jnp.nan
    coverage = jnp.array([0.6, 0.99, 0.65, 0.7, 0.95])
    idx, measured = ranked_by_coverage(orient, defect, coverage, 3)
    # the swapped 1 is not allowed and 4 (infinite defect) is never measured: 3, 2, 0
    assert np.asarray(idx).tolist() == [3, 2, 0] and bool(np.all(measured))
    assert int(idx[0]) == int(select_candidate(orient, defect, coverage))
    # fewer measured than asked: the rest are flagged
    idx, measured = ranked_by_coverage(orient, defect, jnp.array([nan, nan, 0.5, nan, nan]), 2)
    assert int(idx[0]) == 2 and np.asarray(measured).tolist() == [True, False]


def test_repaired_finalists_are_the_allowed_repairs_of_smallest_defect():
    from jfmaps.matching.select import repaired_finalists

    # 5 starts, the last 3 repaired: 2 allowed (defects 0.4, 0.25), 4 swapped
    orient = jnp.array([0.1, 0.2, 0.12, 0.15, 0.9])
    defect = jnp.array([0.1, 0.2, 0.4, 0.25, 0.05])
    idx, kept = repaired_finalists(orient, defect, 3, 1)
    assert np.asarray(idx).tolist() == [3] and bool(kept[0])
    idx, kept = repaired_finalists(orient, defect, 3, 3)
    assert np.asarray(idx).tolist() == [3, 2, 4] and np.asarray(kept).tolist() == [True, True, False]
    # an empty repair slot (infinite defect) is never kept; more asked than repaired: r
    idx, kept = repaired_finalists(orient, defect.at[3].set(jnp.inf), 2, 5)
    assert np.asarray(idx).tolist() == [3, 4] and not bool(np.any(kept))


def test_a_shortlist_of_one_is_the_smallest_defect(sample_pair):
    """shortlist=1 measures no coverage and keeps the smallest defect (the previous rule)."""
    import jfmaps

    res = jfmaps.match(sample_pair.mesh1, sample_pair.mesh2, k=20, k_final=40, shortlist=1, seeds=3, screen_k=30)
    sel = res.selection
    assert all(np.isnan(sel["coverage"]))
    assert sel["chosen"] == int(select_candidate(jnp.asarray(sel["orientation"]), jnp.asarray(sel["defect"])))


def test_signal_residual_is_zero_for_a_carried_signal_and_two_for_an_unrelated_one():
    rng = np.random.default_rng(0)
    f1 = rng.normal(size=(500, 3))
    p2p = rng.permutation(500)[:300]
    assert float(signal_residual(jnp.asarray(p2p), jnp.asarray(f1), jnp.asarray(f1[p2p]))) == 0.0
    # scalar signals as (n,), the same as (n, 1); an independent signal of the same law: about 2
    g = rng.normal(size=300)
    r = float(signal_residual(jnp.asarray(p2p), jnp.asarray(f1[:, 0]), jnp.asarray(g)))
    assert r == pytest.approx(float(signal_residual(jnp.asarray(p2p), jnp.asarray(f1[:, :1]), jnp.asarray(g[:, None]))))
    assert r == pytest.approx(np.mean((f1[p2p, 0] - g) ** 2) / np.mean(g**2)) and 1.6 < r < 2.4


@pytest.mark.parametrize(
    "score, residual, expected",
    [
        ([0.80, 0.79, 0.70], [1.0, 0.5, 0.1], 1),  # a near tie carried better wins
        ([0.80, 0.79, 0.70], [1.0, 0.7, 0.1], 0),  # not markedly better (0.7 > 0.64)
        ([0.80, 0.70, 0.79], [1.0, 0.1, 0.3], 2),  # the far one (0.1 below) cannot win
        ([0.80, 0.78, 0.77], [1.0, 0.5, 0.3], 2),  # of the close ones, the smallest residual
        ([-np.inf, 0.80, 0.79], [0.01, 1.0, 0.9], 1),  # unmeasured finalists never win
        ([0.80, 0.79, 0.78], [1.0, np.nan, 0.9], 0),  # nor a NaN residual
    ],
)
def test_residual_tiebreak(score, residual, expected):
    got = residual_tiebreak(jnp.asarray(score), jnp.asarray(residual), 0.05, 0.64)
    assert int(got) == expected
    # ratio 0: the score alone
    assert int(residual_tiebreak(jnp.asarray(score), jnp.asarray(residual), 0.05, 0.0)) == int(np.argmax(score))


def test_spectral_gap_is_the_mean_log_ratio_of_eigenvalues_1_to_50():
    ev = jnp.concatenate([jnp.zeros(1), jnp.linspace(1.0, 60.0, 60)])
    assert float(spectral_gap(ev, ev)) == 0.0
    # every eigenvalue 1..50 10% larger; the 51st and beyond do not count
    other = ev.at[1:51].multiply(1.1).at[51:].multiply(5.0)
    assert float(spectral_gap(ev, other)) == pytest.approx(np.log(1.1))
    assert float(spectral_gap(other, ev)) == pytest.approx(np.log(1.1))
    assert float(spectral_gap(ev, other, m=55)) > np.log(1.1)


def test_start_consensus_is_the_mean_agreement_with_the_other_voters():
    """Each start's share of target points sent within the radius of where another voting
    start sends them, averaged over the other voters (a hand count on four points)."""
    from jfmaps.matching.select import CONSENSUS_RADIUS, start_consensus

    r = CONSENSUS_RADIUS
    points = jnp.array([[0.0, 0, 0], [0.5 * r, 0, 0], [3 * r, 0, 0], [6 * r, 0, 0]])
    maps = jnp.array(
        [
            [0, 2, 3, 3],  # start 0
            [1, 2, 3, 0],  # start 1: agrees with 0 on 3 of 4 points (0 and 1 lie within r)
            [3, 0, 0, 0],  # start 2: agrees with 0 on none, with 1 on 1 point (the last)
            [0, 2, 3, 3],  # start 3: start 0's map, but does not vote
        ]
    )
    among = jnp.array([True, True, True, False])
    cons = np.asarray(start_consensus(maps, points, among))
    np.testing.assert_allclose(cons, [(0.75 + 0.0) / 2, (0.75 + 0.25) / 2, (0.0 + 0.25) / 2, (1.0 + 0.75 + 0.0) / 3])
    # one voter: the others' agreement with it, its own 0 (no other voter); none: all 0
    np.testing.assert_array_equal(start_consensus(maps, points, jnp.zeros(4, bool)), np.zeros(4))
    cons = np.asarray(start_consensus(maps, points, jnp.array([True, False, False, False])))
    np.testing.assert_allclose(cons, [0.0, 0.75, 0.0, 1.0])
