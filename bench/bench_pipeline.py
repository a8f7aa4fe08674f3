"""The classical pipeline end to end on the shared bench pairs, jfmaps vs pyfmaps 1.3.1.

Usage: python bench/bench_pipeline.py [--sets faust_5k tosca_5k] [--k 30] [--cli]
       [--json bench/results/pipeline.json]

Both libraries get the same work: unit-area meshes, cotangent W + barycentric mass,
100 eigenpairs, 100 WKS (automatic scales, scaled, L2-normalised) subsampled to 20,
the classical energy ||C F - G||^2 + w_lap sum (mu_i - lambda_j)^2 C_ij^2 at k x k,
then nearest neighbours in the spectral embedding. pyfmaps 1.3.1 by default rescales its
weights (canonical taus) and uses a resolvent mask; here it runs with
``normalize_weights=False`` (its "legacy" weights: w_d' = w_d / (w_d + w_l),
w_l' = w_l / (w_d + w_l) / sum(mask)) and ``use_resolvent_laplacian=False``, and is given
``w_lap = 1e-3 * sum(mask)`` so that its energy is exactly ours with w_desc = 1,
w_lap = 1e-3 (up to a constant factor). Both maps are scored by the same evaluator
(Dijkstra on the edge graph, errors / sqrt(area) of the source shape). Writes the tables
to ``--json`` (parts ``pairs``, ``sets`` and, with ``--cli``, ``cli``) and prints them.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import jax
import numpy as np
from _common import (
    add_json_flag,
    load_pair,
    machine,
    print_part,
    pyfmaps_fit_ours,
    pyfmaps_model,
    shared_root,
    write_parts,
)

from jfmaps import (
    FmapWeights,
    MatchConfig,
    compute_descriptors,
    geodesic_errors,
    laplacian_mask,
    match,
    project,
    shared_pairs,
    standard_energy,
    truncate,
)


def run_pyfmaps(mesh1, mesh2, k: int, w_lap_ours: float, evals1, evals2):
    """pyfmaps' pipeline on the same energy; the fit at its default L-BFGS tolerance
    (factr=1e7, pgtol=1e-5) and at a tight one (factr=1e2, pgtol=1e-12).

    Returns ({tol: (p2p_21, C_12, seconds)}, preprocessing seconds, the pyFM meshes)."""
    t0 = time.perf_counter()
    model = pyfmaps_model(mesh1, mesh2)
    model.preprocess(n_descr=100, descr_type="WKS", subsample_step=5, k_process=100, k_descr=100)
    t_pre = time.perf_counter() - t0
    S = float(np.sum(np.asarray(laplacian_mask(evals1[:k], evals2[:k]))))
    out = {}
    for tol, (factr, pgtol) in {"default": (1e7, 1e-5), "tight": (1e2, 1e-12)}.items():
        t0 = time.perf_counter()
        pyfmaps_fit_ours(model, k, w_lap_ours * S, 0.0, factr=factr, pgtol=pgtol)
        p2p = model.get_p2p()
        out[tol] = (p2p, model.FM_12.copy(), time.perf_counter() - t0)
    return out, t_pre, (model.mesh1, model.mesh2)


def sign_align(C_py, meshes_py, b1, b2):
    """pyfmaps' C in our eigenvector signs (each library fixes signs its own way)."""
    s = []
    for m, b in zip(meshes_py, (b1, b2)):
        k = b.evecs.shape[1]
        s.append(np.sign(np.sum(m.eigenvectors[:, :k] * np.asarray(b.evecs) * m.vertex_areas[:, None], 0)))
    return s[1][:, None] * C_py * s[0][None, :]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", nargs="+", default=["faust_5k", "tosca_5k"])
    ap.add_argument("--k", type=int, default=30)
    ap.add_argument(
        "--cli", action="store_true", help="also run `jfmaps match` and `jfmaps eval` from files on each pair"
    )
    add_json_flag(ap, "pipeline")
    args = ap.parse_args()
    root = shared_root()
    config = MatchConfig.from_flat(k=args.k, solver="std", orient="none", refine="none")
    weights = FmapWeights(desc=1.0, lap=1e-3)  # the standard energy uses only these two
    print(f"machine: {machine()}")
    print(f"recipe: {config}, weights: {weights}\n")
    print(
        "Errors are direct / symmetry-aware means; energy ratio = pyfmaps' energy / ours "
        "(our energy, pyfmaps' C in our eigenvector signs); times in seconds from meshes in "
        "memory to point map.\n"
    )
    pair_rows, set_rows, cli_rows = [], [], []
    first = True
    for set_name in args.sets:
        rows = []
        for a, b in shared_pairs("bench", set_name, root=root):
            pair = load_pair("bench", set_name, a, b, root)
            if first:  # compile once outside the timings, as a warm CLI call would
                match(pair.mesh1, pair.mesh2, config, weights)
                first = False
            res = match(pair.mesh1, pair.mesh2, config, weights)
            e_ours = geodesic_errors(pair.mesh1, res.p2p_21, pair.gt)
            b1, b2 = truncate(res.basis1, args.k), truncate(res.basis2, args.k)
            fits, t_pre, meshes_py = run_pyfmaps(
                pair.mesh1, pair.mesh2, args.k, weights.lap, np.asarray(res.basis1.evals), np.asarray(res.basis2.evals)
            )
            # energies of both maps under our energy, with our descriptors
            f1 = compute_descriptors(res.basis1, "wks", 100, subsample=5)
            f2 = compute_descriptors(res.basis2, "wks", 100, subsample=5)
            F, G = project(b1, f1), project(b2, f2)
            mask = laplacian_mask(b1.evals, b2.evals)
            E = lambda C: float(standard_energy(jax.numpy.asarray(C), F, G, mask, weights.desc, weights.lap))
            row = {
                "pair": f"{a}-{b}",
                "jf_direct": e_ours.mean,
                "jf_sym": e_ours.mean_sym,
                "jf_s": res.timings["total_s"],
                "jf_flipped": bool(e_ours.flipped),
            }
            for tol, key in (("default", "py"), ("tight", "tight")):
                p2p_py, C_py, t_fit = fits[tol]
                e_py = geodesic_errors(pair.mesh1, p2p_py, pair.gt)
                row |= {
                    f"{key}_direct": e_py.mean,
                    f"{key}_sym": e_py.mean_sym,
                    f"{key}_energy_ratio": E(sign_align(C_py, meshes_py, b1, b2)) / E(res.C_12),
                    f"{key}_s": t_pre + t_fit,
                    f"{key}_flipped": bool(e_py.flipped),
                }
            rows.append(row)
            print(f"  {set_name} {a}-{b} done", flush=True)
            if args.cli:
                cli_rows.append(run_cli(root, set_name, a, b, args.k, e_ours.mean))
        pair_rows += rows
        set_rows.append(set_row(set_name, rows))
    print_part("pipeline", "pairs", pair_rows)
    print()
    print_part("pipeline", "sets", set_rows)
    parts = {"pairs": {"rows": pair_rows}, "sets": {"rows": set_rows}}
    if cli_rows:
        print(
            "\n`jfmaps match` + `jfmaps eval` from the OFF files (one process each, JAX start-up "
            "included, warm caches):\n"
        )
        print_part("pipeline", "cli", cli_rows)
        parts["cli"] = {"rows": cli_rows}
    write_parts(args.json, parts, units="geodesic error / sqrt(area); seconds")


