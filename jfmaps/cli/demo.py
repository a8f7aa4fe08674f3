"""``jfmaps demo``: match the embedded TOSCA wolf pair, report its geodesic error and write
the point map and, where matplotlib is installed, a picture of the match; host-only.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from jfmaps.cli.common import add_match_flags, eval_report, print_eval, run_match, warn


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("demo", help="match the embedded TOSCA wolf pair and report the error")
    p.add_argument("--out", default="demo_map.txt")
    p.add_argument("--no-plot", action="store_true", help="do not write demo_match.png beside the map")
    add_match_flags(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from jfmaps.data.shared import load_sample_pair

    t0 = time.perf_counter()
    pair = load_sample_pair()
    load_s = time.perf_counter() - t0
    out = Path(args.out)
    report: dict[str, Any] = {"pair": pair.name}
    res = run_match(pair.mesh1, pair.mesh2, args, load_s, out, report)
    t0 = time.perf_counter()
    report["eval"] = eval_report(pair.mesh1, res.p2p_21, pair.gt, False)
    report["eval_s"] = time.perf_counter() - t0
    if not args.no_plot:
        report["plot"] = _picture(pair, res.p2p_21, out.with_name("demo_match.png"))
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"{pair.name}: {report['n_tgt']} -> {report['n_src']} vertices, "
            f"k={report['settings']['k']}, {report['settings']['descriptor']} descriptors"
        )
        print_eval(report["eval"])
        print(
            f"matched in {report['total_s']:.2f} s; point map written to {out}"
            + (f", picture to {report['plot']}" if report.get("plot") else "")
        )
    return 0


def _picture(pair, p2p_21, path: Path) -> str | None:
    """The demo's correspondence picture; without matplotlib, one warning line and None
    (the first README command installs jfmaps without the viz extra)."""
    from jfmaps.viz import VizDependencyError, plot_correspondence

    try:
        return str(plot_correspondence(pair.mesh1, pair.mesh2, p2p_21, path))
    except VizDependencyError as exc:
        warn(f"no picture: {exc}")
        return None
