"""How the finalists are compared: every start of the default recipe refined as a finalist
would be, scored, and each ground-truth-free score tried as the finalists' last word, on a
seeded sample of a split's pairs.

For each pair, every start of `jfmaps.matching.match_pair` (2 fits, 16 sign seeds, 2
repairs; empty repair slots left out) is refined from its screened map to k = 100 by the
fast ZoomOut on the final samples (`jfmaps.matching.program.refine_fmap`), finished as the
kept finalist would be (`finish_finalist`), and converted to a point map on all vertices:
its true error is what the recipe would give if it kept that start. Scores of the refined
map on the final samples: the coverage of its point map, its spectral defect, the residual
of the signed mean curvature projected on the basis (``||H1[p] - H2||^2 / ||H2||^2``, the
curvature clipped at its 1st and 99th percentiles; `jfmaps.spectral.curvature`) and the
residual of the last quarter of 100 WKS descriptors (the highest energies).

Rules (which start is kept): ``default`` (the recipe's finalists: the two shortlisted of
largest screened coverage and the repaired start of smallest defect; coverage less
`DEFAULT_FINALIST_DEFECT` times the defect, near ties broken by the product of the two
residuals as `jfmaps.matching.select.residual_tiebreak` does), ``no-tiebreak`` (the same
without breaking ties: the recipe before), ``coverage`` (the same finalists, coverage
alone), ``curvature`` and ``wks`` (the same finalists, that residual alone),
``two-finalists`` (the two ranked finalists only, coverage alone: the recipe before the
repaired finalist), ``best-finalist`` and ``best-start`` (chosen with the truth, among the
finalists and among all starts). Per set: mean, median, pairs above 0.1 and above 0.2.

    python bench/bench_finalists.py [--split train] [--sets faust_r,scape_r,smal_r]
        [--pairs 30] [--seed 1] [--exclude bench/results/robust.json]
        [--json bench/results/finalists.json]
    python bench/bench_finalists.py --rescore bench/results/finalists.json   # the rules again, no matching

``--rescore`` computes the rules' table again from the per-start scores a file holds (its
measurement's stamp kept), after a change of the rules.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from _common import (
    add_json_flag,
    add_sample_flags,
    load_pair,
    sample_record,
    score_sample,
    shared_root,
    write_results,
)
from bench_robust import THRESHOLDS, summary
from report import finalists_table
from scipy.sparse.csgraph import dijkstra

import jfmaps
from jfmaps.evaluate.geodesic import edge_graph
from jfmaps.files import atomic_write
from jfmaps.matching.config import (
    DEFAULT_FINALIST_DEFECT,
    DEFAULT_FINALIST_MARGIN,
    DEFAULT_FINALIST_RESIDUAL,
    DEFAULT_ISOMETRY_GAP,
)
from jfmaps.matching.program import finish_finalist, match_pair, refine_fmap
from jfmaps.matching.select import (
    fine_signals,
    point_map_coverage,
    ranked_by_coverage,
    repaired_finalists,
    residual_tiebreak,
    signal_residual,
    spectral_defect,
    spectral_gap,
)
from jfmaps.matching.shape import prepare_pair
from jfmaps.spectral.basis import subsample

RULES = ("default", "no-tiebreak", "coverage", "curvature", "wks", "two-finalists", "best-finalist", "best-start")


def score_pair(pair) -> dict:
    """Every start's true error if kept and its scores as a finalist, and the finalists."""
    s1, s2, cfg = prepare_pair(pair.mesh1, pair.mesh2, jfmaps.MatchConfig())
    out = match_pair(s1, s2, cfg)
    sc = out.scores
    b1, b2 = s1.basis, s2.basis
    f1, f2 = np.asarray(s1.finals), np.asarray(s2.finals)
    sub1, sub2 = subsample(b1, s1.finals), subsample(b2, s2.finals)
    src, row = np.unique(pair.gt.idx1, return_inverse=True)
    dist = dijkstra(edge_graph(pair.mesh1), indices=src) / np.sqrt(pair.mesh1.area)
    # the program's own fine signals on the final samples (the shapes carry their curvature)
    h1, w1 = fine_signals(b1, s1.curvature)
    h2, w2 = fine_signals(b2, s2.curvature)
    H1, W1, H2, W2 = h1[f1], w1[f1], h2[f2], w2[f2]
    k = cfg.k_out
    starts = {}
    for i in np.flatnonzero(np.isfinite(np.asarray(sc.defect))):
        C = refine_fmap(sc.C_12[i], b1, b2, cfg, s1.finals, s2.finals)
        final = finish_finalist(C, sc.C_12[i], b1, b2, cfg, s1.samples, s2.samples)
        p = np.asarray(jfmaps.fmap_to_p2p(final, b1, b2, nn_dtype=jnp.float32))
        q = np.asarray(jfmaps.fmap_to_p2p(C, sub1, sub2, nn_dtype=jnp.float32))
        starts[int(i)] = {
            "error": float(dist[row, p[pair.gt.idx2]].mean()),
            "coverage": float(point_map_coverage(jnp.asarray(q), sub1.mass)),
            "defect": float(spectral_defect(C, b1.evals[:k], b2.evals[:k])),
            "curvature": float(signal_residual(jnp.asarray(q), H1, H2)),
            "wks": float(signal_residual(jnp.asarray(q), W1, W2)),
        }
    ranked, measured = ranked_by_coverage(sc.orientation, sc.defect, sc.coverage, cfg.finalists)
    rep, kept = repaired_finalists(sc.orientation, sc.defect, cfg.n_repairs, cfg.repair_finalists)
    two = [int(i) for i, m in zip(np.asarray(ranked), np.asarray(measured)) if m]
    return {
        "starts": starts,
        "two_finalists": two,
        "finalists": list(dict.fromkeys(two + [int(i) for i, m in zip(np.asarray(rep), np.asarray(kept)) if m])),
        "kept": int(sc.chosen),
        "final": jfmaps.geodesic_errors(pair.mesh1, np.asarray(out.p2p_21), pair.gt).mean,
        "gap": float(spectral_gap(b1.evals, b2.evals)),
    }