def set_row(set_name: str, rows: list[dict]) -> dict:
    """A set's summary of its pair rows: mean errors, median energy ratios and times,
    flipped maps."""
    mean = lambda key: float(np.mean([r[key] for r in rows]))  # noqa: E731
    median = lambda key: statistics.median(r[key] for r in rows)  # noqa: E731
    return {
        "set": set_name,
        "pairs": len(rows),
        **{f"{w}_{e}": mean(f"{w}_{e}") for w in ("jf", "py", "tight") for e in ("direct", "sym")},
        **{f"{w}_energy_ratio": median(f"{w}_energy_ratio") for w in ("py", "tight")},
        **{f"{w}_s": median(f"{w}_s") for w in ("jf", "py", "tight")},
        **{f"{w}_flipped": sum(r[f"{w}_flipped"] for r in rows) for w in ("jf", "py", "tight")},
    }


def run_cli(root, set_name, a, b, k, api_err):
    """`jfmaps match` then `jfmaps eval` on one pair through the console script: its row of
    the ``cli`` part."""
    import json
    import subprocess
    import sys
    import tempfile

    base = root / "bench" / set_name
    src, tgt = base / f"{a}.off", base / f"{b}.off"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "map.txt"
        exe = [sys.executable, "-m", "jfmaps.cli"]
        t0 = time.perf_counter()
        classical = ["--solver", "std", "--orient", "none", "--refine", "none"]
        m = subprocess.run(
            exe + ["match", str(src), str(tgt), "--out", str(out), "--k", str(k), "--json"] + classical,
            capture_output=True,
            text=True,
            check=True,
        )
        t_match = time.perf_counter() - t0
        t0 = time.perf_counter()
        e = subprocess.run(
            exe
            + [
                "eval",
                str(src),
                str(tgt),
                str(out),
                "--gt-src",
                str(base / "corres" / f"{a}.vts"),
                "--gt-tgt",
                str(base / "corres" / f"{b}.vts"),
                "--sym-src",
                str(base / "corres" / f"{a}.sym.vts"),
                "--json",
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        t_eval = time.perf_counter() - t0
    rm, re_ = json.loads(m.stdout), json.loads(e.stdout)
    return {
        "pair": f"{a}-{b}",
        "cli_direct": re_["mean"],
        "cli_sym": re_["mean_sym"],
        "api_err": api_err,
        "total_s": rm["total_s"],
        "match_wall_s": t_match,
        "eval_wall_s": t_eval,
    }


if __name__ == "__main__":
    main()
