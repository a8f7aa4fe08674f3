"""The matching recipe as small frozen records, one per stage (host; static under jit).

A recipe is a `MatchConfig`: how to build the bases (`BasisConfig`), the descriptors
(`DescriptorConfig`), the fit (`FitConfig`) and the refinement (one of `ZoomOut`, `ICP`,
`NoRefine`), plus the point-map search. Every field fixes shapes or branches of the
compiled program; the energy weights are not here: they are traced arguments
(`jfmaps.fmap.FmapWeights`), so that changing them does not recompile and gradients flow
into them.

Each record validates itself, so an invalid combination cannot be built (ICP fields on a
ZoomOut recipe, orientation with the standard solver). The flat names that users type
(``k``, ``k_descr``, ``refine``, ``zoomout_step``, ...) live in each field's metadata: one
list, from which `MatchConfig.from_flat` / `MatchConfig.replace`, the CLI flags
(`add_recipe_flags`, `recipe_from_args`) and `MatchConfig.to_flat` are all generated.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar, Literal, cast, get_args

from jfmaps.descriptors import DescriptorKind
from jfmaps.fmap import FmapWeights
from jfmaps.fmap.energies import MaskKind
from jfmaps.records import check_choices, check_int, check_number, setting
from jfmaps.spectral.laplacian import MassType, TriangulationKind

SolverKind = Literal["std", "comm"]


OrientKind = Literal["none", "preserve", "reverse"]


PrecisionKind = Literal["float32", "float64"]


RefineKind = Literal["none", "icp", "zoomout"]


BasisMethodKind = Literal["auto", "exact", "reduced"]


FULL_ZOOMOUT_MAX_VERTICES = 15_000  # above this, the default ZoomOut runs on samples


FAST_ZOOMOUT_SAMPLES = 2_000


DENSE_MIN_VERTICES = 50_000  # above this, "auto" takes the dense path (README, "Dense meshes")


COMPRESS_MIN_DESCRIPTORS = 32  # the default compression of descriptor pairs starts here


# further (w_comm, w_orient) of the default recipe (solver "comm"); chosen on all bench
# sets (README, "Defaults of jfmaps match and why")
DEFAULT_CANDIDATES = ((0.1, 1e-3),)


DEFAULT_SEEDS = 5  # ZoomOut's sign seeds (README, "Defaults of jfmaps match and why")


SCREEN_K = 50  # default size up to which ZoomOut's starts are screened
# on a near pair the diagonal sign seeds are screened again with this step (the step-1
# screening can drift from the right seed into another basin: bench/RESULTS.md, the
# default on shapes nobody tuned on)
DEFAULT_COARSE_STEP = 5
# ... and the coarse finalist is kept only when it scores this much better than the others
DEFAULT_COARSE_MARGIN = 0.015

# starts of smallest spectral defect whose point maps are compared by their coverage
# (bench/RESULTS.md, the score study)
DEFAULT_SHORTLIST = 4
# of the shortlist, the starts of largest coverage refined to the final size on the final
# ZoomOut's samples and compared by coverage there (bench/RESULTS.md, the default on shapes
# nobody tuned on)
DEFAULT_FINALISTS = 2
# the kept finalist's map, refined on the final samples, is finished by this many of the
# final ZoomOut's last steps (on all vertices, or the final ZoomOut's samples) instead of a
# whole ZoomOut from its (k, k) block (bench/RESULTS.md, the default on shapes nobody tuned on)
DEFAULT_FINISH_STEPS = 3
# repaired starts (of smallest defect, orientation kept) that join the finalists whatever
# their screened coverage: on humans the repair of a turned start is often the right map
# while a turned start covers more at the screening's size (bench/RESULTS.md, the default
# on shapes nobody tuned on)
DEFAULT_REPAIR_FINALISTS = 1
# the finalists are compared by coverage less this weight times the spectral defect of
# their refined maps (bench/RESULTS.md, the default on shapes nobody tuned on)
DEFAULT_FINALIST_DEFECT = 0.15
# a finalist within this margin of the best score whose fine-signal residual is below this
# fraction of the best-scored one's is kept instead (`jfmaps.matching.select.residual_tiebreak`;
# bench/RESULTS.md, the default on shapes nobody tuned on)
DEFAULT_FINALIST_MARGIN = 0.05
DEFAULT_FINALIST_RESIDUAL = 0.64
# ... on near-isometric pairs only: the mean |log| ratio of their eigenvalues 1..50 below
# this (`jfmaps.matching.select.spectral_gap`; on the choice sample: below it for 97% of the
# SCAPE_r pairs, above it for every SMAL_r pair, whose fine signals mislead); at or above
# it, the sign seeds follow the eigenfunctions' order (``permute_seeds``)
DEFAULT_ISOMETRY_GAP = 0.04
# on pairs at or above that gap, this many starts whose screened point maps agree most with
# the other starts' join the finalists (`jfmaps.matching.select.start_consensus`;
# bench/RESULTS.md, the default on shapes nobody tuned on)
DEFAULT_CONSENSUS_FINALISTS = 1

# reversed starts of smallest defect that are refitted toward themselves with a stronger
# orientation term (`jfmaps.matching.program.repair_starts`; bench/RESULTS.md)
DEFAULT_REPAIRS = 2


# the energy weights of the default recipe (meshes are scaled to unit area first)
DEFAULT_WEIGHTS = FmapWeights(desc=1.0, lap=1e-3, comm=1.0, orient=1e-3)


@dataclasses.dataclass(frozen=True)
class BasisConfig:
    """How each shape's eigenbasis is built (`jfmaps.spectral.eigensolve.compute_basis`).

    Attributes:
        mass: lumped mass, ``"barycentric"`` or ``"voronoi"``.
        triangulation: Laplacian on the mesh's triangles (``"mesh"``), on its intrinsic
            Delaunay triangulation (``"intrinsic_delaunay"``), on that of its tufted
            cover (``"tufted"``, Sharp & Crane 2020; non-manifold edges accepted), or on
            the vertices alone as a point cloud (``"pointcloud"``, Sharp & Crane's local
            triangulations, `jfmaps.spectral.pointcloud`; the faces still give the
            orientation operators, the geodesics and the pictures).
        method: ``"exact"`` eigenbasis and exact point-map search, ``"reduced"``: the dense
            path (the reduced basis of `jfmaps.spectral.reduced` and the coarse-to-fine search
            `jfmaps.matching.convert.fmap_to_p2p_cells`), or ``"auto"``: reduced when a mesh of
            the pair has more than `DENSE_MIN_VERTICES` vertices.
        parts: a mesh in several connected parts is prepared on its ``"largest"`` (by
            area; the other parts' vertices follow their nearest vertex of it,
            `jfmaps.mesh.parts`), or on ``"all"`` of them (each adds a zero eigenvalue).
    """

    mass: MassType = setting("barycentric", "mass", "lumped mass matrix")
    triangulation: TriangulationKind = setting(
        "mesh",
        "triangulation",
        "Laplacian on the mesh, its intrinsic Delaunay triangulation, its tufted cover, or the vertices alone",
    )
    basis: BasisMethodKind = setting(
        "auto",
        "basis",
        f"exact basis and search, or the dense path (reduced basis, coarse-to-fine search); "
        f"auto: reduced above {DENSE_MIN_VERTICES:,} vertices",
    )

    parts: Literal["largest", "all"] = setting(
        "largest",
        "parts",
        "a mesh in several connected parts: its basis on the largest part (the others follow their nearest "
        "vertex of it), or on all of them",
    )

    def __post_init__(self):
        check_choices(self)

    def method_for(self, n: int) -> Literal["exact", "reduced"]:
        """The method for a pair whose larger mesh has n vertices."""
        if self.basis != "auto":
            return self.basis
        return "reduced" if n > DENSE_MIN_VERTICES else "exact"


@dataclasses.dataclass(frozen=True)
class DescriptorConfig:
    """Descriptors (`jfmaps.descriptors.compute_descriptors`).

    Attributes:
        kind: ``"wks"`` or ``"hks"``.
        n: automatic scales before subsampling.
        subsample: keep every ``subsample``-th scale: ``p = ceil(n / subsample)``
            descriptors (plus landmark kernels).
        k: eigenpairs the descriptors are computed from (at least the fit's k).
        learned: how the shapes' learned descriptors (a model's, `jfmaps.features`;
            ``--features``) enter when they carry them: ``"replace"`` the WKS / HKS, or
            ``"join"`` them (both sets, each column normalised).
    """

    descriptor: DescriptorKind = setting("wks", "descriptor", "descriptor kind")
    n_descr: int = setting(100, "n_descr", "descriptor scales before subsampling")
    subsample: int = setting(5, "subsample", "keep every n-th scale")
    k_descr: int = setting(100, "k_descr", "eigenpairs for the descriptors")
    learned: Literal["replace", "join"] = setting(
        "replace", "learned", "with --features: the learned descriptors replace the WKS/HKS, or join them"
    )

    def __post_init__(self):
        check_choices(self)
        check_int(self, "n_descr", "subsample", "k_descr")

    @property
    def count(self) -> int:
        """Number of descriptor columns p (without landmark kernels)."""
        return math.ceil(self.n_descr / self.subsample)


@dataclasses.dataclass(frozen=True)
class FitConfig:
    """The map energy and its exact solve (`jfmaps.fmap.solve_fmap`, thesis ch. 2).

    Attributes:
        k: basis size of the map (k1 = k2 = k).
        solver: ``"comm"`` (descriptor preservation, Laplacian and descriptor
            commutativity, optional orientation; Nogneng & Ovsjanikov 2017) or ``"std"``
            (descriptor preservation and Laplacian commutativity only; Ovsjanikov 2012).
        orient: orientation term of Ren et al. 2018: ``"none"``, ``"preserve"`` or
            ``"reverse"`` (mirrored shapes); needs ``solver="comm"``.
        mask: Laplacian mask, ``"standard"`` or ``"resolvent"``.
        fix_constant: fix ``C e_1`` to the value every point map gives (thesis thm 2.4.2).
        compress: build the commutativity and orientation operators from the
            descriptor pairs' numerically nonzero combinations
            (`jfmaps.fmap.compress_descriptor_pairs`; same energy, fewer operators):
            True, False (needed for per-descriptor commutativity weights) or None: on
            from `COMPRESS_MIN_DESCRIPTORS` descriptors.
    """

    k: int = setting(30, "k", "basis size of the map")
    solver: SolverKind = setting("comm", "solver", "comm: full energy of thesis ch. 2; std: classical energy")
    orient: OrientKind = setting("preserve", "orient", "orientation term (needs --solver comm)")
    mask: MaskKind = setting("standard", "mask", "Laplacian commutativity mask")
    fix_constant: bool = setting(True, "fix_constant", "fix C e_1 (constants to constants)")
    compress: bool | None = setting(
        None, "compress", "compress the descriptor pairs' operators (auto: from 32 descriptors)"
    )

    def __post_init__(self):
        check_choices(self)
        check_int(self, "k")
        if self.orient != "none" and self.solver != "comm":
            raise ValueError(f"orient={self.orient!r} needs solver='comm'; with solver='std' use orient='none'")
        if self.compress not in (None, True, False) or not isinstance(self.fix_constant, bool):
            raise ValueError("compress must be None, True or False and fix_constant a bool")

    def compressed(self, p: int) -> bool:
        """Whether the operators of ``p`` descriptor pairs are compressed."""
        return p >= COMPRESS_MIN_DESCRIPTORS if self.compress is None else self.compress


class _AtFitSize:
    """What a refinement record answers (`ZoomOut` overrides all of it): by default it
    refines at the fit's size k, on all vertices, from the fitted maps only."""

    screens: ClassVar[bool] = False  # several starts are screened on samples (`MatchConfig.screens`)

    def samples_for(self, n1: int, n2: int) -> int:
        """Samples per shape for meshes of n1, n2 vertices: 0 (all vertices)."""
        return 0

    def k_out(self, k: int) -> int:
        """Size of the refined map of a (k, k) fit."""
        return k

    def check_fit(self, k: int) -> None:
        """Raise `ValueError` when the fit's size k cannot be refined (any k can here)."""

    def seeds_for(self, orient: str) -> int:
        """K of the sign seeds for a fit with orientation term ``orient`` (none here)."""
        return 0


