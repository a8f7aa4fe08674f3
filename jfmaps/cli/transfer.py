"""``jfmaps transfer SRC TGT --function F.npy --out G.npy [--p2p MAP] [--method product]``:
functions on SRC transferred to TGT through a functional map (standard, product or MLP
transfer), the point map given or computed with the match flags; host-only.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from jfmaps.cli.common import (
    add_match_flags,
    add_points_flag,
    add_up_flag,
    cache_dir,
    check_out,
    check_plot,
    load_features,
    load_shapes,
    paths,
    recipe,
)


def add_parser(subparsers) -> None:
    from jfmaps.cli.flags import add_record_flags
    from jfmaps.transfer.config import TransferConfig

    p = subparsers.add_parser("transfer", help="transfer functions from SRC to TGT (thesis ch. 3, 4)")
    p.add_argument("src", help="source mesh (shape 1), where the functions live")
    p.add_argument("tgt", help="target mesh (shape 2)")
    p.add_argument("--function", required=True, help=".npy file: (n_src,) or (n_src, q) values")
    p.add_argument("--out", required=True, help=".npy output: (n_tgt,) or (n_tgt, q)")
    p.add_argument(
        "--p2p",
        help="point map file (as `jfmaps match --out` writes); default: "
        "computed with the default recipe (the match flags below)",
    )
    p.add_argument(
        "--plot", help="also write a PNG of the (first) function on SRC and its transfer on TGT; needs jfmaps[viz]"
    )
    add_up_flag(p)
    add_record_flags(p.add_argument_group("transfer"), TransferConfig)
    add_points_flag(p)
    add_match_flags(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from jfmaps.cli.flags import record_from_args
    from jfmaps.data.formats import read_functions, read_p2p, save_functions
    from jfmaps.transfer.config import TransferConfig
    from jfmaps.transfer.meshes import transfer_meshes

    settings = record_from_args(args, TransferConfig)
    src, tgt, fpath, out = Path(args.src), Path(args.tgt), Path(args.function), Path(args.out)
    inputs = [src, tgt, fpath] + paths(args.p2p, args.weights)
    check_out(out, inputs)
    plot = check_plot(args.plot, inputs + [out])
    if out.suffix != ".npy":
        raise ValueError(f"--out {out}: the transferred functions are written as .npy; name it *.npy")
    config, weights = recipe(args)
    t0 = time.perf_counter()
    mesh1, mesh2 = load_shapes(args, src, tgt)
    f = read_functions(fpath)
    p2p = read_p2p(args.p2p, n2=mesh2.n_vertices, n1=mesh1.n_vertices) if args.p2p else None
    load_s = time.perf_counter() - t0
    res = transfer_meshes(
        mesh1,
        mesh2,
        f,
        settings,
        p2p_21=p2p,
        config=config,
        weights=weights,
        cache_dir=cache_dir(args),
        features=load_features(args, mesh1, mesh2),
    )
    save_functions(out, res.g)
    report = {
        "src": str(src),
        "tgt": str(tgt),
        "function": str(fpath),
        "out": str(out),
        **settings.to_flat(),
        "shape": list(res.g.shape),
        "map": "given" if p2p is not None else "computed",
        "load_s": load_s,
        **res.timings,
    }
    if plot is not None:
        from jfmaps.viz import plot_functions

        first = lambda a: a if a.ndim == 1 else a[:, 0]
        report["plot"] = str(
            plot_functions(
                [mesh1, mesh2],
                [first(np.asarray(f)), first(res.g)],
                plot,
                up=args.up,
                titles=["source", f"target ({settings.method} transfer)"],
                label="function (first column)",
            )
        )
    if args.json:
        print(json.dumps(report))
    else:
        q = 1 if res.g.ndim == 1 else res.g.shape[1]
        print(
            f"wrote {out}: {q} function(s) transferred to {mesh2.n_vertices} target vertices "
            f"({settings.method}, {settings.k2} x {settings.k1} map, {report['map']}) in "
            f"{load_s + res.timings['total_s']:.2f} s" + (f"; picture {plot}" if plot else "")
        )
    return 0
