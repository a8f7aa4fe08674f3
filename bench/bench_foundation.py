"""Laplacian + eigenbasis and descriptor timings, jfmaps vs pyfmaps 1.3.1, in one run.

Usage: python bench/bench_foundation.py [--repeats 3] [--json bench/results/foundation.json]
(needs the `bench` extra)

Data: shared FAUST 5k tr_reg_080 (~5k vertices) and TOSCA high-resolution cat0 (27,894).
Basis: cotangent W + barycentric lumped mass, k = 50, 100, 200 eigenpairs, shift-invert
Lanczos in both libraries (jfmaps.compute_basis without cache vs pyFM TriMesh.process).
Descriptors: 100 WKS and 100 HKS (automatic scales, scaled, L2-normalised) from a
k = 100 basis, for one shape; jfmaps compiled (compile time separate) vs pyfmaps NumPy.
Writes both tables to ``--json`` (parts ``basis`` and ``descriptors``) and prints them.
"""

from __future__ import annotations

import argparse
import time
import warnings

import jax
import numpy as np
from _common import add_json_flag, machine, median_time, print_part, pyfmaps_mesh, shared_root, write_parts

from jfmaps import compute_basis, compute_descriptors, load_mesh


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    add_json_flag(ap, "foundation")
    args = ap.parse_args()
    import pyFM.signatures as sg

    root = shared_root()
    shapes = {
        "FAUST 5k tr_reg_080": root / "bench/faust_5k/tr_reg_080.off",
        "TOSCA hires cat0": root / "bench/tosca_hires/cat0.off",
    }
    print(f"machine: {machine()}\n")
    basis_rows, bases = [], {}
    for name, path in shapes.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mesh = load_mesh(path)
        for k in (50, 100, 200):
            tj, b = median_time(lambda: compute_basis(mesh, k), args.repeats)

            def pyfm_basis():
                tm = pyfmaps_mesh(mesh)
                tm.process(k=k, intrinsic=False)
                return tm

            tp, tm = median_time(pyfm_basis, args.repeats)
            rel = np.abs(b.evals[1:] - tm.eigenvalues[1:]) / tm.eigenvalues[1:]
            assert rel.max() < 1e-6, f"spectra disagree: {rel.max()}"
            basis_rows.append({"shape": name, "n": mesh.n_vertices, "k": k, "jfmaps_s": tj, "pyfmaps_s": tp})
            basis_rows[-1]["ratio"] = tp / tj
            print(f"  {name} k = {k}: {tj:.3f} s / {tp:.3f} s", flush=True)
            if k == 100:
                bases[name] = (b, tm)
    print_part("foundation", "basis", basis_rows)

    descr_rows = []
    for name, (b, tm) in bases.items():
        db = jax.device_put(b)
        for kind, pyfn in (("wks", sg.mesh_WKS), ("hks", sg.mesh_HKS)):
            t0 = time.perf_counter()
            jax.block_until_ready(compute_descriptors(db, kind, 100, subsample=1))
            compile_s = time.perf_counter() - t0
            tj, ours = median_time(lambda: compute_descriptors(db, kind, 100, subsample=1), 10 * args.repeats)

            def pyfm_descr():
                d = pyfn(tm, 100, k=100)
                return d / np.sqrt(tm.l2_sqnorm(d))[None, :]

            tp, theirs = median_time(pyfm_descr, 10 * args.repeats)
            diff = float(np.max(np.abs(np.asarray(ours) - theirs)) / np.max(np.abs(theirs)))
            descr_rows.append(
                {
                    "shape": name,
                    "descriptor": f"{kind.upper()} x100",
                    "compile_s": compile_s,
                    "jfmaps_s": tj,
                    "pyfmaps_s": tp,
                    "ratio": tp / tj,
                    "max_rel_diff": diff,
                }
            )
    print()
    print_part("foundation", "descriptors", descr_rows)
    write_parts(args.json, {"basis": {"rows": basis_rows}, "descriptors": {"rows": descr_rows}}, units="seconds")


if __name__ == "__main__":
    main()