@dataclasses.dataclass(frozen=True)
class ZoomOut(_AtFitSize):
    """ZoomOut refinement (Melzi et al. 2019; `jfmaps.matching.refine.zoomout_refine`).

    Attributes:
        k_final: final map size (> the fit's k).
        step: size increase per iteration.
        samples: 0 (exact, all vertices), the number of farthest-point samples per shape
            (the fast variant; the final point map is still on all vertices), or None:
            all vertices when both meshes have at most `FULL_ZOOMOUT_MAX_VERTICES`, else
            `FAST_ZOOMOUT_SAMPLES` samples.
        seeds: K: ZoomOut also starts from the ``2^(K-1)`` sign patterns of the first K
            eigenfunctions (`jfmaps.matching.refine.sign_seeds`), besides the fitted maps; 0: from
            the fitted maps only; None: `DEFAULT_SEEDS` when the fit has an orientation
            term, else 0 (half the seeds are left-right mirrors, which only the
            orientation score tells apart).
        screen_samples, screen_k, screen_step: with several starts (seeds, or several
            weight candidates), each start is first refined by the fast ZoomOut on
            ``screen_samples`` farthest-point samples up to ``screen_k`` in steps of
            ``screen_step``, scored (`jfmaps.matching.select`), and only the chosen one is refined
            in full, from the leading (k, k) block of its screened map.
        repairs: with several starts and an orientation term, the screened starts the
            orientation score calls reversed, this many of smallest defect, are each
            fitted again with a prior toward their own map and a stronger orientation
            term, screened, and join the starts (`jfmaps.matching.program.repair_starts`):
            on humans a start can be right left to right but turned front to back, which
            reverses the orientation, and no start is right in both; 0: none.
        bijective: weight of the bijectivity term of the final refinement: > 0 refines
            the kept start by bijective ZoomOut (maps both ways, Ren et al. 2021;
            `jfmaps.matching.refine.bijective_zoomout_refine`); 0: ZoomOut. The screening
            is plain ZoomOut either way (and ``adjoint`` applies to it only).
    """

    k_final: int = setting(100, "k_final", "ZoomOut's final basis size")
    zoomout_step: int = setting(5, "zoomout_step", "ZoomOut's step")
    zoomout_subsample: int | None = setting(
        None, "zoomout_subsample", "ZoomOut samples per shape (0: all vertices; auto by size)"
    )
    seeds: int | None = setting(
        None,
        "seeds",
        f"also start ZoomOut from the 2^(K-1) sign patterns of the first K "
        f"eigenfunctions (0: from the fitted maps only); auto: {DEFAULT_SEEDS} with an "
        f"orientation term, else 0",
    )
    screen_samples: int = setting(300, "screen_samples", "samples on which every start is refined and scored")
    screen_k: int | None = setting(
        None,
        "screen_k",
        f"size up to which every start is refined before one is chosen; "
        f"auto: {SCREEN_K}, within k < screen_k <= k_final",
    )
    screen_step: int = setting(1, "screen_step", "step of the screening ZoomOut")
    coarse_step: int = setting(
        DEFAULT_COARSE_STEP,
        "coarse_step",
        "near pairs under wide seeds: the diagonal seeds screened again with this step, the one of smallest "
        "defect a finalist if below every other start's (0: none)",
    )
    repairs: int = setting(
        DEFAULT_REPAIRS,
        "repairs",
        "reversed starts of smallest defect refitted toward themselves with a stronger orientation term (0: none)",
    )
    bijective: float = setting(
        0.0, "bijective", "weight of the bijectivity term of the final ZoomOut (maps both ways; 0: plain ZoomOut)"
    )

    def __post_init__(self):
        check_int(self, "k_final", "zoomout_step", "screen_samples", "screen_step")
        check_int(self, "repairs", "coarse_step", minimum=0)
        check_number(self, "bijective")
        for name, minimum in (("zoomout_subsample", 0), ("screen_k", 1), ("seeds", 0)):
            if getattr(self, name) is not None:
                check_int(self, name, minimum=minimum)
        if self.seeds == 1:
            raise ValueError("seeds must be 0 (none) or at least 2 (eigenfunctions whose signs are tried)")
        if self.screen_k is not None and self.screen_k > self.k_final:
            raise ValueError(f"screen_k ({self.screen_k}) must be at most k_final ({self.k_final})")

    screens: ClassVar[bool] = True

    def samples_for(self, n1: int, n2: int) -> int:
        """Samples per shape for meshes of n1, n2 vertices (0: all vertices)."""
        if self.zoomout_subsample is not None:
            return self.zoomout_subsample
        return 0 if max(n1, n2) <= FULL_ZOOMOUT_MAX_VERTICES else FAST_ZOOMOUT_SAMPLES

    def k_out(self, k: int) -> int:
        """Size of the refined map of a (k, k) fit: ``k_final``."""
        return self.k_final

    def check_fit(self, k: int) -> None:
        """Raise `ValueError` when the fit's size k leaves nothing to grow."""
        if self.k_final <= k:
            raise ValueError(f"k_final ({self.k_final}) must exceed k ({k}) for ZoomOut")

    def seeds_for(self, orient: str) -> int:
        """K of the sign seeds for a fit with orientation term ``orient``: ``seeds``, by
        default `DEFAULT_SEEDS` with an orientation term (else 0)."""
        if self.seeds is not None:
            return self.seeds
        return DEFAULT_SEEDS if orient != "none" else 0

    def refine(self, C_12, basis1, basis2, k: int, *, adjoint: bool, nn_dtype, sub1=None, sub2=None):
        """ZoomOut of C_12 (k, k) to (k_final, k_final) (`zoomout_refine`; the fast variant
        on the samples ``sub1``, ``sub2`` when given). Device, traceable."""
        from jfmaps.matching.refine import bijective_zoomout_refine, zoomout_refine
        from jfmaps.spectral.basis import truncate

        kf = self.k_final
        maps = (C_12, truncate(basis1, kf), truncate(basis2, kf))
        common = dict(k_final=kf, step=self.zoomout_step, nn_dtype=nn_dtype, sub1=sub1, sub2=sub2)
        if self.bijective > 0:
            return bijective_zoomout_refine(*maps, weight=self.bijective, **common)
        return zoomout_refine(*maps, adjoint=adjoint, **common)


