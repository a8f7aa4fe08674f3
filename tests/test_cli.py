import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import assert_picture, digest, run_cli

from jfmaps import read_p2p
from jfmaps.cli.main import main
from jfmaps.viz import PANEL_PX

HAVE_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None


pytestmark = pytest.mark.usefixtures("cache_in_tmp")


@pytest.mark.slow
def test_match_then_eval_round_trip(pair_files, tmp_path, capsys):
    src, tgt = pair_files / "wolf0.off", pair_files / "wolf1.off"
    before = digest(src), digest(tgt)
    out, plot = tmp_path / "map.txt", tmp_path / "match.png"
    plot_args = ["--plot", str(plot)] if HAVE_MATPLOTLIB else []  # the --plot flag, where it can run
    assert main(["match", str(src), str(tgt), "--out", str(out), "--k", "20", "--json", *plot_args]) == 0
    rep = json.loads(capsys.readouterr().out)
    if HAVE_MATPLOTLIB:
        assert rep["plot"] == str(plot)
        assert_picture(plot, (4 * PANEL_PX, PANEL_PX + 30))
    for key in ("load_s", "basis_s", "match_s", "total_s"):
        assert rep[key] >= 0
    assert rep["n_src"] == rep["n_tgt"] == 4344 and rep["settings"]["k"] == 20
    p2p = read_p2p(out, n2=4344)
    assert p2p.min() >= 0 and p2p.max() < 4344
    assert (digest(src), digest(tgt)) == before
    assert run_cli("eval", src, tgt, out, "--gt", "identity", "--sym-src", pair_files / "wolf.sym.txt", "--json") == 0
    ev = json.loads(capsys.readouterr().out)
    assert 0 <= ev["mean"] < 0.05 and ev["mean_sym"] <= ev["mean"]
    assert len(ev["curve"]["thresholds"]) == len(ev["curve"]["fraction"]) == 101
    assert main(["eval", str(src), str(tgt), str(out), "--gt", "identity"]) == 0
    assert "mean geodesic error" in capsys.readouterr().out


