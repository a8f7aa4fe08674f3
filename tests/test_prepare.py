"""The one host path of a pair (`jfmaps.matching.shape`): the plan settled once, every
caller preparing through it, and one check of the program's outputs."""

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import grid

from jfmaps import BasisConfig, MatchConfig, compute_basis, normalize_mesh, save_mesh, transfer_meshes
from jfmaps.data.datasets import read_folder
from jfmaps.evaluate.dataset import evaluate_dataset
from jfmaps.matching import PairPlan, check_match, match_pair, plan_pair, prepare_pair, prepare_shape


def bumpy(nx, ny, amp, seed=0):
    m = grid(nx, ny, h=1.0 / max(nx, ny))
    v = np.array(m.vertices)
    rng = np.random.default_rng(seed)
    v[:, 2] = amp * np.sin(3 * v[:, 0] + 1) * np.cos(2 * v[:, 1]) + 0.01 * rng.standard_normal(len(v))
    return type(m)(vertices=v, faces=m.faces)


SMALL = dict(k=10, k_descr=20, n_descr=20, subsample=2, refine="none", candidates=())


def test_plan_is_settled_by_the_larger_mesh():
    cfg, plan = plan_pair(MatchConfig(), 5_000, 60_000)
    assert plan == PairPlan(method="reduced", samples=2_000, finals=2_000) and cfg.basis.basis == "reduced"
    cfg, plan = plan_pair(MatchConfig(), 5_000, 4_000)
    assert plan == PairPlan(method="exact", samples=0, finals=2_000) and cfg.basis.basis == "exact"


def test_shapes_record_their_plan_and_mismatched_plans_are_refused():
    cfg = MatchConfig.from_flat(**SMALL)
    m1, m2 = bumpy(12, 10, 0.2), bumpy(12, 10, 0.3, seed=1)
    s1, s2, settled = prepare_pair(m1, m2, cfg)
    assert s1.plan == s2.plan == plan_pair(cfg, m1.n_vertices, m2.n_vertices)[1]
    other = prepare_shape(m2, cfg, plan=PairPlan(method="exact", samples=7))
    with pytest.raises(ValueError, match="different plans"):
        match_pair(s1, other, settled)


def test_check_match_names_the_pair():
    check_match(np.array([True, True]), np.array([1e-12, 1e-11]), np.array([3, 4]), np.eye(3))
    with pytest.raises(RuntimeError, match="SET:a-b: the map solver did not converge"):
        check_match(False, 0.5, 100, pair="SET:a-b")
    with pytest.raises(RuntimeError, match="non-finite"):
        check_match(True, 0.0, 1, np.array([1.0, np.nan]))


def test_evaluate_dataset_raises_on_a_non_finite_pair(tmp_path, monkeypatch):
    """`evaluate_dataset` documents RuntimeError for a pair whose map is not finite; it
    reads the program's outputs through the same check as `jfmaps.match`."""
    import jfmaps.matching.program as program

    for name, amp in (("a", 0.2), ("b", 0.3)):
        save_mesh(bumpy(11, 9, amp), tmp_path / f"{name}.off")
    (tmp_path / "corres").mkdir()
    for name in "ab":
        np.savetxt(tmp_path / "corres" / f"{name}.vts", np.arange(1, 100), fmt="%d")
    (tmp_path / "pairs.txt").write_text("a b\n")
    # NaN descriptors (a recipe of its own, so that the program is traced anew)
    monkeypatch.setattr(program, "compute_descriptors", lambda b, *a, **kw: jnp.full((b.n, 3), jnp.nan))
    cfg = MatchConfig.from_flat(**{**SMALL, "k": 9})
    with pytest.raises(RuntimeError, match="a-b: .*(non-finite|did not converge)"):
        evaluate_dataset(read_folder(tmp_path), cfg, workers=0, progress=False)


def test_transfer_with_a_given_map_uses_the_recipes_basis():
    """With ``p2p_21`` given, the bases follow the recipe's basis settings (here the
    Voronoi mass and the intrinsic Delaunay triangulation), not `compute_basis`'s defaults."""
    m = bumpy(12, 10, 0.25)
    cfg = MatchConfig(basis=BasisConfig(mass="voronoi", triangulation="intrinsic_delaunay"))
    res = transfer_meshes(m, m, m.vertices, method="standard", k1=8, k2=8, p2p_21=np.arange(m.n_vertices), config=cfg)
    want = compute_basis(normalize_mesh(m, center=False), 8, mass="voronoi", triangulation="intrinsic_delaunay")
    default = compute_basis(normalize_mesh(m, center=False), 8)
    np.testing.assert_allclose(np.asarray(res.basis1.mass), want.mass, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(res.basis1.evals), want.evals, rtol=1e-9, atol=1e-12)
    assert not np.allclose(want.mass, default.mass)
