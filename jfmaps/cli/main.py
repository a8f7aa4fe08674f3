"""The ``jfmaps`` command line: a thin layer over the public API (host-only).

Commands:
    jfmaps match SRC TGT [--out map.txt] ...   point map from SRC (shape 1) to TGT (shape 2)
    jfmaps eval SRC TGT MAP (--gt identity | --gt-src A.vts --gt-tgt B.vts) [--sym-src F]
    jfmaps view SRC TGT MAP [--out match.html] [--gt identity | --gt-src A.vts --gt-tgt B.vts]
    jfmaps transfer SRC TGT --function F.npy --out G.npy [--p2p MAP] [--method product]
    jfmaps evaluate MANIFEST_OR_DIR [--split NAME] [--sets A,B] [--json] [--plot curves.png]
                    [--out DIR]                 every pair of a dataset, one process
    jfmaps learn MANIFEST --split NAME [--sets A,B] --out W.npz   learn descriptor weights
    jfmaps demo                                 match the embedded TOSCA wolf pair

``--weights W.npz`` (match, transfer, demo) uses learned weights and the recipe stored
with them.

``--plot`` (match, eval, transfer), ``view`` and the demo's picture need the ``viz`` extra.

Errors in the input give one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path


def _setup_jax() -> None:
    import jax

    from jfmaps.spectral.eigensolve import default_cache_dir

    jax.config.update("jax_enable_x64", True)
    # Persistent compilation cache: a second CLI call reuses the compiled programs.
    jax.config.update("jax_compilation_cache_dir", str(default_cache_dir() / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _add_match_flags(p: argparse.ArgumentParser) -> None:
    from jfmaps.cli.recipe_flags import add_recipe_flags

    add_recipe_flags(p)
    p.add_argument(
        "--weights",
        help="learned weights (.npz from `jfmaps learn`): their recipe applies, and a "
        "recipe flag that contradicts it is refused",
    )
    p.add_argument("--landmarks", help="file of landmark pairs: 'src_index tgt_index' per line, 0-based")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the basis cache")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _recipe(args):
    """(MatchConfig, FmapWeights) of the recipe flags, or of the ``--weights`` file (then a
    given flag must agree with the file)."""
    from jfmaps.cli.recipe_flags import recipe_from_args

    if getattr(args, "weights", None) is None:
        return recipe_from_args(args)
    import numpy as np

    from jfmaps.cli.recipe_flags import given_recipe_flags
    from jfmaps.learn.weights import load_weights
    from jfmaps.matching.config import WEIGHT_FLAGS

    stored = load_weights(args.weights)
    if getattr(args, "landmarks", None):
        raise ValueError(
            f"--landmarks adds descriptors that the learned weights of {args.weights} do not cover; "
            "match without --weights to use landmarks"
        )
    flat = stored.config.to_flat()
    for name, value in given_recipe_flags(args).items():
        if name in WEIGHT_FLAGS:
            have = np.asarray(getattr(stored.weights, WEIGHT_FLAGS[name][0]))
            if have.ndim or float(have) != value:
                shown = "learned per descriptor" if have.ndim else f"{float(have):g}"
                raise ValueError(f"--{name.replace('_', '-')} {value:g} contradicts {args.weights} ({name}: {shown})")
        elif flat[name] != value:
            raise ValueError(f"--{name.replace('_', '-')} {value} contradicts {args.weights} ({name}={flat[name]})")
    return stored.config, stored.weights


def _settings_report(config, weights) -> dict:
    """The recipe and weights as one flat JSON-able dict (the CLI's flag names)."""
    import numpy as np

    from jfmaps.matching.config import WEIGHT_FLAGS

    flat = config.to_flat()
    for name, (attr, _) in WEIGHT_FLAGS.items():
        flat[name] = np.asarray(getattr(weights, attr)).tolist()
    if weights.wks is not None:
        flat["wks_positions"] = np.asarray(weights.wks.positions).tolist()
        flat["wks_sigma_scale"] = float(np.exp(weights.wks.log_sigma))
    return flat


def _cache_dir(args):
    from jfmaps.spectral.eigensolve import default_cache_dir

    return None if args.no_cache else default_cache_dir() / "bases"


def _check_out(out: Path, inputs: list[Path], flag: str = "--out") -> None:
    for p in inputs:
        if p.exists() and out.exists() and out.resolve() == p.resolve():
            raise ValueError(f"{flag} {out} is one of the inputs; choose another output path")


def _run_match(mesh1, mesh2, args, load_s: float, out: Path, report: dict):
    """Match, write the point map to ``out``, add settings and stage times to ``report``;
    returns the `MatchResult`."""
    from jfmaps.data.formats import read_landmarks, write_p2p
    from jfmaps.matching.api import match

    landmarks = None
    if args.landmarks:
        landmarks = read_landmarks(args.landmarks, mesh1.n_vertices, mesh2.n_vertices)
    config, weights = _recipe(args)
    res = match(mesh1, mesh2, config, weights, landmarks=landmarks, cache_dir=_cache_dir(args))
    write_p2p(out, res.p2p_21)
    times = {"load_s": load_s, **res.timings}
    times["total_s"] = load_s + res.timings["total_s"]
    report.update(
        {
            "out": str(out),
            "n_src": mesh1.n_vertices,
            "n_tgt": mesh2.n_vertices,
            "settings": _settings_report(res.config, res.weights),
            **times,
        }
    )
    if landmarks is not None:
        report["n_landmarks"] = int(landmarks.shape[0])
    report["solver"] = {
        "residual": float(res.info.residual),
        "iterations": int(res.info.iterations),
        "converged": bool(res.info.converged),
    }
    return res


def _check_plot(plot: str | None, inputs: list[Path]) -> Path | None:
    """The ``--plot`` path, checked before any work: not an input, matplotlib present."""
    if plot is None:
        return None
    from jfmaps.viz.core import require

    _check_out(Path(plot), inputs, "--plot")
    require("matplotlib")
    return Path(plot)


def cmd_match(args) -> int:
    from jfmaps.mesh.io import load_mesh

    src, tgt, out = Path(args.src), Path(args.tgt), Path(args.out)
    _check_out(out, _paths(args.src, args.tgt, args.weights))
    plot = _check_plot(args.plot, _paths(args.src, args.tgt, args.out, args.weights))
    t0 = time.perf_counter()
    mesh1, mesh2 = load_mesh(src), load_mesh(tgt)
    load_s = time.perf_counter() - t0
    report = {"src": str(src), "tgt": str(tgt)}
    res = _run_match(mesh1, mesh2, args, load_s, out, report)
    if plot is not None:
        from jfmaps.viz.core import plot_correspondence

        report["plot"] = str(plot_correspondence(mesh1, mesh2, res.p2p_21, plot, up=args.up))
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"wrote {out}: {report['n_tgt']} target vertices matched to {report['n_src']} source "
            f"vertices in {report['total_s']:.2f} s" + (f"; picture {plot}" if plot else "")
        )
    return 0


