"""Settings records: one name per setting (field, keyword, flag, settings-file key and
error message), and their checks."""

import dataclasses

import pytest

from jfmaps import (
    ICP,
    BasisConfig,
    DescriptorConfig,
    FitConfig,
    MatchConfig,
    NoRefine,
    TransferConfig,
    ZoomOut,
)
from jfmaps.cli import build_parser
from jfmaps.learn import LearnConfig

RECORDS = (BasisConfig, DescriptorConfig, FitConfig, ZoomOut, ICP, NoRefine, MatchConfig, TransferConfig, LearnConfig)


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: c.__name__)
def test_every_setting_has_one_name(cls):
    for f in dataclasses.fields(cls):
        if "flat" in f.metadata:
            assert f.metadata["flat"] == f.name, f"{cls.__name__}.{f.name} is called {f.metadata['flat']!r} elsewhere"


def test_the_flags_are_the_names():
    """Each setting of a command's records is its flag (``k_final`` -> ``--k-final``)."""
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices
    for command, records in (("match", (MatchConfig,)), ("transfer", (TransferConfig,)), ("learn", (LearnConfig,))):
        flags = {s for a in sub[command]._actions for s in a.option_strings}
        for name in (n for cls in records for n in cls().to_flat()):
            assert "--" + name.replace("_", "-") in flags, (command, name)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: MatchConfig.from_flat(k_final=0), "k_final must be an integer >= 1"),
        (lambda: MatchConfig.from_flat(n_descr=-2), "n_descr must be an integer >= 1"),
        (lambda: MatchConfig.from_flat(icp_iters=0, refine="icp"), "icp_iters must be an integer >= 1"),
        (lambda: MatchConfig.from_flat(finish_steps=-1), "finish_steps must be an integer >= 0"),
        (lambda: MatchConfig.from_flat(refine="icp").finish_size, "only ZoomOut has finalists"),
        (lambda: TransferConfig(k2=1), "k2 must be an integer >= 2"),
        (lambda: TransferConfig(cut=0.0), "cut must be a positive number"),
        (lambda: LearnConfig(tau=0.0), "tau must be a positive number"),
        (lambda: LearnConfig(learn_terms=("lap", "scale")), "learn_terms must be names from"),
        (lambda: LearnConfig().replace(stepz=3), r"unknown settings \['stepz'\]"),
    ],
)
def test_checks_name_the_setting(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.parametrize(
    "flat, size",
    [
        ({}, 85),  # the default: 3 steps of 5 below k_final = 100
        ({"finish_steps": 0}, 100),  # the finalist's map as it is
        ({"finish_steps": 14}, 30),  # every step: from the fit's size
        ({"finish_steps": 99}, 30),  # more than ZoomOut has: the same
        ({"finish_steps": 2, "zoomout_step": 7, "k_final": 60, "k": 20}, 46),
    ],
)
def test_finish_size_is_the_start_of_the_last_zoomout_steps(flat, size):
    assert MatchConfig.from_flat(**flat).finish_size == size
