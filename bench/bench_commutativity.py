"""Thesis chapter 2 on the shared bench pairs: descriptor commutativity vs the classical
energy, and the solver's speed against pyfmaps 1.3.1.

Usage: python bench/bench_commutativity.py --part {fig24,fig21,speed,batch,all} [--pairs N]
       [--results bench/results]

Writes fig24 and fig21 to ``commutativity.json`` (parts ``fig24_direct``, ``fig24_sym``,
``fig21``) and speed and batch to ``solver.json`` (parts ``speed``, ``batch``) in
``--results`` (the other parts of those files kept), and prints the tables.

fig24  (thesis fig. 2.4): two descriptors (WKS at the middle of 100 automatic energies and
       HKS at the middle of 100 automatic times), mean point-map error vs k in 10..100,
       standard vs commutativity energy.
fig21  (thesis figs. 2.1-2.3): 1, 2, 10, 100 WKS descriptors (evenly chosen among 100
       automatic energies), k = 100, standard vs commutativity, with and without ICP
       (10 iterations).
speed  FAUST 5k pair tr_reg_080 -> tr_reg_085, 100 WKS subsampled to 20 and 100, k = 30,
       50, 100, the same energy in both libraries with descriptor commutativity: fit time
       (ours compiled, compile time apart) and the energy reached.
batch  16 pairs (10 FAUST + 6 TOSCA) with 20 descriptors at k = 30 (dense solve) and
       k = 50 (cg), one vmapped call vs 16 sequential calls.

Common settings: unit-area meshes, 100 eigenpairs, barycentric mass, descriptors
L2-normalised, commutativity operators from the compressed descriptor pairs
(`compress=True`: the same energy), weights w_desc = 1, w_lap = 1e-3 (standard mask), w_comm = 1 for the
commutativity energy, no orientation term, C e_1 fixed. Errors: mean geodesic error /
sqrt(area) on 1,000 ground-truth points per pair drawn with a fixed seed (Dijkstra on the
edge graph), symmetry-aware = min of the direct and mirrored means.
"""

from __future__ import annotations

import argparse
import statistics
import time
from functools import cache, partial

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    add_results_flag,
    bench_pairs,
    fit_pair,
    load_pair,
    median_time,
    print_part,
    pyfmaps_fit_ours,
    pyfmaps_model,
    run_parts,
    write_part_files,
)

from jfmaps import (
    Basis,
    Correspondence,
    FitConfig,
    FmapWeights,
    build_problem,
    compute_basis,
    compute_descriptors,
    fmap_to_p2p,
    geodesic_errors,
    hks,
    hks_times,
    normalize_descriptors,
    normalize_mesh,
    solve_fmap,
    truncate,
    wks,
    wks_energies,
)
from jfmaps.fmap import fmap_energy
from jfmaps.fmap.problem import DENSE_MAX_UNKNOWNS
from jfmaps.matching.refine import icp_refine

SETS = ("faust_5k", "tosca_5k")


def load_pairs(root, n_pairs=None, n_points=1000):
    """The bench pairs (the first ``n_pairs`` of each set, default all) with unit-area bases
    (100) and a fixed subsample of the ground truth."""
    out = []
    rng = np.random.default_rng(0)
    for set_name, a, b, pair in bench_pairs(SETS, root):
        if n_pairs is not None and sum(p[0] == set_name for p in out) == n_pairs:
            continue
        bases = [jax.device_put(compute_basis(normalize_mesh(m, center=False), 100)) for m in (pair.mesh1, pair.mesh2)]
        gt = pair.gt
        sel = rng.choice(gt.idx1.size, size=min(n_points, gt.idx1.size), replace=False)
        sub = Correspondence(
            idx1=gt.idx1[sel],
            idx2=gt.idx2[sel],
            idx1_sym=None if gt.idx1_sym is None else gt.idx1_sym[sel],
            idx2_sym=None if gt.idx2_sym is None else gt.idx2_sym[sel],
        )
        out.append((set_name, f"{a}-{b}", pair.mesh1, bases, sub))
    return out


def two_descriptors(basis):
    e, s = wks_energies(basis.evals, 100)
    t = hks_times(basis.evals, 100)
    f = jnp.concatenate([wks(basis, e[50:51], s), hks(basis, t[50:51], scaled=True)], axis=1)
    return normalize_descriptors(f, basis.mass)


def wks_subset(basis, p):
    f = compute_descriptors(basis, "wks", 100, subsample=1)
    idx = np.arange(100) if p == 100 else np.round(np.linspace(0, 99, p + 2)[1:-1]).astype(int)
    return f[:, idx]


def errors(mesh1, C, b1, b2, gt):
    e = geodesic_errors(mesh1, np.asarray(fmap_to_p2p(C, b1, b2)), gt)
    return e.mean, e.mean_sym


# the weights of every fit here (the standard energy uses desc and lap only)
WEIGHTS = FmapWeights(desc=1.0, lap=1e-3, comm=1.0)


def fit_for(solver, k):
    return FitConfig(k=k, solver=solver, orient="none", compress=True)


