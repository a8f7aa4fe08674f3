"""Topological noise and holes: the recipes on train pairs whose target is glued where its
parts touch, or cut by holes, against the same pairs clean.

Each pair of a seeded sample of the train split (FAUST_r, SCAPE_r, SMAL_r) is matched three
ways, the source always clean:

- ``clean``: the pair as it is;
- ``weld``: the target's touching parts glued (`jfmaps.mesh.perturb.weld_touching`: vertices
  within 0.01 sqrt(area) in space but more than 0.1 sqrt(area) apart along the surface
  merged pairwise; the topological noise of SHREC'16 TOPKIDS);
- ``holes``: three holes of geodesic radius 0.05 sqrt(area) cut in the target around seeded
  random vertices (`cut_holes`).

The ground truth follows the target's vertices (`remap_truth`); errors are measured on the
clean source (mean geodesic error / sqrt(source area), Dijkstra on the edge graph), so the
shortcuts never shorten an error. Recipes as `bench_robust.py`. Pairs whose target has no
contact are left out of the ``weld`` rows (the count says how many remain).

    python bench/bench_topology.py [--pairs 10] [--seed 0] [--sets faust_r,scape_r,smal_r]
        [--recipes default,smallest-defect,one-fit,pyfmaps] [--keep] [--json bench/results/topology.json]

``--keep`` keeps the recipes of an existing file of the same sample that this run does not
measure, each with the commit and date that measured it (as `bench_robust.py --keep`).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
from _common import (
    add_json_flag,
    add_sample_flags,
    commit,
    load_pair,
    print_table,
    pyfmaps_recipe,
    sampled_dataset,
    shared_root,
    write_results,
)
from bench_robust import RECIPES, SUMMARY_HEADER, parse_recipes, summary, summary_cells

import jfmaps
from jfmaps.mesh.perturb import cut_holes, remap_truth, weld_touching

WELD_RADIUS = 0.01  # x sqrt(area)
HOLES, HOLE_RADIUS = 3, 0.05  # holes per target, radius x sqrt(area)


def variants(pair, seed: int) -> dict:
    """{variant: (target mesh, ground truth) or None (no contact to weld)}."""
    mesh2, scale = pair.mesh2, np.sqrt(pair.mesh2.area)
    welded = weld_touching(mesh2, WELD_RADIUS * scale)
    centers = np.random.default_rng(seed).choice(mesh2.n_vertices, HOLES, replace=False)
    holed = cut_holes(mesh2, centers, HOLE_RADIUS * scale)
    return {
        "clean": (mesh2, pair.gt),
        "weld": (welded.mesh, remap_truth(pair.gt, map2=welded.vertex_map)) if welded.changed else None,
        "holes": (holed.mesh, remap_truth(pair.gt, map2=holed.vertex_map)),
        "merged": welded.changed,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_sample_flags(ap, pairs=10)
    ap.add_argument("--recipes", default="default,smallest-defect,one-fit,pyfmaps")
    ap.add_argument("--keep", action="store_true", help="keep the other recipes of an existing file")
    add_json_flag(ap, "topology")
    args = ap.parse_args()
    root = shared_root()
    recipes = parse_recipes(args.recipes)
    dataset = sampled_dataset(args, root)
    names = ("clean", "weld", "holes")
    errors: dict = {r: {v: {} for v in names} for r in recipes}
    merged, seconds = {}, {r: 0.0 for r in recipes}
    for i, spec in enumerate(dataset.pairs):
        pair = load_pair(args.split, spec.set_name, spec.path1.stem, spec.path2.stem, root)
        var = variants(pair, args.seed + i)
        merged[spec.name] = var.pop("merged")
        for v, target in var.items():
            if target is None:
                continue
            mesh2, gt = target
            for r in recipes:
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # the glued targets' non-manifold warnings
                    if r == "pyfmaps":
                        p2p = np.asarray(pyfmaps_recipe(pair.mesh1, mesh2)[0])
                    else:
                        p2p = jfmaps.match(pair.mesh1, mesh2, **RECIPES[r]).p2p_21
                seconds[r] += time.perf_counter() - t0
                errors[r][v][spec.name] = jfmaps.geodesic_errors(pair.mesh1, p2p, gt).mean
        got = {r: {v: round(e.get(spec.name, np.nan), 3) for v, e in errors[r].items()} for r in recipes}
        print(spec.name, f"merged {merged[spec.name]}", got, flush=True)

    stamps = {r: {"commit": commit(), "date": time.strftime("%Y-%m-%d")} for r in recipes}
    if args.keep and args.json.exists():
        old = json.loads(args.json.read_text())
        if sorted(old["merged"]) != sorted(merged):
            raise SystemExit(f"--keep: {args.json} holds another sample; measure all its recipes again")
        for r in old["pairs"]:
            if r not in errors:
                errors[r], seconds[r] = old["pairs"][r], old["seconds"][r]
                stamps[r] = old.get("recipes", {}).get(r, {"commit": old["commit"], "date": old["date"][:10]})
    recipes = [r for r in RECIPES if r in errors] + ["pyfmaps"] * ("pyfmaps" in errors)
    sets = list(dict.fromkeys(p.set_name for p in dataset.pairs))
    table: dict = {}
    rows = []
    for s in sets:
        for v in names:
            for r in recipes:
                names_sv = [n for n in errors[r][v] if n.startswith(s + ":")]
                if not names_sv:
                    continue
                t = summary(errors[r][v], names_sv)
                table.setdefault(s, {}).setdefault(v, {})[r] = t
                rows.append([s, v, r, *summary_cells(t)])
    print_table(["set", "target", "recipe", *SUMMARY_HEADER], rows)
    print("wall s: " + ", ".join(f"{r} {seconds[r]:.0f}" for r in recipes))
    write_results(
        args.json,
        units="mean geodesic error / sqrt(source area) on the clean source, Dijkstra on the edge graph",
        perturbation={"weld_radius": WELD_RADIUS, "holes": HOLES, "hole_radius": HOLE_RADIUS},
        table=table,
        seconds=seconds,
        merged=merged,
        pairs=errors,
        recipes=stamps,
    )


if __name__ == "__main__":
    main()