@dataclasses.dataclass(frozen=True)
class ICP(_AtFitSize):
    """ICP refinement at the fit's size (Ovsjanikov et al. 2012; `jfmaps.matching.refine.icp_refine`).

    Attributes:
        n_iter: iterations.
    """

    icp_iters: int = setting(10, "icp_iters", "ICP iterations")

    def __post_init__(self):
        check_int(self, "icp_iters")

    def refine(self, C_12, basis1, basis2, k: int, *, adjoint: bool, nn_dtype, sub1=None, sub2=None):
        """ICP of C_12 (k, k) at size k (`icp_refine`; the samples are not used). Device,
        traceable."""
        from jfmaps.matching.refine import icp_refine
        from jfmaps.spectral.basis import truncate

        return icp_refine(
            C_12, truncate(basis1, k), truncate(basis2, k), n_iter=self.icp_iters, adjoint=adjoint, nn_dtype=nn_dtype
        )


@dataclasses.dataclass(frozen=True)
class NoRefine(_AtFitSize):
    """No refinement: the point map of the fitted map."""

    def refine(self, C_12, basis1, basis2, k: int, *, adjoint: bool, nn_dtype, sub1=None, sub2=None):
        """The fitted map itself."""
        return C_12


Refinement = ZoomOut | ICP | NoRefine


