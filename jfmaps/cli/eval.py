"""``jfmaps eval SRC TGT MAP (--gt identity | --gt-src A.vts --gt-tgt B.vts) [--sym-src F]``:
the geodesic error of a point map against ground truth, symmetry-aware with a mirror map,
with an optional picture (``--plot``, needs the ``viz`` extra); host-only.
"""

from __future__ import annotations

import json

from jfmaps.cli.common import (
    add_gt_flags,
    add_json_flag,
    add_points_flag,
    add_up_flag,
    check_plot,
    eval_report,
    load_shapes,
    paths,
    print_eval,
    read_gt,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("eval", help="geodesic error of a point map against ground truth")
    p.add_argument("src")
    p.add_argument("tgt")
    p.add_argument("map", help="point map file (0-based, one line per TGT vertex)")
    add_gt_flags(p)
    p.add_argument("--sym-src", help="mirrored ground truth on SRC (1-based, .sym.vts or mirror map)")
    add_json_flag(p, "print JSON with the error curve")
    p.add_argument("--plot", help="also write a PNG of the error map and curve; needs jfmaps[viz]")
    add_up_flag(p)
    add_points_flag(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from jfmaps.data.formats import read_p2p

    plot = check_plot(args.plot, paths(args.src, args.tgt, args.map, args.gt_src, args.gt_tgt, args.sym_src))
    mesh1, mesh2 = load_shapes(args, args.src, args.tgt)
    p2p = read_p2p(args.map, n2=mesh2.n_vertices, n1=mesh1.n_vertices)
    gt = read_gt(args, mesh1, mesh2, required=True, sym_src=args.sym_src)
    rep = eval_report(mesh1, p2p, gt, args.json, plot, args.up)
    if plot is not None:
        rep["plot"] = str(plot)
    if args.json:
        print(json.dumps(rep))
    else:
        print_eval(rep)
        if plot is not None:
            print(f"picture written to {plot}")
    return 0
