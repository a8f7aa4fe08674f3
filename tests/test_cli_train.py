"""``jfmaps train``: a tiny model from a manifest of three small shapes, its file read
back, and bad requests refused with one line and exit status 2, the inputs untouched."""

import json

import numpy as np
import pytest
from conftest import digest, icosphere, run_cli

from jfmaps.features import load_model
from jfmaps.mesh.io import save_mesh
from jfmaps.mesh.record import make_mesh

TINY = ["--k-diffusion", "24", "--k", "12", "--c-out", "8", "--width", "8", "--blocks", "2", "--samples", "60"]
SHORT = ["--steps", "2", "--eval-every", "1", "--batch-size", "1"]


@pytest.fixture(scope="module")
def manifest(tmp_path_factory):
    d = tmp_path_factory.mktemp("train")
    s = icosphere(3)
    files = {}
    for i, bend in enumerate((0.0, 0.15, -0.1)):
        v = np.asarray(s.vertices) * [1.0, 1.5, 0.7]
        v[:, 2] += bend * v[:, 1] ** 2
        save_mesh(make_mesh(v, s.faces), d / f"e{i}.off")
        files[f"e{i}"] = f"e{i}.off"
    pairs = [["e0", "e1"], ["e1", "e2"], ["e2", "e0"], ["e1", "e0"]]
    (d / "manifest.json").write_text(json.dumps({"s": {"ell": {"files": files, "gt": "identity", "pairs": pairs}}}))
    return d / "manifest.json"


def test_a_tiny_model_is_trained_and_written(manifest, tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert run_cli("train", manifest, "--split", "s", "--out", out, *TINY, *SHORT, "--val", "1", "--json") == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["train_pairs"] == 3 and rep["val_pairs"] == 1 and rep["steps_run"] == 2 and rep["shapes"] == 3
    model = load_model(out)
    assert model.settings.k == 12 and model.training["split"] == "s" and "jfmaps train" in model.training["command"]


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--k", "30"], "must not exceed k_diffusion"),
        (["--val", "4"], "val must leave training pairs"),
        (["--width", "0"], "width must be an integer >= 1"),
        (["--out", "{manifest}"], "is one of the inputs"),
        (["--out", "{existing}"], "exists"),
        (["--lr", "-1"], "lr must be a positive number"),
    ],
)
def test_bad_requests_are_one_line_exit_2(manifest, tmp_path, capsys, extra, match):
    existing = tmp_path / "old.npz"
    existing.write_bytes(b"keep me")
    before = digest(manifest), digest(existing)
    extra = [e.format(manifest=manifest, existing=existing) for e in extra]
    args = ["train", manifest, "--split", "s", *TINY, *SHORT]
    if "--out" not in extra:
        args += ["--out", tmp_path / "m.npz"]
    assert run_cli(*args, *extra) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jfmaps: error:") and match in err and "\n" not in err
    assert (digest(manifest), digest(existing)) == before


@pytest.fixture(scope="module")
def model_file(manifest, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "m.npz"
    assert run_cli("train", manifest, "--split", "s", "--out", out, *TINY, *SHORT, "--val", "1") == 0
    return out


@pytest.mark.parametrize("learned", ["replace", "join"])
def test_match_with_learned_descriptors(manifest, model_file, tmp_path, learned):
    """``--features`` gives the map of ``jfmaps.match(..., features=model)``; ``--pairs``
    (padded batches, the model read once per worker) gives the same maps."""
    import jfmaps
    from jfmaps.mesh.io import load_mesh

    d = manifest.parent
    flags = ["--features", model_file, "--learned", learned, "--k", "20", "--k-final", "30", "--k-descr", "40"]
    assert run_cli("match", d / "e0.off", d / "e1.off", "--out", tmp_path / "a.txt", *flags) == 0
    p2p = np.loadtxt(tmp_path / "a.txt", dtype=int)
    res = jfmaps.match(
        load_mesh(d / "e0.off"), load_mesh(d / "e1.off"), features=load_model(model_file), learned=learned,
        k=20, k_final=30, k_descr=40,
    )  # fmt: skip
    np.testing.assert_array_equal(p2p, res.p2p_21)
    (tmp_path / "list.txt").write_text(f"{d / 'e0.off'} {d / 'e1.off'} b.txt\n{d / 'e2.off'} {d / 'e1.off'} c.txt\n")
    assert run_cli("match", "--pairs", tmp_path / "list.txt", *flags, "--workers", "0") == 0
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "b.txt", dtype=int), p2p)


