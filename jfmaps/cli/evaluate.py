"""``jfmaps evaluate MANIFEST_OR_DIR [--split NAME] [--sets A,B] [--json] [--plot P.png] [--out DIR]``:
match and evaluate every pair of a dataset (a manifest or a folder of meshes with ``.vts``
ground truth) in one process, or across JAX processes with ``--distributed`` /
``--coordinator``; process 0 reports; host-only.
"""

from __future__ import annotations

import json
from pathlib import Path

from jfmaps.cli.common import (
    add_features_flag,
    add_json_flag,
    add_no_cache_flag,
    add_points_flag,
    add_sets_flag,
    add_workers_flag,
    cache_dir,
    check_out,
    check_plot,
    parse_sets,
    paths,
    program_cache,
    recipe,
    warn,
)


def add_parser(subparsers) -> None:
    from typing import get_args

    from jfmaps.cli.recipe_flags import add_recipe_flags
    from jfmaps.matching.batch import Strategy

    p = subparsers.add_parser("evaluate", help="match and evaluate every pair of a dataset in one process")
    p.add_argument(
        "dataset",
        metavar="MANIFEST_OR_DIR",
        help="a manifest.json (splits -> sets -> files, gt, pairs) or a folder of meshes with "
        "corres/X.vts (1-based) and an optional pairs.txt",
    )
    p.add_argument("--split", help="the manifest's split (e.g. bench); needed when it has several")
    add_sets_flag(p)
    add_json_flag(p, "print one JSON object: per-pair rows, mean, mean_sym")
    p.add_argument("--plot", help="write the cumulative error curves (one per set) as a PNG; needs jfmaps[viz]")
    p.add_argument("--out", help="folder for the point maps (OUT/SET/A-B.txt) and evaluation.json")
    add_workers_flag(p, "bases and geodesic errors")
    p.add_argument(
        "--strategy",
        choices=get_args(Strategy),
        default="auto",
        help="how a bucket of pairs runs on a device (default: measured best per device kind)",
    )
    add_no_cache_flag(p)
    p.add_argument(
        "--distributed",
        action="store_true",
        help="join JAX's multi-process runtime as described by the cluster manager (SLURM, ...)",
    )
    p.add_argument("--coordinator", help="HOST:PORT of process 0, for a multi-process run without a cluster manager")
    p.add_argument("--num-processes", type=int, help="with --coordinator: the number of processes")
    p.add_argument("--process-id", type=int, help="with --coordinator: this process' rank, 0 .. N-1")
    p.add_argument("--weights", help="learned weights (.npz from `jfmaps learn`): their recipe applies")
    add_points_flag(p)
    add_features_flag(p)
    add_recipe_flags(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from jfmaps.data.datasets import open_dataset
    from jfmaps.data.formats import write_p2p
    from jfmaps.evaluate.dataset import evaluate_dataset, pair_map_path
    from jfmaps.files import atomic_write

    if args.adapt is not None:
        raise ValueError("--adapt adapts a model to one pair; use it with jfmaps match SRC TGT")
    config, weights = recipe(args)
    sets = parse_sets(args)
    dataset = open_dataset(args.dataset, args.split, sets)
    inputs = list(dataset.inputs) + paths(args.weights)
    out = Path(args.out) if args.out else None
    if out is not None:
        _check_out_dir(out, inputs)
        for spec in dataset.pairs:
            check_out(pair_map_path(out, spec), inputs)
    plot = check_plot(args.plot, inputs)
    _init_distributed(args)
    import jax

    ev = evaluate_dataset(
        dataset,
        config,
        weights,
        cache_dir=cache_dir(args),
        workers=args.workers,
        strategy=args.strategy,
        warn=warn,
        points=args.points,
        features=args.features,
        program_cache=program_cache(),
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

        from jfmaps.viz import plot_error_curves

        curves = {
            s: np.concatenate([p.errors.direct for p in ev.pairs if p.set_name == s])
            for s in dict.fromkeys(p.set_name for p in ev.pairs)
        }
        rep["plot"] = str(plot_error_curves(curves, plot))
    if args.json:
        print(json.dumps(rep))
        return 0
    _print_report(rep)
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


def _print_report(rep: dict) -> None:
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
