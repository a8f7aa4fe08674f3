"""Pictures: render times of `jfmaps.viz` on a FAUST 5k pair and on the TOSCA
high-resolution cat pair (27,894 vertices, 55,712 faces per shape).

Usage: python bench/bench_viz.py [--repeats 3] [--out-dir /tmp/jfmaps_viz] [--json bench/results/viz.json]

For each pair, the median wall time (file written included) of:
- `plot_correspondence` (2 shapes x 2 views, painter's algorithm on a 2D PolyCollection);
- the same four panels drawn with mpl_toolkits.mplot3d's Poly3DCollection (the
  alternative, same face colours, no shading), as the baseline;
- `plot_error_map` (1 shape x 2 views and the error curve), errors given;
- `write_viewer` (the self-contained plotly HTML page, errors given) and the size of the
  file;
- the geodesic errors themselves (`geodesic_errors`, which `jfmaps eval` and `jfmaps view`
  also pay), for comparison.
The map pictured is `jfmaps.match`'s default recipe (the render times do not depend on the
map). Writes the table to ``--json`` (part ``pairs``) and prints it; the pictures stay in
``--out-dir``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from _common import add_json_flag, machine, median_time, print_part, write_parts

from jfmaps import geodesic_errors, load_shared_pair, match, viz

PAIRS = (("bench", "faust_5k", "tr_reg_080", "tr_reg_084"), ("bench", "tosca_hires", "cat0", "cat1"))


def mplot3d_correspondence(mesh1, mesh2, p2p_21, path: Path) -> None:
    """The four panels of `plot_correspondence` drawn by mplot3d (the baseline)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    colors1, colors2 = viz.correspondence_colors(mesh1, p2p_21)
    fig = Figure(figsize=(14.4, 3.9), dpi=100)
    FigureCanvasAgg(fig)
    for i, (mesh, rgb) in enumerate(((mesh1, colors1), (mesh1, colors1), (mesh2, colors2), (mesh2, colors2))):
        ax = fig.add_subplot(1, 4, i + 1, projection="3d")
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        ax.add_collection3d(Poly3DCollection(v[f], facecolors=rgb[f].mean(axis=1), linewidths=0))
        lo, hi = v.min(axis=0), v.max(axis=0)
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
        ax.set_box_aspect(hi - lo)
        ax.view_init(elev=10, azim=-60 + 180 * (i % 2))
        ax.set_axis_off()
    fig.savefig(path, format="png")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out-dir", default="/tmp/jfmaps_viz")
    add_json_flag(ap, "viz")
    args = ap.parse_args()
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    print(f"machine: {machine()}")
    rows = []
    for split, set_name, a, b in PAIRS:
        pair = load_shared_pair(split, set_name, a, b)
        m1, m2 = pair.mesh1, pair.mesh2
        p2p = np.asarray(match(m1, m2).p2p_21)
        t_geo, errs = median_time(lambda: geodesic_errors(m1, p2p, pair.gt), 1)
        tag = f"{set_name}_{a}_{b}"
        t_corr, _ = median_time(lambda: viz.plot_correspondence(m1, m2, p2p, out / f"{tag}_match.png"), args.repeats)
        t_base, _ = median_time(lambda: mplot3d_correspondence(m1, m2, p2p, out / f"{tag}_mplot3d.png"), args.repeats)
        t_err, _ = median_time(lambda: viz.plot_error_map(m1, errs, pair.gt, out / f"{tag}_errors.png"), args.repeats)
        html = out / f"{tag}.html"
        t0 = time.perf_counter()
        viz.write_viewer(m1, m2, p2p, html, gt=pair.gt, errors=errs.direct)
        t_html = time.perf_counter() - t0
        rows.append(
            {
                "pair": f"{set_name} {a}-{b}",
                "n1": m1.n_vertices,
                "n2": m2.n_vertices,
                "faces": m1.n_faces,
                "plot_correspondence_s": t_corr,
                "mplot3d_s": t_base,
                "plot_error_map_s": t_err,
                "write_viewer_s": t_html,
                "html_mb": html.stat().st_size / 1e6,
                "geodesic_errors_s": t_geo,
            }
        )
        print(f"  {set_name} {a}-{b} done", flush=True)
    print_part("viz", "pairs", rows)
    write_parts(args.json, {"pairs": {"rows": rows}}, units="seconds (median wall, file written), MB")


if __name__ == "__main__":
    main()