def _eval_report(mesh1, p2p_21, gt, with_curve: bool, plot: Path | None = None, up: str = "auto") -> dict:
    from jfmaps.evaluate.errors import error_curve, geodesic_errors

    errs = geodesic_errors(mesh1, p2p_21, gt)
    if plot is not None:
        from jfmaps.viz.core import plot_error_map

        plot_error_map(mesh1, errs, gt, plot, up=up)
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


def _add_gt_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gt", choices=("identity",), help="shapes share vertex order")
    p.add_argument("--gt-src", help=".vts file on SRC (1-based)")
    p.add_argument("--gt-tgt", help=".vts file on TGT (1-based)")


def _add_up_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--up",
        choices=("auto", "+x", "-x", "+y", "-y", "+z", "-z"),
        default="auto",
        help="the shapes' up axis in pictures, e.g. --up +y or --up=-z (default: "
        "found from the floor the shape stands on)",
    )


def _paths(*names: str | None) -> list[Path]:
    return [Path(a) for a in names if a]


def _read_gt(args, mesh1, mesh2, *, required: bool, sym_src: str | None = None):
    """The `Correspondence` given by ``--gt`` / ``--gt-src --gt-tgt`` (and a mirror map on
    SRC); None when none is given and ``required`` is false."""
    import numpy as np

    from jfmaps.data.formats import read_indices, read_vts
    from jfmaps.evaluate.errors import Correspondence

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
    elif required or args.gt_src or args.gt_tgt:
        raise ValueError("give the ground truth: --gt identity, or both --gt-src and --gt-tgt")
    else:
        return None
    sym = None
    if sym_src:
        sym = read_indices(sym_src, one_based=True, n=mesh1.n_vertices, what="mirror")
    return Correspondence(idx1=idx1, idx2=idx2, idx1_sym=sym)


