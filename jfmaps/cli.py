"""The ``jfmaps`` command line: a thin layer over the public API (host-only).

Commands:
    jfmaps match SRC TGT [--out map.txt] ...   point map from SRC (shape 1) to TGT (shape 2)
    jfmaps eval SRC TGT MAP (--gt identity | --gt-src A.vts --gt-tgt B.vts) [--sym-src F]
    jfmaps demo                                 match the embedded TOSCA wolf pair

Errors in the input give one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

__all__ = ["main"]


def _setup_jax() -> None:
    import jax

    from .basis import default_cache_dir

    jax.config.update("jax_enable_x64", True)
    # Persistent compilation cache: a second CLI call reuses the compiled programs.
    jax.config.update("jax_compilation_cache_dir", str(default_cache_dir() / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _add_match_flags(p: argparse.ArgumentParser) -> None:
    from typing import get_args

    from .descriptors import DescriptorKind
    from .fmap import MaskKind
    from .laplacian import TriangulationKind
    from .pipeline import MatchSettings, OrientKind, PrecisionKind, RefineKind, SolverKind

    d = MatchSettings()
    p.add_argument("--k", type=int, default=d.k, help=f"basis size of the map (default {d.k})")
    p.add_argument("--k-descr", type=int, default=d.k_descr, help="eigenpairs for the descriptors")
    p.add_argument("--n-descr", type=int, default=d.n_descr, help="descriptor scales before subsampling")
    p.add_argument("--subsample", type=int, default=d.subsample, help="keep every n-th scale")
    p.add_argument("--descriptor", choices=get_args(DescriptorKind), default=d.descriptor)
    p.add_argument("--solver", choices=get_args(SolverKind), default=d.solver,
                   help="comm: descriptor commutativity (thesis ch. 2); std: classical energy")
    p.add_argument("--orient", choices=get_args(OrientKind), default=d.orient,
                   help="orientation term (Ren et al. 2018); reverse for mirrored shapes")
    p.add_argument("--mask", choices=get_args(MaskKind), default=d.mask)
    p.add_argument("--w-desc", type=float, default=d.w_desc, help="descriptor preservation weight")
    p.add_argument("--w-lap", type=float, default=d.w_lap, help="Laplacian commutativity weight")
    p.add_argument("--w-comm", type=float, default=d.w_comm, help="descriptor commutativity weight")
    p.add_argument("--w-orient", type=float, default=d.w_orient, help="orientation weight")
    p.add_argument("--refine", choices=get_args(RefineKind), default=d.refine,
                   help="refinement (icp: Ovsjanikov et al. 2012; zoomout: Melzi et al. 2019)")
    p.add_argument("--k-final", type=int, default=d.k_final, help="ZoomOut's final basis size")
    p.add_argument("--zoomout-step", type=int, default=d.zoomout_step, help="ZoomOut's step")
    p.add_argument("--zoomout-subsample", type=int, default=d.zoomout_subsample,
                   help="fast ZoomOut on this many farthest-point samples per shape (0: all "
                        "vertices; default: all up to 15,000 vertices, else 2,000 samples)")
    p.add_argument("--icp-iters", type=int, default=d.icp_iters, help="ICP iterations")
    p.add_argument("--adjoint", action="store_true", help="adjoint point-map conversion")
    p.add_argument("--triangulation", choices=get_args(TriangulationKind), default=d.triangulation,
                   help="Laplacian on the mesh's triangles or on its intrinsic Delaunay "
                        "triangulation (robust to obtuse and sliver triangles)")
    p.add_argument("--search", choices=get_args(PrecisionKind), default=d.search,
                   help=f"precision of the point-map searches (default {d.search})")
    p.add_argument("--candidates",
                   help="further W_COMM:W_ORIENT pairs, comma-separated, fitted and refined besides "
                        "--w-comm/--w-orient, the best kept by ground-truth-free scores; 'none' for "
                        "one fit (default: the recipe's, jfmaps.pipeline.DEFAULT_CANDIDATES)")
    p.add_argument("--landmarks", help="file of landmark pairs: 'src_index tgt_index' per line, 0-based")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the basis cache")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _candidates(text: str) -> tuple[tuple[float, float], ...]:
    """``--candidates``: 'none' or 'W_COMM:W_ORIENT,...'."""
    if text.strip().lower() == "none":
        return ()
    try:
        pairs = [tuple(float(w) for w in item.split(":")) for item in text.split(",")]
    except ValueError:
        pairs = [()]
    if any(len(p) != 2 for p in pairs):
        raise ValueError(
            f"--candidates {text!r} is not 'none' or a comma-separated list of W_COMM:W_ORIENT; "
            "write e.g. --candidates 0.1:1e-3")
    return tuple(pairs)


def _settings(args):
    from .pipeline import MatchSettings

    return MatchSettings(
        k=args.k,
        k_descr=args.k_descr,
        descriptor=args.descriptor,
        n_descr=args.n_descr,
        subsample=args.subsample,
        solver=args.solver,
        orient=args.orient,
        mask=args.mask,
        w_desc=args.w_desc,
        w_lap=args.w_lap,
        w_comm=args.w_comm,
        w_orient=args.w_orient,
        refine=args.refine,
        icp_iters=args.icp_iters,
        k_final=args.k_final,
        zoomout_step=args.zoomout_step,
        zoomout_subsample=args.zoomout_subsample,
        adjoint=args.adjoint,
        search=args.search,
        triangulation=args.triangulation,
        candidates=None if args.candidates is None else _candidates(args.candidates),
    )


def _cache_dir(args):
    from .basis import default_cache_dir

    return None if args.no_cache else default_cache_dir() / "bases"


def _check_out(out: Path, inputs: list[Path]) -> None:
    for p in inputs:
        if p.exists() and out.exists() and out.resolve() == p.resolve():
            raise ValueError(f"--out {out} is one of the inputs; choose another output path")


def _run_match(mesh1, mesh2, args, load_s: float, out: Path, report: dict):
    """Match, write the point map to ``out``, add settings and stage times to ``report``;
    returns the `MatchResult`."""
    import dataclasses

    from .io import read_landmarks, write_p2p
    from .pipeline import match

    landmarks = None
    if args.landmarks:
        landmarks = read_landmarks(args.landmarks, mesh1.n_vertices, mesh2.n_vertices)
    res = match(mesh1, mesh2, _settings(args), landmarks=landmarks, cache_dir=_cache_dir(args))
    write_p2p(out, res.p2p_21)
    times = {"load_s": load_s, **res.timings}
    times["total_s"] = load_s + res.timings["total_s"]
    report.update(
        {
            "out": str(out),
            "n_src": mesh1.n_vertices,
            "n_tgt": mesh2.n_vertices,
            "settings": dataclasses.asdict(res.settings),
            **times,
        }
    )
    if landmarks is not None:
        report["n_landmarks"] = int(landmarks.shape[0])
    if res.info is not None:
        report["solver"] = {
            "residual": float(res.info.residual),
            "iterations": int(res.info.iterations),
            "converged": bool(res.info.converged),
        }
    return res


def cmd_match(args) -> int:
    from .mesh import load_mesh

    src, tgt, out = Path(args.src), Path(args.tgt), Path(args.out)
    _check_out(out, [src, tgt])
    t0 = time.perf_counter()
    mesh1, mesh2 = load_mesh(src), load_mesh(tgt)
    load_s = time.perf_counter() - t0
    report = {"src": str(src), "tgt": str(tgt)}
    _run_match(mesh1, mesh2, args, load_s, out, report)
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"wrote {out}: {report['n_tgt']} target vertices matched to {report['n_src']} source "
            f"vertices in {report['total_s']:.2f} s"
        )
    return 0


def _eval_report(mesh1, p2p_21, gt, with_curve: bool) -> dict:
    from .evaluate import error_curve, geodesic_errors

    errs = geodesic_errors(mesh1, p2p_21, gt)
    rep = {
        "mean": errs.mean,
        "mean_sym": errs.mean_sym,
        "flipped": errs.flipped,
        "n_points": int(errs.direct.size),
        "units": "geodesic distance / sqrt(source area)",
        "method": errs.method,
    }
    if with_curve:
        t, frac = error_curve(errs.direct)
        rep["curve"] = {"thresholds": t.tolist(), "fraction": frac.tolist()}
    return rep


def _print_eval(rep: dict) -> None:
    line = f"mean geodesic error: {rep['mean']:.4f}"
    if rep["mean_sym"] != rep["mean"] or rep["flipped"]:
        line += f" (symmetry-aware: {rep['mean_sym']:.4f}{', map is flipped' if rep['flipped'] else ''})"
    print(line + f"  [x sqrt(area), {rep['method']}, {rep['n_points']} points]")


def cmd_eval(args) -> int:
    import numpy as np

    from .evaluate import Correspondence
    from .io import read_indices, read_p2p, read_vts
    from .mesh import load_mesh

    mesh1, mesh2 = load_mesh(args.src), load_mesh(args.tgt)
    p2p = read_p2p(args.map, n2=mesh2.n_vertices, n1=mesh1.n_vertices)
    if args.gt == "identity":
        if mesh1.n_vertices != mesh2.n_vertices:
            raise ValueError(
                f"--gt identity needs meshes of equal size, got {mesh1.n_vertices} and "
                f"{mesh2.n_vertices} vertices; give --gt-src/--gt-tgt instead"
            )
        idx1 = idx2 = np.arange(mesh1.n_vertices)
    elif args.gt_src and args.gt_tgt:
        idx1 = read_vts(args.gt_src, n=mesh1.n_vertices)
        idx2 = read_vts(args.gt_tgt, n=mesh2.n_vertices)
    else:
        raise ValueError("give the ground truth: --gt identity, or both --gt-src and --gt-tgt")
    sym = None
    if args.sym_src:
        sym = read_indices(args.sym_src, one_based=True, n=mesh1.n_vertices, what="mirror")
    gt = Correspondence(idx1=idx1, idx2=idx2, idx1_sym=sym)
    rep = _eval_report(mesh1, p2p, gt, args.json)
    if args.json:
        print(json.dumps(rep))
    else:
        _print_eval(rep)
    return 0


def cmd_demo(args) -> int:
    from .datasets import load_sample_pair

    t0 = time.perf_counter()
    pair = load_sample_pair()
    load_s = time.perf_counter() - t0
    out = Path(args.out)
    report = {"pair": pair.name}
    res = _run_match(pair.mesh1, pair.mesh2, args, load_s, out, report)
    t0 = time.perf_counter()
    report["eval"] = _eval_report(pair.mesh1, res.p2p_21, pair.gt, False)
    report["eval_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"{pair.name}: {report['n_tgt']} -> {report['n_src']} vertices, "
            f"k={report['settings']['k']}, {report['settings']['descriptor']} descriptors"
        )
        _print_eval(report["eval"])
        print(f"matched in {report['total_s']:.2f} s; point map written to {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="jfmaps", description="Functional maps in JAX.")
    parser.add_argument("--version", action="version", version=f"jfmaps {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("match", help="point map between two meshes")
    p.add_argument("src", help="source mesh (shape 1): .off, .ply or .obj")
    p.add_argument("tgt", help="target mesh (shape 2)")
    p.add_argument("--out", default="map.txt", help="output: line i = SRC vertex of TGT vertex i")
    _add_match_flags(p)
    p.set_defaults(func=cmd_match)

    p = sub.add_parser("eval", help="geodesic error of a point map against ground truth")
    p.add_argument("src")
    p.add_argument("tgt")
    p.add_argument("map", help="point map file (0-based, one line per TGT vertex)")
    p.add_argument("--gt", choices=("identity",), help="shapes share vertex order")
    p.add_argument("--gt-src", help=".vts file on SRC (1-based)")
    p.add_argument("--gt-tgt", help=".vts file on TGT (1-based)")
    p.add_argument("--sym-src", help="mirrored ground truth on SRC (1-based, .sym.vts or mirror map)")
    p.add_argument("--json", action="store_true", help="print JSON with the error curve")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("demo", help="match the embedded TOSCA wolf pair and report the error")
    p.add_argument("--out", default="demo_map.txt")
    _add_match_flags(p)
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jfmaps`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from .basis import BasisError
    from .mesh import MeshError, MeshWarning

    _setup_jax()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", MeshWarning)
            warnings.showwarning = _warning_line
            return args.func(args)
    except (MeshError, BasisError, ValueError, OSError, RuntimeError) as exc:
        print(f"jfmaps: error: {exc}", file=sys.stderr)
        return 2


def _warning_line(message, category, filename, lineno, file=None, line=None):
    print(f"jfmaps: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
