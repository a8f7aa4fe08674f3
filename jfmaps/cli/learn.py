"""``jfmaps learn MANIFEST --split NAME [--sets A,B] --out W.npz``: learn the map energy's
per-descriptor weights (and optionally the WKS energies) through the solver from the pairs
of a manifest with ground truth, written with their recipe for ``--weights``; host-only.
"""

from __future__ import annotations

import json
from pathlib import Path

from jfmaps.cli.common import (
    add_json_flag,
    add_no_cache_flag,
    add_sets_flag,
    cache_dir,
    check_out,
    parse_sets,
    recipe,
    settings_report,
)


def add_parser(subparsers) -> None:
    from jfmaps import learn as learn_module
    from jfmaps.cli.recipe_flags import add_recipe_flags

    p = subparsers.add_parser(
        "learn", help="learn per-descriptor weights through the solver from pairs with ground truth"
    )
    p.add_argument("manifest", help="manifest.json of a dataset (or its folder), in the format of the shared data")
    p.add_argument("--split", required=True, help="the manifest's split, e.g. bench")
    add_sets_flag(p)
    p.add_argument("--out", required=True, help=".npz output: the learned weights and their recipe")
    p.add_argument("--steps", type=int, default=learn_module.STEPS, help=f"most steps (default {learn_module.STEPS})")
    p.add_argument(
        "--lr", type=float, default=learn_module.LR, help=f"Adam's learning rate (default {learn_module.LR})"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the validation split and the minibatches")
    p.add_argument("--val", type=int, help="validation pairs for early stopping (default: a fifth)")
    p.add_argument(
        "--batch-size",
        type=int,
        default=learn_module.BATCH_SIZE,
        help=f"pairs per step (default {learn_module.BATCH_SIZE})",
    )
    p.add_argument(
        "--reg",
        type=float,
        default=learn_module.REG,
        help=f"penalty on the log-weights' spread (default {learn_module.REG})",
    )
    p.add_argument(
        "--learn-terms",
        default=",".join(learn_module.LEARN_TERMS) or "none",
        help="term scales learned too: none, all, or names from "
        f"{','.join(learn_module.TERMS)} (default {','.join(learn_module.LEARN_TERMS) or 'none'})",
    )
    p.add_argument(
        "--loss",
        choices=("map", "geodesic"),
        default=learn_module.LOSS,
        help=f"training loss: the map's distance to the ground-truth map, or the soft point map's "
        f"geodesic error (default {learn_module.LOSS})",
    )
    p.add_argument(
        "--tau",
        type=float,
        default=learn_module.TAU,
        help=f"temperature of the geodesic loss's soft point map (default {learn_module.TAU})",
    )
    p.add_argument(
        "--patience",
        type=int,
        default=learn_module.PATIENCE,
        help="validation checks without improvement before stopping",
    )
    p.add_argument(
        "--learn-descriptors",
        action="store_true",
        help="also learn the WKS energies' positions and bandwidth (stored in the weights file)",
    )
    add_recipe_flags(p)
    add_no_cache_flag(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from jfmaps.data.shared import manifest_pairs
    from jfmaps.learn.train import learn, parse_terms
    from jfmaps.learn.weights import save_weights

    manifest, out = Path(args.manifest), Path(args.out)
    check_out(out, [manifest, manifest / "manifest.json"])
    if out.suffix != ".npz":
        raise ValueError(f"--out {out}: learned weights are written as .npz; name it *.npz")
    config, base = recipe(args)
    sets = parse_sets(args)
    pairs = manifest_pairs(manifest, args.split, sets)
    res = learn(
        pairs,
        config,
        base,
        n_val=args.val,
        seed=args.seed,
        cache_dir=cache_dir(args),
        steps=args.steps,
        lr=args.lr,
        batch_size=args.batch_size,
        reg=args.reg,
        learn_terms=parse_terms(args.learn_terms),
        loss=args.loss,
        tau=args.tau,
        patience=args.patience,
        learn_descriptors=args.learn_descriptors,
    )
    training = {"manifest": str(manifest), "split": args.split, "sets": sets, **res.summary()}
    save_weights(out, res.config, res.weights, training)
    start, best = res.history[0]["val"], min((h["val"] for h in res.history if h["val"] is not None), default=None)
    if args.json:
        print(json.dumps({"out": str(out), "settings": settings_report(res.config, res.weights), **training}))
    else:
        line = (
            f"wrote {out}: {np.size(res.weights.desc)} descriptor weights"
            + (" and their WKS scales" if res.weights.wks is not None else "")
            + f" learned on {len(res.train_pairs)} pairs "
            f"in {res.steps_run} steps ({res.total_s:.1f} s, {res.step_s:.2f} s per step)"
        )
        if best is not None:
            line += f"; validation loss {start:.4f} -> {best:.4f} on {len(res.val_pairs)} pairs (step {res.best_step})"
        print(line)
    return 0
