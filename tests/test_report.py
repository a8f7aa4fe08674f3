"""bench/report.py: RESULTS.md rendered from bench/results/*.json (no shared data needed)."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def report():
    spec = importlib.util.spec_from_file_location("bench_report", ROOT / "bench" / "report.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


STAMP = {"commit": "abc1234", "date": "2026-12-23T12:00:00+00:00", "machine": "2 cores (x86_64), jax 0.9.2"}


def robust_file(pairs: dict) -> dict:
    """A bench_robust.py results file: a sample, its table and per-recipe records."""
    summary = {
        r: {"pairs": len(e), "mean": m, "median": md, "above_0.1": a1, "above_0.2": a2}
        for r, (e, m, md, a1, a2) in pairs.items()
    }
    return {
        "command": "bench/bench_robust.py --pairs 2",
        **STAMP,
        "sample": {"split": "train", "sets": "faust_r", "pairs": 2, "seed": 1, "exclude": []},
        "table": {"faust_r": summary},
        "recipes": {r: {"commit": "abc1234", "seconds": 10.0, "errors": e} for r, (e, *_) in pairs.items()},
    }


def write(folder: Path, name: str, doc: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.json").write_text(json.dumps(doc))


def test_table_helper(report):
    assert report.table(["a", "b"], [["1", ""], ["2", "x"]], align="lr") == (
        "| a | b |\n|---|---:|\n| 1 | |\n| 2 | x |"
    )


def test_fixture_renders_the_expected_table(report, tmp_path):
    errors = {"faust_r:a-b": 0.0211, "faust_r:c-d": 0.0579}
    doc = robust_file({"default": (errors, 0.0395, 0.0211, 1, 0), "smallest-defect": (errors, 0.07368, 0.021079, 3, 3)})
    write(tmp_path, "robust_choice", doc)
    text = report.render(tmp_path)
    assert (
        "**Chosen on** 2 pairs per train set (seed 1):\n\n"
        "| set | pairs | default | smallest-defect |\n"
        "|---|---|---|---|\n"
        "| faust_r | 2 | 0.0395 / 0.0211 (1, 0) | 0.0737 / 0.0211 (3, 3) |\n\n"
        "*Reproduce:* `python bench/bench_robust.py --pairs 2`; measured 2026-12-23 at commit abc1234; "
        "machine: 2 cores (x86_64), jax 0.9.2. Recipes measured at: default abc1234, smallest-defect abc1234."
    ) in text
    assert text.startswith(report.GENERATED + "\n")
    assert "## The default recipe on shapes nobody tuned on" in text
    assert "carried over" not in text


def test_the_finalists_study_renders_each_rule(report, tmp_path):
    cell = {"pairs": 2, "mean": 0.0395, "median": 0.0211, "above_0.1": 1, "above_0.2": 0}
    rules = {r: dict(cell) for r in report.FINALIST_RULES}
    rules["best-start"] = {"pairs": 2, "mean": 0.02, "median": 0.0199, "above_0.1": 0, "above_0.2": 0}
    doc = {
        "command": "bench/bench_finalists.py --pairs 2",
        **STAMP,
        "sample": {"split": "train", "sets": "faust_r", "pairs": 2, "seed": 1, "exclude": []},
        "finalist_defect": 0.15,
        "table": {"faust_r": rules},
    }
    write(tmp_path, "finalists", doc)
    text = report.render(tmp_path)
    assert "### How the finalists are compared" in text and "less 0.15 times the defect" in text
    assert (
        "On 2 pairs per train set (seed 1):\n\n"
        "| set | pairs | default | no-tiebreak | coverage | curvature | wks | two-finalists | best-finalist "
        "| best-start |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
        "| faust_r | 2 |" + " 0.0395 / 0.0211 (1, 0) |" * 7 + " 0.0200 / 0.0199 (0, 0) |"
    ) in text


def test_carried_over_figures_are_marked(report, tmp_path):
    row = {
        "pair": "FAUST 5k a-b (closed)",
        "n1": 5000,
        "n2": 5000,
        "faces": 9996,
        "plot_correspondence_s": 0.61,
        "mplot3d_s": 0.96,
        "plot_error_map_s": 0.68,
        "write_viewer_s": 1.23,
        "html_mb": 6.1,
        "geodesic_errors_s": 5.69,
    }
    doc = {
        "carried_over": True,
        "command": "python bench/bench_viz.py --repeats 5",
        "commit": "d169b05",
        "date": "2026-12-15",
        "machine": "2 cores (x86_64)",
        "parts": {"pairs": {"measured": {"conditions": "load 8-14"}, "rows": [row]}},
    }
    write(tmp_path, "viz", doc)
    text = report.render(tmp_path)
    assert "| FAUST 5k a-b (closed) | 5000/5000 | 9996 | 0.61 | 0.96 | 0.68 | 1.23 | 6.1 | 5.69 |" in text
    assert (
        "*Reproduce:* `python bench/bench_viz.py --repeats 5`; carried over, measured 2026-12-15 "
        "(recorded at commit d169b05); machine: 2 cores (x86_64); load 8-14."
    ) in text


def test_carried_cells_keep_bold_digits_and_text(report):
    row = {"wall_runs": [9.7, 9.4], "wall_s": 17.8, "load_s": 67.2, "rss_gb": [0.94, 0.97], "digits": {"load_s": 1}}
    row["bold"] = ["wall_s"]
    assert report.cell("{wall_runs:list.1f}", row) == "9.7, 9.4"
    assert report.cell("{wall_s:.1f}", row) == "**17.8**"
    assert report.cell("{load_s:.2f}", row) == "67.2"
    assert report.cell("{rss_gb:range.2f}", row) == "0.94-0.97"
    assert report.cell("{n_original:,} -> {n_subdivided:,}", {"n_original": ""}) == ""
    assert report.cell("{x:.4f}", {"x": 0}) == "0"


def test_section_order_is_stable(report):
    text = report.render(ROOT / "bench" / "results")
    headings = [line[3:] for line in text.splitlines() if line.startswith("## ")]
    assert headings == [
        "The default recipe on shapes nobody tuned on",
        "Accuracy against pyfmaps: the classical pipeline",
        "Descriptor commutativity: thesis figures 2.1-2.4",
        "Intrinsic Delaunay Laplacian",
        "Speed: Laplacian, eigenbasis and descriptors",
        "Speed: the solver",
        "Speed: ZoomOut",
        "Speed: the whole pipeline",
        "Scale: the exact path",
        "Dense meshes",
        "Point clouds",
        "Learned descriptors",
        "Learned descriptor weights",
        "Function transfer: product-preserving (thesis tables 3.1-3.3)",
        "Function transfer: MLP (thesis chapter 4)",
        "Whole datasets: `jfmaps evaluate`",
        "Pictures",
    ]
    assert "issue" not in "\n".join(headings).lower() and "session" not in "\n".join(headings).lower()


def test_check_detects_a_stale_file(report, tmp_path, capsys):
    results, out = tmp_path / "results", tmp_path / "RESULTS.md"
    errors = {"faust_r:a-b": 0.02}
    write(results, "robust_choice", robust_file({"default": (errors, 0.02, 0.02, 0, 0)}))
    args = ["--results", str(results), "--out", str(out)]
    assert report.main(["--check", *args]) == 1  # no file yet
    assert report.main(args) == 0
    assert out.read_text() == report.render(results)
    assert report.main(["--check", *args]) == 0
    out.write_text(out.read_text().replace("0.0200", "0.0300"))  # edited by hand
    assert report.main(["--check", *args]) == 1
    assert report.main(args) == 0
    write(results, "robust_choice", robust_file({"default": (errors, 0.03, 0.02, 0, 0)}))  # a new measurement
    assert report.main(["--check", *args]) == 1
    assert "not what bench/report.py renders" in capsys.readouterr().err
