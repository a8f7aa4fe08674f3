"""Failure rates on shapes nobody tuned on: recipes on a seeded sample of the train split's
pairs (FAUST_r, SCAPE_r, SMAL_r; none of them a bench shape) and on the bench sets.

For each set and recipe: pairs, mean, median, pairs with a mean geodesic error above 0.1
and above 0.2 (units: geodesic distance / sqrt(source area), Dijkstra on the edge graph,
as `jfmaps evaluate`), and the wall time. Recipes: ``default`` (`jfmaps match`'s),
``no-far-coarse`` (a far pair's wide seeds screened with ZoomOut's step 1 only, no coarse
finalist there, ``far_coarse=False``: the default before 2026-12-24, ninth version),
``no-coarse`` (a near pair's seeds screened with ZoomOut's step 1 only, no coarse
finalist, ``coarse_step=0``: the default before 2026-12-24, seventh version),
``no-consensus`` (that recipe with no start joining the finalists for its consensus with
the others, ``consensus_finalists=0``: the default before 2026-12-24, sixth version),
``narrow-seeds`` (the seeds of pairs far from an isometry over the first five
eigenfunctions, as the near pairs' ones, ``wide_seeds=False``: the default before
2026-12-24, fifth version), ``diagonal-seeds`` (the sign seeds never permuted,
``permute_seeds=False``: the default before 2026-12-24, fourth version), ``repaired-finalists`` (that recipe with the
finalists' near ties not broken by the fine signals, ``finalist_residual=0``: the default
before 2026-12-24, third version),
``coverage-finalists`` (the two finalists of largest screened coverage compared by their
coverage alone, no repaired finalist, ``repair_finalists=0, finalist_defect=0``: the
default before 2026-12-24, second version), ``whole-zoomout`` (that recipe refining the
kept finalist by the whole ZoomOut from its (k, k) block, ``finish_steps=14``: the
default before 2026-12-24, first version),
``screened-coverage`` (the default choosing among the shortlist by the screened coverage
alone, ``finalists=1``: the default before the finalists),
``smallest-defect`` (the default choosing its start by the smallest spectral defect alone,
``shortlist=1``: the default before the coverage score), ``one-fit`` (``candidates=(),
seeds=0``: one fit, ZoomOut from it), ``bijective`` (the default refining its kept start
by bijective ZoomOut, ``bijective=1``), ``pointcloud`` (the default on each shape's
vertices as a point cloud, ``triangulation="pointcloud"``: the basis from the points alone),
``all-parts`` (a mesh in several connected parts prepared on all of them, ``parts="all"``,
and ``far_coarse=False``: the default before 2026-12-24, eighth version; on connected
meshes ``no-far-coarse``)
and ``pyfmaps`` (pyfmaps 1.3.1's documented recipe, `_common.pyfmaps_recipe`). The jfmaps recipes run through
`jfmaps.evaluate.dataset.evaluate_dataset` (batched, one process); pyfmaps pair by pair.

    python bench/bench_robust.py [--split train] [--sets faust_r,scape_r,smal_r]
        [--pairs 40] [--seed 0] [--recipes default,smallest-defect,one-fit,pyfmaps]
        [--keep] [--json bench/results/robust.json]
    python bench/bench_robust.py --cost 7     # warm match seconds of the recipes (robust_cost.json)

Writes the per-pair errors and the table to the JSON file (with the command, commit, date,
machine and load; each recipe's errors with the commit and date that measured them) and
prints the table. ``--keep`` keeps the recipes of an existing file of the same sample that
this run does not measure (one recipe can be measured again without the others).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _common import (
    RESULTS_DIR,
    add_json_flag,
    add_sample_flags,
    commit,
    load_pair,
    print_table,
    pyfmaps_recipe,
    sample_record,
    sampled_dataset,
    shared_root,
    write_results,
)

import jfmaps
from jfmaps.evaluate.dataset import evaluate_dataset

# the earlier defaults, each with the later steps turned off
_F = {"far_coarse": False}
_S = {"coarse_step": 0}
_C = {**_S, "consensus_finalists": 0}
_D = {**_C, "permute_seeds": False}
_R = {**_D, "finalist_residual": 0.0}
RECIPES = {
    "default": {},
    "no-far-coarse": _F,
    "no-coarse": _S,
    "no-consensus": _C,
    "narrow-seeds": {**_C, "wide_seeds": False},
    "diagonal-seeds": _D,
    "repaired-finalists": _R,
    "coverage-finalists": {**_R, "repair_finalists": 0, "finalist_defect": 0.0},
    "whole-zoomout": {**_R, "finish_steps": 14, "repair_finalists": 0, "finalist_defect": 0.0},
    "screened-coverage": {**_D, "finalists": 1},
    "smallest-defect": {**_D, "shortlist": 1},
    "one-fit": {"candidates": (), "seeds": 0},
    "bijective": {"bijective": 1.0},
    "pointcloud": {"triangulation": "pointcloud"},
    "all-parts": {**_F, "parts": "all"},
}
THRESHOLDS = (0.1, 0.2)


def run_jfmaps(dataset, flat: dict) -> tuple[dict, float]:
    """{pair name: mean error} of a jfmaps recipe, and the wall seconds."""
    t0 = time.perf_counter()
    ev = evaluate_dataset(dataset, jfmaps.MatchConfig.from_flat(**flat), progress=False)
    return {p.name: p.mean for p in ev.pairs}, time.perf_counter() - t0


def run_pyfmaps(dataset, root: Path, split: str) -> tuple[dict, float]:
    """{pair name: mean error} of pyfmaps' documented recipe, and the wall seconds."""
    out, t0 = {}, time.perf_counter()
    for spec in dataset.pairs:
        pair = load_pair(split, spec.set_name, spec.path1.stem, spec.path2.stem, root)
        p2p, _ = pyfmaps_recipe(pair.mesh1, pair.mesh2)
        out[spec.name] = jfmaps.geodesic_errors(pair.mesh1, np.asarray(p2p), pair.gt).mean
    return out, time.perf_counter() - t0


