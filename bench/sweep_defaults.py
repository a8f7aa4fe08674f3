"""The sweep behind the defaults of `jfmaps match` (solver, weights, orientation).

Usage: python bench/sweep_defaults.py

Five bench pairs (FAUST 5k 086-089 and 080-084, TOSCA 5k cat0-cat1, dog0-dog1,
horse0-horse5), all other settings at their defaults; prints the direct / symmetry-aware
mean geodesic error of each pair and the mean direct error over the five.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from _common import shared_root

from jfmaps import geodesic_errors, load_shared_pair, match

PAIRS = [
    ("faust_5k", "tr_reg_086", "tr_reg_089"),
    ("faust_5k", "tr_reg_080", "tr_reg_084"),
    ("tosca_5k", "cat0", "cat1"),
    ("tosca_5k", "dog0", "dog1"),
    ("tosca_5k", "horse0", "horse5"),
]


def configs():
    for k in (30, 50):
        yield dict(k=k, solver="std", orient="none")
        for wc in (1e-2, 1e-1, 1.0, 10.0):
            yield dict(k=k, solver="comm", orient="none", w_comm=wc)
        for wc, wo in ((1e-1, 1e-2), (1e-1, 1e-1), (1.0, 1e-3), (1.0, 3e-3), (1.0, 1e-2), (1.0, 3e-2)):
            yield dict(k=k, solver="comm", orient="preserve", w_comm=wc, w_orient=wo)


def main():
    root = shared_root()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pairs = [load_shared_pair("bench", *p, root=root) for p in PAIRS]
    print("| settings | " + " | ".join(f"{a}-{b}" for _, a, b in PAIRS) + " | mean direct | s |")
    print("|---|" + "---|" * (len(PAIRS) + 2))
    for cfg in configs():
        t0 = time.perf_counter()
        errs = []
        for pair in pairs:
            res = match(pair.mesh1, pair.mesh2, **cfg)
            e = geodesic_errors(pair.mesh1, res.p2p_21, pair.gt)
            errs.append((e.mean, e.mean_sym))
        errs = np.array(errs)
        cells = " | ".join(f"{a:.3f} / {b:.3f}" for a, b in errs)
        print(f"| {cfg} | {cells} | {errs[:, 0].mean():.4f} | {time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
