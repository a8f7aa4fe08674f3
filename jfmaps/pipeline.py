"""Matching recipes as functions: basis -> descriptors -> fit -> point map.

`match` is what the CLI, batch evaluation and notebooks call; every stage is also a
public function of its own module. Shape 1 is the source, shape 2 the target; the result
``p2p_21`` gives for each target vertex its source vertex.
"""

from __future__ import annotations

import dataclasses
import os
import time
from functools import partial
from typing import Literal, get_args

import jax
import jax.numpy as jnp
import numpy as np

from .basis import compute_basis
from .convert import fmap_to_p2p
from .descriptors import DescriptorKind, compute_descriptors
from .fmap import (
    FaceGeometry,
    FmapProblem,
    FmapWeights,
    MaskKind,
    SolveInfo,
    compress_descriptor_pairs,
    laplacian_mask,
    multiplication_operators,
    orientation_operators,
    solve_fmap,
    solve_standard,
)
from .geometry import compute_face_geometry
from .laplacian import MassType, TriangulationKind
from .mesh import Mesh, normalize_mesh
from .refine import icp_refine, zoomout_refine
from .sampling import farthest_point_sampling
from .select import orientation_score, select_candidate, spectral_defect
from .spectral import Basis, project, truncate

__all__ = [
    "MatchSettings",
    "MatchResult",
    "DEFAULT_CANDIDATES",
    "match",
    "fit_fmap",
    "build_problem",
    "constant_column",
    "OrientKind",
    "RefineKind",
    "SolverKind",
    "PrecisionKind",
]

RefineKind = Literal["none", "icp", "zoomout"]
SolverKind = Literal["std", "comm"]
OrientKind = Literal["none", "preserve", "reverse"]
PrecisionKind = Literal["float32", "float64"]

FULL_ZOOMOUT_MAX_VERTICES = 15_000  # above this, the default ZoomOut runs on samples
FAST_ZOOMOUT_SAMPLES = 2_000
COMPRESS_MIN_DESCRIPTORS = 32  # the default compression of descriptor pairs starts here
# further (w_comm, w_orient) of the default recipe (solver "comm"); chosen on all bench
# sets (README, "Defaults of jfmaps match and why")
DEFAULT_CANDIDATES = ((0.1, 1e-3),)


