"""Data (host): datasets (manifests, folders of meshes), ground truth, the shared benchmark data
and the embedded sample pair, and the text formats of maps, landmarks and functions.
"""

from jfmaps.data.datasets import Dataset, PairSpec, ShapePair, manifest_splits, open_dataset, read_folder, read_manifest
from jfmaps.data.formats import (
    read_functions,
    read_indices,
    read_landmarks,
    read_p2p,
    read_vts,
    save_functions,
    write_p2p,
)
from jfmaps.data.shared import find_shared_data, load_sample_pair, load_shared_pair, manifest_pairs, shared_pairs
from jfmaps.data.truth import load_ground_truth, load_pair
