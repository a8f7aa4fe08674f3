"""Learning descriptor weights through the solver (jfmaps.learn), weights files and the
``jfmaps learn`` / ``--weights`` command line."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import shared_path

import jfmaps
from jfmaps import learn as L
from jfmaps.cli.main import main
from jfmaps.learn.data import _pad_soft
from jfmaps.learn.weights import load_weights, save_weights

# a small recipe: 5 WKS from 30 eigenpairs, a 10 x 10 map with orientation, no refinement
FLAT = dict(k=10, k_descr=30, n_descr=20, subsample=4, refine="none")
FLAGS = ["--k", "10", "--k-descr", "30", "--n-descr", "20", "--subsample", "4", "--refine", "none"]


@pytest.fixture(scope="module")
def config():
    return L.training_config(jfmaps.MatchConfig.from_flat(**FLAT))


@pytest.fixture(scope="module")
def pairs(sample_pair, config):
    """wolf0 -> wolf1 and wolf1 -> wolf0 (identity ground truth) as training pairs, with
    soft-map targets on 60 samples."""
    rev = jfmaps.ShapePair(name="wolf1-wolf0", mesh1=sample_pair.mesh2, mesh2=sample_pair.mesh1, gt=sample_pair.gt)
    return L.prepare_training_pairs([sample_pair, rev], config, soft_samples=60)


@pytest.fixture(scope="module")
def shape_pairs(sample_pair, config):
    """The two pairs of `pairs`, carrying their shapes (for learning WKS scales); the
    reversed pair's meshes are padded by `stack_pairs` to the same sizes."""
    rev = jfmaps.ShapePair(name="wolf1-wolf0", mesh1=sample_pair.mesh2, mesh2=sample_pair.mesh1, gt=sample_pair.gt)
    return L.prepare_training_pairs([sample_pair, rev], config, soft_samples=60, shapes=True)


def wks_base(config):
    d = config.descriptors
    return dataclasses.replace(jfmaps.DEFAULT_WEIGHTS, wks=jfmaps.wks_default_params(d.n_descr, d.subsample))


def random_params(p, seed=0):
    rng = np.random.default_rng(seed)
    return L.WeightParams(
        desc=jnp.asarray(rng.normal(0, 0.5, p)),
        comm=jnp.asarray(rng.normal(0, 0.5, p)),
        terms=jnp.asarray(rng.normal(0, 0.5, 3)),
    )


def test_training_config_is_learnable():
    cfg = L.training_config()
    assert cfg.fit.compress is False and cfg.candidates == () and cfg.fit.solver == "comm"
    # ZoomOut's sign seeds stay on (the default recipe's): a learned fit is not the only start
    assert cfg.n_seeds == jfmaps.MatchConfig().n_seeds > 0
    with pytest.raises(ValueError, match="candidates"):
        L.training_config(jfmaps.MatchConfig.from_flat(candidates=((0.1, 1e-3),)))
    with pytest.raises(ValueError, match="solver"):
        L.training_config(jfmaps.MatchConfig.from_flat(solver="std"))


def test_params_give_mean_one_weights():
    base = jfmaps.DEFAULT_WEIGHTS
    w = L.params_to_weights(L.uniform_params(5), base)
    np.testing.assert_allclose(w.desc, base.desc)
    np.testing.assert_allclose(w.comm, base.comm)
    assert float(w.lap) == base.lap and float(w.orient) == base.orient
    w = L.params_to_weights(random_params(5), base)
    assert np.all(np.asarray(w.desc) > 0) and abs(float(jnp.mean(w.desc)) - base.desc) < 1e-12
    assert float(L.weight_penalty(L.uniform_params(5))) == 0.0


def test_starting_wks_scales_are_the_recipe_s_and_stay_sorted(config):
    base = wks_base(config)
    w = L.params_to_weights(L.uniform_params(5, descriptors=True), base)
    np.testing.assert_allclose(w.wks.positions, base.wks.positions, atol=1e-15)
    assert float(w.wks.log_sigma) == 0.0
    assert float(L.weight_penalty(L.uniform_params(5, descriptors=True), base)) < 1e-24
    moved = dataclasses.replace(L.uniform_params(5, descriptors=True), wks_gaps=jnp.array([3.0, -4, 2, 0, 5, -1]))
    t = np.asarray(L.params_to_weights(moved, base).wks.positions)
    # the order of the start (here downwards: 20 energies, overlapping margins), inside (0, 1)
    assert np.all(np.sign(np.diff(t)) == np.sign(np.diff(base.wks.positions))) and np.all((t > 0) & (t < 1))
    with pytest.raises(ValueError, match="base weights with wks"):
        L.params_to_weights(moved, jfmaps.DEFAULT_WEIGHTS)