def cmd_eval(args) -> int:
    from jfmaps.data.formats import read_p2p
    from jfmaps.mesh.io import load_mesh

    plot = _check_plot(args.plot, _paths(args.src, args.tgt, args.map, args.gt_src, args.gt_tgt, args.sym_src))
    mesh1, mesh2 = load_mesh(args.src), load_mesh(args.tgt)
    p2p = read_p2p(args.map, n2=mesh2.n_vertices, n1=mesh1.n_vertices)
    gt = _read_gt(args, mesh1, mesh2, required=True, sym_src=args.sym_src)
    rep = _eval_report(mesh1, p2p, gt, args.json, plot, args.up)
    if plot is not None:
        rep["plot"] = str(plot)
    if args.json:
        print(json.dumps(rep))
    else:
        _print_eval(rep)
        if plot is not None:
            print(f"picture written to {plot}")
    return 0


def cmd_view(args) -> int:
    from jfmaps.data.formats import read_p2p
    from jfmaps.mesh.io import load_mesh
    from jfmaps.viz.core import require, write_viewer

    out = Path(args.out)
    _check_out(out, _paths(args.src, args.tgt, args.map, args.gt_src, args.gt_tgt))
    mesh1, mesh2 = load_mesh(args.src), load_mesh(args.tgt)
    p2p = read_p2p(args.map, n2=mesh2.n_vertices, n1=mesh1.n_vertices)
    gt = _read_gt(args, mesh1, mesh2, required=False)
    require("plotly")
    write_viewer(mesh1, mesh2, p2p, out, gt=gt, up=args.up)
    print(f"wrote {out}: open it in a browser" + (" (error map: the button above the shapes)" if gt else ""))
    return 0


