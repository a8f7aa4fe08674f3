"""Product-preserving function transfer (thesis ch. 3) on the shared bench pairs.

Usage: python bench/bench_transfer.py [--part {tables,defaults,sweep,recovery,speed,all}] [--pairs N]
       [--json bench/results/transfer.json]

Writes each part's table to ``--json`` (parts ``table``, ``defaults``, ``sweep``,
``recovery``, ``speed``; the other parts of that file kept) and prints it.

tables: thesis tables 3.1-3.3 on the FAUST 5k bench pairs: transfer error (relative
  area-weighted L2 on the target, against the function pulled back by the dense
  ground-truth map) of standard vs product transfer (the thesis' approach B, 0.1% cut, and
  jfmaps' default, the uncertainty-weighted fit), per function family;
(a) ground-truth map k1 = k2 = 10, (b) the map of the default `jfmaps match`
  (commutativity + ZoomOut) at k1 = 30, k2 = 40, (c) ground truth k1 = 7, k2 = 8 and
  k1 = 28, k2 = 36. Our k counts the constant: the thesis' k1 = 9 is our 10.
defaults: the same families on FAUST 5k, FAUST_a, TOSCA 5k, SCAPE_a and SMAL_r pairs (3
  each), ground-truth and computed maps, maps 10 x 10, 40 x 30 and 40 x 10, for candidate
  coefficient fits (cut, ridge and lasso weights, uncertainty weights): per (set, map,
  family) the mean ratio product / standard over the pairs; the worst of those, their mean,
  and in how many product is better.
sweep: why approach B fails on square maps: k1 = 10, k2 from 10 to 60, ground-truth maps on
  3 FAUST 5k pairs: the energy the map's columns lose (1 - ||C e_l||^2, mean and max over
  l) and the errors of standard, approach B and the default per family; plot in bench/out.
recovery: thesis figs. 3.12-3.13: point maps from a (40, 30) map (ground truth and
  computed) by heat-kernel embeddings, standard vs extended, mean geodesic error and
  cumulative curves.
speed: 100 functions at k1 = 30, k2 = 40 on a FAUST 5k pair and the 28k TOSCA cat:
  extended bases, C~, transfer; compiled and cold; peak memory (tracemalloc does not see
  XLA's buffers, so the figure is the process' peak RSS growth, from a fresh process).

Dense ground truth (`jfmaps.dense_p2p`, first listed occurrence; "vts_common": A.vts[k] <-> B.vts[k]): a listed
target vertex takes the source vertex of its first listing, any other target vertex that of
its nearest (Euclidean) listed target vertex.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import add_json_flag, machine, print_part, shared_root, write_parts
from report import family_key

import jfmaps
from jfmaps.evaluate.geodesic import geodesics_from
from jfmaps.transfer import DEFAULT_FLOOR, DEFAULT_GAMMA, extended_basis, heat_p2p, product_transfer, standard_transfer

K_MAX = 200
FAMILIES = ("HK k1", "HK 200", "HKS", "WKS", "random", "XYZ", "indicator")
OUT = Path(__file__).parent / "out"


def prepare(split, set_name, a, b, computed: bool):
    pair = jfmaps.load_shared_pair(split, set_name, a, b)
    cache = jfmaps.default_cache_dir() / "bases"
    unit = [jfmaps.normalize_mesh(m, center=False) for m in (pair.mesh1, pair.mesh2)]
    b1, b2 = (jax.device_put(jfmaps.compute_basis(m, K_MAX, cache_dir=cache)) for m in unit)
    maps = {"gt": jfmaps.dense_p2p(pair.gt, pair.mesh2)}
    if computed:
        maps["computed"] = jfmaps.match(pair.mesh1, pair.mesh2, cache_dir=cache).p2p_21
    return pair, unit, b1, b2, maps


def families(unit1, b1, k1: int, seed: int) -> dict[str, np.ndarray]:
    """The thesis' test functions on shape 1 (unit area), (n1, q) per family."""
    rng = np.random.default_rng(seed)
    n = b1.n
    ev, phi = np.asarray(b1.evals), np.asarray(b1.evecs)
    out = {}
    pts = rng.choice(n, 5, replace=False)
    for name, k in (("HK k1", k1), ("HK 200", K_MAX)):
        t = 1.0 / ev[min(k1, k) - 1] * rng.uniform(0.5, 2.0, size=5)
        out[name] = phi[:, :k] @ (np.exp(-t[None, :] * ev[:k, None]) * phi[pts, :k].T)
    bk = jfmaps.truncate(b1, k1)
    lo, hi = np.log(np.asarray(jfmaps.hks_times(bk.evals, 2)))
    out["HKS"] = np.asarray(jfmaps.hks(bk, jnp.exp(jnp.asarray(rng.uniform(lo, hi, 10)))))
    energies, sigma = jfmaps.wks_energies(bk.evals, 10)
    e = np.asarray(energies)
    out["WKS"] = np.asarray(jfmaps.wks(bk, jnp.asarray(rng.uniform(e.min(), e.max(), 10)), sigma))
    ext = extended_basis(b1, k1)
    out["random"] = np.asarray(ext.functions @ jnp.asarray(rng.normal(size=(ext.K, 10))))
    out["XYZ"] = unit1.vertices - unit1.vertices.mean(0)
    centres = rng.choice(n, 10, replace=False)
    d = geodesics_from(unit1, centres)  # (10, n)
    radius = rng.uniform(0.1, 0.3, size=10)
    out["indicator"] = (d < radius[:, None]).T.astype(np.float64)
    return out


