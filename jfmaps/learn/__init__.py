"""Learning the map energy's weights and WKS scales through the exact solver (optax), and the
learned-weights file: the parameters (`jfmaps.learn.params`), the losses
(`jfmaps.learn.losses`), the host preparation of pairs (`jfmaps.learn.data`), the training
loop (`jfmaps.learn.train`) and the weights file (`jfmaps.learn.weights`).
"""

from jfmaps.learn.config import (
    BATCH_SIZE,
    EVAL_EVERY,
    LEARN_TERMS,
    LOSS,
    LR,
    PATIENCE,
    REG,
    STEPS,
    LearnConfig,
    parse_terms,
)
from jfmaps.learn.data import (
    SOFT_SAMPLES,
    TrainingPair,
    prepare_training_pair,
    prepare_training_pairs,
    soft_target,
    split_pairs,
    stack_pairs,
)
from jfmaps.learn.losses import (
    TAU,
    LossKind,
    SoftTarget,
    geodesic_loss,
    map_loss,
    pair_loss,
    sample_geodesic_error,
    training_loss,
)
from jfmaps.learn.params import (
    TERMS,
    WeightParams,
    params_to_weights,
    training_config,
    uniform_params,
    weight_penalty,
)
from jfmaps.learn.train import (
    LearnResult,
    learn,
    learn_weights,
)
from jfmaps.learn.weights import WeightsFile, load_weights, save_weights
