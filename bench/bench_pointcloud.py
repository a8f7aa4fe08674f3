"""The point-cloud Laplacian (`jfmaps.spectral.pointcloud`): its spectrum against the mesh
Laplacian's on the bench shapes' vertices (coincident vertices merged), and its time and
memory by size.

``--part spectrum``: every distinct source mesh of the five bench sets, its vertices taken
as a cloud (faces dropped), unit area: the relative error of eigenvalues 1..49 of the cloud
against the mesh's (cotangent Laplacian, barycentric mass), median and worst per shape,
and the cloud's area; plus 5,000 random points on the unit sphere against l (l + 1).
``--part time``: ``point_cloud_laplacian`` of n random points on the unit sphere (k = 30),
each size in a fresh process: wall seconds and the process's peak RSS.

    python bench/bench_pointcloud.py [--part spectrum|time|all] [--sizes 5000,50000,500000]
        [--json bench/results/pointcloud.json]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from _common import bench_pairs, machine, print_table, shared_root, write_results
from scipy.sparse.linalg import eigsh

from jfmaps import normalize_mesh
from jfmaps.spectral.laplacian import laplacian
from jfmaps.spectral.pointcloud import point_cloud_laplacian

SETS = ("faust_5k", "tosca_5k", "faust_a", "scape_a", "smal_r")
K_EIG = 50


def spectrum(W, A, k: int = K_EIG) -> np.ndarray:
    return np.sort(eigsh(W, k, M=sp.diags(A), sigma=-1e-3)[0])


def sphere(n: int, seed: int = 0) -> np.ndarray:
    x = np.random.default_rng(seed).normal(size=(n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def part_spectrum(root: Path) -> dict:
    rows, out = [], {}
    seen = set()
    for set_name, a, _, pair in bench_pairs(SETS, root):
        if (set_name, a) in seen:
            continue
        seen.add((set_name, a))
        mesh = normalize_mesh(pair.mesh1)
        cloud = np.unique(np.asarray(mesh.vertices), axis=0)  # coincident vertices merged
        t0 = time.perf_counter()
        Wc, Ac = point_cloud_laplacian(cloud)
        seconds = time.perf_counter() - t0
        em, ec = spectrum(*laplacian(mesh)), spectrum(Wc, Ac)
        rel = np.abs(ec[1:] / em[1:] - 1)
        out[f"{set_name}:{a}"] = {
            "vertices": mesh.n_vertices,
            "points": int(cloud.shape[0]),
            "area": float(Ac.sum()),
            "median_rel": float(np.median(rel)),
            "max_rel": float(rel.max()),
            "seconds": seconds,
        }
        r = out[f"{set_name}:{a}"]
        rows.append(
            [set_name, a, str(r["vertices"]), f"{r['area']:.3f}", f"{r['median_rel']:.3f}", f"{r['max_rel']:.3f}"]
        )
    W, A = point_cloud_laplacian(sphere(5000))
    ev = spectrum(W, A, 16)
    exact = np.repeat([0.0, 2.0, 6.0, 12.0], [1, 3, 5, 7])
    rel = np.abs(ev[1:] / exact[1:] - 1)
    out["sphere_5000"] = {"area": float(A.sum()), "median_rel": float(np.median(rel)), "max_rel": float(rel.max())}
    rows.append(
        ["sphere", "5,000 random", "5000", f"{A.sum() / (4 * np.pi):.3f}", f"{np.median(rel):.3f}", f"{rel.max():.3f}"]
    )
    print_table(["set", "shape", "points", "area (unit)", "median rel. err 1..49", "worst"], rows)
    return out


def child(n: int) -> None:
    """One size, in this process: prints {"n", "seconds", "rss_gb"} as JSON."""
    x = sphere(n)
    t0 = time.perf_counter()
    W, A = point_cloud_laplacian(x)
    seconds = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(json.dumps({"n": n, "seconds": seconds, "rss_gb": rss, "nnz": int(W.nnz)}))


def part_time(sizes) -> dict:
    out, rows = {}, []
    for n in sizes:
        res = subprocess.run(
            [sys.executable, __file__, "--child", str(n)], capture_output=True, text=True, check=True
        ).stdout
        r = json.loads(res.strip().splitlines()[-1])
        out[str(n)] = r
        rows.append([f"{n:,}", f"{r['seconds']:.1f}", f"{r['rss_gb']:.2f}", f"{r['nnz']:,}"])
    print_table(["points", "seconds", "peak RSS GB", "nnz(W)"], rows)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", default="all", choices=["spectrum", "time", "all"])
    ap.add_argument("--sizes", default="5000,50000,500000")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, default=Path(__file__).parent / "results" / "pointcloud.json")
    args = ap.parse_args()
    if args.child:
        child(args.child)
        return
    print(f"machine: {machine()}")
    fields = {}
    if args.part in ("spectrum", "all"):
        fields["spectrum"] = part_spectrum(shared_root())
    if args.part in ("time", "all"):
        fields["time"] = part_time([int(s) for s in args.sizes.split(",")])
    write_results(args.json, units="relative eigenvalue error; seconds; GB", **fields)


if __name__ == "__main__":
    main()