def transfer_errors(funcs, p2p_21, C_12, b1, b2, methods) -> dict:
    """{method: {family: mean relative error}} for one map."""
    k2, k1 = C_12.shape
    exts = (extended_basis(b1, k1, decompose=True), extended_basis(b2, k2))
    res = {}
    for mname, fn in methods.items():
        res[mname] = {}
        for fam, f in funcs.items():
            g = fn(C_12, b1, b2, exts, jnp.asarray(f))
            res[mname][fam] = float(jnp.mean(jfmaps.transfer_error(g, jnp.asarray(f[p2p_21]), b2.mass)))
    return res


def std_method(C, b1, b2, exts, f):
    return standard_transfer(C, b1, b2, f)


def product_method(approach="uncertainty", cut=1e-3, eps=1e-3, gamma=DEFAULT_GAMMA, floor=DEFAULT_FLOOR):
    def run(C, b1, b2, exts, f):
        return product_transfer(C, exts[0], exts[1], f, approach, cut, eps, gamma, floor)

    return run


def method_cells(errors: dict, families) -> dict:
    """{method: {family: err}} as row cells ``<family key>_<method>``."""
    return {f"{family_key(f)}_{m}": errors[m][f] for f in families for m in errors}


def part_tables(n_pairs: int) -> list[dict]:
    pairs = jfmaps.shared_pairs("bench", "faust_5k")[:n_pairs]
    settings = {
        "(a) gt 10x10": ("gt", 10, 10),
        "(b) computed 40x30": ("computed", 30, 40),
        "(c) gt 8x7": ("gt", 7, 8),
        "(c) gt 36x28": ("gt", 28, 36),
    }
    methods = {"standard": std_method, "svd": product_method("svd"), "default": product_method()}
    acc = {s: [] for s in settings}
    for i, (a, b) in enumerate(pairs):
        pair, unit, b1, b2, maps = prepare("bench", "faust_5k", a, b, computed=True)
        for s, (which, k1, k2) in settings.items():
            C = jfmaps.p2p_to_fmap(jnp.asarray(maps[which]), b1, b2, k1, k2)
            funcs = families(unit[0], b1, k1, seed=i)
            acc[s].append(transfer_errors(funcs, maps[which], C, b1, b2, methods))
        print(f"tables: {a}-{b} done", file=sys.stderr)
    print(
        f"Transfer error, standard -> product (thesis: approach B, cut 0.1%) / **product "
        f"(jfmaps default: uncertainty weights)**, mean over {len(pairs)} FAUST 5k pairs"
    )
    means = {s: {m: {f: statistics.mean(r[m][f] for r in acc[s]) for f in FAMILIES} for m in methods} for s in settings}
    return [{"map": s, **method_cells(means[s], FAMILIES)} for s in settings]


