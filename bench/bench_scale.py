"""Scale: `jfmaps match` (default recipe) on the TOSCA high-resolution cat pair and on the
same pair subdivided once and twice (about 28k, 111k and 446k vertices).

Usage: python bench/bench_scale.py [--levels 0 1 2] [--eval-points 1000]

Each level runs `/usr/bin/time -v jfmaps match cat0.off cat1.off --json` in a fresh
process with empty basis and compilation caches (compilation included), and reads the
times (load, basis, match, total) from --json and the peak resident memory from
/usr/bin/time. Subdivision (`trimesh.remesh.subdivide`: each triangle into four, new vertices at edge midpoints) keeps
the original vertices first and gives both shapes the same connectivity, so the ground
truth stays the identity; the error is measured at ``--eval-points`` random target
vertices (mean geodesic error / sqrt(area)). Prints a markdown table and the growth
exponents (least-squares slope of log time / log memory against log n).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from _common import machine, print_table, shared_root

from jfmaps import Correspondence, Mesh, geodesic_errors, load_mesh, read_p2p, save_mesh

STAGES = ("load_s", "basis_s", "match_s", "total_s")  # the times `jfmaps match --json` reports


def subdivided(mesh, level: int):
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    for _ in range(level):
        v, f = trimesh.remesh.subdivide(v, f)
    return v, f


def level_files(root: Path, level: int, tmp: Path) -> list[Path]:
    """The cat pair subdivided ``level`` times, written to ``tmp`` (once)."""
    paths = []
    for name in ("cat0", "cat1"):
        path = tmp / f"{name}_l{level}.off"
        if not path.exists():
            v, f = subdivided(load_mesh(root / "bench" / "tosca_hires" / f"{name}.off"), level)
            save_mesh(Mesh(vertices=v, faces=f), path)
        paths.append(path)
    return paths


def identity_truth(n: int, points: int = 1000) -> Correspondence:
    """The identity ground truth of the subdivided cat pair at ``points`` random vertices
    (seed 0) of an n-vertex mesh."""
    pts = np.random.default_rng(0).choice(n, min(points, n), replace=False)
    return Correspondence(idx1=pts, idx2=pts)


def identity_error(mesh1: Mesh, p2p_file: Path, points: int = 1000) -> float:
    """Mean geodesic error (/ sqrt(area)) of the point-map file of a cat pair (mesh1 -> its
    twin, the same vertex order) against `identity_truth` at ``points`` vertices."""
    p2p_21 = read_p2p(p2p_file, n2=mesh1.n_vertices, n1=mesh1.n_vertices)
    return geodesic_errors(mesh1, p2p_21, identity_truth(mesh1.n_vertices, points)).mean


def timed_run(cmd: list[str], env: dict | None = None) -> tuple[subprocess.CompletedProcess, dict]:
    """Run ``cmd`` under ``/usr/bin/time -v``: the process and its wall time (s), peak RSS
    (GB) and user + system CPU time (s; on a shared machine far steadier than the wall time)."""
    t0 = time.perf_counter()
    proc = subprocess.run(["/usr/bin/time", "-v", *cmd], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:2])} ... failed:\n{proc.stderr[-2000:]}")
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr).group(1))
    cpu = sum(
        float(re.search(rf"{kind} time \(seconds\): ([\d.]+)", proc.stderr).group(1)) for kind in ("User", "System")
    )
    return proc, dict(wall=wall, cpu=cpu, rss_gb=rss_kb / 2**20)


def run_level(root: Path, level: int, eval_points: int, tmp: Path, flags: tuple[str, ...] = ()) -> dict:
    """One fresh-process ``jfmaps match ... --json`` (plus ``flags``) with empty caches at one level."""
    import shutil

    paths = level_files(root, level, tmp)
    cache = tmp / f"cache{level}"
    shutil.rmtree(cache, ignore_errors=True)
    env = dict(os.environ, JFMAPS_CACHE_DIR=str(cache))
    jfmaps_exe = Path(sys.executable).parent / "jfmaps"
    out = tmp / f"map{level}.txt"
    proc, usage = timed_run(
        [str(jfmaps_exe), "match", str(paths[0]), str(paths[1]), "--json", "--out", str(out), *flags], env
    )
    report = json.loads(proc.stdout)
    mesh1 = load_mesh(paths[0])
    return dict(
        n=mesh1.n_vertices,
        err=identity_error(mesh1, out, eval_points),
        load=os.getloadavg()[0],
        basis=report["settings"]["basis"],
        out=out,
        **usage,
        **{s: report[s] for s in STAGES},
    )


def slope(ns, ys) -> float:
    return float(np.polyfit(np.log(ns), np.log(np.maximum(ys, 1e-9)), 1)[0])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--eval-points", type=int, default=1000)
    args = ap.parse_args()
    root = shared_root()
    print(f"machine: {machine()}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for level in args.levels:
            rows.append(run_level(root, level, args.eval_points, Path(tmp)))
            r = rows[-1]
            print(
                f"level {level}: n={r['n']} wall {r['wall']:.1f} s, peak {r['rss_gb']:.2f} GB, error {r['err']:.4f}",
                flush=True,
            )
    print()
    print_table(
        ["vertices", *(s[:-2] + " s" for s in STAGES), "wall s", "peak RSS GB", "mean err"],
        [
            [f"{r['n']:,}", *(f"{r[s]:.2f}" for s in STAGES)]
            + [f"{r['wall']:.1f}", f"{r['rss_gb']:.2f}", f"{r['err']:.4f}"]
            for r in rows
        ],
    )
    if len(rows) > 1:
        ns = [r["n"] for r in rows]
        parts = [f"{s[:-2]} n^{slope(ns, [r[s] for r in rows]):.2f}" for s in STAGES]
        parts += [
            f"wall n^{slope(ns, [r['wall'] for r in rows]):.2f}",
            f"peak memory n^{slope(ns, [r['rss_gb'] for r in rows]):.2f}",
        ]
        print("\ngrowth exponents: " + ", ".join(parts))


if __name__ == "__main__":
    main()
