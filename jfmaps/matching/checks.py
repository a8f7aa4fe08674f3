"""The one check of a match's outputs on the host: the solver converged and the maps are
finite. `jfmaps.match`, `jfmaps.evaluate.dataset` and every other caller of the device
program read its outputs through `check_match`."""

from __future__ import annotations

import numpy as np


def check_match(converged, residual, iterations, *maps, pair: str | None = None) -> None:
    """Raise `RuntimeError` when the map solver did not converge or a map has non-finite
    entries (NaN or inf never flows silently into a result).

    Args:
        converged, residual, iterations: the chosen fit's `jfmaps.fmap.SolveInfo` fields
            (scalars; arrays are reduced: all converged, largest residual and count).
        *maps: arrays that must be finite (the fitted and refined maps).
        pair: the pair's name, for the message (None: a single match).

    Raises:
        RuntimeError: naming the pair, the residual and the remedy.

    Example:
        >>> check_match(True, 1e-12, 3, np.eye(2))
        >>> check_match(False, 1e-2, 500, pair="faust:a-b")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        RuntimeError: faust:a-b: the map solver did not converge (relative residual 1.00e-02 ...
    """
    where = f"{pair}: " if pair else ""
    if not bool(np.all(np.asarray(converged))):  # (NumPy's reductions of a jax.Array compile programs)
        raise RuntimeError(
            f"{where}the map solver did not converge (relative residual {float(np.max(residual)):.2e} "
            f"after {int(np.max(iterations))} iterations); lower k or the weights' spread"
        )
    for a in maps:
        if not np.isfinite(np.asarray(a)).all():
            raise RuntimeError(f"{where}the functional map has non-finite entries; check the meshes and settings")
