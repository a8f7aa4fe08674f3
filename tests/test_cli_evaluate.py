"""``jfmaps evaluate``: the embedded pair through a manifest gives what ``jfmaps match`` +
``jfmaps eval`` give; bad input gives one line and exit status 2 and writes nothing;
two ``jax.distributed`` processes give what one gives."""

import importlib.util
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
from conftest import digest, read_png, run_cli

from jfmaps import read_p2p
from jfmaps.cli.main import main

HAVE_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None
FAST = ["--k", "20", "--refine", "none"]  # small and quick: the device program is what is tested

pytestmark = pytest.mark.usefixtures("cache_in_tmp")


@pytest.fixture
def manifest(pair_files, tmp_path):
    """A manifest of the embedded pair both ways (identity ground truth, mirror map)."""
    path = tmp_path / "data" / "manifest.json"
    path.parent.mkdir()
    path.write_text(
        json.dumps(
            {
                "tests": {
                    "wolf": {
                        "files": {"wolf0": str(pair_files / "wolf0.off"), "wolf1": str(pair_files / "wolf1.off")},
                        "gt": "identity",
                        "sym": f"{pair_files / 'wolf.sym.txt'}: line i holds the mirror of vertex i",
                        "pairs": [["wolf0", "wolf1"], ["wolf1", "wolf0"]],
                    }
                }
            }
        )
    )
    return path


