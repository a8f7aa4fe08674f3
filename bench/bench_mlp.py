"""Thesis chapter 4 (non-linear transfer) on the shared bench pairs: figure 4.2 with
ground-truth maps, the same comparison with computed maps with and without the robust
training, and the speed of vmapped training.

Usage: python bench/bench_mlp.py --part {fig42,computed,speed,all} [--pairs N] [--steps 1000]
       [--json bench/results/mlp.json]

Writes the tables to ``--json`` (parts ``fig42``, ``computed``, ``summary``, ``speed``; the
other parts of that file kept) and prints them.

fig42     (thesis fig. 4.2): the 10 FAUST 5k pairs, k1 = 10, k2 in 10, 30, ..., 210, the
          rectangular map of the ground truth ``C_12 = p2p_to_fmap(p2p_gt_21, b1, b2, 10, k2)``;
          functions: the 3 coordinates (unit-area mesh, centred) and the indicators of 10
          segments (geodesic Voronoi cells, Dijkstra on the edge graph, of 10 Euclidean
          farthest-point samples of shape 1). Methods: standard ``Phi2 C Phi1^+ f``;
          p2p: ``f[T]`` with T the point map recovered from C (adjoint conversion, rows of
          ``Phi2 C`` searched among the rows of ``Phi1``: the conversion that suits a
          rectangular C); product (ch. 3, svd approach, cut 1e-3); mlp (ch. 4, defaults:
          at most 3,000 Adam steps, lr 1e-3, width k1, seed 0). Plus each method's
          approximation error on shape 1. The product transfer ``B2 C~ a`` is evaluated as
          ``[Psi, psi_l psi_m] a`` with ``Psi = Phi2 C`` (equal by lemma 3.4.2, checked
          against `product_transfer` at k2 = 30 on every pair): the extended basis of
          shape 2 at k2 = 210 would have 22,155 columns.
computed  3 pairs of each of faust_5k, scape_a, smal_r: the default `jfmaps.match`
          (commutativity + orientation, ZoomOut 30 -> 100), ``C_12 = p2p_to_fmap(res.p2p_21,
          b1, b2, 10, 50)``; standard, p2p (``f[res.p2p_21]``), product, mlp with
          ``robust`` in 0 (the thesis), 10, 100; and, for reference, standard and the
          same (robust = 0) networks through the true map at the same sizes; summary: the
          means over the good maps (geodesic error <= 0.1) and over the poor ones.
speed     13 functions, k1 = 10 and 30, FAUST 5k tr_reg_080 (5,000 vertices): one vmapped
          training vs a loop of 13, ``--steps`` steps each (tol = 0), compiled (compile time
          apart), median of 3.

Errors: ``transfer_error(g, f1[p2p_gt_21], mass2)`` (relative L2 with the area element) on
every vertex of shape 2. The ground truth lists corresponding vertices (idx1, idx2); the
dense p2p_gt_21 (`jfmaps.dense_p2p`) gives a listed vertex of shape 2 its first listed
partner, and any other vertex the partner of its nearest (Euclidean) listed vertex of shape 2.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import add_json_flag, machine, median_time, print_part, shared_root, write_parts
from report import mlp_key

import jfmaps
from jfmaps import (
    compute_basis,
    default_cache_dir,
    farthest_point_sampling,
    fmap_to_p2p,
    load_shared_pair,
    normalize_mesh,
    p2p_to_fmap,
    shared_pairs,
    transfer_error,
)
from jfmaps.evaluate.geodesic import geodesics_from
from jfmaps.transfer import (
    apply_mlp,
    extended_basis,
    fit_mlp,
    mlp_transfer,
    product_coefficients,
    product_pairs,
    product_transfer,
    standard_transfer,
)

OUT = Path(__file__).parent / "out"
FIG = Path(__file__).parent / "figures"
K1 = 10
K2S = tuple(range(10, 211, 20))
METHODS = ("standard", "p2p", "product", "mlp")
CACHE = default_cache_dir() / "bases"


def functions(mesh1) -> np.ndarray:
    """(n1, 13): centred coordinates of the unit-area mesh, then 10 segment indicators."""
    unit = normalize_mesh(mesh1, center=True)
    seeds = np.asarray(farthest_point_sampling(jnp.asarray(unit.vertices), 10))
    cell = np.argmin(geodesics_from(unit, seeds), axis=0)
    return np.concatenate([unit.vertices, (cell[:, None] == np.arange(10)).astype(float)], axis=1)


def bases(pair, k):
    return [
        jax.device_put(compute_basis(normalize_mesh(m, center=False), k, cache_dir=CACHE))
        for m in (pair.mesh1, pair.mesh2)
    ]


def product_on_target(C, b2, a):
    """``B2 C~ a`` as the extended functions of the images ``Psi = Phi2 C`` (lemma 3.4.2)."""
    psi = b2.evecs[:, : C.shape[0]] @ C
    l, m = product_pairs(C.shape[1])
    return jnp.concatenate([psi, psi[:, l] * psi[:, m]], axis=1) @ a


def split_means(err) -> tuple[float, float]:
    """Mean error over the coordinates and over the segments."""
    err = np.asarray(err)
    return float(err[:3].mean()), float(err[3:].mean())


def cells(errors: dict) -> dict:
    """{method: (xyz, seg)} as row cells ``<method key>_xyz``, ``<method key>_seg``."""
    return {f"{mlp_key(m)}_{f}": v for m, e in errors.items() for f, v in zip(("xyz", "seg"), e)}


def fig42(n_pairs: int) -> dict:
    """The ``fig42`` part."""
    pairs = shared_pairs("bench", "faust_5k")[:n_pairs]
    rows = {m: {k2: [] for k2 in K2S} for m in METHODS}
    approx = {m: [] for m in ("standard", "product", "mlp")}
    t_mlp = []
    for a, b in pairs:
        pair = load_shared_pair("bench", "faust_5k", a, b)
        b1, b2 = bases(pair, max(K2S))
        gt = jnp.asarray(jfmaps.dense_p2p(pair.gt, pair.mesh2))
        F = jnp.asarray(functions(pair.mesh1))
        ref = F[gt]
        ext1 = extended_basis(b1, K1, decompose=True)  # the svd approach needs the SVD
        coef = product_coefficients(ext1, F, "svd")
        t0 = time.perf_counter()
        fit = fit_mlp(b1.evecs[:, :K1], F, b1.mass, progress=False)
        t_mlp.append(time.perf_counter() - t0)
        phi1 = b1.evecs[:, :K1]
        approx["standard"].append(transfer_error(phi1 @ (phi1.T @ (b1.mass[:, None] * F)), F, b1.mass))
        approx["product"].append(transfer_error(ext1.functions @ coef, F, b1.mass))
        approx["mlp"].append(jnp.sqrt(fit.loss))
        for k2 in K2S:
            C = p2p_to_fmap(gt, b1, b2, K1, k2)
            g = {
                "standard": standard_transfer(C, b1, b2, F),
                "p2p": F[fmap_to_p2p(C, b1, b2, adjoint=True)],
                "product": product_on_target(C, b2, coef),
                "mlp": apply_mlp(fit.params, b2.evecs[:, :k2] @ C),
            }
            if k2 == 30:
                want = product_transfer(C, ext1, extended_basis(b2, k2), F, "svd")
                np.testing.assert_allclose(g["product"], want, atol=1e-8 * float(jnp.max(jnp.abs(want))))
            for m in METHODS:
                rows[m][k2].append(split_means(transfer_error(g[m], ref, b2.mass)))
        print(
            f"  {pair.name}: mlp fit {t_mlp[-1]:.1f} s, steps {np.asarray(fit.steps).min()}-"
            f"{np.asarray(fit.steps).max()}",
            flush=True,
        )
    mean = lambda xs: [float(np.mean([x[i] for x in xs])) for i in range(2)]  # noqa: E731
    out = {
        "pairs": [f"{a}-{b}" for a, b in pairs],
        "k2": list(K2S),
        "transfer": {m: {k2: mean(rows[m][k2]) for k2 in K2S} for m in METHODS},
        "approx": {m: mean([split_means(e) for e in approx[m]]) for m in approx},
        "mlp_fit_s": float(np.median(t_mlp)),
    }
    rows = []
    for k2 in K2S:
        row: dict = {"k2": k2, **cells({m: out["transfer"][m][k2] for m in METHODS})}
        row["bold"] = [min((f"{m}_{f}" for m in METHODS), key=row.get) for f in ("xyz", "seg")]
        rows.append(row)
    rows.append({"k2": "approximation on shape 1", **cells({"p2p": (0, 0), **out["approx"]})})
    print()
    print_part("mlp", "fig42", rows)
    plot42(out)
    return {"fig42": {"rows": rows, "pairs": out["pairs"], "mlp_fit_s": out["mlp_fit_s"]}}


def plot42(out: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=False)
    colors = dict(zip(METHODS, ("C0", "C2", "C1", "C3")))
    for i, (ax, title) in enumerate(zip(axes, ("coordinates (3)", "segment indicators (10)"))):
        for m in METHODS:
            ax.plot(out["k2"], [out["transfer"][m][k][i] for k in out["k2"]], "o-", ms=3, color=colors[m], label=m)
            if m in out["approx"]:
                ax.axhline(out["approx"][m][i], color=colors[m], ls=":", lw=1)
        ax.set(title=title, xlabel="k2 (k1 = 10)", ylabel="mean relative L2 error", yscale="log")
        ax.grid(alpha=0.3)
    axes[0].legend(title="dotted: approximation on shape 1", fontsize=8, title_fontsize=8)
    fig.suptitle(f"Transfer with ground-truth maps, FAUST 5k, {len(out['pairs'])} pairs (thesis fig. 4.2)")
    fig.tight_layout()
    for folder in (OUT, FIG):
        folder.mkdir(exist_ok=True)
        fig.savefig(folder / "mlp_fig4_2.png", dpi=80)
    plt.close(fig)


COMPUTED_SETS = ("faust_5k", "scape_a", "smal_r")
ROBUST = (0.0, 10.0, 1e2)  # the first is the thesis' plain fit
K2_COMPUTED = 50


def computed(n_pairs: int) -> dict:
    """The ``computed`` and ``summary`` parts."""
    rows = []
    for set_name in COMPUTED_SETS:
        for a, b in shared_pairs("bench", set_name)[:n_pairs]:
            pair = load_shared_pair("bench", set_name, a, b)
            res = jfmaps.match(pair.mesh1, pair.mesh2, cache_dir=CACHE)
            geo = jfmaps.geodesic_errors(pair.mesh1, res.p2p_21, pair.gt).mean
            b1, b2 = res.basis1, res.basis2
            gt = jnp.asarray(jfmaps.dense_p2p(pair.gt, pair.mesh2))
            F = jnp.asarray(functions(pair.mesh1))
            ref = F[gt]
            C = p2p_to_fmap(jnp.asarray(res.p2p_21), b1, b2, K1, K2_COMPUTED)
            ext1 = extended_basis(b1, K1, decompose=True)
            g = {
                "standard": standard_transfer(C, b1, b2, F),
                "p2p": F[jnp.asarray(res.p2p_21)],
                "product": product_on_target(C, b2, product_coefficients(ext1, F, "svd")),
            }
            g["mlp r=0"], fit = mlp_transfer(C, b1, b2, F, progress=False)
            for r in ROBUST[1:]:
                g[f"mlp r={r:g}"] = mlp_transfer(C, b1, b2, F, robust=r, progress=False)[0]
            # the same networks through the true map: what the map's errors cost
            C_gt = p2p_to_fmap(gt, b1, b2, K1, K2_COMPUTED)
            g["standard, true map"] = standard_transfer(C_gt, b1, b2, F)
            g["mlp r=0, true map"] = apply_mlp(fit.params, b2.evecs[:, :K2_COMPUTED] @ C_gt)
            errs = {m: split_means(transfer_error(v, ref, b2.mass)) for m, v in g.items()}
            rows.append({"set": set_name, "pair": f"{a}-{b}", "geo_err": geo, **cells(errs)})
            print(f"  computed: {set_name} {a}-{b} done", flush=True)

    def mean(rows_):
        return {key: float(np.mean([r[key] for r in rows_])) for key in rows[0] if key.endswith(("_xyz", "_seg"))}

    good = [r for r in rows if r["geo_err"] <= 0.1]
    poor = [r for r in rows if r["geo_err"] > 0.1]
    summary = [{"maps": f"{name} ({len(rs)})", **mean(rs)} for name, rs in (("good", good), ("poor", poor)) if rs]
    rows.append({"set": "all", "pair": "mean", "geo_err": "", **mean(rows)})
    print("\n(xyz / seg)\n")
    print_part("mlp", "computed", rows)
    print()
    print_part("mlp", "summary", summary)
    return {"computed": {"rows": rows}, "summary": {"rows": summary}}


def speed(steps: int = 1000) -> dict:
    """The ``speed`` part."""
    pair = load_shared_pair("bench", "faust_5k", "tr_reg_080", "tr_reg_085")
    b1, _ = bases(pair, 30)
    F = jnp.asarray(functions(pair.mesh1))
    rows = []
    for k1 in (10, 30):
        X = b1.evecs[:, :k1]

        def vmapped():
            return fit_mlp(X, F, b1.mass, steps=steps, tol=0, progress=False).loss

        def loop():
            return [fit_mlp(X, F[:, j], b1.mass, steps=steps, tol=0, progress=False).loss for j in range(F.shape[1])]

        t0 = time.perf_counter()
        jax.block_until_ready(vmapped())
        first_v = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(loop())
        first_l = time.perf_counter() - t0
        t_v, _ = median_time(vmapped, 3)
        t_l, _ = median_time(loop, 3)
        ratio = t_l / t_v
        rows.append(
            {
                "k1": k1,
                "vmap_s": t_v,
                "vmap_ms_per_step": 1e3 * t_v / steps,
                "loop_s": t_l,
                "ratio": f"{ratio:.1f}x faster" if ratio >= 1 else f"{ratio:.1f}x (slower)",
                "compile": f"{first_v - t_v:.1f} s / {first_l - t_l:.1f} s",
                "vmap_compile_s": first_v - t_v,
                "loop_compile_s": first_l - t_l,
                "steps": steps,
            }
        )
    print(f"\n13 functions x {steps} steps\n")
    print_part("mlp", "speed", rows)
    return {"speed": {"rows": rows}}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("fig42", "computed", "speed", "all"), default="all")
    parser.add_argument("--pairs", type=int, default=None, help="pairs per set (default 10 / 3)")
    parser.add_argument("--steps", type=int, default=1000, help="speed: Adam steps per training")
    add_json_flag(parser, "mlp")
    args = parser.parse_args()
    shared_root()
    print(machine())
    OUT.mkdir(exist_ok=True)
    parts = {}
    t0 = time.perf_counter()
    if args.part in ("fig42", "all"):
        parts |= fig42(args.pairs or 10)
    if args.part in ("computed", "all"):
        parts |= computed(args.pairs or 3)
    if args.part in ("speed", "all"):
        parts |= speed(args.steps)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    write_parts(args.json, parts, units="relative L2 transfer error; geodesic error / sqrt(area); seconds")


if __name__ == "__main__":
    main()