DEFAULT_SETS = (("faust_5k", 3), ("faust_a", 3), ("tosca_5k", 3), ("scape_a", 3), ("smal_r", 3))
CANDIDATES = {
    "svd cut 1e-3 (thesis)": product_method("svd", 1e-3),
    "svd cut 1e-2": product_method("svd", 1e-2),
    "svd cut 3e-2": product_method("svd", 3e-2),
    "ridge 1e-3": product_method("ridge", eps=1e-3),
    "ridge 1e-2": product_method("ridge", eps=1e-2),
    "lasso 1e-3": product_method("lasso", eps=1e-3),
    "uncertainty g=1 floor=0": product_method("uncertainty", gamma=1.0, floor=0.0),
    "uncertainty g=1 floor=0.02 (default)": product_method("uncertainty", gamma=1.0, floor=0.02),
    "uncertainty g=1 floor=0.05": product_method("uncertainty", gamma=1.0, floor=0.05),
    "uncertainty g=3 floor=0.02": product_method("uncertainty", gamma=3.0, floor=0.02),
}


def part_defaults(shapes=((10, 10), (30, 40), (10, 40))) -> list[dict]:
    methods = {"standard": std_method, **CANDIDATES}
    ratios = {}  # (shape, cand) -> list of (set, map, family, ratio)
    for set_name, n in DEFAULT_SETS:
        for i, (a, b) in enumerate(jfmaps.shared_pairs("bench", set_name)[:n]):
            pair, unit, b1, b2, maps = prepare("bench", set_name, a, b, computed=True)
            for which, p2p in maps.items():
                for k1, k2 in shapes:
                    C = jfmaps.p2p_to_fmap(jnp.asarray(p2p), b1, b2, k1, k2)
                    errs = transfer_errors(families(unit[0], b1, k1, seed=i), p2p, C, b1, b2, methods)
                    for cand in CANDIDATES:
                        for fam in FAMILIES:
                            ratios.setdefault((k1, k2, cand), []).append(
                                (set_name, which, fam, errs[cand][fam] / errs["standard"][fam])
                            )
            print(f"defaults: {set_name} {a}-{b} done", file=sys.stderr)
    (OUT / "transfer_defaults.json").write_text(json.dumps({f"{k}": v for k, v in ratios.items()}))
    rows = []
    for (k1, k2, cand), rs in ratios.items():
        # per (set, map, family): mean ratio over the pairs
        groups = {}
        for s, w, fam, r in rs:
            groups.setdefault((s, w, fam), []).append(r)
        g = {key: statistics.mean(v) for key, v in groups.items()}
        worst = max(g, key=g.get)
        rows.append(
            {
                "k2": k2,
                "k1": k1,
                "coefficients": cand,
                "worst": g[worst],
                "worst_at": "/".join(worst),
                "mean": statistics.mean(g.values()),
                "better": sum(v < 1 for v in g.values()),
                "cells": len(g),
            }
        )
    return rows


