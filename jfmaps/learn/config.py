"""The settings of a training run (`LearnConfig`): steps, optimiser, minibatches, penalty,
the scales learned besides the per-descriptor weights, the loss, early stopping and the
seed. One name per setting: the field, the keyword of `jfmaps.learn.learn` and the flag
of ``jfmaps learn``; the defaults are those measured in bench/RESULTS.md ("Descriptor
weights learned through the solver")."""

from __future__ import annotations

import dataclasses
from typing import Any

from jfmaps.learn.losses import TAU, LossKind
from jfmaps.learn.params import TERMS
from jfmaps.records import check_choices, check_int, check_number, replace_flat, setting, to_flat

STEPS = 200
LR = 0.1
BATCH_SIZE = 4
REG = 0.01
# the orientation scale is kept: the map loss drives it down and breaks TOSCA (bench/RESULTS.md)
LEARN_TERMS = ("lap", "comm")
LOSS: LossKind = "geodesic"
EVAL_EVERY = 5
PATIENCE = 6


def parse_terms(text: str) -> tuple[str, ...]:
    """Term scales named on a command line: "none", "all" or comma-separated `TERMS`.

    Raises:
        ValueError: a name that is not one of `TERMS`.
    """
    text = text.strip()
    names = () if text == "none" else TERMS if text == "all" else tuple(t.strip() for t in text.split(",") if t.strip())
    if not set(names) <= set(TERMS):
        raise ValueError(f"--learn-terms {text}: term scales are none, all, or names from {','.join(TERMS)}")
    return names


@dataclasses.dataclass(frozen=True)
class LearnConfig:
    """How descriptor weights are learned (`jfmaps.learn.learn_weights` has the details).

    Attributes:
        steps: most optimisation steps.
        lr: Adam's learning rate (on log-weights).
        batch_size: pairs per minibatch.
        reg: weight of the penalty on the log-weights' spread.
        learn_terms: the term scales learned too, names from `jfmaps.learn.TERMS`.
        loss: ``"map"`` or ``"geodesic"`` (the soft point map's geodesic error).
        tau: the soft point map's temperature.
        eval_every: steps between validation checks.
        patience: validation checks without improvement before stopping.
        seed: seed of the validation split and of the minibatch order.
        val: validation pairs (None: a fifth of the pairs).
        learn_descriptors: also learn the WKS energies' positions and bandwidth.

    Example:
        >>> LearnConfig().replace(steps=50, loss="map").loss
        'map'
    """

    steps: int = setting(STEPS, "steps", "most steps")
    lr: float = setting(LR, "lr", "Adam's learning rate")
    batch_size: int = setting(BATCH_SIZE, "batch_size", "pairs per step")
    reg: float = setting(REG, "reg", "penalty on the log-weights' spread")
    learn_terms: tuple[str, ...] = setting(
        LEARN_TERMS,
        "learn_terms",
        f"term scales learned too: none, all, or names from {','.join(TERMS)}",
        parse=parse_terms,
    )
    loss: LossKind = setting(
        LOSS,
        "loss",
        "training loss: distance to the ground-truth map, or the soft point map's geodesic error",
    )
    tau: float = setting(TAU, "tau", "temperature of the geodesic loss's soft point map")
    eval_every: int = setting(EVAL_EVERY, "eval_every", "steps between validation checks")
    patience: int = setting(PATIENCE, "patience", "validation checks without improvement before stopping")
    seed: int = setting(0, "seed", "seed of the validation split and the minibatches")
    val: int | None = setting(None, "val", "validation pairs for early stopping (auto: a fifth)")
    learn_descriptors: bool = setting(
        False, "learn_descriptors", "also learn the WKS energies' positions and bandwidth (stored in the weights file)"
    )

    def __post_init__(self):
        check_choices(self)
        check_int(self, "steps", "batch_size", "eval_every", "patience")
        check_int(self, "seed", minimum=0)
        if self.val is not None:
            check_int(self, "val", minimum=0)
        check_number(self, "lr", "tau", positive=True)
        check_number(self, "reg")
        terms = self.learn_terms
        if not isinstance(terms, tuple) or not set(terms) <= set(TERMS):
            raise ValueError(f"learn_terms must be names from {TERMS}, got {terms!r}")

    def replace(self, **flat: Any) -> LearnConfig:
        """These settings with some replaced by name (ValueError for an unknown name or an
        invalid value)."""
        return replace_flat(self, **flat)

    def to_flat(self) -> dict[str, Any]:
        """The settings by name."""
        return to_flat(self)
