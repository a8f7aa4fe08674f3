"""The settings of a function transfer between two meshes (`TransferConfig`): the method
(standard, product-preserving of thesis ch. 3, MLP of ch. 4), the map's size and each
method's coefficients or training. One name per setting: the field, the keyword of
`jfmaps.transfer_meshes` and the flag of ``jfmaps transfer``."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

from jfmaps.records import check_choices, check_int, check_number, replace_flat, setting, to_flat
from jfmaps.transfer.mlp import MLP_STEPS
from jfmaps.transfer.product import DEFAULT_CUT, DEFAULT_GAMMA, ProductApproach

TransferMethod = Literal["standard", "product", "mlp"]

DEFAULT_K1 = 30  # source basis functions (constant included)
DEFAULT_K2 = 40  # target basis functions: rectangular, k2 > k1 (thesis ch. 3, 4)


@dataclasses.dataclass(frozen=True)
class TransferConfig:
    """How functions are transferred (`jfmaps.transfer.transfer`).

    Attributes:
        method: ``"standard"``, ``"product"`` (thesis ch. 3) or ``"mlp"`` (ch. 4).
        k1, k2: basis sizes of the (k2, k1) map on the source / target (constant included).
        approach, cut, eps, gamma: the product method's coefficients
            (`jfmaps.transfer.product_coefficients`).
        steps, seed, robust: the MLP method's training (`jfmaps.transfer.mlp_transfer`).

    Example:
        >>> TransferConfig().replace(method="mlp", steps=500).steps
        500
    """

    method: TransferMethod = setting("product", "method", "transfer method")
    k1: int = setting(DEFAULT_K1, "k1", "source basis size")
    k2: int = setting(DEFAULT_K2, "k2", "target basis size")
    approach: ProductApproach = setting(
        "uncertainty",
        "approach",
        "product coefficients: uncertainty (source fit + estimated transfer error), svd (thesis "
        "approach B), ridge or lasso (approach A)",
    )
    cut: float = setting(DEFAULT_CUT, "cut", "svd: relative singular value cut")
    eps: float = setting(1e-3, "eps", "ridge / lasso: relative weight")
    gamma: float = setting(DEFAULT_GAMMA, "gamma", "uncertainty: weight of the estimated transfer error")
    steps: int = setting(MLP_STEPS, "steps", "mlp: most training steps per function")
    seed: int = setting(0, "seed", "mlp: random seed of the initialisation")
    robust: float = setting(
        0.0, "robust", "mlp: weight of the map-uncertainty penalty (0: the thesis' fit; 10 suits doubtful maps)"
    )

    def __post_init__(self):
        check_choices(self)
        check_int(self, "k1", "k2", minimum=2)
        check_int(self, "steps")
        check_int(self, "seed", minimum=0)
        check_number(self, "cut", "eps", positive=True)
        check_number(self, "gamma", "robust")

    def replace(self, **flat: Any) -> TransferConfig:
        """These settings with some replaced by name (ValueError for an unknown name or an
        invalid value)."""
        return replace_flat(self, **flat)

    def to_flat(self) -> dict[str, Any]:
        """The settings by name."""
        return to_flat(self)
