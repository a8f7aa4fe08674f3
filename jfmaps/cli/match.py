"""``jfmaps match SRC TGT [--out map.txt] [--plot P.png] ...``: the point map from SRC
(shape 1) to TGT (shape 2), one line per TGT vertex, with the recipe flags or a learned
``--weights`` file; ``jfmaps match --pairs LIST``: every ``SRC TGT OUT`` line of LIST in
one process (`jfmaps.evaluate.dataset.match_files`: start-up and compilation paid once,
the same maps as one call per pair); host-only.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from jfmaps.cli.common import (
    add_match_flags,
    add_points_flag,
    add_up_flag,
    add_workers_flag,
    check_out,
    check_plot,
    load_shapes,
    paths,
    run_match,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("match", help="point map between two meshes (or every pair of a list)")
    p.add_argument(
        "src",
        nargs="?",
        help="source shape (shape 1): a mesh (.off, .ply, .obj) or a point cloud (.xyz, .pts, .npy; .off, .ply "
        "without faces)",
    )
    p.add_argument("tgt", nargs="?", help="target shape (shape 2), a mesh or a point cloud")
    p.add_argument("--out", help="output: line i = SRC vertex of TGT vertex i (default map.txt)")
    p.add_argument(
        "--pairs",
        help="match every 'SRC TGT OUT' line of this file instead (paths relative to the file's folder) in one "
        "process; the recipe flags apply to all pairs",
    )
    add_workers_flag(p, "the meshes' bases with --pairs")
    p.add_argument("--plot", help="also write a PNG of the map (colour transfer); needs jfmaps[viz]")
    add_up_flag(p)
    add_points_flag(p)
    add_match_flags(p)
    p.set_defaults(func=run)


def run(args) -> int:
    if args.pairs:
        return run_list(args)
    if args.src is None or args.tgt is None:
        raise ValueError("give SRC and TGT (two meshes), or --pairs LIST")
    if args.workers is not None:
        raise ValueError("--workers applies to --pairs LIST; drop it for one pair")
    src, tgt, out = Path(args.src), Path(args.tgt), Path(args.out or "map.txt")
    check_out(out, paths(args.src, args.tgt, args.weights))
    plot = check_plot(args.plot, paths(args.src, args.tgt, str(out), args.weights))
    t0 = time.perf_counter()
    mesh1, mesh2 = load_shapes(args, src, tgt)
    load_s = time.perf_counter() - t0
    report = {"src": str(src), "tgt": str(tgt)}
    res = run_match(mesh1, mesh2, args, load_s, out, report)
    if plot is not None:
        from jfmaps.viz import plot_correspondence

        report["plot"] = str(plot_correspondence(mesh1, mesh2, res.p2p_21, plot, up=args.up))
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"wrote {out}: {report['n_tgt']} target vertices matched to {report['n_src']} source "
            f"vertices in {report['total_s']:.2f} s" + (f"; picture {plot}" if plot else "")
        )
    return 0


def run_list(args) -> int:
    """``--pairs LIST``: validate the list, match all pairs in one run, write each map."""
    from jfmaps.cli.common import cache_dir, program_cache, recipe, settings_report, warn
    from jfmaps.data.formats import read_pair_list, write_p2p
    from jfmaps.evaluate.dataset import match_files

    alone = (
        ("SRC/TGT", args.src),
        ("--out", args.out),
        ("--plot", args.plot),
        ("--landmarks", args.landmarks),
        ("--adapt", args.adapt),
    )
    given = [flag for flag, value in alone if value]
    if given:
        raise ValueError(f"--pairs takes each pair's paths from its list; drop {', '.join(given)}")
    pairs = read_pair_list(args.pairs)
    config, weights = recipe(args)
    results, timings = match_files(
        [(s, t) for s, t, _ in pairs],
        config,
        weights,
        cache_dir=cache_dir(args),
        warn=warn,
        points=args.points,
        features=args.features,
        program_cache=program_cache(),
    )
    for (_, _, out), res in zip(pairs, results):
        write_p2p(out, res.p2p_21)
    if args.json:
        report = {
            "pairs": [
                {"src": str(s), "tgt": str(t), "out": str(o), "n_tgt": int(r.p2p_21.shape[0]), "converged": r.converged}
                for (s, t, o), r in zip(pairs, results)
            ],
            "settings": settings_report(config, weights),
            **timings,
        }
        print(json.dumps(report))
    else:
        for (_, _, out), res in zip(pairs, results):
            print(f"wrote {out}: {res.p2p_21.shape[0]} target vertices")
        print(f"{len(pairs)} pairs in {timings['total_s']:.2f} s")
    return 0