def part_sweep(n_pairs: int = 3, k1: int = 10, k2s=(10, 12, 15, 20, 30, 40, 60)) -> list[dict]:
    methods = {"standard": std_method, "svd": product_method("svd"), "default": product_method()}
    fams = ("HK 200", "HKS", "XYZ", "indicator")
    acc = {}
    for i, (a, b) in enumerate(jfmaps.shared_pairs("bench", "faust_5k")[:n_pairs]):
        pair, unit, b1, b2, maps = prepare("bench", "faust_5k", a, b, computed=False)
        funcs = {f: v for f, v in families(unit[0], b1, k1, seed=i).items() if f in fams}
        for k2 in k2s:
            C = jfmaps.p2p_to_fmap(jnp.asarray(maps["gt"]), b1, b2, k1, k2)
            lost = np.asarray(1.0 - jnp.sum(C**2, axis=0))[1:]
            r = transfer_errors(funcs, maps["gt"], C, b1, b2, methods)
            acc.setdefault(k2, []).append((lost.mean(), lost.max(), r))
    out = []
    for k2, rows in acc.items():
        mean_lost, max_lost = (statistics.mean(x[j] for x in rows) for j in (0, 1))
        errors = {m: {f: statistics.mean(x[2][m][f] for x in rows) for f in fams} for m in methods}
        out.append({"k2": k2, "lost_mean": mean_lost, "lost_max": max_lost, **method_cells(errors, fams)})
    _plot_sweep(acc, fams, methods)
    print("cells: standard / approach B (thesis) / **default**")
    return out


def _plot_sweep(acc, fams, methods):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, axes = plt.subplots(1, len(fams), figsize=(4 * len(fams), 3.2))
    k2s = list(acc)
    for ax, f in zip(axes, fams):
        for m in methods:
            ax.plot(k2s, [statistics.mean(x[2][m][f] for x in acc[k2]) for k2 in k2s], marker="o", label=m)
        ax.set_title(f)
        ax.set_xlabel("k2 (k1 = 10)")
        ax.set_yscale("log")
    axes[0].set_ylabel("transfer error")
    axes[0].legend()
    fig.savefig(OUT / "transfer_sweep.png", dpi=110, bbox_inches="tight")


def part_recovery(n_pairs: int, k1=30, k2=40) -> list[dict]:
    curves, means = {}, {}
    for a, b in jfmaps.shared_pairs("bench", "faust_5k")[:n_pairs]:
        pair, unit, b1, b2, maps = prepare("bench", "faust_5k", a, b, computed=True)
        ext2 = extended_basis(b2, k2, decompose=True)
        for which, p2p in maps.items():
            C = jfmaps.p2p_to_fmap(jnp.asarray(p2p), b1, b2, k1, k2)
            for c in (0.0, 1.0, 3.0):  # heat time in units of 1 / lambda_k1
                t = c / float(b1.evals[k1 - 1])
                for kind in ("standard", "extended"):
                    p = np.asarray(heat_p2p(C, b1, b2, t, ext2, kind=kind))
                    errs = jfmaps.geodesic_errors(pair.mesh1, p, pair.gt)
                    key = (which, f"{c:g}", kind)
                    means.setdefault(key, []).append(errs.mean)
                    curves.setdefault(key, []).append(jfmaps.error_curve(errs.direct)[1])
    (OUT / "transfer_recovery.json").write_text(
        json.dumps({" ".join(k): np.mean(v, 0).tolist() for k, v in curves.items()})
    )
    rows = []
    for which in ("gt", "computed"):
        for t in sorted({k[1] for k in means}):
            s, e = (statistics.mean(means[(which, t, kind)]) for kind in ("standard", "extended"))
            rows.append({"map": f"{which} ({k2} x {k1})", "t": t, "standard": s, "extended": e})
    _plot_recovery(curves)
    return rows


def _plot_recovery(curves):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    t = jfmaps.error_curve(np.zeros(1))[0]
    fig, ax = plt.subplots(figsize=(5, 4))
    for k, v in curves.items():
        ax.plot(t, np.mean(v, 0), label=" ".join(k), ls="-" if k[2] == "extended" else "--")
    ax.set_xlabel("geodesic error / sqrt(area)")
    ax.set_ylabel("fraction of points")
    ax.legend(fontsize=6)
    fig.savefig(OUT / "transfer_recovery.png", dpi=120, bbox_inches="tight")