@pytest.mark.slow
def test_evaluate_equals_match_and_eval(manifest, pair_files, tmp_path, capsys):
    out, plot = tmp_path / "maps", tmp_path / "curves.png"
    plot_args = ["--plot", str(plot)] if HAVE_MATPLOTLIB else []
    before = {p.name: digest(p) for p in pair_files.iterdir()}
    assert main(["evaluate", str(manifest), "--json", "--out", str(out), "--workers", "0", *FAST, *plot_args]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert [r["pair"] for r in rep["pairs"]] == ["wolf:wolf0-wolf1", "wolf:wolf1-wolf0"]
    assert rep["mean"] == pytest.approx(np.mean([r["mean"] for r in rep["pairs"]]))
    assert rep["mean_sym"] <= rep["mean"] < 0.1 and rep["units"].startswith("geodesic")
    assert json.loads((out / "evaluation.json").read_text())["mean"] == rep["mean"]
    if HAVE_MATPLOTLIB:
        img = read_png(plot)
        assert img.shape[:2] == (480, 640) and img[..., :3].std() > 0.05
    # the same maps and errors as one `jfmaps match` + `jfmaps eval` per pair
    src, tgt = pair_files / "wolf0.off", pair_files / "wolf1.off"
    single = tmp_path / "single.txt"
    assert main(["match", str(src), str(tgt), "--out", str(single), *FAST]) == 0
    np.testing.assert_array_equal(read_p2p(out / "wolf" / "wolf0-wolf1.txt"), read_p2p(single))
    capsys.readouterr()
    assert (
        run_cli("eval", src, tgt, single, "--gt", "identity", "--sym-src", pair_files / "wolf.sym.txt", "--json") == 0
    )
    ev = json.loads(capsys.readouterr().out)
    assert (ev["mean"], ev["mean_sym"]) == (rep["pairs"][0]["mean"], rep["pairs"][0]["mean_sym"])
    assert {p.name: digest(p) for p in pair_files.iterdir()} == before


@pytest.mark.slow
def test_evaluate_table_and_workers(manifest, capsys):
    assert main(["evaluate", str(manifest), "--sets", "wolf", "--split", "tests", "--workers", "2", *FAST]) == 0
    text = capsys.readouterr().out
    assert "wolf:wolf0-wolf1" in text and "sym-aware" in text and "mean (2 pairs)" in text


def bad_cases(manifest, pair_files, tmp_path):
    vts_dir = tmp_path / "bad"
    (vts_dir / "corres").mkdir(parents=True)
    for name in ("wolf0", "wolf1"):
        (vts_dir / f"{name}.off").write_bytes((pair_files / f"{name}.off").read_bytes())
    (vts_dir / "corres" / "wolf0.vts").write_text("1\n2\nx\n")
    (vts_dir / "corres" / "wolf1.vts").write_text("1\n2\n3\n")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    return [
        ([str(tmp_path / "none.json")], "no such manifest"),
        ([str(manifest), "--split", "bench"], "no split 'bench'; choose one of tests"),
        ([str(manifest), "--sets", "wolves"], "unknown set 'wolves'"),
        ([str(vts_dir)], "wolf0.vts:3: not an integer"),
        ([str(manifest), "--out", str(pair_files / "wolf0.off")], "is a file, not a folder"),
        ([str(manifest), "--out", str(locked / "maps")], "cannot write there"),
        ([str(manifest), "--plot", str(pair_files / "wolf1.off")], "--plot"),
    ]


def test_evaluate_bad_input(manifest, pair_files, tmp_path, capsys):
    before = {p.name: digest(p) for p in pair_files.iterdir()}
    for argv, message in bad_cases(manifest, pair_files, tmp_path):
        if message == "cannot write there" and os.geteuid() == 0:
            continue  # root writes anywhere
        assert main(["evaluate", *argv, *FAST, "--workers", "0"]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("jfmaps: error:") and message in err, (argv, err)
    assert {p.name: digest(p) for p in pair_files.iterdir()} == before


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_equal_one(manifest, tmp_path):
    """Two local `jax.distributed` processes (each its share of the pairs, results gathered
    on process 0) report what one process reports."""

    def cmd(*extra):
        return [
            sys.executable,
            "-m",
            "jfmaps.cli",
            "evaluate",
            str(manifest),
            "--json",
            "--workers",
            "0",
            *FAST,
            *extra,
        ]

    env = dict(os.environ, JAX_PLATFORMS="cpu")
    one = subprocess.run(cmd("--out", str(tmp_path / "one")), env=env, capture_output=True, text=True, timeout=600)
    assert one.returncode == 0, one.stderr[-2000:]
    port = free_port()
    procs = [
        subprocess.Popen(
            cmd(
                "--out",
                str(tmp_path / f"two{i}"),
                "--coordinator",
                f"localhost:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ),
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    rep1, rep2 = json.loads(one.stdout), json.loads(outs[0][0])
    assert outs[1][0].strip() == ""  # process 1 reports nothing
    assert rep2["n_processes"] == 2 and rep1["n_processes"] == 1
    strip = ("map",)
    assert [{k: v for k, v in r.items() if k not in strip} for r in rep2["pairs"]] == [
        {k: v for k, v in r.items() if k not in strip} for r in rep1["pairs"]
    ]
    assert (rep2["mean"], rep2["mean_sym"]) == (rep1["mean"], rep1["mean_sym"])
    for name in ("wolf0-wolf1.txt", "wolf1-wolf0.txt"):
        np.testing.assert_array_equal(
            read_p2p(tmp_path / "two0" / "wolf" / name), read_p2p(tmp_path / "one" / "wolf" / name)
        )
    assert not (tmp_path / "two1").exists() or not any((tmp_path / "two1").rglob("*.txt"))


@pytest.mark.slow
def test_workers_run_blas_on_one_thread():
    # two workers with OpenBLAS's own threads spin against each other on the eigensolves
    # (30 s instead of 7 s for the 17 bench pairs' 19 meshes on 2 cores)
    from threadpoolctl import threadpool_info

    from jfmaps.evaluate.dataset import _executor

    pool = _executor(1)
    try:
        info = pool.submit(threadpool_info).result()
    finally:
        pool.shutdown()
    blas = [lib for lib in info if lib["user_api"] == "blas"]
    assert blas and all(lib["num_threads"] == 1 for lib in blas)
