"""pyfmaps 1.3.1's documented recipe (its README's quickstart: WKS, descriptor
commutativity and orientation), with ZoomOut 30 -> 100 as jfmaps' default, in a module
that imports neither jax nor jfmaps, so that a fresh process can run pyfmaps alone:

    python bench/pyfmaps_recipe.py SRC.off TGT.off OUT.txt

reads both meshes with pyfmaps' own loader (scaled to unit area by pyfmaps), runs the
recipe and writes the point map as `jfmaps match --out` does (line i: the SRC vertex of
TGT vertex i). `bench/_common.py` runs the same recipe on meshes in memory.
"""

from __future__ import annotations

import sys

PYFMAPS_PREPROCESS = dict(descr_type="WKS", subsample_step=2)
PYFMAPS_FIT = dict(K=(30, 30), w_descr=1.0, w_lap=1e-1, w_dcomm=1.0, w_orient=1.0)
# pyfmaps' point clouds have no gradients ("this mesh has no faces"): no orientation term
PYFMAPS_CLOUD_FIT = {**PYFMAPS_FIT, "w_orient": 0.0}


def run_recipe(model, preprocess=None, fit=None):
    """``model.preprocess(**preprocess)``, ``model.fit(**fit)`` (default: the documented
    recipe), ZoomOut 30 -> 100 (nit=14, step=5) and the point map p2p_21 (n2,)."""
    model.preprocess(**(PYFMAPS_PREPROCESS if preprocess is None else preprocess))
    model.fit(**(PYFMAPS_FIT if fit is None else fit))
    C = model.zoomout_refine(nit=14, step=5)
    return model.get_p2p(FM=C)


def main(argv: list[str]) -> int:
    import numpy as np
    import pyFM.functional
    import pyFM.mesh

    src, tgt, out = argv
    meshes = (pyFM.mesh.TriMesh(path, area_normalize=True) for path in (src, tgt))
    p2p_21 = run_recipe(pyFM.functional.FunctionalMapping(*meshes))
    np.savetxt(out, np.asarray(p2p_21, dtype=np.int64), fmt="%d")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
