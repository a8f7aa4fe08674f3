"""The recipe's command-line flags (host): one flag per `jfmaps.matching.config` field,
generated from the records, and the `MatchConfig` of parsed flags.
"""

from __future__ import annotations

import argparse
import dataclasses

from jfmaps.cli.flags import flag_kwargs
from jfmaps.fmap import FmapWeights
from jfmaps.matching.config import (
    _REFINE_KINDS,
    DEFAULT_WEIGHTS,
    FLAT_NAMES,
    WEIGHT_FLAGS,
    MatchConfig,
    _other_refinement_field,
    check_weights,
    parse_candidates,
)


def add_recipe_flags(parser: argparse.ArgumentParser) -> None:
    """Add one flag per recipe field (``--k``, ``--k-descr``, ``--refine``, ...) and per
    energy weight (``--w-desc``, ...), generated from the records. Flags default to
    "not given" (the record's default applies); see `recipe_from_args`."""
    from jfmaps.cli.settings_file import add_settings_file_flags

    add_settings_file_flags(parser)
    group = parser.add_argument_group("recipe")
    group.add_argument("--refine", choices=tuple(_REFINE_KINDS), default=None, help="refinement (default zoomout)")
    for name, (cls, f) in FLAT_NAMES.items():
        if f is not None:
            group.add_argument("--" + name.replace("_", "-"), dest=name, default=None, **flag_kwargs(cls, f))
    d = DEFAULT_WEIGHTS
    for name, (attr, help_text) in WEIGHT_FLAGS.items():
        group.add_argument(
            "--" + name.replace("_", "-"),
            dest=name,
            type=float,
            default=None,
            help=f"{help_text} (default {getattr(d, attr)})",
        )


def given_recipe_flags(args: argparse.Namespace) -> dict:
    """The recipe and weight flags given on the command line, by flat name."""
    return {n: getattr(args, n) for n in list(FLAT_NAMES) + list(WEIGHT_FLAGS) if getattr(args, n, None) is not None}


def _as_flags(message: str) -> str:
    """A record's message in the CLI's words: ``k_final must ...`` -> ``--k-final must ...``."""
    import re

    names = "|".join(sorted(FLAT_NAMES, key=len, reverse=True))
    return re.sub(rf"\b({names})\b(?=( must|=| belongs| \())", lambda m: "--" + m.group(1).replace("_", "-"), message)


def recipe_from_args(
    args: argparse.Namespace, base: MatchConfig | None = None, weights: FmapWeights | None = None
) -> tuple[MatchConfig, FmapWeights]:
    """The `MatchConfig` and `FmapWeights` of parsed `add_recipe_flags` flags, on top of
    ``base`` and ``weights`` (defaults: the default recipe and `DEFAULT_WEIGHTS`).

    Raises:
        ValueError: one line naming the flag and what it needs (e.g. ``--orient
            preserve needs --solver comm``).
    """
    given = given_recipe_flags(args)
    flat = {n: v for n, v in given.items() if n in FLAT_NAMES}
    if isinstance(flat.get("candidates"), str):
        flat["candidates"] = parse_candidates(flat["candidates"])
    weights = weights or DEFAULT_WEIGHTS
    for name, (attr, _) in WEIGHT_FLAGS.items():
        if name in given:
            weights = dataclasses.replace(weights, **{attr: given[name]})
    kind = flat.get("refine", (base or MatchConfig()).refine_kind)
    conflict = _other_refinement_field(flat, kind)
    if conflict:
        name, need = conflict
        raise ValueError(f"--{name.replace('_', '-')} needs --refine {need} (the recipe has --refine {kind})")
    solver = flat.get("solver", (base or MatchConfig()).fit.solver)
    if solver == "std":
        if flat.get("orient", "none") != "none":
            raise ValueError(f"--orient {flat['orient']} needs --solver comm")
        if flat.get("candidates"):
            raise ValueError("--candidates needs --solver comm")
    try:
        config = (base or MatchConfig()).replace(**flat)
    except ValueError as e:
        raise ValueError(_as_flags(str(e))) from None
    check_weights(weights)
    return config, weights