def _check_out_dir(out: Path, inputs) -> None:
    """``--out DIR`` of ``evaluate``, checked before any work: a folder (created) that we
    may write to, none of whose files would be an input."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder; give a folder for the point maps")
    inputs = {Path(p).resolve() for p in inputs}
    if out.resolve() in inputs:
        raise ValueError(f"--out {out} is one of the inputs; choose another folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        import tempfile

        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise OSError(f"--out {out}: cannot write there ({exc.strerror or exc}); choose a writable folder") from None


def _init_distributed(args) -> None:
    """JAX's multi-process runtime, before any computation: ``--distributed`` (the
    cluster's own description, e.g. SLURM's variables) or ``--coordinator`` with
    ``--num-processes`` and ``--process-id``."""
    if not (args.distributed or args.coordinator):
        return
    import jax

    # gathering the results on CPU-only processes needs CPU collectives (gloo); no effect on
    # GPUs. (Asking for the backend here would start it before the runtime is joined.)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    if args.coordinator:
        if args.num_processes is None or args.process_id is None:
            raise ValueError(
                "--coordinator needs --num-processes and --process-id (or use --distributed "
                "under a cluster manager such as SLURM)"
            )
        jax.distributed.initialize(args.coordinator, num_processes=args.num_processes, process_id=args.process_id)
    else:
        jax.distributed.initialize()


def cmd_evaluate(args) -> int:
    from jfmaps.data.datasets import open_dataset
    from jfmaps.data.formats import write_p2p
    from jfmaps.evaluate.dataset import evaluate_dataset, pair_map_path
    from jfmaps.files import atomic_write

    config, weights = _recipe(args)
    sets = [s.strip() for s in args.sets.split(",") if s.strip()] if args.sets else None
    dataset = open_dataset(args.dataset, args.split, sets)
    inputs = list(dataset.inputs) + _paths(args.weights)
    out = Path(args.out) if args.out else None
    if out is not None:
        _check_out_dir(out, inputs)
        for spec in dataset.pairs:
            _check_out(pair_map_path(out, spec), inputs)
    plot = _check_plot(args.plot, inputs)
    _init_distributed(args)
    import jax

    ev = evaluate_dataset(
        dataset,
        config,
        weights,
        cache_dir=_cache_dir(args),
        workers=args.workers,
        strategy=args.strategy,
        warn=lambda msg: print(f"jfmaps: warning: {msg}", file=sys.stderr),
    )
    if jax.process_index() != 0:  # process 0 reports for all
        return 0
    rep = ev.report()
    rep["source"] = str(dataset.source)
    if out is not None:
        for spec, res, row in zip(dataset.pairs, ev.pairs, rep["pairs"]):
            row["map"] = str(pair_map_path(out, spec))
            write_p2p(row["map"], res.p2p_21)
        rep["out"] = str(out)
        atomic_write(out / "evaluation.json", lambda tmp: Path(tmp).write_text(json.dumps(rep, indent=1)))
    if plot is not None:
        import numpy as np

        from jfmaps.viz.core import plot_error_curves

        curves = {
            s: np.concatenate([p.errors.direct for p in ev.pairs if p.set_name == s])
            for s in dict.fromkeys(p.set_name for p in ev.pairs)
        }
        rep["plot"] = str(plot_error_curves(curves, plot))
    if args.json:
        print(json.dumps(rep))
        return 0
    _print_evaluation(rep)
    return 0


def _print_evaluation(rep: dict) -> None:
    width = max(len("pair"), *(len(r["pair"]) for r in rep["pairs"]))

    def sym(v):
        return f"{v:10.4f}" if v is not None else f"{'-':>10}"

    print(f"{'pair':<{width}} {'n1':>6} {'n2':>6} {'error':>8} {'sym-aware':>10}")
    for r in rep["pairs"]:
        print(
            f"{r['pair']:<{width}} {r['n1']:>6} {r['n2']:>6} {r['mean']:8.4f} {sym(r['mean_sym'])}"
            + ("  (flipped)" if r["flipped"] else "")
        )
    if len(rep["sets"]) > 1:
        for name, s in rep["sets"].items():
            print(
                f"{'mean ' + name + ' (' + str(s['n_pairs']) + ')':<{width}} {'':>6} {'':>6} "
                f"{s['mean']:8.4f} {s['mean_sym']:10.4f}"
            )
    print(
        f"{'mean (' + str(rep['n_pairs']) + ' pairs)':<{width}} {'':>6} {'':>6} {rep['mean']:8.4f} "
        f"{rep['mean_sym']:10.4f}"
    )
    print(
        f"[x sqrt(area), {rep['method']}; {rep['total_s']:.1f} s: bases {rep['prepare_s']:.1f} s, "
        f"matching {rep['match_s']:.1f} s, errors {rep['errors_s']:.1f} s]"
        + (f"; maps in {rep['out']}" if rep.get("out") else "")
        + (f"; curves {rep['plot']}" if rep.get("plot") else "")
    )


def cmd_demo(args) -> int:
    from jfmaps.data.shared import load_sample_pair

    t0 = time.perf_counter()
    pair = load_sample_pair()
    load_s = time.perf_counter() - t0
    out = Path(args.out)
    report = {"pair": pair.name}
    res = _run_match(pair.mesh1, pair.mesh2, args, load_s, out, report)
    t0 = time.perf_counter()
    report["eval"] = _eval_report(pair.mesh1, res.p2p_21, pair.gt, False)
    report["eval_s"] = time.perf_counter() - t0
    if not args.no_plot:
        report["plot"] = _demo_picture(pair, res.p2p_21, out.with_name("demo_match.png"))
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"{pair.name}: {report['n_tgt']} -> {report['n_src']} vertices, "
            f"k={report['settings']['k']}, {report['settings']['descriptor']} descriptors"
        )
        _print_eval(report["eval"])
        print(
            f"matched in {report['total_s']:.2f} s; point map written to {out}"
            + (f", picture to {report['plot']}" if report.get("plot") else "")
        )
    return 0


def _demo_picture(pair, p2p_21, path: Path) -> str | None:
    """The demo's correspondence picture; without matplotlib, one warning line and None
    (the first README command installs jfmaps without the viz extra)."""
    from jfmaps.viz.core import VizDependencyError, plot_correspondence

    try:
        return str(plot_correspondence(pair.mesh1, pair.mesh2, p2p_21, path))
    except VizDependencyError as exc:
        print(f"jfmaps: warning: no picture: {exc}", file=sys.stderr)
        return None


def cmd_transfer(args) -> int:
    import numpy as np

    from jfmaps.data.formats import read_functions, read_p2p, save_functions
    from jfmaps.mesh.io import load_mesh
    from jfmaps.transfer.meshes import transfer_meshes

    src, tgt, fpath, out = Path(args.src), Path(args.tgt), Path(args.function), Path(args.out)
    inputs = [src, tgt, fpath] + _paths(args.p2p, args.weights)
    _check_out(out, inputs)
    plot = _check_plot(args.plot, inputs + [out])
    if out.suffix != ".npy":
        raise ValueError(f"--out {out}: the transferred functions are written as .npy; name it *.npy")
    t0 = time.perf_counter()
    mesh1, mesh2 = load_mesh(src), load_mesh(tgt)
    f = read_functions(fpath)
    p2p = read_p2p(args.p2p, n2=mesh2.n_vertices, n1=mesh1.n_vertices) if args.p2p else None
    load_s = time.perf_counter() - t0
    res = transfer_meshes(
        mesh1,
        mesh2,
        f,
        method=args.method,
        k1=args.k1,
        k2=args.k2,
        p2p_21=p2p,
        **(dict(zip(("config", "weights"), _recipe(args))) if p2p is None else {}),
        approach=args.approach,
        cut=args.cut,
        eps=args.eps,
        gamma=args.gamma,
        steps=args.steps,
        seed=args.seed,
        robust=args.robust,
        cache_dir=_cache_dir(args),
    )
    save_functions(out, res.g)
    report = {
        "src": str(src),
        "tgt": str(tgt),
        "function": str(fpath),
        "out": str(out),
        "method": args.method,
        "k1": args.k1,
        "k2": args.k2,
        "shape": list(res.g.shape),
        "map": "given" if p2p is not None else "computed",
        "load_s": load_s,
        **res.timings,
    }
    if plot is not None:
        from jfmaps.viz.core import plot_functions

        first = lambda a: a if a.ndim == 1 else a[:, 0]
        report["plot"] = str(
            plot_functions(
                [mesh1, mesh2],
                [first(np.asarray(f)), first(res.g)],
                plot,
                up=args.up,
                titles=["source", f"target ({args.method} transfer)"],
                label="function (first column)",
            )
        )
    if args.json:
        print(json.dumps(report))
    else:
        q = 1 if res.g.ndim == 1 else res.g.shape[1]
        print(
            f"wrote {out}: {q} function(s) transferred to {mesh2.n_vertices} target vertices "
            f"({args.method}, {args.k2} x {args.k1} map, {report['map']}) in "
            f"{load_s + res.timings['total_s']:.2f} s" + (f"; picture {plot}" if plot else "")
        )
    return 0


def cmd_learn(args) -> int:
    from jfmaps.data.shared import manifest_pairs
    from jfmaps.learn.core import learn, parse_terms
    from jfmaps.learn.weights import save_weights

    manifest, out = Path(args.manifest), Path(args.out)
    _check_out(out, [manifest, manifest / "manifest.json"])
    if out.suffix != ".npz":
        raise ValueError(f"--out {out}: learned weights are written as .npz; name it *.npz")
    config, base = _recipe(args)
    sets = None if args.sets is None else [s.strip() for s in args.sets.split(",") if s.strip()]
    pairs = manifest_pairs(manifest, args.split, sets)
    res = learn(
        pairs,
        config,
        base,
        n_val=args.val,
        seed=args.seed,
        cache_dir=_cache_dir(args),
        steps=args.steps,
        lr=args.lr,
        batch_size=args.batch_size,
        reg=args.reg,
        learn_terms=parse_terms(args.learn_terms),
        loss=args.loss,
        tau=args.tau,
        patience=args.patience,
        learn_descriptors=args.learn_descriptors,
    )
    training = {"manifest": str(manifest), "split": args.split, "sets": sets, **res.summary()}
    save_weights(out, res.config, res.weights, training)
    start, best = res.history[0]["val"], min((h["val"] for h in res.history if h["val"] is not None), default=None)
    if args.json:
        print(json.dumps({"out": str(out), "settings": _settings_report(res.config, res.weights), **training}))
    else:
        line = (
            f"wrote {out}: {res.weights.desc.size} descriptor weights"
            + (" and their WKS scales" if res.weights.wks is not None else "")
            + f" learned on {len(res.train_pairs)} pairs "
            f"in {res.steps_run} steps ({res.total_s:.1f} s, {res.step_s:.2f} s per step)"
        )
        if best is not None:
            line += f"; validation loss {start:.4f} -> {best:.4f} on {len(res.val_pairs)} pairs (step {res.best_step})"
        print(line)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from jfmaps import __version__

    parser = argparse.ArgumentParser(prog="jfmaps", description="Functional maps in JAX.")
    parser.add_argument("--version", action="version", version=f"jfmaps {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("match", help="point map between two meshes")
    p.add_argument("src", help="source mesh (shape 1): .off, .ply or .obj")
    p.add_argument("tgt", help="target mesh (shape 2)")
    p.add_argument("--out", default="map.txt", help="output: line i = SRC vertex of TGT vertex i")
    p.add_argument("--plot", help="also write a PNG of the map (colour transfer); needs jfmaps[viz]")
    _add_up_flag(p)
    _add_match_flags(p)
    p.set_defaults(func=cmd_match)

    p = sub.add_parser("eval", help="geodesic error of a point map against ground truth")
    p.add_argument("src")
    p.add_argument("tgt")
    p.add_argument("map", help="point map file (0-based, one line per TGT vertex)")
    _add_gt_flags(p)
    p.add_argument("--sym-src", help="mirrored ground truth on SRC (1-based, .sym.vts or mirror map)")
    p.add_argument("--json", action="store_true", help="print JSON with the error curve")
    p.add_argument("--plot", help="also write a PNG of the error map and curve; needs jfmaps[viz]")
    _add_up_flag(p)
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("view", help="interactive HTML page of a point map (needs jfmaps[viz])")
    p.add_argument("src")
    p.add_argument("tgt")
    p.add_argument("map", help="point map file (0-based, one line per TGT vertex)")
    p.add_argument("--out", default="match.html", help="output HTML file (self-contained)")
    _add_gt_flags(p)
    _add_up_flag(p)
    p.set_defaults(func=cmd_view)

    from typing import get_args

    from jfmaps.transfer import MLP_STEPS, ProductApproach
    from jfmaps.transfer.meshes import DEFAULT_K1, DEFAULT_K2
    from jfmaps.transfer.product import DEFAULT_CUT, DEFAULT_GAMMA

    p = sub.add_parser("transfer", help="transfer functions from SRC to TGT (thesis ch. 3, 4)")
    p.add_argument("src", help="source mesh (shape 1), where the functions live")
    p.add_argument("tgt", help="target mesh (shape 2)")
    p.add_argument("--function", required=True, help=".npy file: (n_src,) or (n_src, q) values")
    p.add_argument("--out", required=True, help=".npy output: (n_tgt,) or (n_tgt, q)")
    p.add_argument("--method", choices=("standard", "product", "mlp"), default="product")
    p.add_argument("--k1", type=int, default=DEFAULT_K1, help=f"source basis size (default {DEFAULT_K1})")
    p.add_argument("--k2", type=int, default=DEFAULT_K2, help=f"target basis size (default {DEFAULT_K2})")
    p.add_argument(
        "--p2p",
        help="point map file (as `jfmaps match --out` writes); default: "
        "computed with the default recipe (the match flags below)",
    )
    p.add_argument(
        "--approach",
        choices=get_args(ProductApproach),
        default="uncertainty",
        help="product coefficients: uncertainty (default: source fit + estimated "
        "transfer error), svd (thesis approach B), ridge or lasso (approach A)",
    )
    p.add_argument("--cut", type=float, default=DEFAULT_CUT, help="svd: relative singular value cut")
    p.add_argument("--eps", type=float, default=1e-3, help="ridge / lasso: relative weight")
    p.add_argument(
        "--steps", type=int, default=MLP_STEPS, help=f"mlp: most training steps per function (default {MLP_STEPS})"
    )
    p.add_argument("--seed", type=int, default=0, help="mlp: random seed of the initialisation")
    p.add_argument(
        "--robust",
        type=float,
        default=0.0,
        help="mlp: weight of the map-uncertainty penalty (0: the thesis' fit; 10 helped "
        "on poor computed maps and cost 5-8%% of the gain on good ones)",
    )
    p.add_argument(
        "--plot", help="also write a PNG of the (first) function on SRC and its transfer on TGT; needs jfmaps[viz]"
    )
    _add_up_flag(p)
    p.add_argument(
        "--gamma",
        type=float,
        default=DEFAULT_GAMMA,
        help=f"uncertainty: weight of the estimated transfer error (default {DEFAULT_GAMMA})",
    )
    _add_match_flags(p)
    p.set_defaults(func=cmd_transfer)

    p = sub.add_parser("evaluate", help="match and evaluate every pair of a dataset in one process")
    p.add_argument(
        "dataset",
        metavar="MANIFEST_OR_DIR",
        help="a manifest.json (splits -> sets -> files, gt, pairs) or a folder of meshes with "
        "corres/X.vts (1-based) and an optional pairs.txt",
    )
    p.add_argument("--split", help="the manifest's split (e.g. bench); needed when it has several")
    p.add_argument("--sets", help="comma-separated sets of the split (default: all)")
    p.add_argument("--json", action="store_true", help="print one JSON object: per-pair rows, mean, mean_sym")
    p.add_argument("--plot", help="write the cumulative error curves (one per set) as a PNG; needs jfmaps[viz]")
    p.add_argument("--out", help="folder for the point maps (OUT/SET/A-B.txt) and evaluation.json")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes for bases and geodesic errors (default: the CPUs, at most 8; 0: none)",
    )
    p.add_argument(
        "--strategy",
        choices=("auto", "vmap", "map", "loop"),
        default="auto",
        help="how a bucket of pairs runs on a device (default: measured best per device kind)",
    )
    p.add_argument("--no-cache", action="store_true", help="do not read or write the basis cache")
    p.add_argument(
        "--distributed",
        action="store_true",
        help="join JAX's multi-process runtime as described by the cluster manager (SLURM, ...)",
    )
    p.add_argument("--coordinator", help="HOST:PORT of process 0, for a multi-process run without a cluster manager")
    p.add_argument("--num-processes", type=int, help="with --coordinator: the number of processes")
    p.add_argument("--process-id", type=int, help="with --coordinator: this process' rank, 0 .. N-1")
    p.add_argument("--weights", help="learned weights (.npz from `jfmaps learn`): their recipe applies")
    from jfmaps.cli.recipe_flags import add_recipe_flags

    add_recipe_flags(p)
    p.set_defaults(func=cmd_evaluate)

    from jfmaps import learn as learn_module
    from jfmaps.cli.recipe_flags import add_recipe_flags

    p = sub.add_parser("learn", help="learn per-descriptor weights through the solver from pairs with ground truth")
    p.add_argument("manifest", help="manifest.json of a dataset (or its folder), in the format of the shared data")
    p.add_argument("--split", required=True, help="the manifest's split, e.g. bench")
    p.add_argument("--sets", help="comma-separated sets of the split (default: all)")
    p.add_argument("--out", required=True, help=".npz output: the learned weights and their recipe")
    p.add_argument("--steps", type=int, default=learn_module.STEPS, help=f"most steps (default {learn_module.STEPS})")
    p.add_argument(
        "--lr", type=float, default=learn_module.LR, help=f"Adam's learning rate (default {learn_module.LR})"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the validation split and the minibatches")
    p.add_argument("--val", type=int, help="validation pairs for early stopping (default: a fifth)")
    p.add_argument(
        "--batch-size",
        type=int,
        default=learn_module.BATCH_SIZE,
        help=f"pairs per step (default {learn_module.BATCH_SIZE})",
    )
    p.add_argument(
        "--reg",
        type=float,
        default=learn_module.REG,
        help=f"penalty on the log-weights' spread (default {learn_module.REG})",
    )
    p.add_argument(
        "--learn-terms",
        default=",".join(learn_module.LEARN_TERMS) or "none",
        help="term scales learned too: none, all, or names from "
        f"{','.join(learn_module.TERMS)} (default {','.join(learn_module.LEARN_TERMS) or 'none'})",
    )
    p.add_argument(
        "--loss",
        choices=("map", "geodesic"),
        default=learn_module.LOSS,
        help=f"training loss: the map's distance to the ground-truth map, or the soft point map's "
        f"geodesic error (default {learn_module.LOSS})",
    )
    p.add_argument(
        "--tau",
        type=float,
        default=learn_module.TAU,
        help=f"temperature of the geodesic loss's soft point map (default {learn_module.TAU})",
    )
    p.add_argument(
        "--patience",
        type=int,
        default=learn_module.PATIENCE,
        help="validation checks without improvement before stopping",
    )
    p.add_argument(
        "--learn-descriptors",
        action="store_true",
        help="also learn the WKS energies' positions and bandwidth (stored in the weights file)",
    )
    add_recipe_flags(p)
    p.add_argument("--no-cache", action="store_true", help="do not read or write the basis cache")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=cmd_learn)

    p = sub.add_parser("demo", help="match the embedded TOSCA wolf pair and report the error")
    p.add_argument("--out", default="demo_map.txt")
    p.add_argument("--no-plot", action="store_true", help="do not write demo_match.png beside the map")
    _add_match_flags(p)
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jfmaps`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from jfmaps.hostmem import disable_numpy_huge_pages
    from jfmaps.mesh.record import MeshError, MeshWarning
    from jfmaps.spectral.eigensolve import BasisError
    from jfmaps.viz.core import VizDependencyError

    disable_numpy_huge_pages()  # (jfmaps.hostmem: the first touch of huge pages stalls)
    _setup_jax()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", MeshWarning)
            warnings.showwarning = _warning_line
            return args.func(args)
    except (MeshError, BasisError, ValueError, OSError, RuntimeError, VizDependencyError) as exc:
        print(f"jfmaps: error: {exc}", file=sys.stderr)
        return 2


def _warning_line(message, category, filename, lineno, file=None, line=None):
    print(f"jfmaps: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