_REFINE_KINDS: dict[RefineKind, type[Refinement]] = {"zoomout": ZoomOut, "icp": ICP, "none": NoRefine}


@dataclasses.dataclass(frozen=True)
class MatchConfig:
    """The whole static recipe of a match (module docstring).

    Attributes:
        basis, descriptors, fit: the stages' records.
        refine: `ZoomOut`, `ICP` or `NoRefine`.
        search: precision of the nearest-neighbour searches that make point maps:
            ``"float32"`` (twice the speed on a CPU, same errors on the bench, near-ties
            may resolve differently) or ``"float64"``.
        adjoint: adjoint conversion to a point map.
        candidates: further ``(w_comm, w_orient)`` pairs: the map is also fitted with
            each (one vmapped solve), every fit is refined (with ZoomOut: screened, with
            the sign seeds, see `ZoomOut`), and the start with the best ground-truth-free
            scores is kept (`jfmaps.matching.select`). ``()``: none; None: `DEFAULT_CANDIDATES`
            for ``solver="comm"``, ``()`` for ``"std"``.
        shortlist: with several candidates or starts, how many of smallest spectral
            defect (among the orientation-preserving) have their point maps compared by
            coverage (`jfmaps.matching.select.select_candidate`); 1: the smallest defect
            alone. Default `DEFAULT_SHORTLIST`.
        finalists: when ZoomOut screens its starts, how many of the shortlist, of largest
            coverage, are refined to ``k_final`` by the fast ZoomOut on the final samples
            (`FAST_ZOOMOUT_SAMPLES` farthest points, those of the final ZoomOut above
            `FULL_ZOOMOUT_MAX_VERTICES`) from their screened maps and compared by
            coverage there. 1: the screened coverage decides. Default `DEFAULT_FINALISTS`.
        finish_steps: with finalists, the kept one's refined map is finished by the last
            ``finish_steps`` steps of the recipe's ZoomOut (on all vertices, or on its
            samples), from its leading block of size `MatchConfig.finish_size`; 0: the
            finalist's map as it is; as many as ZoomOut has (or more): the whole ZoomOut from
            the (k, k) block, as without finalists. Default `DEFAULT_FINISH_STEPS`.
        repair_finalists: with finalists and repairs (`ZoomOut.repairs`), this many of the
            repaired starts, of smallest defect among those the orientation filter keeps,
            join the finalists whatever their screened coverage
            (`jfmaps.matching.select.repaired_finalists`); 0: none. Default
            `DEFAULT_REPAIR_FINALISTS`.
        finalist_defect: the finalists are compared by the coverage of their point maps
            less this weight times the spectral defect of their refined maps; 0: the
            coverage alone. Default `DEFAULT_FINALIST_DEFECT`.
        permute_seeds: on pairs whose spectral gap is at least ``isometry_gap`` (far from
            an isometry: animals of different species), the sign seeds are signed
            permutations of the first eigenfunctions, in the order the descriptor fits carry
            (`jfmaps.matching.refine.seed_permutation`), instead of signed diagonals; the
            identity on near-isometric pairs. Default True.
        wide_seeds: with ``permute_seeds``, the seeds of those pairs span one more
            eigenfunction: the ``2^K`` sign patterns of the first K + 1, in the fits'
            order; a near-isometric pair keeps its ``2^(K-1)`` diagonal seeds, the other
            slots spare (infinite defect, never chosen). One branch runs: `jfmaps.match`
            and the loop strategy decide it on the host and compile only it
            (`jfmaps.matching.program.host_pair_is_far`); under ``jax.vmap`` (the batched
            strategy of `jfmaps.matching.batch` on GPUs) it is a ``jax.lax.cond`` and both
            branches run. The near pairs' maps are unchanged. Default True.
        consensus_finalists: on pairs whose spectral gap is at least ``isometry_gap``, this
            many starts whose screened point maps agree most with the other starts' (the
            share of the final samples that two maps send within
            `jfmaps.matching.select.CONSENSUS_RADIUS` of each other, mean over the starts the
            orientation filter keeps and of finite defect;
            `jfmaps.matching.select.start_consensus`) join the finalists, compared with them
            as they are; 0: none. Near pairs are unchanged: one branch runs (as for
            ``wide_seeds``); under ``jax.vmap`` both run.
            Default `DEFAULT_CONSENSUS_FINALISTS`.
        far_coarse: with coarse seeds, pairs far from an isometry screen their wide seeds
            a second time with ZoomOut's coarse step too, in slots of their own (the seed
            slots double, ``coarse_far``), and the coarse seed of smallest screened defect
            that the orientation filter keeps joins their finalists by the near pairs' rule;
            near pairs' maps unchanged. Default True.
        coarse_margin: with coarse seeds (``coarse_seeds``), the coarse finalist's score
            counts this much less: it is kept only when it beats the others clearly (a
            coarse seed in the basin of another finalist scores within 0.013 of it on the
            choice sample; the right starts it recovered, by 0.020-0.030). Default
            `DEFAULT_COARSE_MARGIN`.
        finalist_residual, finalist_margin: a finalist whose score is within
            ``finalist_margin`` of the best one's and whose residual of the fine signals
            (signed mean curvature, highest WKS energies) is below ``finalist_residual``
            times the best one's is kept instead
            (`jfmaps.matching.select.residual_tiebreak`); ``finalist_residual=0``: the
            score decides. Only on pairs whose spectral gap
            (`jfmaps.matching.select.spectral_gap`) is below ``isometry_gap``.
            Defaults `DEFAULT_FINALIST_RESIDUAL`, `DEFAULT_FINALIST_MARGIN`,
            `DEFAULT_ISOMETRY_GAP`.

    Example:
        >>> cfg = MatchConfig.from_flat(k=40, refine="icp", icp_iters=5)
        >>> cfg.fit.k, cfg.refine
        (40, ICP(icp_iters=5))
    """

    basis: BasisConfig = BasisConfig()
    descriptors: DescriptorConfig = DescriptorConfig()
    fit: FitConfig = FitConfig()
    refine: Refinement = ZoomOut()
    search: PrecisionKind = setting("float32", "search", "precision of the nearest-neighbour searches")
    adjoint: bool = setting(False, "adjoint", "adjoint point-map conversion")
    candidates: tuple[tuple[float, float], ...] | None = setting(
        None,
        "candidates",
        "further w_comm:w_orient weight pairs to fit and score, comma-separated "
        "(e.g. 0.1:1e-3); 'none' for only the given weights; default: the recipe's",
    )
    shortlist: int = setting(
        DEFAULT_SHORTLIST,
        "shortlist",
        "starts of smallest spectral defect whose point maps are compared by coverage (1: the smallest defect)",
    )
    finalists: int = setting(
        DEFAULT_FINALISTS,
        "finalists",
        "shortlisted starts of largest coverage refined to k_final on the final samples and compared by coverage "
        "again (1: the screened coverage decides)",
    )
    finish_steps: int = setting(
        DEFAULT_FINISH_STEPS,
        "finish_steps",
        "with finalists: the last ZoomOut steps run in full from the kept finalist's map (0: none; "
        "more than ZoomOut has: the whole ZoomOut from the fit's size)",
    )
    repair_finalists: int = setting(
        DEFAULT_REPAIR_FINALISTS,
        "repair_finalists",
        "with finalists: repaired starts of smallest defect that join them whatever their coverage (0: none)",
    )
    finalist_defect: float = setting(
        DEFAULT_FINALIST_DEFECT,
        "finalist_defect",
        "with finalists: weight of their refined maps' spectral defect against their coverage (0: coverage alone)",
    )
    finalist_residual: float = setting(
        DEFAULT_FINALIST_RESIDUAL,
        "finalist_residual",
        "with finalists: one that carries the curvature and the highest WKS energies with less than this fraction "
        "of the best-scored one's residual, its score within finalist_margin, is kept instead (0: the score decides)",
    )
    finalist_margin: float = setting(
        DEFAULT_FINALIST_MARGIN,
        "finalist_margin",
        "with finalists: how far below the best score a finalist with a smaller residual may be and be kept",
    )
    permute_seeds: bool = setting(
        True,
        "permute_seeds",
        "on pairs whose spectral gap is at least isometry_gap, the sign seeds follow the order of the first "
        "eigenfunctions that the screened descriptor fits carry",
    )
    wide_seeds: bool = setting(
        True,
        "wide_seeds",
        "with permute_seeds: on those pairs the seeds span one more eigenfunction (twice as many; the near "
        "pairs' seeds unchanged)",
    )
    consensus_finalists: int = setting(
        DEFAULT_CONSENSUS_FINALISTS,
        "consensus_finalists",
        "with finalists, on pairs whose spectral gap is at least isometry_gap: the starts of most consensus "
        "with the others that join the finalists (0: none)",
    )
    far_coarse: bool = setting(
        True,
        "far_coarse",
        "with coarse seeds: pairs far from an isometry screen their wide seeds again with the coarse step too, "
        "the one of smallest defect a finalist if below every other start's",
    )
    coarse_margin: float = setting(
        DEFAULT_COARSE_MARGIN,
        "coarse_margin",
        "with coarse seeds (coarse_step): the coarse finalist is kept only if its score beats the others' by more "
        "than this",
    )
    isometry_gap: float = setting(
        DEFAULT_ISOMETRY_GAP,
        "isometry_gap",
        "pairs whose eigenvalues 1..50 differ by less than this mean |log| ratio are near-isometric: their "
        "finalists' ties are broken by the residuals; the others' sign seeds are permuted (permute_seeds)",
    )

    def __post_init__(self):
        check_int(self, "shortlist", "finalists")
        check_int(self, "finish_steps", "repair_finalists", "consensus_finalists", minimum=0)
        check_number(self, "finalist_defect", "finalist_residual", "finalist_margin", "coarse_margin", "isometry_gap")
        if self.search not in get_args(PrecisionKind):
            raise ValueError(f"search must be one of {get_args(PrecisionKind)}, got {self.search!r}")
        if not isinstance(self.refine, tuple(_REFINE_KINDS.values())):
            raise ValueError(f"refine must be ZoomOut, ICP or NoRefine, got {self.refine!r}")
        self.refine.check_fit(self.fit.k)
        if self.screens and not (self.seed_count < self.screen_size and self.fit.k < self.screen_size):
            raise ValueError(
                f"need seeds < screen_k and k < screen_k (every start is refined past its size), got "
                f"seeds={self.seed_count}, k={self.fit.k}, screen_k={self.screen_size}"
            )
        cands = self.candidates
        if cands is not None:
            ok = isinstance(cands, tuple) and all(
                isinstance(c, tuple)
                and len(c) == 2
                and all(isinstance(w, (int, float)) and not isinstance(w, bool) and w >= 0 for w in c)
                for c in cands
            )
            if not ok:
                raise ValueError(
                    f"candidates must be a tuple of (w_comm, w_orient) pairs of non-negative numbers, got {cands!r}"
                )
            if cands and self.fit.solver != "comm":
                raise ValueError("candidate weights need solver='comm'; use candidates=() with solver='std'")

    @property
    def refine_kind(self) -> RefineKind:
        return next(name for name, cls in _REFINE_KINDS.items() if isinstance(self.refine, cls))

    @property
    def k_out(self) -> int:
        """Size of the returned map: k_final after ZoomOut, else the fit's k."""
        return self.refine.k_out(self.fit.k)

    @property
    def k_descr(self) -> int:
        """Eigenpairs the descriptors use: ``max(descriptors.k_descr, fit.k)``."""
        return max(self.descriptors.k_descr, self.fit.k)

    @property
    def k_basis(self) -> int:
        """Eigenpairs each shape needs."""
        return max(self.k_descr, self.k_out)

    def for_pair(self, n1: int, n2: int) -> MatchConfig:
        """This recipe with the basis method settled for a pair of n1, n2 vertices: a pair
        takes one path, so "auto" is settled by the larger mesh (`BasisConfig.method_for`)."""
        method = self.basis.method_for(max(n1, n2))
        return dataclasses.replace(self, basis=dataclasses.replace(self.basis, basis=method))

    def zoomout_samples(self, n1: int, n2: int) -> int:
        """ZoomOut samples per shape for a pair of n1, n2 vertices (0: all vertices, or no
        ZoomOut in the recipe); `ZoomOut.samples_for`."""
        return self.refine.samples_for(n1, n2)

    @property
    def seed_count(self) -> int:
        """K of ZoomOut's sign seeds: ``refine.seeds``, by default `DEFAULT_SEEDS` when the
        fit has an orientation term (else 0); 0 without ZoomOut."""
        return self.refine.seeds_for(self.fit.orient)

    @property
    def n_seeds(self) -> int:
        """Slots of ZoomOut's sign seeds (`jfmaps.matching.refine.sign_seeds`): ``2^(K-1)``,
        ``2^K`` with wide seeds (``permute_seeds`` and ``wide_seeds``), twice that with
        ``coarse_far``, or 0."""
        if not self.seed_count:
            return 0
        return 2 ** (self.seed_count - (0 if self.widens_seeds else 1)) * (2 if self.coarse_far else 1)

    @property
    def widens_seeds(self) -> bool:
        """True when the seeds of pairs far from an isometry span K + 1 eigenfunctions."""
        return bool(self.seed_count) and self.permute_seeds and self.wide_seeds

    @property
    def screen_size(self) -> int:
        """Size up to which ZoomOut's starts are screened: ``refine.screen_k``, by default
        `SCREEN_K` within ``k < screen_k <= k_final``."""
        z = self.refine
        if not isinstance(z, ZoomOut):
            raise ValueError(f"only ZoomOut screens its starts; the recipe has refine={self.refine_kind!r}")
        if z.screen_k is not None:
            return z.screen_k
        return min(z.k_final, max(SCREEN_K, self.fit.k + 1))

    @property
    def screens(self) -> bool:
        """True when ZoomOut starts from several maps (weight candidates or sign seeds),
        which are screened on samples before one is refined in full."""
        return self.refine.screens and 1 + len(self.extra_candidates) + self.n_seeds > 1

    @property
    def breaks_ties(self) -> bool:
        """True when the finalists' near ties are broken by their fine-signal residuals
        (the shapes carry their curvature, ``Shape.curvature``)."""
        return self.compares_finalists and self.finalist_residual > 0

    @property
    def coarse_seeds(self) -> bool:
        """True when a near pair's spare seed slots (under ``widens_seeds``) hold the
        diagonal sign seeds screened again with ZoomOut's step ``refine.coarse_step``, and
        the one of smallest screened defect that the orientation filter keeps joins the
        finalists when that defect is below every other start's there
        (`jfmaps.matching.program.compare_finalists`)."""
        # (``compares_finalists`` spelt out: under wide seeds the recipe has seeds, so it
        # screens if its refinement does; and ``compares_finalists`` counts the slots, which
        # `coarse_far` doubles)
        z = self.refine
        return (
            self.widens_seeds
            and bool(getattr(z, "coarse_step", 0))
            and z.screens
            and self.finalists > 1
            and self.shortlist > 1
        )

    @property
    def coarse_far(self) -> bool:
        """True when, beside the near pairs' coarse seeds (``coarse_seeds``), a pair far from
        an isometry screens its wide seeds again with the coarse step in slots of their own
        (``far_coarse``), the one of smallest screened defect the orientation filter keeps
        joining its finalists by the near pairs' rule; the slots double."""
        return self.far_coarse and self.coarse_seeds

    @property
    def nominates_by_consensus(self) -> bool:
        """True when, on pairs far from an isometry, the starts of most consensus join the
        finalists (``consensus_finalists``; the shapes carry the positions of their final
        samples, ``Shape.final_points``)."""
        return self.compares_finalists and self.consensus_finalists > 0

    @property
    def compares_finalists(self) -> bool:
        """True when ZoomOut screens its starts and refines ``finalists > 1`` of them to the
        final size before the choice (on `FAST_ZOOMOUT_SAMPLES` samples per shape); the
        finalists are ranked by coverage, so a shortlist of one has none."""
        return self.screens and self.finalists > 1 and self.shortlist > 1

    @property
    def finish_size(self) -> int:
        """Size of the kept finalist's leading block from which its map is finished by the
        last ``finish_steps`` steps of ZoomOut: ``k_final - finish_steps * zoomout_step``, at
        least the fit's k (``k_final``: the finalist's map is kept as it is)."""
        z = self.refine
        if not isinstance(z, ZoomOut):
            raise ValueError(f"only ZoomOut has finalists; the recipe has refine={self.refine_kind!r}")
        return max(self.fit.k, z.k_final - self.finish_steps * z.zoomout_step)

    @property
    def n_repairs(self) -> int:
        """Reversed starts repaired (`ZoomOut.repairs`) when ZoomOut screens its starts and
        the fit has an orientation term; else 0."""
        if not self.screens or self.fit.orient == "none" or not isinstance(self.refine, ZoomOut):
            return 0
        return self.refine.repairs

    @property
    def extra_candidates(self) -> tuple[tuple[float, float], ...]:
        """The further ``(w_comm, w_orient)`` pairs fitted besides the given weights."""
        if self.candidates is None:
            return DEFAULT_CANDIDATES if self.fit.solver == "comm" else ()
        return self.candidates

    # --- the flat names -------------------------------------------------------------
    def to_flat(self) -> dict:
        """The recipe as flat names (those of `from_flat` and the CLI flags)."""
        flat = {"refine": self.refine_kind}
        for record in (self.basis, self.descriptors, self.fit, self.refine, self):
            for f in dataclasses.fields(record):
                if "flat" in f.metadata:
                    flat[f.metadata["flat"]] = getattr(record, f.name)
        return flat

    @classmethod
    def from_flat(cls, **flat) -> MatchConfig:
        """A recipe from flat names (defaults for the others); see `replace`."""
        return cls().replace(**flat)

    def replace(self, **flat) -> MatchConfig:
        """This recipe with some flat names replaced.

        ``refine`` picks the refinement record; a field of another refinement (say
        ``icp_iters`` with ``refine="zoomout"``) is refused. Switching to
        ``solver="std"`` turns the orientation term off unless ``orient`` is given.

        Raises:
            ValueError: an unknown name, a field of another refinement, or an invalid
                value (the message names the flat name).
        """
        unknown = set(flat) - set(FLAT_NAMES)
        if unknown:
            raise ValueError(f"unknown recipe settings {sorted(unknown)}; known: {sorted(FLAT_NAMES)}")
        kind = flat.get("refine", self.refine_kind)
        if kind not in _REFINE_KINDS:
            raise ValueError(f"refine must be one of {tuple(_REFINE_KINDS)}, got {kind!r}")
        refine_cls = _REFINE_KINDS[kind]
        conflict = _other_refinement_field(flat, kind)
        if conflict:
            name, need = conflict
            raise ValueError(f"{name} belongs to refine={need!r}, but the recipe has refine={kind!r}")
        if flat.get("solver") == "std" and "orient" not in flat:
            flat = {**flat, "orient": "none"}
        current = self.to_flat()
        if refine_cls is not type(self.refine):
            current = {n: v for n, v in current.items() if FLAT_NAMES.get(n, (None,))[0] is not type(self.refine)}
        values = {**current, **flat}

        def build(record_cls):
            kwargs = {
                f.name: values[f.metadata["flat"]]
                for f in dataclasses.fields(record_cls)
                if f.metadata.get("flat") in values
            }
            return record_cls(**kwargs)

        top = {f.name: values[f.metadata["flat"]] for f in dataclasses.fields(MatchConfig) if "flat" in f.metadata}
        return MatchConfig(
            basis=build(BasisConfig),
            descriptors=build(DescriptorConfig),
            fit=build(FitConfig),
            refine=build(refine_cls),
            **top,
        )


