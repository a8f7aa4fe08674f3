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
    from jfmaps.cli.flags import add_record_flags
    from jfmaps.cli.recipe_flags import add_recipe_flags
    from jfmaps.learn.config import LearnConfig

    p = subparsers.add_parser(
        "learn", help="learn per-descriptor weights through the solver from pairs with ground truth"
    )
    p.add_argument("manifest", help="manifest.json of a dataset (or its folder), in the format of the shared data")
    p.add_argument("--split", required=True, help="the manifest's split, e.g. bench")
    add_sets_flag(p)
    p.add_argument("--out", required=True, help=".npz output: the learned weights and their recipe")
    add_record_flags(p.add_argument_group("training"), LearnConfig)
    add_recipe_flags(p)
    add_no_cache_flag(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from jfmaps.cli.flags import record_from_args
    from jfmaps.data.shared import manifest_pairs
    from jfmaps.learn.config import LearnConfig
    from jfmaps.learn.train import learn
    from jfmaps.learn.weights import save_weights

    manifest, out = Path(args.manifest), Path(args.out)
    check_out(out, [manifest, manifest / "manifest.json"])
    if out.suffix != ".npz":
        raise ValueError(f"--out {out}: learned weights are written as .npz; name it *.npz")
    settings = record_from_args(args, LearnConfig)
    config, base = recipe(args)
    sets = parse_sets(args)
    pairs = manifest_pairs(manifest, args.split, sets)
    res = learn(pairs, config, base, settings, cache_dir=cache_dir(args))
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
