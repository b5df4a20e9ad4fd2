"""The method value (mbmf.config.Method): labels, parsing and the paper's order."""

from __future__ import annotations

import random

import pytest

from mbmf.config import Config, Method
from mbmf.paper import PAPER, paper_configs, reference_configs

LABELS = ["MF", "MB", "MB+MF (K=5)", "MBMF (F=10)", "MBMF (F=auto)", "Random"]


def test_labels_are_todays():
    configs = [
        Config(method="mf"),
        Config(method="mb"),
        Config(method="mb+mf", K=5),
        Config(method="mbmf", F=10),
        Config(method="mbmf", refit="auto"),
        Config(method="random"),
    ]
    assert [c.label for c in configs] == LABELS
    assert [c.method_value.label for c in configs] == LABELS


@pytest.mark.parametrize("task", list(PAPER))
def test_every_label_round_trips_through_parse(task):
    configs = paper_configs(task, trials=1) + reference_configs(task, trials=1)
    configs.append(Config(task=task, method="mbmf", refit="auto"))
    for c in configs:
        method = Method.parse(c.label)
        assert method == c.method_value
        assert method.label == c.label
        assert Config(task=task, **method.settings).label == c.label


def test_unused_settings_are_normalised():
    assert Method("mf", F=5, K=3) == Method("mf")
    assert Method("mb+mf", F=5, K=3) == Method("mb+mf", K=3)
    assert Method("mbmf", F=5, auto=True) == Method("mbmf", auto=True)
    assert Method("mb", auto=True).label == "MB"


def test_sort_key_gives_the_papers_order():
    task = "point-mass"
    paper = [c.label for c in paper_configs(task, trials=1)]
    wanted = [*paper, "MBMF (F=auto)", "Random"]
    shuffled = list(wanted)
    random.Random(0).shuffle(shuffled)
    assert sorted(shuffled, key=lambda lab: Method.parse(lab).sort_key) == wanted
    assert wanted[:4] == ["MF", "MB", "MB+MF (K=5)", "MB+MF (K=10)"]
    assert sorted(["MBMF (F=10)", "MBMF (F=2)"], key=lambda lab: Method.parse(lab).sort_key) == [
        "MBMF (F=2)",
        "MBMF (F=10)",
    ]


@pytest.mark.parametrize(
    "label",
    ["", "mf", "MBMF", "MB+MF", "MB (K=5)", "MBMF (K=5)", "MB+MF (F=5)", "MB+MF (K=auto)",
     "MBMF (F=x)", "MBMF(F=5)", "Random (F=1)", None, 5],
)  # fmt: skip
def test_a_bad_label_raises_a_clear_error(label):
    with pytest.raises(ValueError, match=r"unknown method label .*the labels are MF, MB"):
        Method.parse(label)


def test_an_unknown_method_name_raises():
    with pytest.raises(ValueError, match="method must be one of mf, mb, mb\\+mf, mbmf, random"):
        Method("bo")