@pytest.mark.slow
def test_ground_truth_map_has_zero_loss(pairs):
    """The loss of C_gt itself is 0, and the identity ground truth of the near-isometric
    wolf pair gives a C_gt close to diagonal with entries +-1 in the low frequencies."""
    C_gt = pairs[0].C_gt
    assert float(L.map_loss(C_gt, C_gt)) == 0.0
    np.testing.assert_allclose(np.abs(np.diag(C_gt))[:4], 1.0, atol=0.1)


def test_prepared_pairs_carry_their_shapes_only_when_asked(pairs, shape_pairs, sample_pair):
    """``shapes=False`` gives pairs without shapes (nothing to pad when stacking), and
    ``shapes=True`` gives each pair its (source, target) shapes, each mesh prepared once."""
    assert all(tp.shapes is None for tp in pairs)
    assert L.stack_pairs(pairs).shapes is None
    assert all(tp.shapes is not None and len(tp.shapes) == 2 for tp in shape_pairs)
    (a1, a2), (b1, b2) = (tp.shapes for tp in shape_pairs)
    assert a1.n == sample_pair.mesh1.n_vertices and a2.n == sample_pair.mesh2.n_vertices
    assert b1 is a2 and b2 is a1


@pytest.mark.slow
def test_soft_target_and_geodesic_loss(pairs, sample_pair):
    """The soft target holds the geodesic distances from each sample's true image (zero
    there); the ground-truth map scores close to 0 and far below a wrong map; as tau ->
    0 the geodesic loss tends to the nearest-neighbour error at the samples; a source
    padded by `stack_pairs` gives the same loss."""
    soft = pairs[0].soft
    assert soft.phi2.shape == (60, 10) and soft.dist.shape == (60, sample_pair.mesh1.n_vertices)
    np.testing.assert_allclose(np.min(soft.dist, axis=1), 0.0)
    C_gt = pairs[0].C_gt
    good, hard = float(L.geodesic_loss(C_gt, soft, 0.1)), float(L.sample_geodesic_error(C_gt, soft))
    wrong = float(L.geodesic_loss(-C_gt, soft, 0.1))
    assert good < 0.05 and hard < 0.05 and wrong > 5 * good
    np.testing.assert_allclose(float(L.geodesic_loss(C_gt, soft, 1e-10)), hard, atol=1e-9)
    padded = _pad_soft(soft, soft.phi1.shape[0] + 7)
    np.testing.assert_allclose(float(L.geodesic_loss(C_gt, padded, 0.1)), good, rtol=1e-12)
    assert float(L.sample_geodesic_error(C_gt, padded)) == hard


def check_directional_derivatives(objective, params, grads, directions, h=1e-5):
    """For each direction v: <grad, v> equals the central difference of ``objective`` at
    ``params`` along v (rtol 1e-6), and is not zero (a direction the loss sees)."""
    for v in directions:
        plus = jax.tree_util.tree_map(lambda a, b: a + h * b, params, v)
        minus = jax.tree_util.tree_map(lambda a, b: a - h * b, params, v)
        fd = (float(objective(plus)) - float(objective(minus))) / (2 * h)
        ad = sum(float(jnp.vdot(g, d)) for g, d in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(v)))
        assert abs(ad - fd) <= 1e-6 * max(1.0, abs(fd)), (ad, fd)
        assert abs(ad) > 1e-8


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["map", "geodesic"])
def test_gradient_matches_central_differences(pairs, loss):
    """d/dt objective(params + t v) at t = 0 by jax.grad (through the implicitly
    differentiated solve) equals central finite differences, for a random direction v and
    for single coordinates, for both losses."""
    batch = L.stack_pairs(pairs)
    base = jfmaps.DEFAULT_WEIGHTS
    params = random_params(5)

    def objective(p):
        return L.training_loss(p, batch, base, 0.1, loss, 0.1)

    grads = jax.grad(objective)(params)
    directions = [random_params(5, seed=2)]
    for field, i in (("desc", 0), ("comm", 3), ("terms", 1)):
        zero = jax.tree_util.tree_map(jnp.zeros_like, params)
        directions.append(dataclasses.replace(zero, **{field: getattr(zero, field).at[i].set(1.0)}))
    check_directional_derivatives(objective, params, grads, directions)


