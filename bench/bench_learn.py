"""Descriptor weights learned through the solver vs uniform weights, on pairs
not trained on.

Split (stated in bench/RESULTS.md): the faust_5k pairs of the manifest, in its order,
0-4 train, 5-6 validate (early stopping), 7-9 test; every pair of tosca_5k, faust_a,
scape_a and smal_r is a test pair too. ``--split mixed`` trains instead on faust_5k 0-4
plus the first pair of tosca_5k, scape_a and smal_r, validates on faust_5k 5-6 and the
second pair of those three sets, and tests on all the other pairs.

Recipe: the default (k = 30, 20 WKS, full energy with orientation) with one weight
candidate (learned weights replace the candidates) and uncompressed operators; errors
are mean geodesic errors (x sqrt(area), Dijkstra on the edge graph) of the unrefined map
and of the map after the default ZoomOut (its starts: the fit and the sign seeds), with
uniform weights (`jfmaps.DEFAULT_WEIGHTS`) and with the learned ones, and of the default
recipe itself (two weight candidates, uniform weights); flips (maps closer to the
mirrored ground truth) are counted on the sets that have one (faust_5k, tosca_5k).

Writes bench/figures/learned_weights_SPLIT.png (the learned weights against WKS energy) and
the table to ``--json`` (part ``weights``, or ``wks`` with ``--learn-descriptors``, with the
learned weights and the training's times; the other parts of that file kept), and prints
the table.

Training: `jfmaps.learn` defaults (the soft geodesic loss, the Laplacian and
commutativity scales learned, the orientation scale kept) unless flags say otherwise;
``--learn-descriptors`` learns the WKS energies' positions and bandwidth too.

Usage: python bench/bench_learn.py [--split faust|mixed] [--loss geodesic|map] [--tau 0.3]
       [--learn-terms none|all|lap,comm] [--learn-descriptors] [--steps 200] [--out W.npz]
       [--no-eval] [--json bench/results/learn.json]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import _common  # x64 on
import jax
import numpy as np

import jfmaps
from jfmaps import learn as L
from jfmaps.data.shared import manifest_pairs

SETS = ("faust_5k", "tosca_5k", "faust_a", "scape_a", "smal_r")
FIGURES = Path(__file__).parent / "figures"


def split(pairs_by_set: dict, kind: str):
    f = pairs_by_set["faust_5k"]
    train, val = list(f[:5]), list(f[5:7])
    if kind == "mixed":
        for s in ("tosca_5k", "scape_a", "smal_r"):
            train.append(pairs_by_set[s][0])
            val.append(pairs_by_set[s][1])
    used = {p.name for p in train + val}
    test = {s: [p for p in ps if p.name not in used] for s, ps in pairs_by_set.items()}
    return train, val, test


def bucket(n: int, q: int) -> int:
    return -(-n // q) * q


VARIANTS = ("none/uniform", "none/learned", "zoomout/uniform", "zoomout/learned")
# beside them, `jfmaps match`'s default (two weight candidates, uniform weights) on the same
# prepared shapes
DEFAULT_VARIANT = "default/uniform"


def evaluate(test: dict, config, learned, cache) -> dict:
    """Mean error per set and variant: (refine, weights) in {none, zoomout} x {uniform,
    learned} (``config``: one fit; ZoomOut from its starts and the sign seeds), and the
    default recipe (`DEFAULT_VARIANT`: ``jfmaps.MatchConfig()``, two fits); where a mirrored
    ground truth exists, the number of flipped maps (closer to the mirrored truth than to
    the direct one) of each variant."""
    variants = {
        ("none", "uniform"): (config.replace(refine="none"), jfmaps.DEFAULT_WEIGHTS),
        ("none", "learned"): (config.replace(refine="none"), learned),
        ("zoomout", "uniform"): (config, jfmaps.DEFAULT_WEIGHTS),
        ("zoomout", "learned"): (config, learned),
        ("default", "uniform"): (jfmaps.MatchConfig(), jfmaps.DEFAULT_WEIGHTS),
    }
    out = {}
    for set_name, pairs in test.items():
        errs = {v: [] for v in variants}
        flips = {v: 0 for v in variants}
        for pair in pairs:
            # padded to buckets (zero mass, zero-area faces: the same maps) so that pairs of
            # nearby sizes share one compiled program per variant
            shapes = [
                jfmaps.pad_shape(
                    jfmaps.prepare_shape(m, config, cache_dir=cache),
                    bucket(m.n_vertices, 1024),
                    bucket(m.faces.shape[0], 2048),
                )
                for m in (pair.mesh1, pair.mesh2)
            ]
            for v, (cfg, w) in variants.items():
                p2p = np.asarray(jfmaps.match_pair(*shapes, cfg, w).p2p_21)[: pair.mesh2.n_vertices]
                e = jfmaps.geodesic_errors(pair.mesh1, p2p, pair.gt)
                errs[v].append(e.mean)
                flips[v] += e.flipped
        out[set_name] = {f"{r}/{w}": float(np.mean(e)) for (r, w), e in errs.items()} | {"n": len(pairs)}
        if pairs and pairs[0].gt.has_sym:
            out[set_name] |= {f"flips {r}/{w}": int(c) for (r, w), c in flips.items()}
        print(set_name, out[set_name], flush=True)
    return out


def plot_weights(res, config, shape: jfmaps.Shape, path: Path, split_name: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = config.descriptors
    energies, _ = jfmaps.wks_energies(shape.basis.evals[: config.k_descr], d.n_descr)
    e = np.asarray(energies)[:: d.subsample]
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    if res.weights.wks is not None:  # learned energies: the weights at them, the start's marked below
        ax.plot(e, np.full_like(e, 0.5), "|", color="grey", label="starting energies")
        e = np.asarray(jfmaps.wks_scales(shape.basis.evals[: config.k_descr], d.n_descr, res.weights.wks)[0])
    ax.semilogy(e, res.weights.desc, "o-", label="descriptor preservation (w_desc,p)")
    ax.semilogy(e, res.weights.comm, "s-", label="descriptor commutativity (w_comm,p)")
    ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("WKS log-energy (on tr_reg_080, unit area)")
    ax.set_ylabel("learned weight (uniform = 1)")
    scale = np.exp(res.params.terms)
    sigma = "" if res.weights.wks is None else f"\nWKS bandwidth x{float(np.exp(res.weights.wks.log_sigma)):.2f}"
    ax.set_title(
        f"split {split_name}; term scales lap {scale[0]:.2f}, comm {scale[1]:.2f}, orient {scale[2]:.2f}" + sigma,
        fontsize=8,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", choices=("faust", "mixed"), default="faust")
    ap.add_argument("--steps", type=int, default=L.STEPS)
    ap.add_argument(
        "--learn-terms",
        default=",".join(L.LEARN_TERMS) or "none",
        help="term scales learned too: none, all, or names from lap,comm,orient",
    )
    ap.add_argument("--loss", choices=("map", "geodesic"), default=L.LOSS)
    ap.add_argument("--tau", type=float, default=L.TAU)
    ap.add_argument("--learn-descriptors", action="store_true", help="also learn the WKS energies and bandwidth")
    ap.add_argument("--out", help="also write the learned weights here (.npz)")
    _common.add_json_flag(ap, "learn")
    ap.add_argument(
        "--eval",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="evaluate on the test pairs (--no-eval: training and its times only)",
    )
    args = ap.parse_args()
    root = _common.shared_root()
    cache = jfmaps.default_cache_dir() / "bases"
    load0 = os.getloadavg()
    pairs_by_set = {s: manifest_pairs(root, "bench", [s]) for s in SETS}
    train, val, test = split(pairs_by_set, args.split)
    config = L.training_config(jfmaps.MatchConfig())
    t0 = time.perf_counter()
    prepared = L.prepare_training_pairs(
        train + val,
        config,
        cache_dir=cache,
        soft_samples=L.SOFT_SAMPLES if args.loss == "geodesic" else 0,
        shapes=args.learn_descriptors,
    )
    prep_s = time.perf_counter() - t0
    terms = L.parse_terms(args.learn_terms)
    res = L.learn_weights(
        prepared[: len(train)],
        prepared[len(train) :],
        base=jfmaps.DEFAULT_WEIGHTS,
        steps=args.steps,
        learn_terms=terms,
        loss=args.loss,
        tau=args.tau,
        progress=False,
        learn_descriptors=args.learn_descriptors,
        config=config,
    )
    load1 = os.getloadavg()
    if args.out:
        from jfmaps.learn.weights import save_weights

        save_weights(
            args.out,
            config,
            res.weights,
            {
                "bench": "bench_learn.py",
                "split": args.split,
                **res.summary(),
                "train_pairs": [p.name for p in train],
                "val_pairs": [p.name for p in val],
            },
        )
    to_best = res.compile_s + res.best_step * res.step_s
    print(
        f"learned: best step {res.best_step} of {res.steps_run} (stopped early: {res.stopped_early}); "
        f"prepare {prep_s:.1f} s, compile {res.compile_s:.1f} s, step {res.step_s:.3f} s (median), "
        f"to the best step {to_best:.1f} s, total {res.total_s:.1f} s; load {load0[0]:.1f} -> {load1[0]:.1f}"
    )
    print("desc", np.round(res.weights.desc, 3).tolist())
    print("comm", np.round(res.weights.comm, 3).tolist())
    print("terms", np.round(np.exp(res.params.terms), 3).tolist(), flush=True)
    if res.weights.wks is not None:
        print(
            "wks positions",
            np.round(res.weights.wks.positions, 4).tolist(),
            "bandwidth x",
            round(float(np.exp(res.weights.wks.log_sigma)), 4),
            flush=True,
        )
    ref = jfmaps.prepare_shape(pairs_by_set["faust_5k"][2].mesh1, config, cache_dir=cache)  # tr_reg_080
    tag = (
        f"{args.split}_{args.loss}"
        + (f"_{'-'.join(terms)}" if terms else "")
        + ("_wks" if args.learn_descriptors else "")
    )
    plot_weights(res, config, ref, FIGURES / f"learned_weights_{tag}.png", tag)
    if not args.eval:
        return
    learned = jax.tree_util.tree_map(np.asarray, res.weights)
    table = evaluate(test, config, learned, cache)
    load2 = os.getloadavg()

    def row(name, n, r, flips):
        out = {"set": name, "pairs": n}
        for refine, v in (("unrefined", "none"), ("zoomout", "zoomout")):
            out |= {f"{refine}_{w}": r[f"{v}/{w}"] for w in ("uniform", "learned")}
            out[f"{refine}_ratio"] = r[f"{v}/learned"] / r[f"{v}/uniform"]
        out["default"] = r[DEFAULT_VARIANT]
        out["default_ratio"] = r["zoomout/learned"] / r[DEFAULT_VARIANT]
        return out | {"flips": flips}

    rows, allp = [], {k: [] for k in (*VARIANTS, DEFAULT_VARIANT)}
    for s, r in table.items():
        flips = "/".join(str(r[f"flips {v}"]) for v in VARIANTS) if f"flips {VARIANTS[0]}" in r else "-"
        rows.append(row(s, r["n"], r, flips))
        for k in allp:
            allp[k] += [r[k]] * r["n"]
    n = len(allp[VARIANTS[0]])
    rows.append(row(f"all {n} test pairs", n, {k: statistics.fmean(v) for k, v in allp.items()}, "-"))
    _common.print_part("learn", "wks" if args.learn_descriptors else "weights", rows)
    print(
        f"load average (1 min): {load0[0]:.1f} at start, {load1[0]:.1f} after training, {load2[0]:.1f} at the end; "
        f"{_common.machine()}"
    )
    wks = (
        None
        if learned.wks is None
        else {"positions": learned.wks.positions.tolist(), "sigma_scale": float(np.exp(learned.wks.log_sigma))}
    )
    part = {
        "rows": rows,
        "split": args.split,
        "loss": args.loss,
        "tau": args.tau,
        "learn_terms": terms,
        "learn_descriptors": args.learn_descriptors,
        "wks": wks,
        "table": table,
        "best_step": res.best_step,
        "steps_run": res.steps_run,
        "step_s": res.step_s,
        "compile_s": res.compile_s,
        "prepare_s": prep_s,
        "total_s": res.total_s,
        "weights": {"desc": learned.desc.tolist(), "comm": learned.comm.tolist()},
        "terms": np.exp(res.params.terms).tolist(),
        "load": [load0[0], load1[0], load2[0]],
    }
    _common.write_parts(args.json, {"wks" if args.learn_descriptors else "weights": part})


if __name__ == "__main__":
    main()