@dataclasses.dataclass(frozen=True)
class MatchSettings:
    """Settings of the matching recipe (all static: they fix shapes or branches).

    Attributes:
        k: basis size of the functional map (k1 = k2 = k).
        k_descr: eigenpairs used to compute descriptors (>= k is typical).
        descriptor: ``"wks"`` or ``"hks"``.
        n_descr: automatic descriptor scales before subsampling.
        subsample: keep every ``subsample``-th scale.
        solver: ``"comm"`` (the full energy of thesis ch. 2: descriptor preservation,
            Laplacian and descriptor commutativity, optional orientation; exact solve by
            `solve_fmap`) or ``"std"`` (the classical energy, exact row solves).
        orient: orientation term of Ren et al. 2018 (``"comm"`` only): ``"none"``,
            ``"preserve"`` or ``"reverse"`` (for mirrored shapes).
        mask: Laplacian mask, ``"standard"`` or ``"resolvent"``.
        w_desc, w_lap, w_comm, w_orient: weights of descriptor preservation, Laplacian
            commutativity, descriptor commutativity and orientation (meshes are scaled to
            unit area first, so these are scale-free).
        refine: ``"none"``, ``"icp"`` (`jfmaps.refine.icp_refine`, ``icp_iters``
            iterations at size k) or ``"zoomout"`` (`jfmaps.refine.zoomout_refine` from k
            to ``k_final`` by ``zoomout_step``; the point map is then taken at k_final).
        icp_iters: ICP iterations.
        k_final, zoomout_step: ZoomOut's final size and step.
        zoomout_subsample: 0 (exact ZoomOut on all vertices), the number of farthest
            point samples per shape for the fast variant (the final point map is still
            computed on all vertices), or None (default): all vertices when both meshes
            have at most `FULL_ZOOMOUT_MAX_VERTICES`, else `FAST_ZOOMOUT_SAMPLES` samples
            (measured on the 27,894-vertex TOSCA cat: the same error in 1/18 of the time; the
            exact searches cost n1 n2 k per step).
        fix_constant: fix ``C e_1`` to the value every point map gives (constants to
            constants), as the thesis' theorem 2.4.2 assumes.
        adjoint: use the adjoint conversion to a point map.
        mass: lumped mass, ``"barycentric"`` or ``"voronoi"``.
        triangulation: Laplacian on the mesh's triangles (``"mesh"``), on its intrinsic
            Delaunay triangulation (``"intrinsic_delaunay"``, for obtuse or sliver
            triangles) or on the intrinsic Delaunay triangulation of its tufted cover
            (``"tufted"``, Sharp & Crane 2020: the same, and non-manifold edges are
            accepted; `jfmaps.laplacian`).
        search: precision of the nearest-neighbour searches that make point maps (inside
            ZoomOut and the final map): ``"float32"`` (default; twice the speed on a CPU,
            same errors on the bench, near-ties may resolve differently) or ``"float64"``.
        compress: build the commutativity and orientation operators from the descriptor
            pairs' numerically nonzero combinations (`jfmaps.fmap.compress_descriptor_pairs`:
            the same energy, 24 instead of 100 operators for 100 WKS on FAUST): True,
            False (needed for per-descriptor weights) or None (default): on from
            `COMPRESS_MIN_DESCRIPTORS` descriptors (below it the rank is close to their
            number in float64, and the skipping costs compile time: 0.4 s at 20 WKS).
        candidates: further ``(w_comm, w_orient)`` pairs: the map is also fitted and
            refined with each (one vmapped solve and refinement), and the candidate with
            the best ground-truth-free scores is kept (`jfmaps.select.select_candidate`:
            the smallest spectral defect among those the orientation score does not call
            left-right swapped). ``()``: only ``(w_comm, w_orient)``. None (default):
            `DEFAULT_CANDIDATES` for ``solver="comm"``, ``()`` for ``"std"``.
    """

    k: int = 30
    k_descr: int = 100
    descriptor: DescriptorKind = "wks"
    n_descr: int = 100
    subsample: int = 5
    solver: SolverKind = "comm"
    orient: OrientKind = "preserve"
    mask: MaskKind = "standard"
    w_desc: float = 1.0
    w_lap: float = 1e-3
    w_comm: float = 1.0
    w_orient: float = 1e-3
    refine: RefineKind = "zoomout"
    icp_iters: int = 10
    k_final: int = 100
    zoomout_step: int = 5
    zoomout_subsample: int | None = None
    fix_constant: bool = True
    adjoint: bool = False
    mass: MassType = "barycentric"
    triangulation: TriangulationKind = "mesh"
    search: PrecisionKind = "float32"
    compress: bool | None = None
    candidates: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self):
        sub = self.zoomout_subsample
        if sub is not None and (not isinstance(sub, int) or isinstance(sub, bool) or sub < 0):
            raise ValueError(f"zoomout_subsample must be None or an integer >= 0, got {sub!r}")
        for name in ("k", "k_descr", "n_descr", "subsample", "icp_iters", "k_final", "zoomout_step"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        choices = {"descriptor": DescriptorKind, "solver": SolverKind, "orient": OrientKind,
                   "mask": MaskKind, "refine": RefineKind, "mass": MassType,
                   "search": PrecisionKind, "triangulation": TriangulationKind}
        for name, kind in choices.items():
            if getattr(self, name) not in get_args(kind):
                raise ValueError(f"{name} must be one of {get_args(kind)}, got {getattr(self, name)!r}")
        if self.orient != "none" and self.solver != "comm":
            raise ValueError("the orientation term needs solver='comm'")
        if self.refine == "zoomout" and self.k_final <= self.k:
            raise ValueError(f"k_final ({self.k_final}) must exceed k ({self.k}) for ZoomOut")
        weights = {n: getattr(self, n) for n in ("w_desc", "w_lap", "w_comm", "w_orient")}
        if not all(w >= 0 for w in weights.values()) or self.w_desc + self.w_lap + self.w_comm <= 0:
            raise ValueError(f"weights must be non-negative and not all zero, got {weights}")
        cands = self.candidates
        if cands is not None:
            ok = isinstance(cands, tuple) and all(
                isinstance(c, tuple) and len(c) == 2 and all(isinstance(w, (int, float)) and w >= 0 for w in c)
                for c in cands)
            if not ok:
                raise ValueError(
                    f"candidates must be a tuple of (w_comm, w_orient) pairs of non-negative numbers, "
                    f"got {cands!r}")
            if cands and self.solver != "comm":
                raise ValueError("candidate weights need solver='comm'; use candidates=() with 'std'")

    @property
    def weight_candidates(self) -> tuple[tuple[float, float], ...]:
        """All ``(w_comm, w_orient)`` pairs the recipe fits: the settings' own first."""
        extra = self.candidates
        if extra is None:
            extra = DEFAULT_CANDIDATES if self.solver == "comm" else ()
        return ((self.w_comm, self.w_orient),) + tuple(extra)


@dataclasses.dataclass(frozen=True)
class MatchResult:
    """Output of `match`.

    Attributes:
        p2p_21: (n2,) int point map, target vertex -> source vertex.
        C_12: (k, k) functional map ((k_final, k_final) after ZoomOut).
        info: `SolveInfo` of the solver (None for ``solver="std"``, which is direct).
        basis1, basis2: the bases used (of the unit-area meshes), size
            max(k, k_descr, k_final if ZoomOut).
        timings: wall times in seconds per stage: basis_s, descr_s, fit_s, refine_s,
            p2p_s, total_s (compilation included on a first call).
        settings: the `MatchSettings` used.
        selection: with several weight candidates, ``{"weights": [(w_comm, w_orient),
            ...], "orientation": [...], "defect": [...], "chosen": i, "C_12": (c, k, k)}``
            (the scores of `jfmaps.select` and the refined map of each candidate); None
            with one.
    """

    p2p_21: np.ndarray
    C_12: np.ndarray
    info: SolveInfo | None
    basis1: Basis
    basis2: Basis
    timings: dict
    settings: MatchSettings
    selection: dict | None = None


def _check_landmarks(landmarks, n1: int, n2: int) -> np.ndarray | None:
    """Validated (L, 2) landmark array, or None."""
    if landmarks is None:
        return None
    lm = np.asarray(landmarks)
    if lm.ndim != 2 or lm.shape[1] != 2 or lm.shape[0] == 0 or not np.issubdtype(lm.dtype, np.integer):
        raise ValueError(
            f"landmarks must be an (L, 2) integer array of (source, target) vertices, got "
            f"shape {lm.shape} and dtype {lm.dtype}"
        )
    for col, n, side in ((0, n1, "source"), (1, n2, "target")):
        bad = (lm[:, col] < 0) | (lm[:, col] >= n)
        if bad.any():
            raise ValueError(
                f"landmark {int(np.flatnonzero(bad)[0])}: {side} vertex {int(lm[bad, col][0])} is "
                f"outside [0, {n})"
            )
    return lm.astype(np.int64)


def _zoomout_samples(zoomout_subsample: int | None, n1: int, n2: int) -> int:
    """Samples per shape for ZoomOut (0: all vertices); None picks by size (MatchSettings)."""
    if zoomout_subsample is not None:
        return zoomout_subsample
    return 0 if max(n1, n2) <= FULL_ZOOMOUT_MAX_VERTICES else FAST_ZOOMOUT_SAMPLES


def _check_finite(what: str, *arrays) -> None:
    """Stage-boundary guard: NaN or inf never flows silently into a result."""
    for a in arrays:
        if not np.isfinite(np.asarray(a)).all():
            raise RuntimeError(f"{what} have non-finite entries; check the meshes and settings")


def _to_device(tree):
    """Host arrays to device arrays (`jax.device_put`: unlike `jnp.asarray`, it compiles
    no copy program per shape)."""
    return jax.tree_util.tree_map(jax.device_put, tree)


def build_problem(
    basis1: Basis,
    basis2: Basis,
    descr1: jax.Array,
    descr2: jax.Array,
    settings: MatchSettings,
    geom1: FaceGeometry | None = None,
    geom2: FaceGeometry | None = None,
) -> FmapProblem:
    """The `FmapProblem` of a pair at size ``settings.k``: projected descriptors, mask,
    multiplication operators, orientation operators (when ``settings.orient`` is not
    "none"; needs the face geometries) and the fixed constant column."""
    b1, b2 = truncate(basis1, settings.k), truncate(basis2, settings.k)
    dtype = b1.evecs.dtype
    compress = settings.compress
    if compress is None:
        compress = descr1.shape[1] >= COMPRESS_MIN_DESCRIPTORS
    if compress:
        f1, f2, n_active = compress_descriptor_pairs(descr1, b1.mass, descr2, b2.mass)
    else:
        f1, f2, n_active = descr1, descr2, None
    if settings.orient != "none":
        if geom1 is None or geom2 is None:
            raise ValueError("the orientation term needs the face geometry of both shapes")
        O1 = orientation_operators(geom1, b1, f1, n_active=n_active)
        O2 = orientation_operators(geom2, b2, f2, reversing=settings.orient == "reverse", n_active=n_active)
    else:
        O1 = jnp.zeros((0, settings.k, settings.k), dtype)
        O2 = jnp.zeros((0, settings.k, settings.k), dtype)
    return FmapProblem(
        F=project(b1, descr1),
        G=project(b2, descr2),
        mask=laplacian_mask(b1.evals, b2.evals, settings.mask),
        X=multiplication_operators(b1, f1, n_active),
        Y=multiplication_operators(b2, f2, n_active),
        O1=O1,
        O2=O2,
        c0=constant_column(b1, b2) if settings.fix_constant else None,
        n_active=n_active,
    )


@partial(jax.jit, static_argnames=("settings",))
def fit_fmap(
    basis1: Basis,
    basis2: Basis,
    descr1: jax.Array,
    descr2: jax.Array,
    settings: MatchSettings,
    geom1: FaceGeometry | None = None,
    geom2: FaceGeometry | None = None,
) -> tuple[jax.Array, SolveInfo | None]:
    """Functional map C_12 (k, k) from descriptors (n1, p), (n2, p) with the settings'
    solver, mask and weights; the bases are truncated to ``settings.k``.

    Returns:
        C_12 and the solver's `SolveInfo` (None for the direct ``"std"`` solver).
        One compiled program per settings and shapes (operators, solve and all).
    """
    problem = build_problem(basis1, basis2, descr1, descr2, settings, geom1, geom2)
    if settings.solver == "std":
        # under jit the unused operators of the problem are never computed
        C_12 = solve_standard(
            problem.F, problem.G, problem.mask, settings.w_desc, settings.w_lap, problem.c0
        )
        return C_12, None
    weights = FmapWeights(
        desc=settings.w_desc, lap=settings.w_lap, comm=settings.w_comm, orient=settings.w_orient
    )
    return solve_fmap(problem, weights)


def constant_column(basis1: Basis, basis2: Basis) -> jax.Array:
    """``C_12 e_1`` of any map that comes from a point map, (k2,): constants go to
    constants, ``sqrt(area_2 / area_1) e_1`` (signs of the constant eigenvectors included)."""
    sign = jnp.sign(basis1.evecs[0, 0] * basis2.evecs[0, 0])
    ratio = jnp.sqrt(jnp.sum(basis2.mass) / jnp.sum(basis1.mass))
    return jnp.zeros(basis2.evecs.shape[1], basis2.evecs.dtype).at[0].set(sign * ratio)


@partial(jax.jit, static_argnames=("settings",))
def _descriptors_stage(basis: Basis, landmarks: jax.Array | None, settings: MatchSettings) -> jax.Array:
    return compute_descriptors(
        basis, settings.descriptor, settings.n_descr, subsample=settings.subsample, landmarks=landmarks
    )


@partial(jax.jit, static_argnames=("settings",))
def _refine_stage(C_12, basis1: Basis, basis2: Basis, sub1, sub2, settings: MatchSettings) -> jax.Array:
    """The settings' refinement of C_12 (k, k): none, ICP at k, or ZoomOut to k_final."""
    nn_dtype = jnp.dtype(settings.search)
    if settings.refine == "icp":
        b1, b2 = truncate(basis1, settings.k), truncate(basis2, settings.k)
        return icp_refine(C_12, b1, b2, n_iter=settings.icp_iters, adjoint=settings.adjoint, nn_dtype=nn_dtype)
    if settings.refine == "zoomout":
        b1, b2 = truncate(basis1, settings.k_final), truncate(basis2, settings.k_final)
        return zoomout_refine(C_12, b1, b2, k_final=settings.k_final, step=settings.zoomout_step,
                              adjoint=settings.adjoint, nn_dtype=nn_dtype, sub1=sub1, sub2=sub2)
    return C_12


@partial(jax.jit, static_argnames=("settings",))
def _fit_candidates(basis1, basis2, descr1, descr2, comm, orient, settings: MatchSettings, geom1, geom2):
    """C_12 (c, k, k) for each candidate weight pair (comm, orient: (c,)), one problem
    and a vmapped solve; also the problem's orientation operators (for the scores)."""
    problem = build_problem(basis1, basis2, descr1, descr2, settings, geom1, geom2)

    def solve(wc, wo):
        return solve_fmap(problem, FmapWeights(desc=settings.w_desc, lap=settings.w_lap, comm=wc, orient=wo))

    C, info = jax.vmap(solve)(comm, orient)
    return C, info, problem.O1, problem.O2


@partial(jax.jit, static_argnames=("settings",))
def _select_stage(C_12, basis1: Basis, basis2: Basis, sub1, sub2, O1, O2, settings: MatchSettings):
    """Refine each candidate C_12 (c, k, k), score it (`jfmaps.select`) and pick one.

    Returns:
        the refined candidates, their orientation scores (c,), spectral defects (c,) and
        the chosen index."""
    refined = jax.vmap(lambda C: _refine_stage(C, basis1, basis2, sub1, sub2, settings))(C_12)
    k = refined.shape[-1]
    orient = jax.vmap(lambda C: orientation_score(C, O1, O2))(refined)
    defect = jax.vmap(lambda C: spectral_defect(C, basis1.evals[:k], basis2.evals[:k]))(refined)
    return refined, orient, defect, select_candidate(orient, defect)


@partial(jax.jit, static_argnames=("settings",))
def _p2p_stage(C_12, basis1: Basis, basis2: Basis, settings: MatchSettings) -> jax.Array:
    return fmap_to_p2p(C_12, basis1, basis2, adjoint=settings.adjoint, nn_dtype=jnp.dtype(settings.search))


def match(
    mesh1: Mesh,
    mesh2: Mesh,
    settings: MatchSettings | None = None,
    *,
    landmarks: np.ndarray | None = None,
    cache_dir: str | os.PathLike | None = None,
    **overrides,
) -> MatchResult:
    """Match two meshes with the functional map pipeline.

    Steps: scale both meshes to unit area; eigenbases of size
    ``max(k_descr, k, k_final if ZoomOut)``; descriptors (WKS/HKS, normalised, plus
    landmark kernels if given); exact solve of the map energy at size k (by default the
    full energy with descriptor commutativity and orientation, thesis ch. 2), at each
    ``(w_comm, w_orient)`` of ``settings.weight_candidates``; refinement (by default
    ZoomOut to k_final, or ICP, or none) of each; with several candidates, the one with
    the best ground-truth-free scores (`jfmaps.select`); conversion to a point map by
    nearest neighbours in the spectral embedding.

    Args:
        mesh1: source shape (shape 1).
        mesh2: target shape (shape 2).
        settings: a `MatchSettings`; keyword ``overrides`` replace its fields.
        landmarks: optional (L, 2) int array of corresponding vertices (source index,
            target index), 0-based; they add landmark kernel descriptors of the settings'
            kind (16 scales per landmark, subsampled like the others).
        cache_dir: basis cache folder (None: no cache).

    Returns:
        `MatchResult` with ``p2p_21`` of length ``mesh2.n_vertices``.

    Raises:
        ValueError: bad settings, or k larger than a mesh allows.
        MeshError, BasisError: from the basis stage.
        RuntimeError: the solver did not converge, or a stage (descriptors, fit,
            refinement) produced non-finite values.

    Example:
        >>> pair = load_sample_pair()  # doctest: +SKIP
        >>> res = match(pair.mesh1, pair.mesh2, k=30)  # doctest: +SKIP
        >>> res.p2p_21.shape
        (4344,)

    Reference: Ovsjanikov et al., "Functional maps", SIGGRAPH 2012.
    """
    settings = dataclasses.replace(settings or MatchSettings(), **overrides)
    lm = _check_landmarks(landmarks, mesh1.n_vertices, mesh2.n_vertices)
    if settings.k > settings.k_descr:
        settings = dataclasses.replace(settings, k_descr=settings.k)
    k_out = settings.k_final if settings.refine == "zoomout" else settings.k
    t_start = time.perf_counter()
    timings = {}

    t0 = time.perf_counter()
    k_basis = max(settings.k_descr, k_out)
    n_min = min(mesh1.n_vertices, mesh2.n_vertices)
    if k_basis > n_min:
        raise ValueError(
            f"the recipe needs {k_basis} eigenpairs (k={settings.k}, k_descr={settings.k_descr}"
            + (f", k_final={settings.k_final}" if settings.refine == "zoomout" else "")
            + f") but a mesh has only {n_min} vertices; lower them to at most {n_min}"
        )
    unit = [normalize_mesh(m, center=False) for m in (mesh1, mesh2)]
    geoms = [None, None]
    if settings.orient != "none":
        geoms = [_to_device(compute_face_geometry(m)) for m in unit]
    lms = [None, None] if lm is None else [_to_device(lm[:, 0]), _to_device(lm[:, 1])]
    n_samples = 0
    if settings.refine == "zoomout":
        n_samples = _zoomout_samples(settings.zoomout_subsample, mesh1.n_vertices, mesh2.n_vertices)
    samples = [min(n_samples, m.n_vertices) for m in unit]  # per mesh; 0: all vertices
    # (compiling the device stages in a thread during the eigensolve was measured slower:
    # XLA's compiler and ARPACK's BLAS then fight over the cores)
    bases = [compute_basis(m, k_basis, mass=settings.mass, triangulation=settings.triangulation,
                           cache_dir=cache_dir) for m in unit]
    basis1, basis2 = (_to_device(b) for b in bases)
    timings["basis_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    descr = jax.block_until_ready([_descriptors_stage(b, lms[i], settings) for i, b in enumerate((basis1, basis2))])
    _check_finite("descriptors", *descr)
    timings["descr_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    candidates = settings.weight_candidates
    if len(candidates) == 1:
        C_12, info = jax.block_until_ready(fit_fmap(basis1, basis2, descr[0], descr[1], settings, *geoms))
    else:
        comm, orient = (jnp.asarray(w, basis1.evecs.dtype) for w in zip(*candidates))
        C_all, info, O1, O2 = jax.block_until_ready(
            _fit_candidates(basis1, basis2, descr[0], descr[1], comm, orient, settings, *geoms))
    if info is not None and not bool(jnp.all(info.converged)):
        raise RuntimeError(
            f"the map solver did not converge (relative residual {float(jnp.max(info.residual)):.2e} "
            f"after {int(jnp.max(info.iterations))} iterations); lower k or the weights' spread"
        )
    _check_finite("the functional map", C_12 if len(candidates) == 1 else C_all)
    timings["fit_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    subs = [None, None]
    if n_samples:
        subs = [farthest_point_sampling(_to_device(m.vertices), n) for m, n in zip(unit, samples)]
    selection = None
    if len(candidates) == 1:
        C_12 = jax.block_until_ready(_refine_stage(C_12, basis1, basis2, subs[0], subs[1], settings))
    else:
        refined, orient_s, defect, chosen = jax.block_until_ready(
            _select_stage(C_all, basis1, basis2, subs[0], subs[1], O1, O2, settings))
        chosen = int(chosen)
        C_12 = refined[chosen]
        info = jax.tree_util.tree_map(lambda x: x[chosen], info)
        selection = {"weights": [tuple(c) for c in candidates], "orientation": np.asarray(orient_s).tolist(),
                     "defect": np.asarray(defect).tolist(), "chosen": chosen, "C_12": np.asarray(refined)}
    _check_finite("the refined functional map", C_12)
    timings["refine_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    p2p_21 = np.asarray(_p2p_stage(C_12, basis1, basis2, settings))
    timings["p2p_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    return MatchResult(
        p2p_21=p2p_21,
        C_12=np.asarray(C_12),
        info=info,
        basis1=basis1,
        basis2=basis2,
        timings=timings,
        settings=settings,
        selection=selection,
    )