def kept_error(r: dict, rule: str) -> float:
    """The error of the start a rule keeps (`RULES`) for one pair's `score_pair` record."""
    st = {int(i): v for i, v in r["starts"].items()}
    pool = r["two_finalists"] if rule == "two-finalists" else list(st) if rule == "best-start" else r["finalists"]
    if rule == "default":
        return st[tiebreak_kept({i: st[i] for i in pool}, r["gap"])]["error"]
    key = {
        "no-tiebreak": lambda v: -(v["coverage"] - DEFAULT_FINALIST_DEFECT * v["defect"]),
        "coverage": lambda v: -v["coverage"],
        "two-finalists": lambda v: -v["coverage"],
        "curvature": lambda v: v["curvature"],
        "wks": lambda v: v["wks"],
        "best-finalist": lambda v: v["error"],
        "best-start": lambda v: v["error"],
    }[rule]
    # ties: the first finalist, as the program's argmax
    return st[min(pool, key=lambda i: key(st[i]))]["error"]


def tiebreak_kept(finalists: dict, gap: float) -> int:
    """The finalist the default keeps ({start: its scores}, in the program's order; the
    pair's spectral gap): the largest coverage less `DEFAULT_FINALIST_DEFECT` times the
    defect, unless the gap is below `DEFAULT_ISOMETRY_GAP` and finalists within
    `DEFAULT_FINALIST_MARGIN` of it have a product of residuals below
    `DEFAULT_FINALIST_RESIDUAL` times its own (then the smallest of those): the program's
    `jfmaps.matching.select.residual_tiebreak` on the stored scores."""
    starts = list(finalists)
    score = jnp.asarray([v["coverage"] - DEFAULT_FINALIST_DEFECT * v["defect"] for v in finalists.values()])
    residual = jnp.asarray([v["curvature"] * v["wks"] for v in finalists.values()])
    ratio = DEFAULT_FINALIST_RESIDUAL if gap < DEFAULT_ISOMETRY_GAP else 0.0
    return starts[int(residual_tiebreak(score, residual, DEFAULT_FINALIST_MARGIN, ratio))]


def pair_gap(split: str, name: str) -> float:
    """The spectral gap (`jfmaps.matching.select.spectral_gap`) of a pair of the shared
    data named ``set:a-b`` as the manifest names it."""
    from jfmaps.data.datasets import read_manifest
    from jfmaps.matching.shape import prepare_shape

    root = shared_root()
    spec = next(p for p in read_manifest(root / "manifest.json", split).pairs if p.name == name)
    pair = load_pair(split, spec.set_name, spec.path1.stem, spec.path2.stem, root)
    cfg = jfmaps.MatchConfig(finalist_residual=0.0)  # (no curvature needed)
    b1, b2 = (prepare_shape(m, cfg).basis for m in (pair.mesh1, pair.mesh2))
    return float(spectral_gap(b1.evals, b2.evals))


def rules_table(per_pair: dict) -> dict:
    """{set: {rule: `summary` of the errors of the starts it keeps}} of `score_pair` records."""
    sets = list(dict.fromkeys(v["set"] for v in per_pair.values()))
    table = {}
    for s in sets:
        names = [n for n, v in per_pair.items() if v["set"] == s]
        table[s] = {rule: summary({n: kept_error(per_pair[n], rule) for n in names}, names) for rule in RULES}
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sample_flags(ap, pairs=30)
    add_json_flag(ap, "finalists")
    ap.add_argument("--rescore", type=Path, metavar="FILE", help="the rules' table again from a file's scores")
    args = ap.parse_args()
    if args.rescore:
        d = json.loads(args.rescore.read_text())
        for name, r in d["pairs"].items():
            if "gap" not in r:  # (files scored before the gap: their bases again)
                r["gap"] = pair_gap(d["sample"]["split"], name)
        d.update(table=rules_table(d["pairs"]), finalist_margin=DEFAULT_FINALIST_MARGIN)
        d.update(finalist_residual=DEFAULT_FINALIST_RESIDUAL, isometry_gap=DEFAULT_ISOMETRY_GAP)
        atomic_write(args.rescore, lambda tmp: Path(tmp).write_text(json.dumps(d, indent=1) + "\n"))
        return print(finalists_table(d["table"]))
    per_pair = score_sample(
        args,
        shared_root(),
        score_pair,
        lambda name, r: print(f"{name}: kept {kept_error(r, 'default'):.3f} (program {r['final']:.3f})", flush=True),
    )
    table = rules_table(per_pair)
    print(finalists_table(table))
    write_results(
        args.json,
        units="mean geodesic error / sqrt(source area) of the start each rule keeps, refined and finished",
        sample=sample_record(args),
        thresholds=list(THRESHOLDS),
        finalist_defect=DEFAULT_FINALIST_DEFECT,
        finalist_margin=DEFAULT_FINALIST_MARGIN,
        finalist_residual=DEFAULT_FINALIST_RESIDUAL,
        isometry_gap=DEFAULT_ISOMETRY_GAP,
        table=table,
        pairs=per_pair,
    )


if __name__ == "__main__":
    main()
