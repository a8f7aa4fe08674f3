"""Shapes prepared for matching: the one host path from two meshes to the inputs of the
device program.

`plan_pair` settles what a pair is prepared for, once, by its larger mesh (`PairPlan`: the
basis path and the ZoomOut samples); `prepare_pair` prepares both shapes under it (the
dense path's two shapes at once); `prepare_shape` prepares one mesh (unit area, eigenbasis
by `shape_basis`, face geometry, samples, cells) and records its plan in the `Shape`
(a pytree); `pad_shape` pads a shape for batches of ragged meshes (zero mass, zero basis
rows, zero-area faces), and `pad_pair` a single pair to the size grid of `padded_size`.
`jfmaps.match`, `jfmaps.evaluate.dataset`, `jfmaps.learn` and `jfmaps.transfer.meshes` all
prepare through these functions.
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Literal

import jax
import numpy as np

from jfmaps.fmap import FaceGeometry
from jfmaps.fmap.geometry import compute_face_geometry
from jfmaps.matching.cells import Cells, vertex_cells
from jfmaps.matching.config import FAST_ZOOMOUT_SAMPLES, MatchConfig, ZoomOut
from jfmaps.mesh.parts import largest_part
from jfmaps.mesh.record import Mesh, normalize_mesh
from jfmaps.mesh.sampling import farthest_point_sampling, farthest_samples
from jfmaps.spectral.basis import Basis, extend_basis, pad_basis, pad_rows
from jfmaps.spectral.curvature import CLIP_PERCENTILES, mean_curvature
from jfmaps.spectral.eigensolve import compute_basis

X64_REMEDY = "call jax.config.update('jax_enable_x64', True) before using jfmaps (the CLI does it)"


def require_x64() -> None:
    """Raise a clear error when JAX runs in 32-bit mode (the bases would silently become
    float32 and the maps change)."""
    if not jax.config.read("jax_enable_x64"):
        raise RuntimeError(f"jfmaps computes in float64 but JAX's 64-bit mode is off; {X64_REMEDY}")


@dataclasses.dataclass(frozen=True)
class PairPlan:
    """What the shapes of a pair are prepared for (`plan_pair`); static, hashable.

    Attributes:
        method: the basis path of both shapes, ``"exact"`` or ``"reduced"`` (the dense
            path: reduced basis and vertex cells), settled by the pair's larger mesh.
        samples: ZoomOut samples per shape (0: all vertices, or no ZoomOut).
        finals: samples per shape on which the finalists among ZoomOut's screened starts
            are compared (``MatchConfig.compares_finalists``: `FAST_ZOOMOUT_SAMPLES`, or
            all vertices of a smaller mesh); 0: none, the screened coverage decides.
    """

    method: Literal["exact", "reduced"]
    samples: int
    finals: int = 0


def plan_pair(config: MatchConfig, n1: int, n2: int) -> tuple[MatchConfig, PairPlan]:
    """Settle a pair of n1, n2 vertices once: the recipe with its basis method fixed by the
    larger mesh (`MatchConfig.for_pair`) and the `PairPlan` both shapes are prepared for.

    Example:
        >>> cfg, plan = plan_pair(MatchConfig(), 5000, 60000)
        >>> plan
        PairPlan(method='reduced', samples=2000, finals=2000)
    """
    config = config.for_pair(n1, n2)
    method = config.basis.method_for(max(n1, n2))  # the settled method itself ("exact" or "reduced")
    finals = min(FAST_ZOOMOUT_SAMPLES, n1, n2) if config.compares_finalists else 0
    return config, PairPlan(method=method, samples=config.zoomout_samples(n1, n2), finals=finals)


def shape_basis(
    unit: Mesh,
    k: int,
    config: MatchConfig,
    method: Literal["exact", "reduced"],
    cache_dir: str | os.PathLike | None = None,
) -> Basis:
    """The eigenbasis (k pairs, device arrays) of a unit-area mesh under the recipe's basis
    settings (mass, triangulation) on the given path: the one place a shape's basis is
    computed (`jfmaps.spectral.compute_basis`, cached in ``cache_dir``)."""
    return jax.device_put(
        compute_basis(
            unit,
            k,
            mass=config.basis.mass,
            method=method,
            triangulation=config.basis.triangulation,
            cache_dir=cache_dir,
        )
    )


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Shape:
    """A shape prepared for matching (device arrays; a pytree, stackable for vmap).

    Attributes:
        basis: `Basis` of the unit-area mesh: evecs (n, K), evals (K,), mass (n,);
            K = ``config.k_basis``.
        geom: `FaceGeometry` (faces (m, 3), areas (m,), normals (m, 3), grad_bary
            (m, 3, 3)) of the unit-area mesh, for the orientation term; None without it.
        samples: (s,) int32 farthest-point samples for fast ZoomOut, or None.
        cells: `Cells` of the dense path's coarse-to-fine point map, or None (exact search).
        screen: (s',) int32 farthest-point samples on which ZoomOut's starts are screened
            (``config.screens``), or None.
        finals: (s'',) int32 farthest-point samples on which the finalists among the
            screened starts are refined and compared (``config.compares_finalists``;
            ``plan.finals`` of them, the same as ``samples`` when the final ZoomOut runs
            on samples), or None (the screened coverage decides).
        plan: the `PairPlan` the shape was prepared for (static: part of the tree's
            structure, so shapes of different plans never stack); None for a shape built
            by hand.
        features: (n, p') learned descriptors (`jfmaps.features.learned_descriptors` of
            a model), or None.
        final_points: (s'', 3) positions of the final samples on the unit-area mesh
            (``config.nominates_by_consensus``: the starts' consensus,
            `jfmaps.matching.select.start_consensus`, measured on the source's), or None.
        curvature: (n,) signed mean curvature of the unit-area mesh, clipped at its
            `jfmaps.spectral.curvature.CLIP_PERCENTILES` (``config.breaks_ties``: the
            finalists' fine signals, `jfmaps.matching.select.fine_signals`), or None.
    """

    basis: Basis
    geom: FaceGeometry | None = None
    samples: jax.Array | None = None
    cells: Cells | None = None
    screen: jax.Array | None = None
    finals: jax.Array | None = None
    plan: PairPlan | None = dataclasses.field(default=None, metadata=dict(static=True))
    features: jax.Array | None = None
    curvature: jax.Array | None = None
    final_points: jax.Array | None = None

    @property
    def n(self) -> int:
        return self.basis.n


def prepare_shape(
    mesh: Mesh,
    config: MatchConfig | None = None,
    *,
    cache_dir: str | os.PathLike | None = None,
    plan: PairPlan | None = None,
    features=None,
) -> Shape:
    """Host preparation of one shape for a plan: scale to unit area, eigenbasis of size
    ``config.k_basis`` on the plan's path (`shape_basis`), face geometry when the fit has
    an orientation term, farthest-point samples for fast ZoomOut and, when ZoomOut starts
    from several maps (``config.screens``), for its screening and its finalists, and the
    signed mean curvature when the finalists' ties are broken (``config.breaks_ties``), the
    positions of the final samples when the starts' consensus nominates finalists
    (``config.nominates_by_consensus``); on
    the dense path (plan
    method "reduced") the reduced basis, the vertex cells of the coarse-to-fine point map,
    and samples drawn by `jfmaps.mesh.sampling.farthest_samples`. A mesh in several
    connected parts is prepared on its largest (``config.basis.parts``,
    `jfmaps.mesh.parts.largest_part`, scaled to unit area itself): the other parts'
    vertices take the basis rows and curvature of their nearest vertex of it, with zero
    mass, and hold no samples and no faces of the orientation operators.

    Args:
        mesh: the shape.
        config: the recipe (default `MatchConfig()`).
        cache_dir: basis cache folder (None: no cache).
        plan: the pair's `PairPlan` (`plan_pair`; `prepare_pair` passes it, so that both
            shapes of a pair agree); None: the plan of this mesh alone,
            ``plan_pair(config, n, n)``.
        features: a learned-descriptor model (`jfmaps.features.FeatureModel`): its
            descriptors of the mesh are carried (``Shape.features``) and enter the fit
            as ``config.descriptors.learned`` says; None: none.

    Returns:
        `Shape` (float64 device arrays) recording ``plan``.

    Raises:
        RuntimeError: JAX's 64-bit mode is off.
        ValueError: the recipe needs more eigenpairs than the mesh has vertices.
        MeshError, BasisError: from the basis stage.

    Example:
        >>> shape = prepare_shape(mesh, MatchConfig())  # doctest: +SKIP
        >>> shape.basis.evecs.shape  # doctest: +SKIP
        (5000, 100)
    """
    require_x64()
    config = config or MatchConfig()
    if config.k_basis > mesh.n_vertices:
        raise ValueError(
            f"the recipe needs {config.k_basis} eigenpairs (k={config.fit.k}, k_descr={config.descriptors.k_descr}"
            + (f", k_final={config.k_out}" if config.k_out != config.fit.k else "")
            + f") but a mesh has only {mesh.n_vertices} vertices; lower them to at most {mesh.n_vertices}"
        )
    if plan is None:
        plan = plan_pair(config, mesh.n_vertices, mesh.n_vertices)[1]
    unit = normalize_mesh(mesh, center=False)
    part = largest_part(unit) if config.basis.parts == "largest" else None
    main = unit if part is None else normalize_mesh(part.mesh, center=False)  # (unit area itself)
    if config.k_basis > main.n_vertices:
        raise ValueError(
            f"the recipe needs {config.k_basis} eigenpairs but the largest connected part of a mesh has only "
            f"{main.n_vertices} vertices; lower k, or use --parts all"
        )
    basis = shape_basis(main, config.k_basis, config, plan.method, cache_dir)
    geom = jax.device_put(compute_face_geometry(main)) if config.fit.orient != "none" else None

    # ZoomOut's samples, the screening's and the finalists' are prefixes of one
    # farthest-point sequence (same start, same candidates): one draw of the largest count
    counts = [
        plan.samples,
        config.refine.screen_samples if isinstance(config.refine, ZoomOut) and config.screens else 0,
        plan.finals if config.compares_finalists else 0,
    ]
    count = min(max(counts), main.n_vertices)
    # (the samples and their indexing stay on the host, in NumPy, until the record is
    # built: eager jax.numpy operations would each compile a small program, which a fresh
    # process loads from the persistent cache at some 10 ms each)
    order = None
    if count and plan.method == "reduced":
        order = farthest_samples(main.vertices, main.area, count).astype("int32")
    elif count:
        order = np.asarray(farthest_point_sampling(jax.device_put(main.vertices), count))
    if config.nominates_by_consensus and order is not None and counts[2]:
        points = jax.device_put(np.asarray(main.vertices)[order[: counts[2]]])
    else:
        points = None
    curvature = mean_curvature(main, CLIP_PERCENTILES) if config.breaks_ties else None
    positions = unit.vertices
    if part is not None:  # the other parts' vertices follow their nearest vertex of the largest
        positions = unit.vertices / np.sqrt(part.share)  # (the scale of ``main``)
        inside = np.zeros(unit.n_vertices, dtype=bool)
        inside[part.vertices] = True
        basis = extend_basis(basis, part.nearest, inside)
        index = np.asarray(part.vertices, dtype=np.int32)
        if geom is not None:
            geom = dataclasses.replace(geom, faces=jax.device_put(index[np.asarray(geom.faces)]))
        order = None if order is None else index[order]
        curvature = None if curvature is None else curvature[part.nearest]
    curvature = None if curvature is None else jax.device_put(curvature)
    # c > 0: order drawn
    sub, screen, finals = (jax.device_put(order[:c]) if c and order is not None else None for c in counts)
    cells = jax.device_put(vertex_cells(positions)) if plan.method == "reduced" else None
    learned = None
    if features is not None:
        from jfmaps.features.model import learned_descriptors

        if part is None:
            learned = learned_descriptors(features, mesh, cache_dir=cache_dir)
        else:  # on the largest part, as the basis: the other vertices copy their nearest's
            learned = learned_descriptors(features, main, cache_dir=cache_dir)[part.nearest]
    return Shape(
        basis=basis,
        geom=geom,
        samples=sub,
        cells=cells,
        screen=screen,
        finals=finals,
        plan=plan,
        features=learned,
        curvature=curvature,
        final_points=points,
    )


def prepare_pair(
    mesh1: Mesh,
    mesh2: Mesh,
    config: MatchConfig | None = None,
    *,
    cache_dir: str | os.PathLike | None = None,
    features=None,
) -> tuple[Shape, Shape, MatchConfig]:
    """Host preparation of a pair: its plan settled once (`plan_pair`), then both shapes
    prepared for it (`prepare_shape`).

    On the dense path both shapes are prepared at once in two threads, each stage with one
    BLAS thread (its farthest points, partitions of unity and eigensolves leave a core
    idle; a thread's own BLAS limit, lifted while the other is in its solve, would change
    the round-off); the exact path's threaded eigensolver gains nothing from it.

    Returns:
        (shape1, shape2, the recipe settled for the pair), ready for
        `jfmaps.matching.match_pair`.

    Example:
        >>> s1, s2, cfg = prepare_pair(pair.mesh1, pair.mesh2, MatchConfig())  # doctest: +SKIP
        >>> out = match_pair(s1, s2, cfg)  # doctest: +SKIP
    """
    config, plan = plan_pair(config or MatchConfig(), mesh1.n_vertices, mesh2.n_vertices)

    def prepare(mesh):
        return prepare_shape(mesh, config, cache_dir=cache_dir, plan=plan, features=features)

    if plan.method == "reduced":
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"), ThreadPoolExecutor(2) as pool:
            shape1, shape2 = pool.map(prepare, (mesh1, mesh2))
    else:
        shape1, shape2 = prepare(mesh1), prepare(mesh2)
    return shape1, shape2, config


def pad_shape(shape: Shape, n_vertices: int, n_faces: int | None = None) -> Shape:
    """Pad a shape to ``n_vertices`` vertices (zero mass, zero basis rows) and, with a
    face geometry, to ``n_faces`` faces (zero area, zero normals and gradients, corner
    0); the samples are unchanged (they index real vertices). Padded pairs give the same
    maps as unpadded ones (on the real vertices). A host step (NumPy)."""
    geom = shape.geom
    if geom is not None:
        m = geom.faces.shape[0]
        n_faces = m if n_faces is None else n_faces
        if n_faces < m:
            raise ValueError(f"cannot pad {m} faces to n_faces={n_faces}")
        rows = n_faces - m
        geom = FaceGeometry(*(pad_rows(x, rows) for x in (geom.faces, geom.areas, geom.normals, geom.grad_bary)))
    features = shape.features
    if features is not None:
        features = pad_rows(features, n_vertices - features.shape[0])
    curvature = shape.curvature
    if curvature is not None:
        curvature = pad_rows(curvature, n_vertices - curvature.shape[0])
    return dataclasses.replace(
        shape, basis=pad_basis(shape.basis, n_vertices), geom=geom, features=features, curvature=curvature
    )


def padded_size(n: int) -> int:
    """The size `jfmaps.match` pads a pair's ``n`` vertices (or faces) to: ``n`` rounded up
    to a multiple of 1/16 of the power of two at or below it (at least 16): at most 6.25%
    more from 256 on. Pairs of similar sizes then share one compiled program (JAX's persistent
    cache and the exported programs are keyed by the arrays' shapes): a new pair of a
    size seen before runs without compiling.

    Example:
        >>> [padded_size(n) for n in (300, 4096, 5000, 5225, 8191)]
        [304, 4096, 5120, 5376, 8192]
    """
    step = max(16, 1 << max(0, int(n).bit_length() - 5))
    return -(-int(n) // step) * step


def pad_pair(shape1: Shape, shape2: Shape) -> tuple[Shape, Shape]:
    """Both shapes of a pair padded to `padded_size` of the larger one's vertices (and of
    faces): the maps are those of the unpadded pair on the real vertices (`pad_shape`).
    The dense path's shapes (with cells, which do not pad) are returned as they are."""
    if shape1.cells is not None or shape2.cells is not None:
        return shape1, shape2
    n = padded_size(max(shape1.n, shape2.n))
    faces = [s.geom.faces.shape[0] for s in (shape1, shape2) if s.geom is not None]
    n_faces = padded_size(max(faces)) if faces else None
    return pad_shape(shape1, n, n_faces), pad_shape(shape2, n, n_faces)
