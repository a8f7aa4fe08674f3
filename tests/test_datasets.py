import numpy as np
import pytest
from conftest import SHARED

from jfmaps import geodesic_errors, load_sample_pair, load_shared_pair, shared_pairs

needs_shared = pytest.mark.skipif(SHARED is None, reason="shared data not available")


def test_sample_pair():
    pair = load_sample_pair()
    assert pair.mesh1.n_vertices == pair.mesh2.n_vertices == 4344
    sym = pair.gt.idx1_sym
    assert (sym[sym] == np.arange(4344)).mean() > 0.6  # nearest-vertex mirror: 69% involutive
    assert (sym != np.arange(4344)).mean() > 0.9


@needs_shared
@pytest.mark.filterwarnings("ignore::jfmaps.MeshWarning")
@pytest.mark.parametrize(
    "split, set_name",
    [("tests", "tosca_wolf"), ("tests", "faust_cross"), ("tests", "scape_orig"), ("bench", "tosca_5k")],
)
@pytest.mark.slow
def test_shared_pairs_load_and_gt_scores_zero(split, set_name):
    a, b = shared_pairs(split, set_name, root=SHARED)[0]
    pair = load_shared_pair(split, set_name, a, b, root=SHARED)
    gt = pair.gt
    assert gt.has_sym or set_name == "scape_orig"
    # a point map realising the ground truth scores 0 wherever it can (a .vts list may send
    # two template points to one target vertex), and the mirrored truth is far from it
    p2p = np.zeros(pair.mesh2.n_vertices, dtype=int)
    p2p[gt.idx2] = gt.idx1
    err = geodesic_errors(pair.mesh1, p2p, gt)
    hit = p2p[gt.idx2] == gt.idx1
    assert hit.mean() > 0.6 and np.all(err.direct[hit] == 0) and np.all(err.direct[~hit] > 0)
    if gt.has_sym:
        assert not err.flipped and np.mean(err.mirrored) > 0.1


@pytest.mark.slow
@needs_shared
@pytest.mark.filterwarnings("ignore::jfmaps.MeshWarning")
@pytest.mark.parametrize("set_name, bound", [("faust_cross", 0.02), ("scape_orig", 0.05)])
def test_default_recipe_across_triangulations(set_name, bound):
    from jfmaps import match

    a, b = shared_pairs("tests", set_name, root=SHARED)[0]
    pair = load_shared_pair("tests", set_name, a, b, root=SHARED)
    err = geodesic_errors(pair.mesh1, match(pair.mesh1, pair.mesh2).p2p_21, pair.gt)
    assert err.mean < bound and not err.flipped  # measured 0.0085 and 0.0232


@pytest.mark.slow
@needs_shared
@pytest.mark.filterwarnings("ignore::jfmaps.MeshWarning")
def test_the_fine_signals_untie_a_turned_human():
    """A train pair of SCAPE_r on which the refined map turned front to back and left to
    right covers more and has a smaller defect than the right one: the residuals of the
    curvature and of the highest WKS energies keep the right one (measured 0.037; without
    the tie-break 0.505)."""
    from jfmaps import MatchConfig, match

    pair = load_shared_pair("train", "scape_r", "mesh001", "mesh008", root=SHARED)
    errors = [
        geodesic_errors(pair.mesh1, match(pair.mesh1, pair.mesh2, cfg).p2p_21, pair.gt).mean
        for cfg in (MatchConfig(), MatchConfig(finalist_residual=0.0))
    ]
    assert errors[0] < 0.06 and errors[1] > 0.3