@pytest.mark.slow
def test_gradient_in_the_wks_scales_matches_central_differences(shape_pairs, config):
    """Learned WKS scales: the gradient of the training objective (problems rebuilt from
    the shapes: descriptors, operators, the implicitly differentiated solve, the soft
    map) in the gap offsets, the bandwidth and the weights equals central differences;
    at the starting scales the objective is the one of the precomputed problems."""
    batch = L.stack_pairs(shape_pairs)
    base = wks_base(config)
    rng = np.random.default_rng(1)
    params = dataclasses.replace(
        random_params(5), wks_gaps=jnp.asarray(rng.normal(0, 0.3, 6)), wks_sigma=jnp.asarray(0.2)
    )

    def objective(p):
        return L.training_loss(p, batch, base, 0.1, "geodesic", 0.1, config)

    start = dataclasses.replace(random_params(5), wks_gaps=jnp.zeros(6), wks_sigma=jnp.asarray(0.0))
    np.testing.assert_allclose(
        float(objective(start)),
        float(
            L.training_loss(random_params(5), L.stack_pairs(shape_pairs), jfmaps.DEFAULT_WEIGHTS, 0.1, "geodesic", 0.1)
        ),
        rtol=1e-9,
    )
    grads = jax.grad(objective)(params)
    zero = jax.tree_util.tree_map(jnp.zeros_like, params)
    directions = [
        jax.tree_util.tree_map(lambda x: jnp.asarray(rng.normal(size=np.shape(x))), params),
        dataclasses.replace(zero, wks_gaps=zero.wks_gaps.at[2].set(1.0)),
        dataclasses.replace(zero, wks_sigma=jnp.asarray(1.0)),
    ]
    check_directional_derivatives(objective, params, grads, directions)


@pytest.mark.slow
def test_a_step_on_the_wks_scales_lowers_the_loss_on_its_batch(shape_pairs, config):
    base = wks_base(config)
    batch = L.stack_pairs(shape_pairs)
    res = L.learn_weights(
        shape_pairs,
        base=base,
        steps=1,
        batch_size=2,
        lr=0.01,
        loss="geodesic",
        learn_descriptors=True,
        config=config,
        progress=False,
    )
    before = float(
        L.training_loss(L.uniform_params(5, descriptors=True), batch, base, L.REG, "geodesic", config=config)
    )
    after = float(
        L.training_loss(jax.tree_util.tree_map(jnp.asarray, res.params), batch, base, L.REG, "geodesic", config=config)
    )
    assert after < before
    assert res.weights.wks.positions.shape == (5,) and float(res.weights.wks.log_sigma) != 0.0
    with pytest.raises(ValueError, match="shapes=True"):
        L.learn_weights(shape_pairs, base=base, steps=1, learn_descriptors=True, progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["map", "geodesic"])
def test_a_step_lowers_the_loss_on_its_batch_and_runs_are_deterministic(pairs, loss):
    base = jfmaps.DEFAULT_WEIGHTS
    batch = L.stack_pairs(pairs)
    runs = [
        L.learn_weights(pairs, base=base, steps=1, batch_size=2, lr=0.01, loss=loss, progress=False) for _ in range(2)
    ]
    res = runs[0]
    before = float(L.training_loss(L.uniform_params(5), batch, base, L.REG, loss))
    after = float(L.training_loss(jax.tree_util.tree_map(jnp.asarray, res.params), batch, base, L.REG, loss))
    assert after < before
    assert res.steps_run == 1 and res.best_step == 1 and res.weights.desc.shape == (5,)
    for a, b in zip(jax.tree_util.tree_leaves(runs[0].params), jax.tree_util.tree_leaves(runs[1].params)):
        np.testing.assert_array_equal(a, b)