def _flat_names() -> dict[str, tuple[type, dataclasses.Field | None]]:
    names: dict[str, tuple[type, dataclasses.Field | None]] = {}
    for cls in (BasisConfig, DescriptorConfig, FitConfig, ZoomOut, ICP, MatchConfig):
        for f in dataclasses.fields(cls):
            if "flat" in f.metadata:
                names[f.metadata["flat"]] = (cls, f)
    names["refine"] = (MatchConfig, None)
    return names


FLAT_NAMES = _flat_names()  # flat name -> (record class, field)


def _other_refinement_field(flat: dict, kind: RefineKind) -> tuple[str, str] | None:
    """The first flat name in ``flat`` that belongs to a refinement other than ``kind``,
    with that refinement's name; None when there is none."""
    for name in flat:
        owner = FLAT_NAMES[name][0]
        if owner in _REFINE_KINDS.values() and owner is not _REFINE_KINDS[kind]:
            return name, next(k for k, c in _REFINE_KINDS.items() if c is owner)
    return None


WEIGHT_FLAGS = {  # flat name -> (FmapWeights field, help)
    "w_desc": ("desc", "descriptor preservation weight"),
    "w_lap": ("lap", "Laplacian commutativity weight"),
    "w_comm": ("comm", "descriptor commutativity weight"),
    "w_orient": ("orient", "orientation weight"),
}


