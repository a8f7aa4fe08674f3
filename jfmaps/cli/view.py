"""``jfmaps view SRC TGT MAP [--out match.html] [--gt identity | --gt-src A.vts --gt-tgt B.vts]``:
a self-contained interactive HTML page of a point map, with its error map when ground truth
is given; needs the ``viz`` extra (plotly); host-only.
"""

from __future__ import annotations

from pathlib import Path

from jfmaps.cli.common import add_gt_flags, add_points_flag, add_up_flag, check_out, load_shapes, paths, read_gt


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("view", help="interactive HTML page of a point map (needs jfmaps[viz])")
    p.add_argument("src")
    p.add_argument("tgt")
    p.add_argument("map", help="point map file (0-based, one line per TGT vertex)")
    p.add_argument("--out", default="match.html", help="output HTML file (self-contained)")
    add_gt_flags(p)
    add_up_flag(p)
    add_points_flag(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from jfmaps.data.formats import read_p2p
    from jfmaps.viz import require, write_viewer

    out = Path(args.out)
    check_out(out, paths(args.src, args.tgt, args.map, args.gt_src, args.gt_tgt))
    mesh1, mesh2 = load_shapes(args, args.src, args.tgt)
    p2p = read_p2p(args.map, n2=mesh2.n_vertices, n1=mesh1.n_vertices)
    gt = read_gt(args, mesh1, mesh2, required=False)
    require("plotly")
    write_viewer(mesh1, mesh2, p2p, out, gt=gt, up=args.up)
    print(f"wrote {out}: open it in a browser" + (" (error map: the button above the shapes)" if gt else ""))
    return 0
