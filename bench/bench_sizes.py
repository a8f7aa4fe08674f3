"""New pairs of sizes matched before: one ``jfmaps match SRC TGT`` per pair in fresh
processes, in order, from an empty cache folder (no basis, no compiled program), so that
a call compiles only when no earlier call left a program for its pair's (padded) sizes:
this tree against a ``--baseline`` checkout of another commit (without the size grid of
`jfmaps.matching.shape.padded_size`, every new pair of vertex counts compiles), the two
alternating pair by pair, each with its own cache folder; the maps compared file by file.

Pairs: the bench pairs of SCAPE_a, SMAL_r and FAUST_a (remeshed independently: 5,200-6,900
vertices, nearly every mesh its own count). Per call: wall seconds and whether it wrote a
new exported program (it compiled). Totals and the ratio.

    python bench/bench_sizes.py --baseline /tmp/wt [--json bench/results/sizes.json]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

from _common import add_json_flag, shared_root, write_results

from jfmaps.data.datasets import read_manifest
from jfmaps.matching.shape import padded_size
from jfmaps.mesh.io import load_mesh

SETS = ["scape_a", "smal_r", "faust_a"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, required=True, help="a checkout of the commit to compare with")
    add_json_flag(ap, "sizes")
    args = ap.parse_args()
    baseline = args.baseline.resolve()
    if not (baseline / "jfmaps" / "__init__.py").is_file():
        ap.error(f"--baseline {baseline}: not a jfmaps checkout (no jfmaps/__init__.py); pass a git worktree")
    base_commit = subprocess.run(
        ["git", "-C", str(baseline), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    warnings.simplefilter("ignore")  # (the meshes' validation notes, here only read for their sizes)
    specs = read_manifest(shared_root() / "manifest.json", "bench", SETS).pairs
    trees = {"this": Path(__file__).resolve().parents[1], "baseline": baseline}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in trees:
            (work / name).mkdir()

        def run(name: str, i: int, spec) -> dict:
            cache = work / name / "cache"
            env = dict(os.environ, JFMAPS_CACHE_DIR=str(cache), PYTHONPATH=str(trees[name]))
            programs = cache / "programs"
            before = len(list(programs.iterdir())) if programs.exists() else 0
            cmd = [sys.executable, "-m", "jfmaps.cli", "match", str(spec.path1), str(spec.path2)]
            t0 = time.perf_counter()
            subprocess.run([*cmd, "--out", f"{name}/{i}.txt"], check=True, env=env, capture_output=True, cwd=work)
            wall = time.perf_counter() - t0
            return {"wall_s": wall, "compiled": len(list(programs.iterdir())) > before}

        for i, spec in enumerate(specs):
            n = [load_mesh(p).n_vertices for p in (spec.path1, spec.path2)]
            order = ("this", "baseline") if i % 2 == 0 else ("baseline", "this")
            runs = {name: run(name, i, spec) for name in order}
            rows.append({"pair": spec.name, "vertices": n, "padded": padded_size(max(n)), **runs})
            print(
                f"{spec.name} {n}: this {runs['this']['wall_s']:.1f} s"
                f"{' (compiled)' if runs['this']['compiled'] else ''}, baseline {runs['baseline']['wall_s']:.1f} s"
                f"{' (compiled)' if runs['baseline']['compiled'] else ''}",
                flush=True,
            )
        same = all(
            (work / "this" / f"{i}.txt").read_text() == (work / "baseline" / f"{i}.txt").read_text()
            for i in range(len(specs))
        )
    total = {name: sum(r[name]["wall_s"] for r in rows) for name in trees}
    compiled = {name: sum(r[name]["compiled"] for r in rows) for name in trees}
    print(
        f"{len(rows)} pairs: this {total['this']:.1f} s ({compiled['this']} compiled), baseline "
        f"{total['baseline']:.1f} s ({compiled['baseline']} compiled): {total['baseline'] / total['this']:.2f}x; "
        f"identical maps: {same}"
    )
    write_results(
        args.json,
        baseline=base_commit,
        pairs=rows,
        total_s=total,
        compiled=compiled,
        ratio=total["baseline"] / total["this"],
        identical_maps=same,
    )


if __name__ == "__main__":
    main()