def check_weights(weights: FmapWeights) -> None:
    """Host-side check of energy weights: finite, non-negative, not all zero; WKS scales
    (``weights.wks``), when given, finite with positions in [0, 1].

    Raises:
        ValueError: naming the offending term.
    """
    import numpy as np

    if weights.wks is not None:
        t, ls = np.asarray(weights.wks.positions, dtype=float), np.asarray(weights.wks.log_sigma, dtype=float)
        if not (np.all(np.isfinite(t)) and np.all((t >= 0) & (t <= 1)) and np.all(np.isfinite(ls))):
            raise ValueError(f"the WKS positions must lie in [0, 1] and log_sigma be finite, got {t}, {ls}")

    total = 0.0
    for name in ("desc", "lap", "comm", "orient"):
        w = np.asarray(getattr(weights, name), dtype=float)
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"the {name} weight must be finite and non-negative, got {w}")
        if name != "orient":
            total += float(np.sum(w))
    if total <= 0:
        raise ValueError("the desc, lap and comm weights are all zero: nothing to fit")


# --- CLI ------------------------------------------------------------------------------
def parse_candidates(text: str) -> tuple[tuple[float, float], ...]:
    """``--candidates``: ``'none'`` or comma-separated ``W_COMM:W_ORIENT`` pairs."""
    if text.strip().lower() == "none":
        return ()
    try:
        pairs = tuple(tuple(float(w) for w in item.split(":")) for item in text.split(","))
    except ValueError:
        pairs = ((),)
    if not pairs or any(len(p) != 2 for p in pairs):
        raise ValueError(
            f"--candidates {text!r} is not 'none' or a comma-separated list of W_COMM:W_ORIENT; "
            "write e.g. --candidates 0.1:1e-3"
        )
    return cast(tuple[tuple[float, float], ...], pairs)  # every pair has two entries (checked above)