def table(title, file, part, rows):
    print(f"\n{title}\n")
    print_part(file, part, rows)


def part_fig24(pairs):
    ks = list(range(10, 101, 10))
    res = {s: {solver: [] for solver in ("std", "comm")} for s in SETS}
    for set_name, name, mesh1, (b1, b2), gt in pairs:
        d1, d2 = two_descriptors(b1), two_descriptors(b2)
        for solver in ("std", "comm"):
            row = []
            for k in ks:
                C, _ = fit_pair(b1, b2, d1, d2, fit_for(solver, k), WEIGHTS)
                row.append(errors(mesh1, C, truncate(b1, k), truncate(b2, k), gt))
            res[set_name][solver].append(row)
        print(f"  fig24 {name} done", flush=True)
    parts = {}
    for sym, label, part in ((0, "direct", "fig24_direct"), (1, "symmetry-aware", "fig24_sym")):
        rows = []
        for set_name in SETS:
            for solver in ("std", "comm"):
                arr = np.array(res[set_name][solver])[:, :, sym]  # (pairs, ks)
                rows.append({"set": set_name, "energy": solver, **{f"k{k}": float(v) for k, v in zip(ks, arr.mean(0))}})
        table(f"Fig. 2.4: 2 descriptors, mean {label} error vs k (mean over pairs)", "commutativity", part, rows)
        parts["commutativity", part] = {"rows": rows}
    return parts


def part_fig21(pairs):
    k = 100
    ps = (1, 2, 10, 100)
    res = {}
    for set_name, name, mesh1, (b1, b2), gt in pairs:
        t1, t2 = truncate(b1, k), truncate(b2, k)
        for p in ps:
            d1, d2 = wks_subset(b1, p), wks_subset(b2, p)
            for solver in ("std", "comm"):
                C, _ = fit_pair(b1, b2, d1, d2, fit_for(solver, k), WEIGHTS)
                C_icp = icp_refine(C, t1, t2, n_iter=10)
                for tag, CC in (("", C), ("+ICP", C_icp)):
                    res.setdefault((set_name, p, solver + tag), []).append(errors(mesh1, CC, t1, t2, gt))
        print(f"  fig21 {name} done", flush=True)
    rows = []
    for set_name in SETS:
        for p in ps:
            row = {"set": set_name, "descriptors": p}
            for method, key in (("std", "std"), ("comm", "comm"), ("std+ICP", "std_icp"), ("comm+ICP", "comm_icp")):
                arr = np.array(res[(set_name, p, method)])
                row |= {f"{key}_direct": float(arr[:, 0].mean()), f"{key}_sym": float(arr[:, 1].mean())}
            rows.append(row)
    table(
        "Figs. 2.1-2.3: k = 100, mean error direct / symmetry-aware (mean over pairs)", "commutativity", "fig21", rows
    )
    return {("commutativity", "fig21"): {"rows": rows}}


MATCHED_TOLS = (3e-1, 1e-1, 3e-2, 1e-2, 3e-3, 1e-3)  # tried loosest first


@partial(jax.jit, static_argnames=("fit", "method", "tol"))
def _fit(b1, b2, d1, d2, fit, method, tol):
    P = build_problem(b1, b2, d1, d2, fit)
    return solve_fmap(P, WEIGHTS, method=method, tol=tol)


