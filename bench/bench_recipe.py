"""Matching recipes with ZoomOut on the bench pairs, jfmaps vs pyfmaps 1.3.1, and ZoomOut's
speed on FAUST 5k and the TOSCA high-resolution cat.

Usage: python bench/bench_recipe.py [--part {accuracy,speed,whole,triangulation,all}] [--repeats 5]
       [--results bench/results]

Writes speed and whole to ``zoomout.json`` (parts ``zoomout``, ``whole``) and triangulation
to ``intrinsic.json`` (part ``pairs``) in ``--results`` (the other parts of those files
kept), and prints the tables; accuracy only prints.

accuracy: all 17 bench pairs (10 FAUST 5k, 7 TOSCA 5k), no landmarks.
  jfmaps: `match(..., refine="zoomout")`: the default recipe (k = 30, 20 WKS, descriptor
  commutativity + orientation) then ZoomOut 30 -> 100, step 5.
  pyfmaps: its documented recipe: preprocess(n_descr=100, descr_type="WKS",
  subsample_step=5, k_process=200), fit(K=30) with its default weights (w_descr=0.1,
  w_lap=1e-3, w_dcomm=1, resolvent mask, normalised weights), then its ZoomOut to 100
  (nit=14, step=5) and the point map.
  Both scored by the same evaluator (mean geodesic error / sqrt(area), Dijkstra on the edge
  graph), direct and symmetry-aware; "flipped" = closer to the mirrored ground truth.
whole: `jfmaps match` from files in a fresh process (cold: empty basis and compilation
  caches; warm: second call) vs pyfmaps' recipe as a fresh Python script, same pairs;
  medians of ``--repeats``.
triangulation: the default recipe with the mesh's own triangles vs the intrinsic Delaunay
  triangulation, on the shared test pairs (different triangulations) and three pairs of
  each bench split: negative cotangent weights, flips and their time, errors.
speed: ZoomOut 30 -> 100 (step 5) from the same initial map, jfmaps (compiled; compile
  time apart; float32 searches, as `match` runs it) vs pyfmaps, on FAUST 5k tr_reg_080 -> tr_reg_085 and on TOSCA hires
  cat0 -> cat1 (27,894 vertices); and the fast variants on 2,000 farthest-point samples
  per shape (ours Euclidean FPS on device; pyfmaps' FPS with geodesic=False), errors on
  the full ground truth.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    add_results_flag,
    bench_pairs,
    load_pair,
    median_time,
    print_part,
    pyfmaps_mesh,
    pyfmaps_recipe,
    run_parts,
    write_part_files,
)

from jfmaps import (
    compute_basis,
    farthest_point_sampling,
    fmap_to_p2p,
    geodesic_errors,
    match,
    normalize_mesh,
    shared_pairs,
)
from jfmaps.matching.refine import zoomout_refine

# the ZoomOut table's recipe: pyfmaps' default weights, no orientation term
PYFMAPS_ISSUE5 = dict(
    preprocess=dict(n_descr=100, descr_type="WKS", subsample_step=5, k_process=200), fit=dict(K=(30, 30))
)


def part_accuracy(root):
    rows, summary = [], {}
    first = True
    for set_name, a, b, pair in bench_pairs(("faust_5k", "tosca_5k"), root):
        if first:
            match(pair.mesh1, pair.mesh2, refine="zoomout")  # compile once
            first = False
        t0 = time.perf_counter()
        res = match(pair.mesh1, pair.mesh2, refine="zoomout")
        t_ours = time.perf_counter() - t0
        e_ours = geodesic_errors(pair.mesh1, res.p2p_21, pair.gt)
        p2p_py, t_py = pyfmaps_recipe(pair.mesh1, pair.mesh2, **PYFMAPS_ISSUE5)
        e_py = geodesic_errors(pair.mesh1, p2p_py, pair.gt)
        summary.setdefault(set_name, []).append(
            (e_ours.mean, e_ours.mean_sym, e_py.mean, e_py.mean_sym, e_ours.flipped, e_py.flipped, t_ours, t_py)
        )
        rows.append(
            [
                f"{a}-{b}",
                f"{e_ours.mean:.4f} / {e_ours.mean_sym:.4f}",
                "yes" if e_ours.flipped else "no",
                f"{t_ours:.2f}",
                f"{e_py.mean:.4f} / {e_py.mean_sym:.4f}",
                "yes" if e_py.flipped else "no",
                f"{t_py:.2f}",
            ]
        )
        print("  ", rows[-1], flush=True)
    print("\n| pair | jfmaps err (direct / sym) | flipped | s | pyfmaps err | flipped | s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print("\n| set | pairs | jfmaps mean err | pyfmaps mean err | flipped (ours / py) | median s (ours / py) |")
    print("|---|---|---|---|---|---|")
    for set_name, r in summary.items():
        arr = np.array([x[:4] for x in r])
        fl = (sum(x[4] for x in r), sum(x[5] for x in r))
        print(
            f"| {set_name} | {len(r)} | {arr[:, 0].mean():.4f} / {arr[:, 1].mean():.4f} | "
            f"{arr[:, 2].mean():.4f} / {arr[:, 3].mean():.4f} | {fl[0]} / {fl[1]} | "
            f"{statistics.median(x[6] for x in r):.2f} / {statistics.median(x[7] for x in r):.2f} |"
        )


def part_speed(root):
    import pyFM.refine
    import pyFM.spectral

    cases = {
        "FAUST 5k tr_reg_080 -> tr_reg_085": ("faust_5k", "tr_reg_080", "tr_reg_085"),
        "TOSCA hires cat0 -> cat1": ("tosca_hires", "cat0", "cat1"),
    }
    rows = []
    for name, (set_name, a, b) in cases.items():
        pair = load_pair("bench", set_name, a, b, root)
        m1, m2 = (normalize_mesh(m, center=False) for m in (pair.mesh1, pair.mesh2))
        gt = pair.gt
        b1, b2 = (compute_basis(m, 100) for m in (m1, m2))
        d1, d2 = jax.device_put(b1), jax.device_put(b2)
        # the same initial map for both: our default fit at k = 30
        C0 = jnp.asarray(match(m1, m2, refine="none").C_12)
        t0 = time.perf_counter()
        zo = lambda: zoomout_refine(C0, d1, d2, k_final=100, step=5, nn_dtype=jnp.float32)
        jax.block_until_ready(zo())
        compile_s = time.perf_counter() - t0
        t_ours, C = median_time(zo, 3)
        p2p_ours = np.asarray(fmap_to_p2p(C, d1, d2))
        s1 = farthest_point_sampling(jnp.asarray(m1.vertices), 2000)
        s2 = farthest_point_sampling(jnp.asarray(m2.vertices), 2000)
        fast = lambda: zoomout_refine(C0, d1, d2, k_final=100, step=5, nn_dtype=jnp.float32, sub1=s1, sub2=s2)
        jax.block_until_ready(fast())
        t_fast, C_fast = median_time(fast, 3)
        t_fps, _ = median_time(lambda: farthest_point_sampling(jnp.asarray(m1.vertices), 2000), 3)
        p2p_fast = np.asarray(fmap_to_p2p(C_fast, d1, d2))
        tm1, tm2 = pyfmaps_mesh(m1, basis=b1), pyfmaps_mesh(m2, basis=b2)  # our bases
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            C_py = pyFM.refine.mesh_zoomout_refine(np.asarray(C0), tm1, tm2, nit=14, step=5)
            times.append(time.perf_counter() - t0)
        t_py = statistics.median(times)
        p2p_py = pyFM.spectral.mesh_FM_to_p2p(C_py, tm1, tm2)
        same = float(np.mean(p2p_py == p2p_ours))
        t0 = time.perf_counter()
        sub_py = (tm1.farthest_point_sampling(2000, geodesic=False), tm2.farthest_point_sampling(2000, geodesic=False))
        t_fps_py = time.perf_counter() - t0
        t0 = time.perf_counter()
        C_py_fast = pyFM.refine.mesh_zoomout_refine(np.asarray(C0), tm1, tm2, nit=14, step=5, subsample=sub_py)
        t_py_fast = time.perf_counter() - t0
        rows.append(
            {
                "pair": name,
                "n": m1.n_vertices,
                "jf_s": t_ours,
                "jf_compile_s": compile_s,
                "py_s": t_py,
                "speedup": t_py / t_ours,
                "same_map_pct": 100 * same,
                "jf_fast_s": t_fast,
                "jf_fps_s": t_fps,
                "py_fast_s": t_py_fast,
                "py_fps_s": t_fps_py,
                "fast_speedup": (t_py_fast + t_fps_py) / (t_fast + t_fps),
            }
        )
        if gt is not None:
            p2p_py_fast = pyFM.spectral.mesh_FM_to_p2p(C_py_fast, tm1, tm2)
            for key, p in (("full_jf", p2p_ours), ("full_py", p2p_py), ("fast_jf", p2p_fast), ("fast_py", p2p_py_fast)):
                rows[-1][f"err_{key}"] = geodesic_errors(m1, p, gt).mean
        print(f"  speed: {name} done", flush=True)
    print()
    print_part("zoomout", "zoomout", rows)
    return {("zoomout", "zoomout"): {"rows": rows}}


PYFMAPS_WHOLE = """
import sys, numpy as np, pyFM.functional, pyFM.mesh
m1 = pyFM.mesh.TriMesh.load(sys.argv[1], area_normalize=True)
m2 = pyFM.mesh.TriMesh.load(sys.argv[2], area_normalize=True)
model = pyFM.functional.FunctionalMapping(m1, m2)
model.preprocess(n_descr=100, descr_type="WKS", subsample_step=5, k_process=200)
model.fit(K=(30, 30))
C = model.zoomout_refine(nit=14, step=5)
np.savetxt(sys.argv[3], model.get_p2p(FM=C), fmt="%d")
"""


def part_whole(root, repeats=5):
    """Whole match from files in a fresh process: `jfmaps match` with empty caches (so
    JAX compiles everything) and warm, vs pyfmaps' recipe as a script."""
    import os
    import subprocess
    import sys
    import tempfile

    rows = []
    for set_name, a, b in (("faust_5k", "tr_reg_080", "tr_reg_085"), ("tosca_5k", "cat0", "cat1")):
        src, tgt = (root / "bench" / set_name / f"{x}.off" for x in (a, b))
        cold, warm, py = [], [], []
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                env = dict(os.environ, JFMAPS_CACHE_DIR=str(tmp) + "/cache")
                cmd = [sys.executable, "-m", "jfmaps.cli", "match", str(src), str(tgt), "--out", tmp + "/m.txt"]
                for times in (cold, warm):
                    t0 = time.perf_counter()
                    subprocess.run(cmd, check=True, env=env, capture_output=True, cwd=tmp)
                    times.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                subprocess.run(
                    [sys.executable, "-c", PYFMAPS_WHOLE, str(src), str(tgt), tmp + "/p.txt"],
                    check=True,
                    capture_output=True,
                    cwd=tmp,
                )
                py.append(time.perf_counter() - t0)
        c, w, p = (statistics.median(x) for x in (cold, warm, py))
        rows.append({"pair": f"{a}-{b}", "cold_s": c, "warm_s": w, "pyfmaps_s": p, "cold_speedup": p / c})
        print(f"  whole: {a}-{b} done", flush=True)
    print(f"\nmedians of {repeats}, alternating\n")
    print_part("zoomout", "whole", rows)
    return {("zoomout", "whole"): {"rows": rows, "repeats": repeats}}