def test_only_the_named_term_scales_are_learned(pairs):
    res = L.learn_weights(
        pairs, base=jfmaps.DEFAULT_WEIGHTS, steps=2, batch_size=2, learn_terms=("lap", "comm"), progress=False
    )
    terms = np.asarray(res.params.terms)
    assert terms[2] == 0.0 and np.all(terms[:2] != 0.0)
    assert float(res.weights.orient) == jfmaps.DEFAULT_WEIGHTS.orient
    assert (
        L.parse_terms("none") == ()
        and L.parse_terms("all") == L.TERMS
        and L.parse_terms("lap, comm") == ("lap", "comm")
    )
    with pytest.raises(ValueError, match="orientation"):
        L.parse_terms("orientation")


@pytest.mark.slow
def test_early_stopping_keeps_the_best_validation_parameters(pairs):
    """With the training pair also used for validation, the kept parameters are those of
    the lowest validation loss in the history, and training stops after `patience`
    evaluations without improvement (a large rate overshoots)."""
    res = L.learn_weights(
        pairs[:1],
        pairs[1:],
        base=jfmaps.DEFAULT_WEIGHTS,
        steps=60,
        lr=2.0,
        reg=0.0,
        eval_every=2,
        patience=2,
        progress=False,
    )
    vals = [h["val"] for h in res.history]
    best = min(range(len(vals)), key=vals.__getitem__)
    assert res.history[best]["step"] == res.best_step
    if res.stopped_early:
        assert res.steps_run < 60 and len(vals) - 1 - best == 2


@pytest.mark.slow
@pytest.mark.parametrize("with_wks", [False, True])
def test_weights_file_round_trip_gives_bit_identical_maps(sample_pair, config, tmp_path, with_wks):
    rng = np.random.default_rng(0)
    wks = None
    if with_wks:
        default = jfmaps.wks_default_params(config.descriptors.n_descr, config.descriptors.subsample)
        wks = jfmaps.WksParams(positions=default.positions + rng.uniform(-0.02, 0.02, 5), log_sigma=np.asarray(0.2))
    weights = jfmaps.FmapWeights(
        desc=rng.uniform(0.5, 2, 5), comm=rng.uniform(0.5, 2, 5), lap=2e-3, orient=1e-3, wks=wks
    )
    path = tmp_path / "w.npz"
    save_weights(path, config, weights, {"note": "test"})
    stored = load_weights(path)
    assert stored.config == config and stored.training == {"note": "test"}
    for name in ("desc", "comm", "lap", "orient"):
        np.testing.assert_array_equal(getattr(stored.weights, name), getattr(weights, name))
    assert (stored.weights.wks is None) == (wks is None)
    if with_wks:
        np.testing.assert_array_equal(stored.weights.wks.positions, wks.positions)
        np.testing.assert_array_equal(stored.weights.wks.log_sigma, wks.log_sigma)
    a = jfmaps.match(sample_pair.mesh1, sample_pair.mesh2, config, weights)
    b = jfmaps.match(sample_pair.mesh1, sample_pair.mesh2, stored.config, stored.weights)
    np.testing.assert_array_equal(a.p2p_21, b.p2p_21)
    np.testing.assert_array_equal(a.C_12, b.C_12)
    if with_wks:  # the scales reach the map
        plain = jfmaps.match(sample_pair.mesh1, sample_pair.mesh2, config, dataclasses.replace(weights, wks=None))
        assert not np.allclose(plain.C_12, a.C_12)


def test_version_1_weights_files_still_load(config, tmp_path):
    """A file of the first format (no WKS scales) loads, with ``wks = None``."""
    weights = jfmaps.FmapWeights(desc=np.ones(5), comm=np.ones(5), lap=1e-3, orient=1e-3)
    path = tmp_path / "w.npz"
    save_weights(path, config, weights)
    with np.load(path) as z:
        arrays = {name: z[name] for name in z.files}
    old = tmp_path / "old.npz"
    np.savez(old, **(arrays | {"version": np.asarray(1)}))
    stored = load_weights(old)
    assert stored.weights.wks is None and stored.config == config
    np.savez(old, **(arrays | {"version": np.asarray(3)}))
    with pytest.raises(ValueError, match="version 3"):
        load_weights(old)


