"""Function transfer between two meshes as one call: bases, the map, the transfer
(used by ``jfmaps transfer`` and the notebooks; host preparation, device transfer).

Shape 1 is the source (where the functions live), shape 2 the target.
"""

from __future__ import annotations

import dataclasses
import os
import time

import jax
import numpy as np

from jfmaps.fmap import FmapWeights
from jfmaps.matching.api import match
from jfmaps.matching.config import MatchConfig
from jfmaps.matching.convert import p2p_to_fmap
from jfmaps.matching.shape import plan_pair, shape_basis
from jfmaps.mesh.record import Mesh, normalize_mesh
from jfmaps.spectral.basis import Basis, truncate
from jfmaps.transfer import transfer
from jfmaps.transfer.config import TransferConfig


@dataclasses.dataclass(frozen=True)
class TransferResult:
    """Output of `transfer_meshes`.

    Attributes:
        g: (n2,) or (n2, q) transferred functions, in the order of f's columns.
        C_12: (k2, k1) the functional map used.
        p2p_21: (n2,) the point map it was built from.
        basis1, basis2: the bases (of the unit-area meshes).
        timings: wall times in seconds: basis_s, map_s, transfer_s, total_s.
    """

    g: np.ndarray
    C_12: np.ndarray
    p2p_21: np.ndarray
    basis1: Basis
    basis2: Basis
    timings: dict


def check_functions(f, n1: int, what: str = "the function") -> np.ndarray:
    """Validated float64 functions, (n1,) or (n1, q); ValueError naming the problem."""
    arr = np.asarray(f)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise ValueError(f"{what} must be numeric, got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise ValueError(f"{what} must be real, got dtype {arr.dtype}")
    if arr.ndim not in (1, 2) or arr.shape[0] != n1 or arr.size == 0:
        raise ValueError(
            f"{what} must have shape ({n1},) or ({n1}, q) for a source mesh of {n1} vertices, got {arr.shape}"
        )
    arr = arr.astype(np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{what} has non-finite values (first at vertex {row}); replace them")
    return arr


def transfer_meshes(
    mesh1: Mesh,
    mesh2: Mesh,
    f,
    settings: TransferConfig | None = None,
    *,
    p2p_21=None,
    config: MatchConfig | None = None,
    weights: FmapWeights | None = None,
    cache_dir: str | os.PathLike | None = None,
    features=None,
    **flat,
) -> TransferResult:
    """Transfer functions from mesh1 to mesh2.

    The meshes are scaled to unit area, their bases computed (cached when ``cache_dir`` is
    given); the (k2, k1) functional map is ``Phi2^+ Pi_21 Phi1`` of the point map
    ``p2p_21`` (given, or computed by `jfmaps.match` with ``config`` and ``weights``, the default
    recipe when None); then `jfmaps.transfer.transfer`.

    Args:
        mesh1, mesh2: source and target meshes.
        f: (n1,) or (n1, q) functions on mesh1.
        settings: a `TransferConfig` (default: the defaults).
        p2p_21: optional (n2,) int point map, target vertex -> source vertex.
        config, weights: the matching recipe: its basis settings (mass, triangulation,
            path) make both bases; with ``p2p_21`` None it also computes the point map.
        cache_dir: basis cache folder (None: no cache).
        features: a learned-descriptor model for the point map (`jfmaps.match`).
        **flat: `TransferConfig` settings replaced by name (``method``, ``k1``, ``k2``,
            ``approach``, ``cut``, ``eps``, ``gamma``, ``steps``, ``seed``, ``robust``).

    Returns:
        `TransferResult`.

    Raises:
        ValueError: bad functions, point map, settings or sizes.

    Example:
        >>> res = transfer_meshes(pair.mesh1, pair.mesh2, pair.mesh1.vertices, method="mlp")  # doctest: +SKIP
        >>> res.g.shape  # doctest: +SKIP
        (4344, 3)
    """
    settings = (settings or TransferConfig()).replace(**flat)
    k1, k2 = settings.k1, settings.k2
    t_start = time.perf_counter()
    n1, n2 = mesh1.n_vertices, mesh2.n_vertices
    f = check_functions(f, n1)
    if max(k1, k2) > min(n1, n2):
        raise ValueError(
            f"k1={k1} and k2={k2} need that many eigenpairs but a mesh has only {min(n1, n2)} "
            f"vertices; lower them to at most {min(n1, n2)}"
        )
    if p2p_21 is not None:
        p2p_21 = np.asarray(p2p_21)
        if p2p_21.shape != (n2,) or not np.issubdtype(p2p_21.dtype, np.integer):
            raise ValueError(
                f"the point map must be ({n2},) integers, one per target vertex, got "
                f"shape {p2p_21.shape} and dtype {p2p_21.dtype}"
            )
        if p2p_21.min() < 0 or p2p_21.max() >= n1:
            raise ValueError(f"the point map refers to source vertex {int(p2p_21.max())} outside [0, {n1})")
    timings = {}
    t0 = time.perf_counter()
    bases: list[Basis | None] = [None, None]
    if p2p_21 is None:
        res = match(mesh1, mesh2, config, weights, cache_dir=cache_dir, features=features)
        p2p_21 = res.p2p_21
        timings["match_s"] = res.timings["total_s"]
        bases = [res.basis1, res.basis2]  # of the same unit-area meshes
    # the bases under the recipe's settings on the pair's path, as `jfmaps.match` makes them
    cfg, plan = plan_pair(config or MatchConfig(), n1, n2)
    basis1, basis2 = (
        truncate(b, k)
        if b is not None and b.k >= k
        else shape_basis(normalize_mesh(m, center=False), k, cfg, plan.method, cache_dir)
        for b, m, k in zip(bases, (mesh1, mesh2), (k1, k2))
    )
    timings["basis_s"] = time.perf_counter() - t0 - timings.get("match_s", 0.0)
    t0 = time.perf_counter()
    C_12 = p2p_to_fmap(jax.device_put(p2p_21), basis1, basis2, k1, k2)
    opts = {n: v for n, v in settings.to_flat().items() if n not in ("method", "k1", "k2")}
    g = np.asarray(transfer(C_12, basis1, basis2, jax.device_put(f), settings.method, **opts))
    timings["transfer_s"] = time.perf_counter() - t0
    if not np.isfinite(g).all():
        raise RuntimeError("the transferred functions have non-finite values; check the meshes")
    timings["total_s"] = time.perf_counter() - t_start
    return TransferResult(
        g=g, C_12=np.asarray(C_12), p2p_21=np.asarray(p2p_21), basis1=basis1, basis2=basis2, timings=timings
    )