def part_triangulation(root):
    """The default recipe on the mesh's triangles vs on the intrinsic Delaunay
    triangulation: negative cotangent weights, flips, flip time, errors."""
    import scipy.sparse as sp

    from jfmaps import cotangent_stiffness, intrinsic_delaunay

    cases = [("tests", "tosca_wolf"), ("tests", "faust_orig"), ("tests", "faust_cross"), ("tests", "scape_orig")]
    cases += [("bench", "faust_5k"), ("bench", "tosca_5k")]
    rows = []
    for split, set_name in cases:
        pairs = shared_pairs(split, set_name, root=root)
        for a, b in pairs[: 3 if split == "bench" else 1]:
            pair = load_pair(split, set_name, a, b, root)
            m = pair.mesh1
            t0 = time.perf_counter()
            tri = intrinsic_delaunay(m)
            t_flip = time.perf_counter() - t0
            neg = [
                int((sp.triu(cotangent_stiffness(m, t), 1).data > 1e-12).sum()) for t in ("mesh", "intrinsic_delaunay")
            ]
            errs = []
            for t in ("mesh", "intrinsic_delaunay"):
                res = match(pair.mesh1, pair.mesh2, triangulation=t)
                errs.append(geodesic_errors(pair.mesh1, res.p2p_21, pair.gt))
            rows.append(
                {
                    "set": set_name,
                    "pair": f"{Path(a).name}-{b}",  # faust_cross's sources are in faust_orig
                    "n": m.n_vertices,
                    "negative_mesh": neg[0],
                    "negative_intrinsic": neg[1],
                    "flips": int(tri.n_flips),
                    "flip_s": t_flip,
                    **{f"{t}_direct": e.mean for t, e in zip(("mesh", "intrinsic"), errs)},
                    **{f"{t}_sym": e.mean_sym for t, e in zip(("mesh", "intrinsic"), errs)},
                    **{f"flipped_{t}": "yes" if e.flipped else "no" for t, e in zip(("mesh", "intrinsic"), errs)},
                }
            )
            print(f"  triangulation: {set_name} {a}-{b} done", flush=True)
    print()
    print_part("intrinsic", "pairs", rows)
    return {("intrinsic", "pairs"): {"rows": rows}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=("accuracy", "speed", "whole", "triangulation", "all"), default="all")
    ap.add_argument("--repeats", type=int, default=5, help="whole: rounds (medians)")
    add_results_flag(ap)
    args = ap.parse_args()
    parts = run_parts(
        args.part,
        {
            "speed": part_speed,
            "whole": lambda root: part_whole(root, args.repeats),
            "accuracy": part_accuracy,
            "triangulation": part_triangulation,
        },
    )
    write_part_files(args.results, parts)


if __name__ == "__main__":
    main()
