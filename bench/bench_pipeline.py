"""The classical pipeline end to end on the shared bench pairs, jfmaps vs pyfmaps 1.3.1.

Usage: python bench/bench_pipeline.py [--sets faust_5k tosca_5k] [--k 30]

Both libraries get the same work: unit-area meshes, cotangent W + barycentric mass,
100 eigenpairs, 100 WKS (automatic scales, scaled, L2-normalised) subsampled to 20,
the classical energy ||C F - G||^2 + w_lap sum (mu_i - lambda_j)^2 C_ij^2 at k x k,
then nearest neighbours in the spectral embedding. pyfmaps 1.3.1 by default rescales its
weights (canonical taus) and uses a resolvent mask; here it runs with
``normalize_weights=False`` (its "legacy" weights: w_d' = w_d / (w_d + w_l),
w_l' = w_l / (w_d + w_l) / sum(mask)) and ``use_resolvent_laplacian=False``, and is given
``w_lap = 1e-3 * sum(mask)`` so that its energy is exactly ours with w_desc = 1,
w_lap = 1e-3 (up to a constant factor). Both maps are scored by the same evaluator
(Dijkstra on the edge graph, errors / sqrt(area) of the source shape).
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np
from _common import machine, shared_root

import jax
from jfmaps import geodesic_errors, laplacian_mask, load_shared_pair, shared_pairs, standard_energy
from jfmaps.pipeline import MatchSettings, match
from jfmaps.spectral import project, truncate


def run_pyfmaps(mesh1, mesh2, k: int, w_lap_ours: float, evals1, evals2):
    import pyFM.functional
    import pyFM.mesh

    t0 = time.perf_counter()
    m1 = pyFM.mesh.TriMesh(mesh1.vertices.copy(), mesh1.faces.copy(), area_normalize=True)
    m2 = pyFM.mesh.TriMesh(mesh2.vertices.copy(), mesh2.faces.copy(), area_normalize=True)
    model = pyFM.functional.FunctionalMapping(m1, m2)
    model.preprocess(n_descr=100, descr_type="WKS", subsample_step=5, k_process=100, k_descr=100)
    t_pre = time.perf_counter() - t0
    S = float(np.sum(np.asarray(laplacian_mask(evals1[:k], evals2[:k]))))
    t0 = time.perf_counter()
    model.fit(K=(k, k), w_descr=1.0, w_lap=w_lap_ours * S, w_dcomm=0.0, w_orient=0.0,
              use_resolvent_laplacian=False, normalize_weights=False)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    p2p = model.get_p2p()
    t_p2p = time.perf_counter() - t0
    return p2p, model.FM_12, {"pre_s": t_pre, "fit_s": t_fit, "p2p_s": t_p2p,
                              "total_s": t_pre + t_fit + t_p2p}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", nargs="+", default=["faust_5k", "tosca_5k"])
    ap.add_argument("--k", type=int, default=30)
    args = ap.parse_args()
    root = shared_root()
    settings = MatchSettings(k=args.k)
    print(f"machine: {machine()}")
    print(f"settings: {settings}\n")
    print("| pair | jfmaps err | jfmaps sym | pyfmaps err | pyfmaps sym | energy ratio py/ours | "
          "jfmaps s | pyfmaps s |")
    print("|---|---|---|---|---|---|---|---|")
    summary = {}
    first = True
    for set_name in args.sets:
        rows = []
        for a, b in shared_pairs("bench", set_name, root=root):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                pair = load_shared_pair("bench", set_name, a, b, root=root)
            if first:  # compile once outside the timings, as a warm CLI call would
                match(pair.mesh1, pair.mesh2, settings)
                first = False
            res = match(pair.mesh1, pair.mesh2, settings)
            e_ours = geodesic_errors(pair.mesh1, res.p2p_21, pair.gt)
            b1, b2 = truncate(res.basis1, args.k), truncate(res.basis2, args.k)
            p2p_py, C_py, t_py = run_pyfmaps(pair.mesh1, pair.mesh2, args.k, settings.w_lap,
                                            np.asarray(res.basis1.evals), np.asarray(res.basis2.evals))
            e_py = geodesic_errors(pair.mesh1, p2p_py, pair.gt)
            # energies of both maps under our energy, with our descriptors
            from jfmaps import compute_descriptors

            f1 = compute_descriptors(res.basis1, "wks", 100, subsample=5)
            f2 = compute_descriptors(res.basis2, "wks", 100, subsample=5)
            F, G = project(b1, f1), project(b2, f2)
            mask = laplacian_mask(b1.evals, b2.evals)
            E = lambda C: float(standard_energy(jax.numpy.asarray(C), F, G, mask, 1.0, settings.w_lap))
            ratio = E(C_py) / E(res.C_12)
            rows.append((e_ours.mean, e_ours.mean_sym, e_py.mean, e_py.mean_sym, ratio,
                         res.timings["total_s"], t_py["total_s"], e_ours.flipped, e_py.flipped))
            print(f"| {a}-{b} | {e_ours.mean:.4f} | {e_ours.mean_sym:.4f} | {e_py.mean:.4f} | "
                  f"{e_py.mean_sym:.4f} | {ratio:.6f} | {res.timings['total_s']:.2f} | "
                  f"{t_py['total_s']:.2f} |", flush=True)
        summary[set_name] = rows
    print("\n| set | pairs | jfmaps mean err | jfmaps mean sym | pyfmaps mean err | pyfmaps mean sym | "
          "jfmaps median s | pyfmaps median s | flipped (ours/py) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for set_name, rows in summary.items():
        r = np.array([x[:7] for x in rows])
        fl = (sum(x[7] for x in rows), sum(x[8] for x in rows))
        print(f"| {set_name} | {len(rows)} | {r[:, 0].mean():.4f} | {r[:, 1].mean():.4f} | "
              f"{r[:, 2].mean():.4f} | {r[:, 3].mean():.4f} | {statistics.median(r[:, 5]):.2f} | "
              f"{statistics.median(r[:, 6]):.2f} | {fl[0]}/{fl[1]} |")


if __name__ == "__main__":
    main()