def test_the_pretrained_model_ships_with_its_record_and_matches(manifest, tmp_path):
    """``--features pretrained`` is the packaged model: a few MB, trained by a recorded
    command on the shared train split, and it gives ``jfmaps.match``'s map with it."""
    import jfmaps
    from jfmaps.features.model import PRETRAINED_FILE
    from jfmaps.mesh.io import load_mesh

    model = load_model("pretrained")
    assert PRETRAINED_FILE.stat().st_size < 8e6
    assert "train" in model.training["command"] and model.training["sets"]
    d = manifest.parent
    flags = ["--features", "pretrained", "--k", "20", "--k-final", "30", "--k-descr", "40"]
    assert run_cli("match", d / "e0.off", d / "e1.off", "--out", tmp_path / "a.txt", *flags) == 0
    res = jfmaps.match(load_mesh(d / "e0.off"), load_mesh(d / "e1.off"), features=model, k=20, k_final=30, k_descr=40)
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "a.txt", dtype=int), res.p2p_21)


def test_a_bad_model_file_is_one_line_exit_2(manifest, tmp_path, capsys):
    d = manifest.parent
    bad = tmp_path / "bad.npz"
    np.savez(bad, a=np.zeros(2))
    for args in (
        ["match", d / "e0.off", d / "e1.off", "--out", tmp_path / "x.txt", "--features", bad],
        ["match", d / "e0.off", d / "e1.off", "--out", tmp_path / "x.txt", "--features", tmp_path / "none.npz"],
    ):
        assert run_cli(*args) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("jfmaps: error:") and "model" in err and "\n" not in err
    assert not (tmp_path / "x.txt").exists()


def test_adapting_to_the_pair(manifest, model_file, tmp_path, capsys):
    """``adapt_model`` moves the parameters and lowers the pair's own loss; ``--adapt N``
    runs from the CLI and is refused without a model or with --pairs."""
    from jfmaps.features import LossWeights, adapt_model, pair_terms, prepare_feature_shape
    from jfmaps.mesh.io import load_mesh

    d = manifest.parent
    m1, m2 = load_mesh(d / "e0.off"), load_mesh(d / "e2.off")
    model = load_model(model_file)
    adapted = adapt_model(model, m1, m2, 8, lr=3e-3)
    assert adapted.training["adapted"] == {"steps": 8, "lr": 3e-3}
    s1, s2 = (prepare_feature_shape(m, model.settings) for m in (m1, m2))

    def loss(params):
        return float(pair_terms(params, s1, s2, model.settings.k, LossWeights())["total"])

    assert loss(adapted.params) < loss(model.params)
    flags = ["--features", model_file, "--k", "20", "--k-final", "30", "--k-descr", "40"]
    assert run_cli("match", d / "e0.off", d / "e2.off", "--out", tmp_path / "a.txt", *flags, "--adapt", "2") == 0
    assert run_cli("match", d / "e0.off", d / "e2.off", "--out", tmp_path / "b.txt", "--adapt", "2") == 2
    assert "needs N >= 1 and a model" in capsys.readouterr().err


def test_per_descriptor_weights_do_not_weigh_learned_descriptors(manifest, model_file):
    import jfmaps
    from jfmaps.mesh.io import load_mesh

    d = manifest.parent
    m1, m2 = load_mesh(d / "e0.off"), load_mesh(d / "e1.off")
    weights = jfmaps.FmapWeights(desc=np.ones(20))
    with pytest.raises(ValueError, match="drop --weights or --features"):
        jfmaps.match(m1, m2, weights=weights, features=load_model(model_file), candidates=())