def parse_recipes(text: str) -> list[str]:
    """The comma-separated recipe names of ``--recipes``, checked against `RECIPES` and
    ``pyfmaps``."""
    recipes = [r.strip() for r in text.split(",") if r.strip()]
    unknown = set(recipes) - set(RECIPES) - {"pyfmaps"}
    if unknown:
        raise SystemExit(f"unknown recipes {sorted(unknown)}; known: {sorted(RECIPES) + ['pyfmaps']}")
    return recipes


def summary(errors: dict, names: list[str]) -> dict:
    """Pairs, mean, median and the counts above each of `THRESHOLDS` of the pairs
    ``names`` in ``errors`` ({pair name: mean error})."""
    e = np.array([errors[n] for n in names])
    return {
        "pairs": len(e),
        "mean": float(e.mean()),
        "median": float(np.median(e)),
        **{f"above_{t}": int(np.sum(e > t)) for t in THRESHOLDS},
    }


SUMMARY_HEADER = ["pairs", "mean", "median", *(f"> {t}" for t in THRESHOLDS)]


def summary_cells(t: dict) -> list[str]:
    """A `summary` as table cells, in the order of `SUMMARY_HEADER`."""
    return [str(t["pairs"]), f"{t['mean']:.4f}", f"{t['median']:.4f}", *(str(t[f"above_{x}"]) for x in THRESHOLDS)]


# the cost of the recipes: a warm match of this bench pair (5k FAUST), in one process; and
# of the default and narrow-seeds on a pair far from an isometry (SMAL_r), where the wide
# seeds screen twice as many starts
COST_PAIR = ("faust_5k", "tr_reg_080", "tr_reg_085")
COST_FAR_PAIR = ("smal_r", "cow_alph", "hippo5")
COST_FAR_RECIPES = ("default", "no-far-coarse", "no-consensus", "narrow-seeds")
COST_RECIPES = {
    "default": {},
    "no-far-coarse": RECIPES["no-far-coarse"],
    "no-coarse": RECIPES["no-coarse"],
    "no-consensus": RECIPES["no-consensus"],
    "narrow-seeds": RECIPES["narrow-seeds"],
    "diagonal-seeds": RECIPES["diagonal-seeds"],
    "repaired-finalists": RECIPES["repaired-finalists"],
    "coverage-finalists": RECIPES["coverage-finalists"],
    "whole-zoomout": RECIPES["whole-zoomout"],
    "screened-coverage": RECIPES["screened-coverage"],
    "smallest-defect": {**RECIPES["smallest-defect"], "repairs": 0},
}


