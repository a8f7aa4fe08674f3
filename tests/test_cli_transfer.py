"""`jfmaps transfer`: functions through a given or computed map; bad input exits 2."""

import hashlib

import numpy as np
import pytest

from jfmaps import transfer_error
from jfmaps.cli.main import main

pytestmark = pytest.mark.usefixtures("cache_in_tmp")


def _digests(d):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir()) if p.is_file()}


@pytest.mark.slow
@pytest.mark.parametrize("method", ["standard", "product", "mlp"])
def test_transfer_with_given_map(pair_files, tmp_path, method, capsys):
    before = _digests(pair_files)
    out = tmp_path / "g.npy"
    argv = [
        "transfer",
        str(pair_files / "wolf0.off"),
        str(pair_files / "wolf1.off"),
        "--function",
        str(pair_files / "xyz.npy"),
        "--p2p",
        str(pair_files / "id.txt"),
        "--out",
        str(out),
        "--method",
        method,
        "--k1",
        "10",
        "--k2",
        "20",
    ] + (["--steps", "200"] if method == "mlp" else [])
    assert main(argv) == 0
    g, f = np.load(out), np.load(pair_files / "xyz.npy")
    assert g.shape == f.shape
    # the identity map: the transferred coordinates are close to the source's own
    from jfmaps import compute_basis, load_sample_pair, normalize_mesh

    mass = compute_basis(normalize_mesh(load_sample_pair().mesh2, center=False), 2).mass
    err = np.asarray(transfer_error(g - f.mean(0), f - f.mean(0), mass))
    assert err.max() < 0.35
    assert _digests(pair_files) == before
    assert "wrote" in capsys.readouterr().out
    # one column keeps its shape; --plot draws it
    if method == "product":
        pytest.importorskip("matplotlib")
        argv += ["--plot", str(tmp_path / "g.png")]
    assert main(argv[:4] + [str(pair_files / "x.npy")] + argv[5:]) == 0
    assert np.load(out).shape == (f.shape[0],)
    if method == "product":
        assert (tmp_path / "g.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "make, extra, match",
    [
        (lambda d: np.save(d / "f.npy", np.ones(10)), [], "must have shape (4344,)"),
        (lambda d: np.save(d / "f.npy", np.full(4344, np.nan)), [], "non-finite"),
        (lambda d: np.save(d / "f.npy", np.array(["a"] * 4344)), [], "must be numeric"),
        (lambda d: (d / "f.npy").write_text("garbage"), [], "not a readable .npy"),
        (lambda d: np.save(d / "f.npy", np.ones(4344)), ["--p2p", "{bad_map}"], "has 3 lines"),
        (lambda d: np.save(d / "f.npy", np.ones(4344)), ["--p2p", "{far_map}"], "out of range"),
        (lambda d: np.save(d / "f.npy", np.ones(4344)), ["--k1", "5000"], "lower them"),
        (lambda d: np.save(d / "f.npy", np.ones(4344)), ["--method", "mlp", "--steps", "0"], "steps"),
        (lambda d: np.save(d / "f.npy", np.ones(4344)), ["--method", "mlp", "--robust", "-1"], "robust"),
        (lambda d: np.save(d / "f.npy", np.ones(4344)), ["--out", "{f}"], "is one of the inputs"),
        (lambda d: np.save(d / "f.npy", np.ones(4344)), ["--out", "{txt}"], "name it *.npy"),
        (lambda d: np.save(d / "f.npy", np.ones(4344)), ["--plot", "{f}"], "--plot"),
    ],
)
def test_bad_input_exit_2(pair_files, tmp_path, capsys, make, extra, match):
    make(tmp_path)
    (tmp_path / "bad_map.txt").write_text("1\n2\n3\n")
    np.savetxt(tmp_path / "far_map.txt", np.full(4344, 99999), fmt="%d")
    paths = {
        "bad_map": tmp_path / "bad_map.txt",
        "far_map": tmp_path / "far_map.txt",
        "f": tmp_path / "f.npy",
        "txt": tmp_path / "g.txt",
    }
    argv = [
        "transfer",
        str(pair_files / "wolf0.off"),
        str(pair_files / "wolf1.off"),
        "--function",
        str(tmp_path / "f.npy"),
        "--out",
        str(tmp_path / "g.npy"),
        "--k1",
        "8",
        "--k2",
        "10",
        "--p2p",
        str(pair_files / "id.txt"),
    ]
    argv += [a.format(**paths) for a in extra]
    before = _digests(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jfmaps: error:") and match in err and "\n" not in err
    assert _digests(tmp_path) == before  # nothing written, inputs untouched
