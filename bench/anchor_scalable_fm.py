"""The dense path's anchor, run as its public code does it: Magnet & Ovsjanikov, "Scalable
and efficient functional map computations on dense meshes" (EG 2023), code
RobinMagnet/Scalable_FM (MIT), section 2 of its Demo.ipynb ("Shape Matching using
approximate spectrum"). Their code is not part of jfmaps: this script imports it from a
checkout given by ``--anchor-dir``, unmodified.

Set-up (a Python of its own with what the anchor needs; measured with commit bb0dd88 of
their code, pymeshlab 2025.7.post1, multiprocess 0.70.19, scikit-learn 1.9.1):
    git clone https://github.com/RobinMagnet/Scalable_FM
    python3 -m venv anchor-venv && anchor-venv/bin/pip install pyfmaps==1.3.1 pymeshlab multiprocess scikit-learn

Usage (`bench_dense.py --part anchor --anchor-python anchor-venv/bin/python --anchor-dir
Scalable_FM` runs it):
    python bench/anchor_scalable_fm.py SRC.off TGT.off --anchor-dir Scalable_FM --out p2p_21.txt
        [--init knn | --init map --init-map START.txt] [--samples 2000] [--k 100]

The Demo's calls, in order (their defaults):
 1. pyFM ``TriMesh(path, area_normalize=True, center=True)``, ``.process(k=0,
    intrinsic=True)``: the intrinsic Laplacian and mass, no eigenvectors;
 2. per shape ``dense_mesh.process_mesh(mesh, samples, dist_ratio=3,
    self_weight_limit=0.25, correct_dist=False, interpolation="poly", adapt_radius=True,
    update_sample=True, ...)``: Poisson-disk samples (pymeshlab), local Dijkstra
    distances within rho = 3 sqrt(area / (pi m)), adapted radii, the partition of unity U
    and the reduced ``(U^T W U, U^T A U)``; ``get_approx_spectrum(Wb, Ab, k=150)``;
 3. the initial 20 x 20 map from a point map between the two sample sets
    (``spectral.p2p_to_FM(..., A2=Ab2)``): ``--init knn`` the Demo's, the nearest sample in
    3D (after area normalisation and centring); ``--init map`` a given vertex-to-vertex
    map (``--init-map``, one 0-based source index per target vertex: `jfmaps.write_p2p`),
    each target sample sent to the source sample nearest its image;
 4. ``zoomout_refine(FM_init, evects1, evects2, nit=16, step=5, A2=Ab2)`` on the samples'
    eigenvectors (20 -> 100);
 5. the dense point map ``spectral.FM_to_p2p(FM, U1 @ evects1, U2 @ evects2)``: the exact
    search over all vertex pairs (the paper's faster search is not in the code).

Prints one JSON line (stage times in seconds, sample counts); their own prints go to
stderr. Their code draws unseeded random numbers (KMeans of the samples): runs differ a little.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

import numpy as np

# the Demo's process_params of section 2 (n_jobs is ignored by process_mesh)
PROCESS_PARAMS = dict(
    dist_ratio=3,
    self_weight_limit=0.25,
    correct_dist=False,
    interpolation="poly",
    return_dist=True,
    adapt_radius=True,
    update_sample=True,
    n_jobs=1,
    force_n_samples=False,
)
K_INIT, STEP, N_EIG = 20, 5, 150  # the Demo's initial size, ZoomOut step and reduced eigenpairs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src")
    ap.add_argument("tgt")
    ap.add_argument("--anchor-dir", required=True, help="a checkout of RobinMagnet/Scalable_FM")
    ap.add_argument("--out", required=True, help="the dense point map p2p_21 (text, 0-based)")
    ap.add_argument("--init", choices=("knn", "map"), default="knn")
    ap.add_argument("--init-map", help="with --init map: a point map file p2p_21 of the same pair")
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--k", type=int, default=100, help="final ZoomOut size, 20 + a multiple of 5 (Demo: 100)")
    args = ap.parse_args(argv)
    if (args.k - K_INIT) % STEP or args.k < K_INIT:
        ap.error(f"--k must be {K_INIT} + a multiple of {STEP}")
    if (args.init == "map") != (args.init_map is not None):
        ap.error("--init-map goes with --init map, and only with it")
    sys.path.insert(0, str(Path(args.anchor_dir).resolve()))

    res = {"init": args.init, "samples": args.samples, "k": args.k}
    t_all = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):
        import dense_mesh as dm
        import pyFM.spectral as spectral
        from pyFM.mesh import TriMesh
        from pyFM.refine.zoomout import zoomout_refine
        from pyFM.spectral.nn_utils import knn_query

        t = time.perf_counter()
        meshes = [TriMesh(p, area_normalize=True, center=True) for p in (args.src, args.tgt)]
        res["load_s"] = time.perf_counter() - t
        res["n_vertices"] = [int(m.n_vertices) for m in meshes]
        shapes = []
        for name, mesh in zip(("src", "tgt"), meshes):
            t = time.perf_counter()
            mesh.process(k=0, intrinsic=True)
            U, Ab, Wb, sub, _ = dm.process_mesh(mesh, args.samples, **PROCESS_PARAMS)
            evals, evects = dm.get_approx_spectrum(Wb, Ab, k=N_EIG)
            res[f"basis_{name}_s"] = time.perf_counter() - t
            res[f"samples_{name}"] = int(sub.size)
            shapes.append((U, Ab, sub, evects))
        (U1, _, sub1, ev1), (U2, Ab2, sub2, ev2) = shapes
        m1, m2 = meshes

        t = time.perf_counter()
        if args.init == "knn":
            start = knn_query(m1.vertices[sub1], m2.vertices[sub2], k=1)
        else:
            p2p_21 = np.loadtxt(args.init_map, dtype=np.int64).reshape(-1)
            if p2p_21.size != m2.n_vertices or p2p_21.min() < 0 or p2p_21.max() >= m1.n_vertices:
                raise SystemExit(f"{args.init_map}: not a point map from {args.src} to {args.tgt}")
            start = knn_query(m1.vertices[sub1], m1.vertices[p2p_21[sub2]], k=1)
        FM_init = spectral.p2p_to_FM(start, ev1[:, :K_INIT], ev2[:, :K_INIT], A2=Ab2)
        FM = zoomout_refine(FM_init, ev1, ev2, nit=(args.k - K_INIT) // STEP, step=STEP, A2=Ab2)
        res["refine_s"] = time.perf_counter() - t
        t = time.perf_counter()
        p2p = spectral.FM_to_p2p(FM, U1 @ ev1, U2 @ ev2)
        res["p2p_s"] = time.perf_counter() - t
    res["total_s"] = time.perf_counter() - t_all
    np.savetxt(args.out, np.asarray(p2p, dtype=np.int64).ravel(), fmt="%d")
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in res.items()}))


if __name__ == "__main__":
    main()
