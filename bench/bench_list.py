"""Many pairs from the shell: one ``jfmaps match --pairs LIST`` against one ``jfmaps match
SRC TGT`` per pair (issue 32), in fresh processes, the basis and compilation caches warm
for both (one warm-up list call first), the two alternating; the maps compared file by
file.

Pairs: the first ``--pairs`` bench pairs of FAUST_5k, TOSCA_5k and FAUST_a (meshes of
4,300-6,900 vertices, so several padded sizes). Wall seconds per repeat and their median;
the ratio of the medians.

    python bench/bench_list.py [--pairs 20] [--repeats 2] [--json bench/results/list.json]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import add_json_flag, shared_root, write_results

from jfmaps.data.datasets import read_manifest

SETS = ["faust_5k", "tosca_5k", "faust_a"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=2)
    add_json_flag(ap, "list")
    args = ap.parse_args()
    specs = read_manifest(shared_root() / "manifest.json", "bench", SETS).pairs[: args.pairs]
    cli = [sys.executable, "-m", "jfmaps.cli", "match"]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        env = dict(os.environ, JFMAPS_CACHE_DIR=str(work / "cache"))
        for d in ("list", "one"):
            (work / d).mkdir()
        listing = work / "pairs.txt"
        listing.write_text("".join(f"{s.path1} {s.path2} list/{i}.txt\n" for i, s in enumerate(specs)))

        def run_list() -> float:
            t0 = time.perf_counter()
            subprocess.run([*cli, "--pairs", str(listing)], check=True, env=env, capture_output=True, cwd=work)
            return time.perf_counter() - t0

        def run_each() -> float:
            t0 = time.perf_counter()
            for i, s in enumerate(specs):
                cmd = [*cli, str(s.path1), str(s.path2), "--out", f"one/{i}.txt"]
                subprocess.run(cmd, check=True, env=env, capture_output=True, cwd=work)
            return time.perf_counter() - t0

        warm_up = run_list()
        times: dict[str, list[float]] = {"list": [], "each": []}
        for r in range(args.repeats):
            for name in ("list", "each") if r % 2 == 0 else ("each", "list"):
                times[name].append(run_list() if name == "list" else run_each())
        same = all(
            (work / "list" / f"{i}.txt").read_text() == (work / "one" / f"{i}.txt").read_text()
            for i in range(len(specs))
        )
    med = {k: statistics.median(v) for k, v in times.items()}
    print(
        f"{len(specs)} pairs: one list call {med['list']:.1f} s, one call per pair {med['each']:.1f} s "
        f"({med['each'] / med['list']:.2f}x); warm-up list call {warm_up:.1f} s; identical maps: {same}"
    )
    write_results(
        args.json,
        pairs=[s.name for s in specs],
        seconds=times,
        median_s=med,
        ratio=med["each"] / med["list"],
        warm_up_s=warm_up,
        identical_maps=same,
    )


if __name__ == "__main__":
    main()