def part_cost(root: Path, repeats: int, path: Path) -> None:
    """Warm `jfmaps.match` seconds of `COST_RECIPES` on `COST_PAIR` (basis cached, programs
    compiled by a first call), the recipes alternating, median of ``repeats``; the ratio of
    the default to ``smallest-defect`` (the default before the selection's study: the
    start of smallest defect, no repairs)."""
    import statistics
    import tempfile

    def warm(names_pair, names):
        pair = load_pair("bench", *names_pair, root)
        times: dict[str, list[float]] = {n: [] for n in names}
        with tempfile.TemporaryDirectory() as cache:
            for n in names:  # compile and cache the bases
                jfmaps.match(pair.mesh1, pair.mesh2, cache_dir=cache, **COST_RECIPES[n])
            for i in range(repeats):
                for n in names if i % 2 == 0 else names[::-1]:
                    t0 = time.perf_counter()
                    jfmaps.match(pair.mesh1, pair.mesh2, cache_dir=cache, **COST_RECIPES[n])
                    times[n].append(time.perf_counter() - t0)
        return {n: statistics.median(t) for n, t in times.items()}

    names = list(COST_RECIPES)
    med = warm(COST_PAIR, names)
    far = warm(COST_FAR_PAIR, list(COST_FAR_RECIPES))
    ratio = med["default"] / med["smallest-defect"]
    print(", ".join(f"{n} {t:.2f} s" for n, t in med.items()) + f"; default / smallest-defect {ratio:.2f}x")
    print("far pair: " + ", ".join(f"{n} {t:.2f} s" for n, t in far.items()))
    write_results(
        path,
        units="seconds (warm jfmaps.match, basis cached)",
        pair=":".join(COST_PAIR),
        repeats=repeats,
        recipes={n: COST_RECIPES[n] for n in names},
        warm_match_s=med,
        far_pair=":".join(COST_FAR_PAIR),
        far_warm_match_s=far,
        ratio=ratio,
        target_ratio=1.3,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sample_flags(ap, pairs=40)
    ap.add_argument("--recipes", default="default,smallest-defect,one-fit,pyfmaps")
    ap.add_argument("--keep", action="store_true", help="keep the other recipes of an existing file of this sample")
    add_json_flag(ap, "robust")
    ap.add_argument("--cost", type=int, metavar="REPEATS", help="time the recipes' warm match instead (COST_PAIR)")
    args = ap.parse_args()
    root = shared_root()
    if args.cost:
        return part_cost(root, args.cost, RESULTS_DIR / "robust_cost.json")
    recipes = parse_recipes(args.recipes)
    sample = sample_record(args)
    measured = {}
    if args.keep and args.json.exists():
        old = json.loads(args.json.read_text())
        if {"exclude": [], **old.get("sample", {})} != sample:
            raise SystemExit(f"--keep: {args.json} holds another sample ({old.get('sample')}); drop --keep or --json")
        measured = {r: v for r, v in old["recipes"].items() if r not in recipes}
    dataset = sampled_dataset(args, root)
    for r in recipes:
        errs, wall = run_pyfmaps(dataset, root, args.split) if r == "pyfmaps" else run_jfmaps(dataset, RECIPES[r])
        measured[r] = {"flat": RECIPES.get(r), "commit": commit(), "seconds": wall, "errors": errs}
    recipes = [r for r in (*RECIPES, "pyfmaps") if r in measured]
    errors = {r: measured[r]["errors"] for r in recipes}
    sets = list(dict.fromkeys(p.set_name for p in dataset.pairs))
    table = {
        s: {r: summary(errors[r], [p.name for p in dataset.pairs if p.set_name == s]) for r in recipes} for s in sets
    }
    rows = []
    for s in sets:
        for r in recipes:
            t = table[s][r]
            rows.append([s, r, *summary_cells(t)])
    print_table(["set", "recipe", *SUMMARY_HEADER], rows)
    print("wall s: " + ", ".join(f"{r} {measured[r]['seconds']:.0f} ({measured[r]['commit']})" for r in recipes))
    write_results(
        args.json,
        units="mean geodesic error / sqrt(source area), Dijkstra on the edge graph",
        sample=sample,
        table=table,
        recipes=measured,
    )


if __name__ == "__main__":
    main()
