"""What several ``jfmaps`` commands share (host-only): JAX set-up, the basis cache, output
checks, the shared flags (``--json``, ``--no-cache``, ``--up``, ground truth, the match
flags), the recipe of parsed flags, ground truth read from flags, and the match and
evaluation reports. Heavy libraries are imported inside the functions that use them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

JSON_HELP = "print one JSON object on stdout"


def setup_jax() -> None:
    """64-bit JAX with the persistent compilation cache under the jfmaps cache folder."""
    import jax

    from jfmaps.spectral.eigensolve import default_cache_dir

    jax.config.update("jax_enable_x64", True)
    # Persistent compilation cache: a second CLI call reuses the compiled programs.
    jax.config.update("jax_compilation_cache_dir", str(default_cache_dir() / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def warn(message: str) -> None:
    """One warning line on stderr."""
    print(f"jfmaps: warning: {message}", file=sys.stderr)


# ---------------------------------------------------------------------------- flags


def add_json_flag(p: argparse.ArgumentParser, help_text: str = JSON_HELP) -> None:
    p.add_argument("--json", action="store_true", help=help_text)


def add_no_cache_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-cache", action="store_true", help="do not read or write the basis cache")


def add_sets_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sets", help="comma-separated sets of the split (default: all)")


def add_up_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--up",
        choices=("auto", "+x", "-x", "+y", "-y", "+z", "-z"),
        default="auto",
        help="the shapes' up axis in pictures, e.g. --up +y or --up=-z (default: "
        "found from the floor the shape stands on)",
    )


def add_gt_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gt", choices=("identity",), help="shapes share vertex order")
    p.add_argument("--gt-src", help=".vts file on SRC (1-based)")
    p.add_argument("--gt-tgt", help=".vts file on TGT (1-based)")


def add_workers_flag(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help=f"worker processes for {what} (default: the CPUs, at most 8; 0: none)",
    )


def add_points_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--points",
        action="store_true",
        help="take the meshes' vertices as point clouds (faces dropped; files without faces are clouds anyway)",
    )


def load_shapes(args, *files) -> list:
    """The shape files (`jfmaps.mesh.io.load_mesh`), as point clouds with ``--points``."""
    from jfmaps.mesh.io import load_mesh

    return [load_mesh(f, points=getattr(args, "points", False)) for f in files]


def add_features_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--features",
        help="learned-descriptor model (.npz from `jfmaps train`, or `pretrained`: the model shipped with jfmaps): "
        "its descriptors replace the WKS (or join them: --learned join)",
    )
    p.add_argument(
        "--adapt", type=int, help="with --features: adapt the model to the pair by N unsupervised steps first"
    )


def load_features(args, mesh1=None, mesh2=None):
    """The ``--features`` model (`jfmaps.features.load_model`), adapted to the pair
    (mesh1, mesh2) by ``--adapt N`` steps; None without ``--features``."""
    adapt = getattr(args, "adapt", None)
    if adapt is not None and (adapt < 1 or not getattr(args, "features", None)):
        raise ValueError("--adapt N needs N >= 1 and a model (--features)")
    if not getattr(args, "features", None):
        return None
    from jfmaps.features.model import load_model

    model = load_model(args.features)
    if adapt:
        from jfmaps.features.train import adapt_model

        model = adapt_model(model, mesh1, mesh2, adapt, cache_dir=cache_dir(args))
    return model


def add_match_flags(p: argparse.ArgumentParser) -> None:
    """The recipe flags, ``--weights``, ``--landmarks``, ``--no-cache`` and ``--json`` of
    the commands that match a pair (`run_match`)."""
    from jfmaps.cli.recipe_flags import add_recipe_flags

    add_recipe_flags(p)
    p.add_argument(
        "--weights",
        help="learned weights (.npz from `jfmaps learn`): their descriptors and energy apply (a flag "
        "that contradicts them is refused); basis, refinement and search flags apply on top",
    )
    p.add_argument("--landmarks", help="file of landmark pairs: 'src_index tgt_index' per line, 0-based")
    add_features_flag(p)
    add_no_cache_flag(p)
    add_json_flag(p)


def parse_sets(args) -> list[str] | None:
    """The ``--sets`` names, or None when the flag is not given."""
    return None if args.sets is None else [s.strip() for s in args.sets.split(",") if s.strip()]


def paths(*names: str | None) -> list[Path]:
    """The given (non-empty) file names as paths."""
    return [Path(a) for a in names if a]


def cache_dir(args):
    """The basis cache folder, or None under ``--no-cache``."""
    from jfmaps.spectral.eigensolve import default_cache_dir

    return None if args.no_cache else default_cache_dir() / "bases"


def program_cache():
    """The folder of exported match programs (`jfmaps.matching.exported`), beside JAX's
    persistent compilation cache (both kept under ``--no-cache``, which is the basis's)."""
    from jfmaps.spectral.eigensolve import default_cache_dir

    return default_cache_dir() / "programs"


# ---------------------------------------------------------------------------- output checks


def check_out(out: Path, inputs: list[Path], flag: str = "--out") -> None:
    """Refuse an output path that is one of the inputs."""
    for p in inputs:
        if p.exists() and out.exists() and out.resolve() == p.resolve():
            raise ValueError(f"{flag} {out} is one of the inputs; choose another output path")


def check_plot(plot: str | None, inputs: list[Path]) -> Path | None:
    """The ``--plot`` path, checked before any work: not an input, matplotlib present."""
    if plot is None:
        return None
    from jfmaps.viz import require

    check_out(Path(plot), inputs, "--plot")
    require("matplotlib")
    return Path(plot)


# ---------------------------------------------------------------------------- recipe


def recipe(args):
    """(MatchConfig, FmapWeights) of the recipe flags, or of the ``--weights`` file with
    the flags it does not pin on top (`jfmaps.learn.weights.pinned_settings`: a given
    descriptor, fit or weight flag must agree with the file; the basis, the refinement and
    the search may change)."""
    from jfmaps.cli.recipe_flags import recipe_from_args

    if getattr(args, "weights", None) is None:
        return recipe_from_args(args)
    import argparse

    import numpy as np

    from jfmaps.cli.recipe_flags import given_recipe_flags
    from jfmaps.learn.weights import load_weights, pinned_settings
    from jfmaps.matching.config import WEIGHT_FLAGS, parse_candidates

    stored = load_weights(args.weights)
    if getattr(args, "landmarks", None):
        raise ValueError(
            f"--landmarks adds descriptors that the learned weights of {args.weights} do not cover; "
            "match without --weights to use landmarks"
        )
    pinned = pinned_settings(stored.config)
    free = argparse.Namespace(**vars(args))
    for name, value in given_recipe_flags(args).items():
        if name in WEIGHT_FLAGS:
            have = np.asarray(getattr(stored.weights, WEIGHT_FLAGS[name][0]))
            if have.ndim or float(have) != value:
                shown = "learned per descriptor" if have.ndim else f"{float(have):g}"
                raise ValueError(f"--{name.replace('_', '-')} {value:g} contradicts {args.weights} ({name}: {shown})")
            setattr(free, name, None)
        elif name in pinned:
            given = parse_candidates(value) if name == "candidates" else value
            if pinned[name] != given:
                raise ValueError(
                    f"--{name.replace('_', '-')} {value} contradicts {args.weights} ({name}={pinned[name]}): "
                    "the weights were learned with it"
                )
            setattr(free, name, None)
    return recipe_from_args(free, base=stored.config, weights=stored.weights)


def settings_report(config, weights) -> dict:
    """The recipe and weights as one flat JSON-able dict (the CLI's flag names)."""
    import numpy as np

    from jfmaps.matching.config import WEIGHT_FLAGS

    flat = config.to_flat()
    for name, (attr, _) in WEIGHT_FLAGS.items():
        flat[name] = np.asarray(getattr(weights, attr)).tolist()
    if weights.wks is not None:
        flat["wks_positions"] = np.asarray(weights.wks.positions).tolist()
        flat["wks_sigma_scale"] = float(np.exp(weights.wks.log_sigma))
    return flat


# ---------------------------------------------------------------------------- ground truth


def read_gt(args, mesh1, mesh2, *, required: bool, sym_src: str | None = None):
    """The `Correspondence` given by ``--gt`` / ``--gt-src --gt-tgt`` (and a mirror map on
    SRC); None when none is given and ``required`` is false."""
    from jfmaps.data.truth import identity_ground_truth, vts_ground_truth

    if args.gt == "identity":
        if mesh1.n_vertices != mesh2.n_vertices:
            raise ValueError(
                f"--gt identity needs meshes of equal size, got {mesh1.n_vertices} and "
                f"{mesh2.n_vertices} vertices; give --gt-src/--gt-tgt instead"
            )
        return identity_ground_truth(mesh1.n_vertices, sym_src or None)
    if args.gt_src and args.gt_tgt:
        return vts_ground_truth(args.gt_src, args.gt_tgt, mesh1.n_vertices, mesh2.n_vertices, sym1=sym_src or None)
    if required or args.gt_src or args.gt_tgt:
        raise ValueError("give the ground truth: --gt identity, or both --gt-src and --gt-tgt")
    return None


# ---------------------------------------------------------------------------- reports


def run_match(mesh1, mesh2, args, load_s: float, out: Path, report: dict):
    """Match, write the point map to ``out``, add settings and stage times to ``report``;
    returns the `MatchResult`."""
    from jfmaps.data.formats import read_landmarks, write_p2p
    from jfmaps.matching.api import match

    landmarks = None
    if args.landmarks:
        landmarks = read_landmarks(args.landmarks, mesh1.n_vertices, mesh2.n_vertices)
    config, weights = recipe(args)
    res = match(
        mesh1,
        mesh2,
        config,
        weights,
        landmarks=landmarks,
        cache_dir=cache_dir(args),
        program_cache=program_cache(),
        features=load_features(args, mesh1, mesh2),
    )
    write_p2p(out, res.p2p_21)
    times = {"load_s": load_s, **res.timings}
    times["total_s"] = load_s + res.timings["total_s"]
    report.update(
        {
            "out": str(out),
            "n_src": mesh1.n_vertices,
            "n_tgt": mesh2.n_vertices,
            "settings": settings_report(res.config, res.weights),
            **times,
        }
    )
    if landmarks is not None:
        report["n_landmarks"] = int(landmarks.shape[0])
    report["solver"] = {
        "residual": float(res.info.residual),
        "iterations": int(res.info.iterations),
        "converged": bool(res.info.converged),
    }
    return res


def eval_report(mesh1, p2p_21, gt, with_curve: bool, plot: Path | None = None, up: str = "auto") -> dict:
    """The geodesic errors of a point map as a JSON-able dict (and their picture at ``plot``)."""
    from jfmaps.evaluate.errors import error_curve, geodesic_errors

    errs = geodesic_errors(mesh1, p2p_21, gt)
    if plot is not None:
        from jfmaps.viz import plot_error_map

        plot_error_map(mesh1, errs, gt, plot, up=up)
    rep = {
        "mean": errs.mean,
        "mean_sym": errs.mean_sym,
        "flipped": errs.flipped,
        "n_points": int(errs.direct.size),
        "units": "geodesic distance / sqrt(source area)",
        "method": errs.method,
    }
    if with_curve:
        t, frac = error_curve(errs.direct)
        rep["curve"] = {"thresholds": t.tolist(), "fraction": frac.tolist()}
    return rep


def print_eval(rep: dict) -> None:
    """The one line of an `eval_report`."""
    line = f"mean geodesic error: {rep['mean']:.4f}"
    if rep["mean_sym"] != rep["mean"] or rep["flipped"]:
        line += f" (symmetry-aware: {rep['mean_sym']:.4f}{', map is flipped' if rep['flipped'] else ''})"
    print(line + f"  [x sqrt(area), {rep['method']}, {rep['n_points']} points]")