def part_speed(root):
    pair = load_pair("bench", "faust_5k", "tr_reg_080", "tr_reg_085", root)
    W = WEIGHTS
    rows = []
    for sub in (5, 1):
        model = pyfmaps_model(pair.mesh1, pair.mesh2)
        model.preprocess(n_descr=100, descr_type="WKS", subsample_step=sub, k_process=100, k_descr=100)
        b1 = jax.device_put(pyfm_basis(model.mesh1))
        b2 = jax.device_put(pyfm_basis(model.mesh2))
        d1, d2 = jnp.asarray(model.descr1), jnp.asarray(model.descr2)
        for k in (30, 50, 100):
            s = fit_for("comm", k)
            P = build_problem(b1, b2, d1, d2, s)
            S = float(jnp.sum(P.mask))
            times_py = []
            for _ in range(5):
                t0 = time.perf_counter()
                pyfmaps_fit_ours(model, k, 1e-3 * S, 1.0)
                times_py.append(time.perf_counter() - t0)
            t_py = statistics.median(times_py)
            E_py = float(fmap_energy(jnp.asarray(model.FM_12), P, W))
            t0 = time.perf_counter()
            pyfmaps_fit_ours(model, k, 1e-3 * S, 1.0, factr=1e2, pgtol=1e-12)
            t_tight = time.perf_counter() - t0
            E_tight = float(fmap_energy(jnp.asarray(model.FM_12), P, W))
            row = {
                "descriptors": int(d1.shape[1]),
                "k": k,
                "py_s": t_py,
                "py_energy": E_py,
                "tight_s": t_tight,
                "tight_energy": E_tight,
            }
            f32 = lambda t: jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), t)
            args64, args32 = (b1, b2, d1, d2), f32((b1, b2, d1, d2))

            def run(args_, tol, method="auto"):
                t0 = time.perf_counter()
                jax.block_until_ready(_fit(*args_, s, method, tol))
                compile_s = time.perf_counter() - t0
                t, (C, info) = median_time(lambda: _fit(*args_, s, method, tol), 5)
                E = float(fmap_energy(jnp.asarray(C, jnp.float64), P, W))
                dense = method == "dense" or (method == "auto" and k * k <= DENSE_MAX_UNKNOWNS)
                return t, compile_s, E, "dense" if dense else f"cg {int(info.iterations)} it"

            def solved(key, t, compile_s, E, method):
                return {
                    f"{key}_s": t,
                    f"{key}_compile_s": compile_s,
                    f"{key}_method": method,
                    f"{key}_energy": E,
                    f"{key}_speedup": t_py / t,
                    f"{key}_energy_ratio": E_py / E,
                }

            for key, args_, tol in (("exact", args64, 1e-10), ("tol3", args64, 1e-3), ("f32", args32, 1e-3)):
                row |= solved(key, *run(args_, tol))
            # float32 cg stopped at the loosest tolerance whose energy is still <= pyfmaps'
            # (or the dense solve, where it is faster)
            for tol in MATCHED_TOLS:
                best, best_tol = run(args32, tol, "cg"), tol
                if best[2] <= E_py:
                    break
            if k * k <= DENSE_MAX_UNKNOWNS:
                dense = run(args32, 1e-3, "dense")
                if best[2] > E_py or dense < best:
                    best, best_tol = dense, 1e-3
            row |= solved("f32_at", *best) | {"f32_at_tol": best_tol}
            rows.append(row)
            print(f"  speed: {row['descriptors']} descriptors, k = {k} done", flush=True)
    table(
        "Speed: FAUST 5k tr_reg_080 -> tr_reg_085, descriptor commutativity (same energy, "
        "same basis and descriptors: pyfmaps')",
        "solver",
        "speed",
        rows,
    )
    return {("solver", "speed"): {"rows": rows}}


def pyfm_basis(m):
    """pyfmaps' own basis as a jfmaps Basis, so both libraries solve the very same problem."""
    return Basis(
        evecs=np.asarray(m.eigenvectors[:, :100]),
        evals=np.asarray(m.eigenvalues[:100]),
        mass=np.asarray(m.vertex_areas),
    )


def part_batch(pairs):
    chosen = [p for p in pairs if p[0] == "faust_5k"][:10] + [p for p in pairs if p[0] == "tosca_5k"][:6]
    W = WEIGHTS
    rows = []
    for k, method in ((30, "dense"), (50, "cg")):
        s = fit_for("comm", k)
        probs = []
        for _, _, _, (b1, b2), _ in chosen:
            d1 = compute_descriptors(b1, "wks", 100, subsample=5)
            d2 = compute_descriptors(b2, "wks", 100, subsample=5)
            probs.append(build_problem(b1, b2, d1, d2, s))
        probs = jax.block_until_ready(probs)
        stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *probs)
        batched = jax.jit(jax.vmap(lambda p: solve_fmap(p, W, method=method)))
        t0 = time.perf_counter()
        jax.block_until_ready(batched(stacked))
        c_b = time.perf_counter() - t0
        jax.block_until_ready(solve_fmap(probs[0], W, method=method))
        t_b, (Cb, _) = median_time(lambda: batched(stacked), 3)
        t_s, outs = median_time(lambda: [solve_fmap(p, W, method=method) for p in probs], 3)
        diff = max(float(jnp.abs(Cb[i] - outs[i][0]).max()) for i in range(len(probs)))
        iters = [int(o[1].iterations) for o in outs]
        row = {"k": k, "method": method, "vmap_s": t_b, "compile_s": c_b, "loop_s": t_s, "speedup": t_s / t_b}
        row["max_diff"] = diff
        if method == "dense":
            row["cg_min"] = "-"
        else:
            row |= {"cg_min": min(iters), "cg_median": int(np.median(iters)), "cg_max": max(iters)}
        rows.append(row)
    table("Batch: 16 pairs, 20 WKS, descriptor commutativity", "solver", "batch", rows)
    return {("solver", "batch"): {"rows": rows}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=("fig24", "fig21", "speed", "batch", "all"), default="all")
    ap.add_argument("--pairs", type=int, help="fig24, fig21, batch: the first N pairs of each set (default all)")
    add_results_flag(ap)
    args = ap.parse_args()
    pairs = cache(lambda root: load_pairs(root, args.pairs))  # loaded once, by the first part that needs them
    parts = run_parts(
        args.part,
        {
            "fig24": lambda root: part_fig24(pairs(root)),
            "fig21": lambda root: part_fig21(pairs(root)),
            "speed": part_speed,
            "batch": lambda root: part_batch(pairs(root)),
        },
    )
    write_part_files(args.results, parts)


if __name__ == "__main__":
    main()
