"""``jfmaps match SRC TGT [--out map.txt] [--plot P.png] ...``: the point map from SRC
(shape 1) to TGT (shape 2), one line per TGT vertex, with the recipe flags or a learned
``--weights`` file; host-only.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from jfmaps.cli.common import add_match_flags, add_up_flag, check_out, check_plot, paths, run_match


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("match", help="point map between two meshes")
    p.add_argument("src", help="source mesh (shape 1): .off, .ply or .obj")
    p.add_argument("tgt", help="target mesh (shape 2)")
    p.add_argument("--out", default="map.txt", help="output: line i = SRC vertex of TGT vertex i")
    p.add_argument("--plot", help="also write a PNG of the map (colour transfer); needs jfmaps[viz]")
    add_up_flag(p)
    add_match_flags(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from jfmaps.mesh.io import load_mesh

    src, tgt, out = Path(args.src), Path(args.tgt), Path(args.out)
    check_out(out, paths(args.src, args.tgt, args.weights))
    plot = check_plot(args.plot, paths(args.src, args.tgt, args.out, args.weights))
    t0 = time.perf_counter()
    mesh1, mesh2 = load_mesh(src), load_mesh(tgt)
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