@pytest.mark.slow
def test_match_with_landmarks(pair_files, tmp_path, capsys):
    lm = tmp_path / "lm.txt"
    lm.write_text("0 0\n1000 1000\n3000 3000\n")
    out = tmp_path / "map.txt"
    assert (
        main(
            [
                "match",
                str(pair_files / "wolf0.off"),
                str(pair_files / "wolf1.off"),
                "--out",
                str(out),
                "--landmarks",
                str(lm),
                "--refine",
                "none",
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["n_landmarks"] == 3


@pytest.mark.slow
def test_match_flags_reach_the_settings(pair_files, tmp_path, capsys):
    out = tmp_path / "map.txt"
    flags = "--triangulation intrinsic_delaunay --search float64 --zoomout-subsample 1000 --candidates none --json"
    assert run_cli("match", pair_files / "wolf0.off", pair_files / "wolf1.off", "--out", out, *flags.split()) == 0
    settings = json.loads(capsys.readouterr().out)["settings"]
    assert (settings["triangulation"], settings["search"], settings["zoomout_subsample"], settings["candidates"]) == (
        "intrinsic_delaunay",
        "float64",
        1000,
        [],
    )
    assert run_cli("eval", pair_files / "wolf0.off", pair_files / "wolf1.off", out, "--gt", "identity", "--json") == 0
    assert json.loads(capsys.readouterr().out)["mean"] < 0.01


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--icp-iters", "3"], "--icp-iters needs --refine icp"),
        (["--refine", "icp", "--k-final", "60"], "--k-final needs --refine zoomout"),
        (["--solver", "std", "--orient", "preserve"], "--orient preserve needs --solver comm"),
        (["--solver", "std", "--candidates", "0.1:1e-3"], "--candidates needs --solver comm"),
        (["--w-comm", "-1"], "comm weight must be finite and non-negative"),
        (["--refine", "none", "--seeds", "3"], "--seeds needs --refine zoomout"),
        (["--seeds", "1"], "--seeds must be 0 (none) or at least 2"),
        (["--screen-k", "200"], "--screen-k (200) must be at most --k-final (100)"),
        (["--screen-k", "20"], "need seeds < screen_k and k < --screen-k"),
    ],
)
def test_recipe_flags_that_need_another_flag(pair_files, tmp_path, capsys, flags, message):
    out = tmp_path / "map.txt"
    argv = ["match", str(pair_files / "wolf0.off"), str(pair_files / "wolf1.off"), "--out", str(out), *flags]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_standard_solver_alone_turns_the_orientation_off(pair_files, tmp_path, capsys):
    out = tmp_path / "map.txt"
    flags = "--solver std --refine none --k 20 --json"
    assert run_cli("match", pair_files / "wolf0.off", pair_files / "wolf1.off", "--out", out, *flags.split()) == 0
    rep = json.loads(capsys.readouterr().out)
    assert (rep["settings"]["solver"], rep["settings"]["orient"], rep["solver"]["iterations"]) == ("std", "none", 0)


def test_eval_with_vts(pair_files, tmp_path, capsys):
    src, tgt = pair_files / "wolf0.off", pair_files / "wolf1.off"
    idx = np.arange(1, 4345)
    np.savetxt(tmp_path / "a.vts", idx, fmt="%d")
    np.savetxt(tmp_path / "map.txt", np.arange(4344), fmt="%d")
    assert (
        run_cli("eval", src, tgt, tmp_path / "map.txt", "--gt-src", tmp_path / "a.vts", "--gt-tgt", tmp_path / "a.vts")
        == 0
    )
    assert "0.0000" in capsys.readouterr().out


@pytest.mark.slow
def test_demo(tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib")
    monkeypatch.chdir(tmp_path)
    assert main(["demo"]) == 0
    text = capsys.readouterr().out
    assert "mean geodesic error" in text and (tmp_path / "demo_map.txt").is_file()
    assert "demo_match.png" in text
    assert_picture(tmp_path / "demo_match.png", (4 * PANEL_PX, PANEL_PX + 30))


@pytest.mark.slow
def test_demo_without_matplotlib_warns_and_succeeds(tmp_path, monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--k", "10", "--k-descr", "20", "--refine", "none"]) == 0
    out, err = capsys.readouterr()
    assert "mean geodesic error" in out and (tmp_path / "demo_map.txt").is_file()
    assert err.count("\n") == 1 and err.startswith("jfmaps: warning: no picture") and "jfmaps[viz]" in err
    assert not (tmp_path / "demo_match.png").exists()
    assert main(["demo", "--no-plot", "--k", "10", "--k-descr", "20", "--refine", "none"]) == 0
    assert capsys.readouterr().err == ""


def test_eval_plot(pair_files, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    src, tgt, out = pair_files / "wolf0.off", pair_files / "wolf1.off", tmp_path / "map.txt"
    p2p = np.arange(4344)
    p2p[::10] = p2p[::10][::-1]  # one vertex in ten sent far away
    np.savetxt(out, p2p, fmt="%d")
    assert main(["eval", str(src), str(tgt), str(out), "--gt", "identity", "--plot", str(tmp_path / "e.png")]) == 0
    assert "picture written to" in capsys.readouterr().out
    assert_picture(tmp_path / "e.png", (2 * PANEL_PX + 90 + 460, PANEL_PX + 30))


def test_view(pair_files, tmp_path, capsys):
    pytest.importorskip("plotly")
    src, tgt = pair_files / "wolf0.off", pair_files / "wolf1.off"
    np.savetxt(tmp_path / "map.txt", np.arange(4344), fmt="%d")
    np.savetxt(tmp_path / "a.vts", np.arange(1, 4345, 3), fmt="%d")
    assert (
        main(
            [
                "view",
                str(src),
                str(tgt),
                str(tmp_path / "map.txt"),
                "--gt-src",
                str(tmp_path / "a.vts"),
                "--gt-tgt",
                str(tmp_path / "a.vts"),
                "--out",
                str(tmp_path / "m.html"),
            ]
        )
        == 0
    )
    assert "error map" in capsys.readouterr().out
    assert "geodesic error (mean 0.0000)" in (tmp_path / "m.html").read_text()
    assert (
        main(["view", str(src), str(tgt), str(tmp_path / "map.txt"), "--out", str(tmp_path / "p.html"), "--up=-y"]) == 0
    )
    html = (tmp_path / "p.html").read_text()
    assert "geodesic error" not in html and '"up":{"x":0.0,"y":-1.0,"z":0.0}' in html


@pytest.mark.parametrize(
    "argv, match",
    [
        (["match", "missing1.off", "missing2.off"], "no such file"),
        (["eval", "{src}", "{tgt}", "{bad_map}", "--gt", "identity"], "has 3 lines"),
        (["eval", "{src}", "{tgt}", "{map}"], "give the ground truth"),
        (["match", "{src}", "{tgt}", "--out", "{src}"], "is one of the inputs"),
        (["match", "{src}", "{tgt}", "--k", "0"], "--k must be an integer >= 1"),
        (["match", "{src}", "{tgt}", "--k", "60", "--k-final", "50"], "--k-final (50) must exceed --k (60)"),
        (["match", "{src}", "{tgt}", "--landmarks", "{bad_map}"], "expected 2 integer(s)"),
        (["match", "{tri}", "{tri}"], "only 3 vertices"),
        (["match", "{src}", "{tgt}", "--plot", "{src}"], "--plot"),
        (["eval", "{src}", "{tgt}", "{map}", "--gt", "identity", "--plot", "{map}"], "is one of the inputs"),
        (["view", "missing.off", "{tgt}", "{map}"], "no such file"),
        (["view", "{src}", "{tgt}", "{bad_map}"], "has 3 lines"),
        (["view", "{src}", "{tgt}", "{far_map}"], "out of range"),
        (["view", "{src}", "{tgt}", "{map}", "--out", "{map}"], "is one of the inputs"),
        (["view", "{src}", "{tgt}", "{map}", "--out", "{tgt}"], "is one of the inputs"),
        (["view", "{src}", "{tgt}", "{map}", "--gt-src", "{map}"], "give the ground truth"),
        (["view", "{src}", "{tri}", "{map}"], "4344 lines but the target mesh has 3"),
        (["match", "{src}", "{tgt}", "--candidates", "0.1"], "W_COMM:W_ORIENT"),
        (["match", "{src}", "{tgt}", "--candidates", "0.1:-1"], "non-negative"),
        (["match", "{src}", "{tgt}", "--workers", "1"], "--workers applies to --pairs"),
        (["match", "{src}"], "give SRC and TGT"),
    ],
)
def test_bad_input_one_line_exit_2(pair_files, tmp_path, capsys, argv, match):
    (tmp_path / "bad_map.txt").write_text("1\n2\n3\n")
    (tmp_path / "tri.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    np.savetxt(tmp_path / "map.txt", np.arange(4344), fmt="%d")
    np.savetxt(tmp_path / "far_map.txt", np.arange(4344) * 2, fmt="%d")
    paths = {
        "src": pair_files / "wolf0.off",
        "tgt": pair_files / "wolf1.off",
        "bad_map": tmp_path / "bad_map.txt",
        "map": tmp_path / "map.txt",
        "far_map": tmp_path / "far_map.txt",
        "tri": tmp_path / "tri.off",
    }
    before = {k: digest(p) for k, p in paths.items()}
    assert main([a.format(**paths) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jfmaps: error:") and match in err and "\n" not in err
    assert {k: digest(p) for k, p in paths.items()} == before


@pytest.mark.slow
def test_console_script_no_traceback(tmp_path):
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n100 10 0\n")
    r = subprocess.run(
        [sys.executable, "-m", "jfmaps.cli", "match", str(bad), str(bad)], capture_output=True, text=True
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and "truncated" in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("env, expected", [(None, "False 0"), ("1", "True 1")])
def test_cli_turns_numpys_huge_pages_off_unless_told(env, expected):
    # a fresh process: the setting is process-wide; an explicit NUMPY_MADVISE_HUGEPAGE wins
    code = (
        "import os\n"
        "from jfmaps.cli import main\n"
        "from jfmaps.hostmem import _switches\n"
        "main(['eval', 'missing.off', 'missing.off', 'missing.txt', '--gt', 'identity'])\n"
        "print(_switches()[0](), os.environ['NUMPY_MADVISE_HUGEPAGE'])\n"
    )
    environ = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    if env is not None:
        environ["NUMPY_MADVISE_HUGEPAGE"] = env
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == expected.split()


@pytest.mark.slow
@pytest.mark.parametrize("entry, frozen", [("console_main", "True"), ("main", "False")])
def test_console_script_leaves_the_last_collections_to_the_os_and_runs_the_atexit_handlers(entry, frozen):
    # a fresh process; the handler registered before the call runs after console_main's
    # (atexit is LIFO): it sees the objects frozen (no collection at exit walks them), and it
    # still runs; main alone (a notebook's, a test's) leaves the collector as it is
    code = (
        "import atexit, gc\n"
        f"from jfmaps.cli import {entry} as run\n"
        "atexit.register(lambda: print('frozen', gc.get_freeze_count() > 0))\n"
        "run(['eval', 'missing.off', 'missing.off', 'missing.txt', '--gt', 'identity'])\n"
        "run(['eval', 'missing.off', 'missing.off', 'missing.txt', '--gt', 'identity'])\n"
        "print('before exit', gc.get_freeze_count())\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["before", "exit", "0", "frozen", frozen]


def test_settings_file_round_trip_and_bad_files(pair_files, tmp_path, capsys):
    """``--print-config`` writes the settings a call would use; ``--config`` reads them
    back (flags given on the command line win); a bad file is one line and exit 2, and the
    file is never written to."""
    src, tgt = pair_files / "wolf0.off", pair_files / "wolf1.off"
    assert run_cli("match", src, tgt, "--k", 24, "--refine", "icp", "--w-comm", 0.5, "--print-config") == 0
    text = capsys.readouterr().out
    assert 'refine = "icp"' in text and "k = 24" in text and "w_comm = 0.5" in text
    recipe = tmp_path / "recipe.toml"
    recipe.write_text(text)
    assert run_cli("match", src, tgt, "--config", recipe, "--print-config") == 0
    assert capsys.readouterr().out == text
    assert run_cli("match", src, tgt, "--config", recipe, "--k", 20, "--print-config") == 0
    assert "k = 20" in capsys.readouterr().out
    # the file's settings reach the match
    out = tmp_path / "map.txt"
    assert run_cli("match", src, tgt, "--config", recipe, "--out", out, "--json") == 0
    settings = json.loads(capsys.readouterr().out)["settings"]
    assert (settings["k"], settings["refine"], settings["w_comm"]) == (24, "icp", 0.5)
    assert recipe.read_text() == text
    for body, word in (("kk = 3\n", "'kk' is not a setting"), ("k = [\n", "not a TOML file"), ('k = "x"\n', "--k")):
        bad = tmp_path / "bad.toml"
        bad.write_text(body)
        assert run_cli("match", src, tgt, "--config", bad, "--out", out) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and word in err, err
        assert bad.read_text() == body
    # transfer and learn settings are settings too
    assert (
        run_cli("transfer", src, tgt, "--function", src, "--out", tmp_path / "g.npy", "--steps", 7, "--print-config")
        == 0
    )
    assert "steps = 7" in capsys.readouterr().out


FAST_RECIPE = ["--k", "10", "--k-descr", "20", "--refine", "none"]


@pytest.mark.slow
def test_match_list_gives_each_pairs_map(pair_files, tmp_path, capsys):
    """``jfmaps match --pairs LIST``: every line's map, the same as one call per pair;
    paths relative to the list's folder; inputs untouched."""
    src, tgt = pair_files / "wolf0.off", pair_files / "wolf1.off"
    before = digest(src), digest(tgt)
    (tmp_path / "maps").mkdir()
    listing = tmp_path / "pairs.txt"
    listing.write_text(f"# two pairs\n{src} {tgt} maps/a.txt\n\n{tgt} {src} maps/b.txt  # the other way\n")
    assert main(["match", "--pairs", str(listing), "--workers", "1", "--json", *FAST_RECIPE]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert [p["out"] for p in rep["pairs"]] == [str(tmp_path / "maps" / n) for n in ("a.txt", "b.txt")]
    assert rep["settings"]["k"] == 10 and rep["total_s"] >= rep["match_s"] >= 0
    for (s, t), name in (((src, tgt), "a.txt"), ((tgt, src), "b.txt")):
        one = tmp_path / f"one-{name}"
        assert main(["match", str(s), str(t), "--out", str(one), *FAST_RECIPE]) == 0
        assert (tmp_path / "maps" / name).read_text() == one.read_text()
    assert (digest(src), digest(tgt)) == before


@pytest.mark.parametrize(
    "lines, extra, match",
    [
        ("{src} {tgt}\n", [], "expected 'SRC TGT OUT'"),
        ("{src} missing.off out.txt\n", [], "is not a file"),
        ("{src} {tgt} nowhere/out.txt\n", [], "does not exist; create it first"),
        ("{src} {tgt} {tgt}\n", [], "is one of the input meshes"),
        ("{src} {tgt} out.txt\n{tgt} {src} out.txt\n", [], "appears twice"),
        ("# nothing\n", [], "no pairs"),
        ("{src} {tgt} out.txt\n", ["--out", "x.txt"], "drop --out"),
        ("{src} {tgt} out.txt\n", ["{src}"], "drop SRC/TGT"),
    ],
)
def test_bad_pair_list_one_line_exit_2(pair_files, tmp_path, capsys, lines, extra, match):
    paths = {"src": pair_files / "wolf0.off", "tgt": pair_files / "wolf1.off"}
    listing = tmp_path / "pairs.txt"
    listing.write_text(lines.format(**paths))
    before = {k: digest(p) for k, p in paths.items()}
    assert main(["match", *[a.format(**paths) for a in extra], "--pairs", str(listing)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jfmaps: error:") and match in err and "\n" not in err
    assert {k: digest(p) for k, p in paths.items()} == before
    assert not (tmp_path / "out.txt").exists()
