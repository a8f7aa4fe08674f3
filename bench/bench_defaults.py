"""The default recipe of `jfmaps match` on all bench sets, against the previous default and
pyfmaps 1.3.1's documented recipe; per-stage errors; the swap detector's hit rate; whole
`jfmaps match` time, new vs previous default.

Usage: python bench/bench_defaults.py [--part {accuracy,time,tufted,diagnose,all}] [--sets ...]
       [--repeats 3] [--json bench/results/defaults.json]

accuracy: every pair of faust_5k, tosca_5k, faust_a, scape_a and smal_r, no landmarks.
  old: the single-start recipe, `MatchConfig.from_flat(candidates=(), seeds=0)` (one
    fit, w_comm = 1, w_orient = 1e-3, ZoomOut from it); "init" is its error before
    refinement (the k = 30 map).
  new: `MatchConfig()` (the default: the fit at every weight candidate and ZoomOut's sign
    seeds, each screened by the fast ZoomOut, the best kept by `jfmaps.matching.select` and refined
    in full); "picked better": the start it kept has the smallest ground-truth error of
    the starts (each start's screened map, from `MatchResult.selection`, converted to a
    point map).
  pyfmaps: its documented recipe (`_common.pyfmaps_recipe`: WKS, descriptor commutativity
    and orientation, ZoomOut 30 -> 100).
  swap detector: the old default's map against the map fitted with the orientation-
    reversing term (usually the left-right swap), both refined; a hit when
    `jfmaps.matching.select.select_candidate` keeps the one with the smaller ground-truth error.
  All scored by the same evaluator (mean geodesic error / sqrt(area), Dijkstra on the edge
  graph: `geodesic_errors`' numbers, from one Dijkstra run per pair); "flipped" = closer
  to the mirrored ground truth (faust_5k, tosca_5k only).
time: whole `jfmaps match` from files in fresh processes, previous default
  (`--candidates none --seeds 0`) and new default alternating, cold (empty basis and compilation
  caches) and warm (the second call), medians of ``--repeats``; written to ``--json`` (part
  ``time``) and printed.
tufted: the default recipe on the mesh's triangles vs on the tufted cover
  (`triangulation="tufted"`), on scape_a and faust_a (non-manifold edges), and the time of
  the tufted Laplacian.
diagnose: per-stage errors (k = 30 map, after ZoomOut) of the previous default and of
  one-setting variants on the two scape_a pairs it fails.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    add_json_flag,
    bench_pairs,
    cli_match_times,
    load_pair,
    print_part,
    pyfmaps_recipe,
    run_parts,
    write_parts,
)

from jfmaps import (
    GeodesicErrors,
    MatchConfig,
    compute_descriptors,
    fmap_to_p2p,
    geodesic_errors,
    match,
    normalize_mesh,
    shared_pairs,
    truncate,
)
from jfmaps.evaluate.geodesic import geodesics_from
from jfmaps.fmap import orientation_operators
from jfmaps.fmap.geometry import compute_face_geometry
from jfmaps.matching.select import SWAP_THRESHOLD, orientation_score, select_candidate, spectral_defect

SETS = ("faust_5k", "tosca_5k", "faust_a", "scape_a", "smal_r")
OLD = MatchConfig.from_flat(candidates=(), seeds=0)
NEW = MatchConfig()


def _scores(results, pair):
    """Orientation scores and spectral defects of refined `MatchResult`s of one pair."""
    r0 = results[0]
    unit = [normalize_mesh(m, center=False) for m in (pair.mesh1, pair.mesh2)]
    ops = []
    for m, b in zip(unit, (r0.basis1, r0.basis2)):
        d = NEW.descriptors
        f = compute_descriptors(b, d.descriptor, d.n_descr, subsample=d.subsample)
        ops.append(orientation_operators(jax.device_put(compute_face_geometry(m)), truncate(b, NEW.fit.k), f))
    orient = [float(orientation_score(jnp.asarray(r.C_12), *ops)) for r in results]
    defect = [float(spectral_defect(jnp.asarray(r.C_12), r0.basis1.evals, r0.basis2.evals)) for r in results]
    return orient, defect


def evaluator(pair):
    """``geodesic_errors`` of point maps of one pair, from one Dijkstra run from every
    ground-truth vertex of shape 1 (the same numbers; the bench scores seven maps a pair)."""
    gt, mesh1 = pair.gt, pair.mesh1
    sym1 = gt.idx1 if gt.idx1_sym is None else gt.idx1_sym
    sym2 = gt.idx2 if gt.idx2_sym is None else gt.idx2_sym
    sources, inverse = np.unique(np.r_[gt.idx1, sym1] if gt.has_sym else gt.idx1, return_inverse=True)
    dist = geodesics_from(mesh1, sources).astype(np.float32) / np.float32(np.sqrt(mesh1.area))
    rows, rows_sym = inverse[: gt.idx1.size], inverse[gt.idx1.size :]

    def err(p2p_21):
        p2p_21 = np.asarray(p2p_21)
        return GeodesicErrors(
            direct=dist[rows, p2p_21[gt.idx2]].astype(np.float64),
            mirrored=dist[rows_sym, p2p_21[sym2]].astype(np.float64) if gt.has_sym else None,
        )

    return err


def run_pair(set_name, a, b, root, cache, light=False):
    pair = load_pair("bench", set_name, a, b, root)
    err = evaluator(pair)

    old = match(pair.mesh1, pair.mesh2, OLD, cache_dir=cache)
    new = match(pair.mesh1, pair.mesh2, NEW, cache_dir=cache)
    e_old, e_new = err(old.p2p_21), err(new.p2p_21)
    # each candidate's refined map (the first has the old default's weights)
    sel = new.selection or {"C_12": new.C_12[None], "chosen": 0}
    cand_err = [
        err(np.asarray(fmap_to_p2p(jnp.asarray(C), new.basis1, new.basis2, nn_dtype=jnp.float32))).mean
        for C in sel["C_12"]
    ]
    chosen = sel["chosen"]
    row = dict(
        set=set_name,
        pair=f"{a}-{b}",
        old=e_old.mean,
        new=e_new.mean,
        flipped_old=e_old.flipped,
        flipped_new=e_new.flipped,
        has_mirror=e_old.mirrored is not None,
        cand_err=cand_err,
        chosen=chosen,
        picked_better=bool(cand_err[chosen] <= min(cand_err) + 1e-12),
        selection={k: v for k, v in sel.items() if k != "C_12"},
        t_old=old.timings["total_s"],
        t_new=new.timings["total_s"],
    )
    if light:
        return row
    init = err(match(pair.mesh1, pair.mesh2, OLD, refine="none", cache_dir=cache).p2p_21)
    rev = match(pair.mesh1, pair.mesh2, OLD, orient="reverse", cache_dir=cache)
    e_rev = err(rev.p2p_21)
    orient, defect = _scores([old, rev], pair)
    pick = int(select_candidate(jnp.asarray(orient), jnp.asarray(defect)))
    p2p_py, t_py = pyfmaps_recipe(pair.mesh1, pair.mesh2)
    e_py = err(p2p_py)
    row.update(
        init=init.mean,
        py=e_py.mean,
        flipped_py=e_py.flipped,
        swap_orient=orient,
        swap_defect=defect,
        swap_err=[e_old.mean, e_rev.mean],
        swap_flipped=[e_old.flipped, e_rev.flipped],
        swap_hit=bool([e_old.mean, e_rev.mean][pick] <= min(e_old.mean, e_rev.mean)),
        t_py=t_py,
    )
    return row


def part_accuracy(root, sets, out_path, light=False, reverse=False):
    """Every pair of the sets (last first with ``reverse``); ``light``: old and new
    default only (no per-stage error, swap test or pyfmaps)."""
    cache = tempfile.mkdtemp(prefix="jfmaps-bench-")
    rows = []
    with open(out_path, "a") as out:
        for set_name in sets:
            pairs = shared_pairs("bench", set_name, root=root)
            for a, b in pairs[::-1] if reverse else pairs:
                r = run_pair(set_name, a, b, root, cache, light)
                rows.append(r)
                out.write(json.dumps(r) + "\n")
                out.flush()
                print(
                    f"  {set_name} {r['pair']}: old {r['old']:.3f} new {r['new']:.3f} "
                    f"(cands {' / '.join(f'{e:.3f}' for e in r['cand_err'])}, kept {r['chosen']})"
                    + (
                        ""
                        if light
                        else f" init {r['init']:.3f} py {r['py']:.3f} | swap: orient "
                        f"{r['swap_orient'][0]:.2f} / {r['swap_orient'][1]:.2f}, hit {r['swap_hit']}"
                    ),
                    flush=True,
                )
    print_tables(rows)


def agree(rows):
    """Maps (the old default's and the reversed fit's, per pair) whose orientation score
    says 'swapped' (>= 0.5) exactly when the mirrored ground truth says flipped."""
    hits = sum((o >= SWAP_THRESHOLD) == f for r in rows for o, f in zip(r["swap_orient"], r["swap_flipped"]))
    return f"{hits}/{2 * len(rows)}"


def picked(rows):
    """Pairs whose kept candidate has the smaller error, of those whose candidates' errors
    differ by more than 5% (the others are ties)."""
    differ = [r for r in rows if max(r["cand_err"]) > 1.05 * min(r["cand_err"])]
    return f"{sum(r['cand_err'][r['chosen']] == min(r['cand_err']) for r in differ)}/{len(differ)}"


def print_tables(rows):
    print(
        "\n| set | pair | init (old, k = 30) | old default | new default | candidates' errors (kept) | "
        "pyfmaps | flipped (old / new / py) |"
    )
    print("|---|---|---|---|---|---|---|---|")

    def cell(r, key):
        return f"{r[key]:.3f}" if key in r else "-"

    def flag(r, key):
        return ("yes" if r[key] else "no") if key in r else "-"

    for r in rows:
        fl = " / ".join(flag(r, k) for k in ("flipped_old", "flipped_new", "flipped_py")) if r["has_mirror"] else "n/a"
        cands = " / ".join(f"{e:.3f}" for e in r["cand_err"])
        print(
            f"| {r['set']} | {r['pair']} | {cell(r, 'init')} | {r['old']:.3f} | {r['new']:.3f} | {cands} "
            f"({r['chosen']}) | {cell(r, 'py')} | {fl} |"
        )
    print(
        "\n| set | pairs | old default | new default | new / old | pyfmaps | worst pair (old / new / py) | "
        "flips (old / new / py) | selection kept the better candidate (of pairs whose candidates differ by > 5%) | "
        "swap detector hits | "
        "orientation score agrees with the mirror GT (maps) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for set_name in dict.fromkeys(r["set"] for r in rows):
        rs = [r for r in rows if r["set"] == set_name]
        full = [r for r in rs if "py" in r]  # pyfmaps and the swap test (not in light rows)
        m = {k: float(np.mean([r[k] for r in rs])) for k in ("old", "new")}
        py = (
            f"{np.mean([r['py'] for r in full]):.4f} ({len(full)} pairs; ours there: "
            f"{np.mean([r['new'] for r in full]):.4f})"
            if full
            else "-"
        )
        worst = " / ".join(f"{max(r[k] for r in rs):.3f}" for k in ("old", "new"))
        worst += f" / {max(r['py'] for r in full):.3f}" if full else " / -"
        flips = " / ".join(str(sum(r[k] for r in rs)) for k in ("flipped_old", "flipped_new"))
        flips += f" / {sum(r['flipped_py'] for r in full)} of {len(full)}"
        print(
            f"| {set_name} | {len(rs)} | {m['old']:.4f} | {m['new']:.4f} | {m['new'] / m['old']:.2f} | {py} | "
            f"{worst} | {flips if rs[0]['has_mirror'] else 'n/a'} | "
            f"{picked(rs)} | "
            f"{sum(r['swap_hit'] for r in full)}/{len(full)} | {agree(full) if rs[0]['has_mirror'] else 'n/a'} |"
        )


def part_time(root, repeats=3):
    """Whole `jfmaps match` (CLI, fresh processes), old vs new default: cold (empty basis
    and compilation caches) then warm (second call), the variants alternating."""
    rows = []
    for set_name, a, b in (("faust_5k", "tr_reg_080", "tr_reg_085"), ("scape_a", "mesh055", "mesh056")):
        src, tgt = (root / "bench" / set_name / f"{x}.off" for x in (a, b))
        variants = {"old": (["--candidates", "none", "--seeds", "0"], {}), "new": ([], {})}
        med = {key[1:]: t for key, t in cli_match_times([(src, tgt)], variants, repeats).items()}
        row = {"pair": f"{set_name} {a}-{b}"}
        for cache in ("cold", "warm"):
            row |= {f"old_{cache}_s": med["old", cache], f"new_{cache}_s": med["new", cache]}
            row[f"{cache}_ratio"] = med["new", cache] / med["old", cache]
        rows.append(row)
        print(f"  time: {set_name} {a}-{b} done", flush=True)
    print(f"\nmedians of {repeats}, alternating\n")
    print_part("defaults", "time", rows)
    return {"time": {"rows": rows, "repeats": repeats}}


# the diagnosis of the scape_a failures: the previous default with one setting changed
DIAGNOSE_PAIRS = (("mesh055", "mesh056"), ("mesh054", "mesh057"))
DIAGNOSE = (
    dict(),
    dict(w_orient=1e-2),
    dict(w_orient=1e-1),
    dict(w_orient=1.0),
    dict(orient="none"),
    dict(mass="voronoi"),
    dict(triangulation="tufted"),
    dict(mask="resolvent"),
    dict(k=20),
    dict(k=50),
    dict(k_descr=200),
    dict(subsample=1),
    dict(n_descr=50),
    dict(descriptor="hks"),
    dict(descriptor="hks", w_orient=1e-2),
    dict(w_comm=0.1),
    dict(w_comm=0.01),
    dict(w_comm=0.1, w_orient=1e-2),
)


def part_diagnose(root):
    """Per-stage errors (the k = 30 map, then after ZoomOut) of the previous default and
    of one-setting variants on the two scape_a pairs it fails."""
    print("\n| pair | variant of the previous default | init (k = 30) | after ZoomOut |")
    print("|---|---|---|---|")
    for a, b in DIAGNOSE_PAIRS:
        pair = load_pair("bench", "scape_a", a, b, root)
        err = evaluator(pair)
        for cfg in DIAGNOSE:
            e0 = err(match(pair.mesh1, pair.mesh2, OLD, refine="none", **cfg).p2p_21).mean
            e1 = err(match(pair.mesh1, pair.mesh2, OLD, **cfg).p2p_21).mean
            print(f"| {a}-{b} | {cfg or 'previous default'} | {e0:.3f} | {e1:.3f} |", flush=True)


def part_tufted(root, sets=("scape_a", "faust_a")):
    """The default recipe on the mesh's triangles vs the tufted cover (the sets whose
    meshes have non-manifold edges, which intrinsic Delaunay refuses)."""
    from jfmaps import cotangent_stiffness, tufted_delaunay

    print("\n| set | pair | err mesh | err tufted | flips (src) | tufted Laplacian s (src) |")
    print("|---|---|---|---|---|---|")
    means = {}
    for set_name, a, b, pair in bench_pairs(sets, root):
        errs = [
            geodesic_errors(pair.mesh1, match(pair.mesh1, pair.mesh2, NEW, triangulation=t).p2p_21, pair.gt).mean
            for t in ("mesh", "tufted")
        ]
        t0 = time.perf_counter()
        cotangent_stiffness(pair.mesh1, "tufted")
        t_lap = time.perf_counter() - t0
        means.setdefault(set_name, []).append(errs)
        print(
            f"| {set_name} | {a}-{b} | {errs[0]:.3f} | {errs[1]:.3f} | {tufted_delaunay(pair.mesh1).n_flips} | "
            f"{t_lap:.2f} |",
            flush=True,
        )
    for set_name, e in means.items():
        e = np.array(e)
        print(f"| {set_name} | mean | {e[:, 0].mean():.4f} | {e[:, 1].mean():.4f} | | |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=("accuracy", "time", "tufted", "diagnose", "all"), default="all")
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--out", default="bench_defaults.jsonl", help="per-pair results, one JSON line each")
    ap.add_argument("--table", nargs="+", help="only print the tables of results files (a pair's last row wins)")
    ap.add_argument("--light", action="store_true", help="old and new default only")
    ap.add_argument("--reverse", action="store_true", help="the pairs of each set last first")
    ap.add_argument("--repeats", type=int, default=3, help="time: rounds (medians)")
    add_json_flag(ap, "defaults")
    args = ap.parse_args()
    if args.table:
        rows = {}
        for path in args.table:
            for line in open(path):
                r = json.loads(line)
                if "py" in r or (r["set"], r["pair"]) not in rows:  # full rows over light ones
                    rows[r["set"], r["pair"]] = r
        print_tables(sorted(rows.values(), key=lambda r: (SETS.index(r["set"]), r["pair"])))
        return
    parts = run_parts(
        args.part,
        {
            "accuracy": lambda root: part_accuracy(root, args.sets.split(","), args.out, args.light, args.reverse),
            "time": lambda root: part_time(root, args.repeats),
            "tufted": part_tufted,
            "diagnose": part_diagnose,
        },
    )
    if parts:
        write_parts(args.json, parts, units="seconds (wall, fresh processes)")


if __name__ == "__main__":
    main()
