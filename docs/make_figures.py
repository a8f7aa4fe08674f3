"""The pictures of the documentation page "Functional maps in pictures"
(``docs/pages/pictures.md``), drawn with jfmaps' own `jfmaps.viz` on the embedded TOSCA wolf
pair (`jfmaps.load_sample_pair`). Run once after a change that alters them, and commit the
PNG files it writes to ``docs/pages/pictures/``:

    .venv/bin/python docs/make_figures.py

(needs the ``viz`` extra; about a minute on a laptop CPU, most of it the two matches).
"""

from __future__ import annotations

from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # host numerics are float64; keep them so

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jfmaps  # noqa: E402
from jfmaps import viz  # noqa: E402

OUT = Path(__file__).resolve().parent / "pages" / "pictures"
VIEW = ((-30.0, 10.0),)  # one view per shape keeps the pictures small
K, K_FINAL = 30, 100


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    pair = jfmaps.load_sample_pair()
    mesh1, mesh2 = pair.mesh1, pair.mesh2
    unit1, unit2 = (jfmaps.normalize_mesh(m, center=False) for m in (mesh1, mesh2))
    basis1, basis2 = jfmaps.compute_basis(unit1, K_FINAL), jfmaps.compute_basis(unit2, K_FINAL)

    # the basis: the first non-constant eigenfunctions on both shapes
    shown = (1, 3)
    phi = [np.asarray(b.evecs[:, i]) for i in shown for b in (basis1, basis2)]
    top = max(np.abs(f).max() for f in phi)
    viz.plot_functions(
        [unit1, unit2] * len(shown),
        phi,
        OUT / "basis.png",
        titles=[f"phi_{i} on {s}" for i in shown for s in ("wolf0", "wolf1")],
        cmap="RdBu_r",
        vmin=-top,
        vmax=top,
        views=VIEW,
    )

    # descriptors: two wave kernel signatures, the same functions on both shapes
    d1, d2 = (np.asarray(jfmaps.compute_descriptors(b, "wks", 100, subsample=5)) for b in (basis1, basis2))
    cols = (0, d1.shape[1] // 2)
    viz.plot_functions(
        [unit1, unit2] * len(cols),
        [d[:, i] for i in cols for d in (d1, d2)],
        OUT / "descriptors.png",
        titles=[f"WKS {i} on {s}" for i in cols for s in ("wolf0", "wolf1")],
        label="WKS (normalised)",
        views=VIEW,
    )

    # two maps: the classical energy at k = 30, and the default recipe
    classical = jfmaps.match(mesh1, mesh2, k=K, solver="std", orient="none", refine="none")
    default = jfmaps.match(mesh1, mesh2)
    errors = {
        name: jfmaps.geodesic_errors(mesh1, r.p2p_21, pair.gt)
        for name, r in (("classical", classical), ("default", default))
    }

    # the functional maps as matrices, beside the map of the true correspondence
    true_C = np.asarray(jfmaps.p2p_to_fmap(np.arange(mesh2.n_vertices), default.basis1, default.basis2, K, K))
    mats = {
        "true map (identity), k = 30": true_C,
        "classical energy, k = 30": np.asarray(classical.C_12)[:K, :K],
        "default recipe, first 30 x 30": np.asarray(default.C_12)[:K, :K],
    }
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.9), dpi=100)
    for ax, (title, C) in zip(axes, mats.items()):
        im = ax.imshow(C, cmap="RdBu_r", vmin=-1, vmax=1)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("basis function on wolf0 (k1)")
    axes[0].set_ylabel("basis function on wolf1 (k2)")
    fig.colorbar(im, ax=axes, shrink=0.8, label="C_12 entry")
    fig.savefig(OUT / "fmap.png", bbox_inches="tight")
    plt.close(fig)

    # the point maps by colour transfer
    for name, res in (("classical", classical), ("default", default)):
        viz.plot_correspondence(
            mesh1,
            mesh2,
            res.p2p_21,
            OUT / f"p2p_{name}.png",
            titles=("wolf0 (source)", f"wolf1, colours pulled through the {name} map"),
            views=VIEW,
        )

    # the errors against the ground truth
    viz.plot_error_map(mesh1, errors["classical"], pair.gt, OUT / "errors_classical.png", views=VIEW)
    viz.plot_error_map(mesh1, errors["default"], pair.gt, OUT / "errors_default.png", views=VIEW)
    viz.plot_error_curves(
        {
            f"classical energy, k = {K}": errors["classical"].direct,
            f"default recipe, ZoomOut to {K_FINAL}": errors["default"].direct,
        },
        OUT / "curves.png",
    )
    for name, e in errors.items():
        print(f"{name}: mean {e.mean:.4f}, symmetry-aware {e.mean_sym:.4f}, flipped {e.flipped}")
    print("wrote", ", ".join(sorted(p.name for p in OUT.glob("*.png"))))


if __name__ == "__main__":
    main()