def _speed_child(set_name, a, b, split):
    """One timing in a fresh process: prints JSON (cold and compiled times, peak RSS)."""
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    pair = jfmaps.load_shared_pair(split, set_name, a, b)
    unit = [jfmaps.normalize_mesh(m, center=False) for m in (pair.mesh1, pair.mesh2)]
    cache = jfmaps.default_cache_dir() / "bases"
    b1, b2 = (jax.device_put(jfmaps.compute_basis(m, 40, cache_dir=cache)) for m in unit)
    p2p = jfmaps.dense_p2p(pair.gt, pair.mesh2)
    f = jnp.asarray(np.random.default_rng(0).normal(size=(b1.n, 100)))
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    def run():
        C = jfmaps.p2p_to_fmap(jnp.asarray(p2p), b1, b2, 30, 40)
        e1, e2 = extended_basis(b1, 30), extended_basis(b2, 40)
        return product_transfer(C, e1, e2, f)

    t0 = time.perf_counter()
    jax.block_until_ready(run())
    cold = time.perf_counter() - t0
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(run())
        times.append(time.perf_counter() - t0)
    e1, e2 = extended_basis(b1, 30), extended_basis(b2, 40)
    C = jfmaps.p2p_to_fmap(jnp.asarray(p2p), b1, b2, 30, 40)
    jax.block_until_ready(product_transfer(C, e1, e2, f))
    t_tr = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(product_transfer(C, e1, e2, f))
        t_tr.append(time.perf_counter() - t0)
    t_std = []
    jax.block_until_ready(standard_transfer(C, b1, b2, f))
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(standard_transfer(C, b1, b2, f))
        t_std.append(time.perf_counter() - t0)
    rss2 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "n1": b1.n,
                "n2": b2.n,
                "cold_s": cold,
                "compiled_s": statistics.median(times),
                "transfer_only_s": statistics.median(t_tr),
                "standard_s": statistics.median(t_std),
                "peak_rss_growth_mb": (rss2 - rss1) / 1024,
                "peak_rss_mb": rss2 / 1024,
                "rss_before_mb": rss0 / 1024,
            }
        )
    )


def part_speed() -> list[dict]:
    rows = []
    for label, args in (
        ("FAUST 5k 080-085", ("faust_5k", "tr_reg_080", "tr_reg_085", "bench")),
        ("TOSCA cat0-cat1", ("tosca_hires", "cat0", "cat1", "bench")),
    ):
        out = subprocess.run(
            [sys.executable, __file__, "--speed-child", *args], capture_output=True, text=True, check=True
        ).stdout
        r = json.loads(out.strip().splitlines()[-1])
        rows.append(
            {
                "pair": label,
                "n1": r["n1"],
                "n2": r["n2"],
                "cold_s": r["cold_s"],
                "compiled_s": r["compiled_s"],
                "transfer_s": r["transfer_only_s"],
                "standard_s": r["standard_s"],
                "rss_mb": round(r["peak_rss_mb"]),
                "rss_growth_mb": round(r["peak_rss_growth_mb"]),
            }
        )
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", default="all", choices=("tables", "defaults", "sweep", "recovery", "speed", "all"))
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--speed-child", nargs=4)
    add_json_flag(ap, "transfer")
    args = ap.parse_args()
    if args.speed_child:
        _speed_child(*args.speed_child[:3], split=args.speed_child[3])
        return
    OUT.mkdir(exist_ok=True)
    _ = shared_root()
    print(machine())
    runs = {
        "table": lambda: part_tables(args.pairs),
        "defaults": part_defaults,
        "sweep": part_sweep,
        "recovery": lambda: part_recovery(min(args.pairs, 5)),
        "speed": part_speed,
    }
    names = list(runs) if args.part == "all" else ["table" if args.part == "tables" else args.part]
    parts = {}
    for name in names:
        t0 = time.perf_counter()
        rows = runs[name]()
        print(f"\n## {name} ({time.perf_counter() - t0:.0f} s)\n", flush=True)
        print_part("transfer", name, rows)
        parts[name] = {"rows": rows}
    write_parts(args.json, parts, units="relative transfer error; geodesic error / sqrt(area); seconds; MB")


if __name__ == "__main__":
    main()
