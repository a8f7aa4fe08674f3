"""How well the ground-truth-free scores rank ZoomOut's starts: every start of the default
recipe (the weight candidates' fits and the sign seeds, each screened by the fast ZoomOut
to k = 50) scored against the ground truth, on a seeded sample of a split's pairs.

Per set: the mean over pairs of Spearman's rank correlation between each score and the
starts' true errors (every score is oriented so that low is good, so +1 is a perfect
predictor), how often the kept start is within 10% of the best start's error, and the mean
error of the kept start against the best start's (the head-room of a better selection).
Scores: the orientation score, the spectral defect, the coverage of the start's point map
(`jfmaps.matching.select.point_map_coverage`, negated; on all vertices), and two that were
tried and not kept: the WKS residual ``||C F - G||^2 / ||G||^2`` (100 WKS on the first
``k`` eigenpairs) and the residual of the smoothed mean curvature (the functions ``H``
projected on the first ``k`` eigenpairs, heat-smoothed at t = 0.01). Errors are of each
start's screened map's point map (mean geodesic error / sqrt(source area), Dijkstra on the
edge graph), not of the final refinement; the starts include the repaired ones.

    python bench/bench_scores.py [--split train] [--sets faust_r,scape_r,smal_r] [--pairs 20]
        [--seed 0] [--json bench/results/scores.json]
"""

from __future__ import annotations

import argparse

import jax.numpy as jnp
import numpy as np
from _common import add_json_flag, add_sample_flags, score_sample, shared_root, write_results
from report import scores_table
from scipy.stats import spearmanr

import jfmaps
from jfmaps.evaluate.geodesic import edge_graph
from jfmaps.matching.select import point_map_coverage
from jfmaps.mesh.record import normalize_mesh
from jfmaps.spectral.curvature import mean_curvature

SCORES = ("orientation", "defect", "coverage", "wks", "curvature")


def score_pair(pair) -> dict:
    """Each start's label, scores (`SCORES`) and true error, and the kept start, for one
    pair under the default recipe."""
    from scipy.sparse.csgraph import dijkstra

    res = jfmaps.match(pair.mesh1, pair.mesh2)
    sel = res.selection
    C = sel["C_12"]
    k = C.shape[-1]
    b1, b2 = jfmaps.truncate(res.basis1, k), jfmaps.truncate(res.basis2, k)
    p2p = [np.asarray(jfmaps.fmap_to_p2p(jnp.asarray(c), b1, b2)) for c in C]
    # one distance matrix from the truth's source points serves every start
    src, row = np.unique(pair.gt.idx1, return_inverse=True)
    dist = dijkstra(edge_graph(pair.mesh1), indices=src) / np.sqrt(pair.mesh1.area)
    wks = [np.asarray(jfmaps.project(b, jfmaps.compute_descriptors(b, "wks", 100))) for b in (b1, b2)]
    t = 0.01
    curv = [
        np.asarray(jfmaps.project(b, jnp.asarray(mean_curvature(normalize_mesh(m, center=False)))))
        * np.exp(-t * np.asarray(b.evals))
        for b, m in ((b1, pair.mesh1), (b2, pair.mesh2))
    ]

    def residual(c, a):
        return float(np.sum((c @ a[0] - a[1]) ** 2) / np.sum(a[1] ** 2))

    return {
        "starts": sel["starts"],
        "orientation": sel["orientation"],
        "defect": sel["defect"],
        "coverage": [-float(point_map_coverage(jnp.asarray(q), res.basis1.mass)) for q in p2p],
        "wks": [residual(c, wks) for c in C],
        "curvature": [residual(c, curv) for c in C],
        "error": [float(dist[row, q[pair.gt.idx2]].mean()) for q in p2p],
        "chosen": sel["chosen"],
        "final": jfmaps.geodesic_errors(pair.mesh1, res.p2p_21, pair.gt).mean,
    }


def set_summary(rows: list[dict]) -> dict:
    rho: dict[str, list[float]] = {s: [] for s in SCORES}
    within, kept, best = [], [], []
    for r in rows:
        # the starts, less the empty repair slots (infinite defect: never chosen)
        real = np.isfinite(np.asarray(r["defect"]))
        err = np.asarray(r["error"])
        for s in rho:
            rho[s].append(float(spearmanr(np.asarray(r[s])[real], err[real]).statistic))
        within.append(bool(err[r["chosen"]] <= 1.1 * err[real].min()))
        kept.append(float(err[r["chosen"]]))
        best.append(float(err[real].min()))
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
    add_json_flag(ap, "scores")
    args = ap.parse_args()
    per_pair = score_sample(args, shared_root(), score_pair)
    sets = list(dict.fromkeys(v["set"] for v in per_pair.values()))
    table = {s: set_summary([v for v in per_pair.values() if v["set"] == s]) for s in sets}
    print(scores_table(table))
    write_results(
        args.json,
        units="mean geodesic error / sqrt(source area) of each start's screened map (k = 50)",
        table=table,
        pairs=per_pair,
    )


if __name__ == "__main__":
    main()