def test_weights_files_are_checked(config, tmp_path):
    weights = jfmaps.FmapWeights(desc=np.ones(5), comm=np.ones(5), lap=1e-3, orient=1e-3)
    with pytest.raises(ValueError, match="npz"):
        save_weights(tmp_path / "w.txt", config, weights)
    with pytest.raises(ValueError, match="shape"):
        save_weights(tmp_path / "w.npz", config, jfmaps.FmapWeights(desc=np.ones(4), comm=np.ones(5)))
    for positions, what in ((np.linspace(0.1, 0.9, 4), "positions have shape"), (np.linspace(0.1, 1.2, 5), "0, 1")):
        wks = jfmaps.WksParams(positions=positions, log_sigma=np.asarray(0.0))
        with pytest.raises(ValueError, match=what):
            save_weights(tmp_path / "w.npz", config, dataclasses.replace(weights, wks=wks))
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 not really a zip archive")
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, format=np.asarray("jfmaps-weights"), version=np.asarray(1), recipe=np.array([{}], dtype=object))
    for path, what in (
        (corrupt, "not a readable"),
        (foreign, "not a jfmaps weights file"),
        (pickled, "not a readable"),
        (tmp_path / "missing.npz", "no such"),
    ):
        with pytest.raises(ValueError, match=what) as exc:
            load_weights(path)
        assert str(path) in str(exc.value)


@pytest.fixture
def toy_manifest(pair_files):
    """A manifest in the shared data's format over the embedded pair (both directions)."""
    info = {
        "toy": {
            "wolf": {
                "gt": "identity",
                "files": {"wolf0": "wolf0.off", "wolf1": "wolf1.off"},
                "pairs": [["wolf0", "wolf1"], ["wolf1", "wolf0"]],
            }
        }
    }
    (pair_files / "manifest.json").write_text(json.dumps(info))
    return pair_files / "manifest.json"


