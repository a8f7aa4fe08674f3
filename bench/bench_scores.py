"""How well the ground-truth-free scores rank ZoomOut's starts: every start of the default
recipe (the weight candidates' fits and the sign seeds, each screened by the fast ZoomOut
to k = 50) scored against the ground truth, on a seeded sample of a split's pairs.

Per set: the mean over pairs of Spearman's rank correlation between each score and the
starts' true errors (both scores keep low values, so +1 is a perfect predictor), how
often the kept start is within 10% of the best start's error, and the mean error of the
kept start against the best start's (the head-room of a better selection). Errors are of
each start's screened map's point map (mean geodesic error / sqrt(source area), Dijkstra
on the edge graph), not of the final refinement.

    python bench/bench_scores.py [--split train] [--sets faust_r,scape_r,smal_r] [--pairs 20]
        [--seed 0] [--json bench/results/scores.json]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from _common import add_sample_flags, load_pair, print_table, sampled_dataset, shared_root, write_results
from scipy.stats import spearmanr

import jfmaps


def score_pair(pair) -> dict:
    """Each start's label, orientation score, spectral defect and true error, and the kept
    start, for one pair under the default recipe."""
    res = jfmaps.match(pair.mesh1, pair.mesh2)
    sel = res.selection
    C = sel["C_12"]
    k = C.shape[-1]
    b1, b2 = jfmaps.truncate(res.basis1, k), jfmaps.truncate(res.basis2, k)
    errors = [
        jfmaps.geodesic_errors(pair.mesh1, np.asarray(jfmaps.fmap_to_p2p(jnp.asarray(c), b1, b2)), pair.gt).mean
        for c in C
    ]
    return {
        "starts": sel["starts"],
        "orientation": sel["orientation"],
        "defect": sel["defect"],
        "error": errors,
        "chosen": sel["chosen"],
        "final": jfmaps.geodesic_errors(pair.mesh1, res.p2p_21, pair.gt).mean,
    }


def set_summary(rows: list[dict]) -> dict:
    rho = {s: [] for s in ("orientation", "defect")}
    within, kept, best = [], [], []
    for r in rows:
        err = np.asarray(r["error"])
        for s in rho:
            rho[s].append(float(spearmanr(r[s], err).statistic))
        within.append(bool(err[r["chosen"]] <= 1.1 * err.min()))
        kept.append(float(err[r["chosen"]]))
        best.append(float(err.min()))
    return {
        "pairs": len(rows),
        **{f"spearman_{s}": float(np.nanmean(v)) for s, v in rho.items()},
        "kept_within_10pct": float(np.mean(within)),
        "kept_error": float(np.mean(kept)),
        "best_error": float(np.mean(best)),
        "final_error": float(np.mean([r["final"] for r in rows])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sample_flags(ap, pairs=20)
    ap.add_argument("--json", type=Path, default=Path(__file__).parent / "results" / "scores.json")
    args = ap.parse_args()
    root = shared_root()
    dataset = sampled_dataset(args, root)
    per_pair = {}
    for spec in dataset.pairs:
        pair = load_pair(args.split, spec.set_name, spec.path1.stem, spec.path2.stem, root)
        per_pair[spec.name] = {"set": spec.set_name, **score_pair(pair)}
    sets = list(dict.fromkeys(v["set"] for v in per_pair.values()))
    table = {s: set_summary([v for v in per_pair.values() if v["set"] == s]) for s in sets}
    rows = [
        [
            s,
            str(t["pairs"]),
            f"{t['spearman_orientation']:+.2f}",
            f"{t['spearman_defect']:+.2f}",
            f"{t['kept_within_10pct']:.0%}",
            f"{t['kept_error']:.4f}",
            f"{t['best_error']:.4f}",
            f"{t['final_error']:.4f}",
        ]
        for s, t in table.items()
    ]
    header = ["set", "pairs", "rho orientation", "rho defect", "kept within 10%", "kept", "best start", "final"]
    print_table(header, rows)
    write_results(
        args.json,
        units="mean geodesic error / sqrt(source area) of each start's screened map (k = 50)",
        table=table,
        pairs=per_pair,
    )


if __name__ == "__main__":
    main()
