"""`jfmaps demo` from the shell: the embedded TOSCA wolf pair (4,344 vertices, identity
truth) matched by the default recipe and by the classical one (``--solver std --orient
none --refine none``), each in a fresh process with an empty cache folder (first call:
every basis and compilation) and again (second call: the caches filled).

Per recipe and call, medians over ``--repeats`` rounds: the match seconds of the
command's ``--json`` report (host preparation and the device program), the command's
wall seconds and peak resident memory (``os.wait4``), and the mean geodesic error.

    python bench/bench_demo.py [--repeats 3] [--json bench/results/demo.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile

from _common import add_json_flag, measured, write_results

RECIPES = (
    ("default", []),
    ("classical", ["--solver", "std", "--orient", "none", "--refine", "none"]),
)


def run(flags: list[str], repeats: int) -> dict:
    """Medians of the first and second calls of ``jfmaps demo --json`` with ``flags``."""
    calls: list[list[dict]] = [[], []]
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, JFMAPS_CACHE_DIR=tmp + "/cache")
            cmd = [sys.executable, "-m", "jfmaps.cli", "demo", "--no-plot", "--json", *flags]
            for call in calls:
                m = measured(cmd, env, tmp)
                call.append({**m, "report": json.loads(m["stdout"])})
    first = calls[0][0]["report"]
    return {
        "error": first["eval"]["mean"],
        "vertices": first["n_src"],
        "match_s": [statistics.median(c["report"]["basis_s"] + c["report"]["match_s"] for c in cs) for cs in calls],
        "wall_s": [statistics.median(c["wall_s"] for c in cs) for cs in calls],
        "peak_rss_mb": [round(statistics.median(c["peak_mib"] for c in cs)) for cs in calls],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    add_json_flag(ap, "demo")
    args = ap.parse_args()
    rows = []
    for name, flags in RECIPES:
        r = run(flags, args.repeats)
        rows.append({"recipe": name, "flags": " ".join(flags), **r})
        print(
            f"{name}: error {r['error']:.4f}, match s {r['match_s'][0]:.1f} / {r['match_s'][1]:.1f}, "
            f"wall s {r['wall_s'][0]:.1f} / {r['wall_s'][1]:.1f}, peak {r['peak_rss_mb']} MiB",
            flush=True,
        )
    write_results(
        args.json,
        units="seconds (wall), MB (peak resident set, MiB), geodesic error / sqrt(area)",
        conditions=f"medians of {args.repeats} fresh processes per call; a second call reuses the basis and "
        "compilation caches; wall and peak RSS from os.wait4",
        pair="embedded TOSCA wolf0 -> wolf1",
        vertices=rows[0]["vertices"],
        repeats=args.repeats,
        recipes=rows,
    )


if __name__ == "__main__":
    main()