@pytest.mark.slow
@pytest.mark.usefixtures("cache_in_tmp")
@pytest.mark.parametrize("descriptors", [False, True])
def test_cli_learn_then_match_with_the_weights(toy_manifest, pair_files, tmp_path, capsys, descriptors):
    out = tmp_path / "w.npz"
    argv = [
        "learn",
        str(toy_manifest),
        "--split",
        "toy",
        "--out",
        str(out),
        "--steps",
        "3",
        "--val",
        "1",
        "--json",
        *FLAGS,
    ] + (["--learn-descriptors"] if descriptors else [])
    assert main(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["steps_run"] == 3 and len(rep["train_pairs"]) == 1 and len(rep["val_pairs"]) == 1
    assert ("wks_positions" in rep["settings"]) == descriptors
    stored = load_weights(out)
    assert stored.config.fit.k == 10 and stored.weights.desc.shape == (5,)
    assert (stored.weights.wks is not None) == descriptors
    src, tgt, m1, m2 = pair_files / "wolf0.off", pair_files / "wolf1.off", tmp_path / "a.txt", tmp_path / "b.txt"
    # the file's recipe applies; flags that agree with it are accepted
    assert main(["match", str(src), str(tgt), "--weights", str(out), "--out", str(m1)]) == 0
    assert main(["match", str(src), str(tgt), "--weights", str(out), "--k", "10", "--out", str(m2)]) == 0
    ref = jfmaps.match(jfmaps.load_mesh(src), jfmaps.load_mesh(tgt), stored.config, stored.weights)
    np.testing.assert_array_equal(jfmaps.read_p2p(m1), ref.p2p_21)
    np.testing.assert_array_equal(jfmaps.read_p2p(m2), ref.p2p_21)


@pytest.mark.slow
@pytest.mark.usefixtures("cache_in_tmp")
def test_cli_weights_take_a_refinement_on_top(pair_files, config, tmp_path, capsys):
    """A weights file pins its descriptors and energy, not the refinement: its learned fit
    can be looked at unrefined, refined by ICP or by ZoomOut, as the API does with the
    file's recipe and that refinement."""
    path = tmp_path / "w.npz"
    weights = jfmaps.FmapWeights(desc=np.linspace(0.5, 1.5, 5), comm=np.ones(5), lap=1e-3, orient=1e-3)
    save_weights(path, config, weights)
    src, tgt = pair_files / "wolf0.off", pair_files / "wolf1.off"
    m1, m2 = jfmaps.load_mesh(src), jfmaps.load_mesh(tgt)
    for extra, flat in (
        (["--refine", "icp", "--icp-iters", "3"], dict(refine="icp", icp_iters=3)),
        (["--refine", "zoomout", "--k-final", "20", "--seeds", "0"], dict(refine="zoomout", k_final=20, seeds=0)),
        (["--search", "float64"], dict(search="float64")),
    ):
        out = tmp_path / "m.txt"
        assert main(["match", str(src), str(tgt), "--weights", str(path), "--out", str(out), *extra]) == 0
        ref = jfmaps.match(m1, m2, config.replace(**flat), load_weights(path).weights)
        np.testing.assert_array_equal(jfmaps.read_p2p(out), ref.p2p_21)
    capsys.readouterr()


@pytest.mark.usefixtures("cache_in_tmp")
def test_cli_weights_refuses_contradicting_flags_and_bad_files(pair_files, config, tmp_path, capsys):
    path = tmp_path / "w.npz"
    save_weights(path, config, jfmaps.FmapWeights(desc=np.ones(5), comm=np.ones(5), lap=1e-3, orient=1e-3))
    src, tgt, out = str(pair_files / "wolf0.off"), str(pair_files / "wolf1.off"), str(tmp_path / "m.txt")
    for extra, names in (
        (["--k", "12"], ("--k 12", "k=10")),
        (["--n-descr", "40"], ("--n-descr 40", "n_descr=20")),
        (["--candidates", "0.1:1e-3"], ("--candidates 0.1:1e-3", "candidates=()")),
        (["--w-comm", "0.5"], ("--w-comm 0.5", "per descriptor")),
        (["--w-lap", "0.1"], ("--w-lap 0.1", "0.001")),
    ):
        assert main(["match", src, tgt, "--weights", str(path), "--out", out, *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(n in err for n in names) and str(path) in err, err
    corrupt = tmp_path / "bad.npz"
    corrupt.write_bytes(b"garbage")
    assert main(["match", src, tgt, "--weights", str(corrupt), "--out", out]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(corrupt) in err
    # the output is never written onto an input
    assert main(["learn", str(tmp_path), "--split", "x", "--out", str(path)]) == 2
    assert main(["match", src, tgt, "--weights", str(path), "--out", str(path)]) == 2
    capsys.readouterr()


def test_cli_learn_refuses_unknown_splits_and_sets(toy_manifest, tmp_path, capsys):
    out = str(tmp_path / "w.npz")
    assert main(["learn", str(toy_manifest), "--split", "nope", "--out", out]) == 2
    assert "no split 'nope'" in capsys.readouterr().err
    assert main(["learn", str(toy_manifest), "--split", "toy", "--sets", "wolf,cat", "--out", out]) == 2
    assert "cat" in capsys.readouterr().err
    assert main(["learn", str(toy_manifest), "--split", "toy", "--out", out, "--candidates", "0.1:1e-3"]) == 2
    assert "candidates" in capsys.readouterr().err
    for flags, word in ((["--learn-terms", "lap,scale"], "--learn-terms"), (["--tau", "0"], "tau")):
        assert main(["learn", str(toy_manifest), "--split", "toy", "--out", out, *flags]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and word in err, err


def test_dense_ground_truth_on_a_remeshed_pair():
    """faust_5k ground truth (a 6890-point template listed on 5k remeshes): the dense map
    agrees with every listed correspondence's first listing, and covers every vertex."""
    shared_path("bench/faust_5k")
    pair = jfmaps.load_shared_pair("bench", "faust_5k", "tr_reg_080", "tr_reg_084")
    p2p = jfmaps.dense_p2p(pair.gt, pair.mesh2)
    assert p2p.shape == (pair.mesh2.n_vertices,) and p2p.min() >= 0 and p2p.max() < pair.mesh1.n_vertices
    idx2, first = np.unique(pair.gt.idx2, return_index=True)
    np.testing.assert_array_equal(p2p[idx2], pair.gt.idx1[first])
    assert jfmaps.geodesic_errors(pair.mesh1, p2p, pair.gt).mean < 0.01
