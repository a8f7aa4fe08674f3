"""``jfmaps train MANIFEST --split NAME [--sets A,B] --out model.npz``: learned descriptors
(DiffusionNet) trained through the functional-map layer on a manifest's pairs,
unsupervised by default (no ground truth read; ``--w-supervised`` > 0 adds the map loss
against it), written as a model file (`jfmaps.features.model`); host-only.
"""

from __future__ import annotations

import json
from pathlib import Path

from jfmaps.cli.common import add_json_flag, add_no_cache_flag, add_sets_flag, cache_dir, check_out, parse_sets


def add_parser(subparsers) -> None:
    from jfmaps.cli.flags import add_record_flags
    from jfmaps.features.losses import LossWeights
    from jfmaps.features.shapes import FeatureSettings
    from jfmaps.features.train import TrainSettings

    p = subparsers.add_parser("train", help="train learned descriptors (DiffusionNet) through the functional-map layer")
    p.add_argument("manifest", help="manifest.json of a dataset (or its folder), in the format of the shared data")
    p.add_argument("--split", required=True, help="the manifest's split, e.g. train")
    add_sets_flag(p)
    p.add_argument("--out", required=True, help=".npz output: the model (parameters, settings, training record)")
    p.add_argument("--val", type=int, help="validation pairs for early stopping (default: a tenth)")
    p.add_argument("--checkpoint", help="checkpoint file, written at each validation; a run resumes from it")
    add_record_flags(p.add_argument_group("model"), FeatureSettings)
    add_record_flags(p.add_argument_group("training"), TrainSettings)
    add_record_flags(p.add_argument_group("loss"), LossWeights)
    add_no_cache_flag(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from jfmaps.cli.flags import record_from_args
    from jfmaps.data.datasets import open_dataset
    from jfmaps.features.data import prepare_feature_data
    from jfmaps.features.losses import LossWeights
    from jfmaps.features.model import save_model
    from jfmaps.features.shapes import FeatureSettings
    from jfmaps.features.train import TrainSettings, train_features

    settings = record_from_args(args, FeatureSettings)
    training = record_from_args(args, TrainSettings)
    weights = record_from_args(args, LossWeights)
    dataset = open_dataset(args.manifest, args.split, parse_sets(args))
    out = Path(args.out)
    inputs = list(dataset.inputs)
    check_out(out, inputs)
    if args.checkpoint:
        check_out(Path(args.checkpoint), inputs + [out], flag="--checkpoint")
    if out.exists():
        raise ValueError(f"--out {out} exists; choose another name or remove it")
    data = prepare_feature_data(
        dataset,
        settings,
        val=args.val,
        seed=training.seed,
        supervised=float(weights.supervised) > 0,
        cache_dir=cache_dir(args),
    )
    record = {
        "command": " ".join(["jfmaps", *map(str, args.argv)]),
        "manifest": str(args.manifest),
        "split": args.split,
        "sets": sorted({spec.set_name for spec in dataset.pairs}),
    }
    result = train_features(
        data.shapes,
        data.train_pairs,
        data.val_pairs,
        settings,
        training,
        weights,
        C_gt=data.C_gt,
        checkpoint=args.checkpoint,
        record=record,
    )
    save_model(out, result.model)
    report = {
        "out": str(out),
        "shapes": len(data.shapes),
        "train_pairs": len(data.train_pairs),
        "val_pairs": len(data.val_pairs),
        "steps_run": result.steps_run,
        "best_step": result.best_step,
        "stopped_early": result.stopped_early,
        "resumed_from": result.resumed_from,
        "history": result.history,
        "compile_s": result.compile_s,
        "step_s": result.step_s,
        "total_s": result.total_s,
    }
    if args.json:
        print(json.dumps(report))
    else:
        last = result.history[-1] if result.history else None
        val = "" if last is None or last["val"] is None else f", validation loss {last['val']['total']:.4g}"
        print(
            f"wrote {out}: {result.steps_run} steps on {len(data.train_pairs)} pairs of {len(data.shapes)} shapes"
            f"{val} (best at step {result.best_step}), {result.total_s:.0f} s"
        )
    return 0
