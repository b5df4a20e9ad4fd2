"""The model-bias study (mbmf.bias): its configurations, table, figure and parameters."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import TINY as _TINY

from mbmf import bias
from mbmf.notebook import ParameterError
from mbmf.results import ResultStore, config_key

TINY = dict(_TINY, n_particles=2, direct_maxfun=25)


def test_configs_run_each_model_and_the_model_free_methods_once():
    cfgs = bias.bias_configs("point-mass", ["oracle", "obstacle-blind"], trials=2)
    labels = [(c.label, c.model if c.uses_model else "-") for c in cfgs]
    assert labels.count(("MF", "-")) == labels.count(("Random", "-")) == 2
    for model in ("oracle", "obstacle-blind"):
        assert labels.count(("MB", model)) == labels.count(("MBMF (F=10)", model)) == 2
    assert {c.seed for c in cfgs} == {100, 101} and {c.iterations for c in cfgs} == {25}
    assert len({config_key(c) for c in cfgs}) == len(cfgs)  # the model is in the key
    arm = bias.bias_configs("arm-push", ["oracle"], trials=1)
    assert {c.F for c in arm if c.method == "mbmf"} == {1}


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    store = ResultStore(tmp_path_factory.mktemp("bias"))
    params = bias.check(
        tasks=["point-mass"], models=["oracle", "obstacle-blind"], F=1, trials=2, seed=100,
        preset="paper", jobs=1,
    )  # fmt: skip
    from mbmf import config

    orig = config.PRESETS["paper"]
    config.PRESETS["paper"] = dict(TINY)
    try:
        return bias.results("point-mass", params, store=store, progress=False)
    finally:
        config.PRESETS["paper"] = orig


def test_table_measures_bias_and_pairs_mbmf_with_mb(frame):
    table = bias.bias_table(frame)
    by = table.set_index(["label", "model"])
    # The oracle's J_L is the true cost: no bias where the methods went.
    assert by.loc[("MB", "oracle"), "bias"] < 1e-9
    assert table["model"].iloc[-1] != "oracle" or by["bias"].max() < 1e-9
    finals = frame.sort_values("iteration").groupby("key").tail(1)
    for model in ("oracle", "obstacle-blind"):
        sel = finals[finals["model"] == model]
        mb = sel[sel["method"] == "mb"].set_index("seed")["best_cost"]
        mbmf = sel[sel["method"] == "mbmf"].set_index("seed")["best_cost"]
        assert by.loc[("MBMF (F=1)", model), "mbmf_minus_mb"] == pytest.approx((mbmf - mb).mean())
        assert by.loc[("MB", model), "mean"] == pytest.approx(mb.mean())
    assert by.loc[("MF", "-"), "n"] == 2 and np.isnan(by.loc[("MF", "-"), "bias"])
    fig = bias.bias_figure(frame, ["point-mass"])
    assert len(fig.axes) == 2
    # The curves: one colour per model, MB solid and MBMF dashed; the legend names each
    # model and each method once.
    curves = {ln.get_label(): ln for ln in fig.axes[1].get_lines()}
    models = sorted(set(table["model"]) - {"-"})
    for model in models:
        mb, mbmf = curves[f"_MB | {model}"], curves[f"_MBMF (F=1) | {model}"]
        np.testing.assert_array_equal(mb.get_color(), mbmf.get_color())
        assert (mb.get_linestyle(), mbmf.get_linestyle()) == ("-", "--")
    colours = {tuple(np.atleast_1d(curves[f"_MB | {m}"].get_color())) for m in models}
    assert len(colours) == len(models)
    legend = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    references = [lab for lab in ("MF", "Random") if lab in set(table["label"])]
    assert "MF" in references
    assert sorted(legend) == sorted([*references, "MB", "MBMF (F=1)", *models])


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"tasks": "point-mass"}, "tasks"),
        ({"tasks": ["moon"]}, "tasks[0]"),
        ({"models": ["nope"]}, "models[0]"),
        ({"F": -1}, "F"),
        ({"trials": 0}, "trials"),
    ],
)
def test_bad_parameters_name_the_parameter(changes, name):
    params = dict(tasks=["point-mass"], models=[], F=0, trials=2, seed=100, preset="paper", jobs=1)
    with pytest.raises(ParameterError, match="parameter " + re.escape(name)):
        bias.check(**{**params, **changes})


def test_figure_name_says_what_differs():
    from mbmf.paper import FIGURES

    fig = FIGURES["bias"]  # the committed notebook's settings
    base = dict(tasks=fig["tasks"], models=(), F=0, trials=fig["trials"], seed=fig["seed"])
    assert bias.figure_name({**base, "preset": fig["preset"]}) == "bias"
    assert bias.figure_name({**base, "preset": fig["preset"], "F": 5}) == "bias-F5"
    other = "fast" if fig["preset"] != "fast" else "paper"
    assert bias.figure_name({**base, "preset": other}) == f"bias-preset{other}"
    n = fig["trials"] + 2
    assert bias.figure_name({**base, "preset": fig["preset"], "trials": n}) == f"bias-trials{n}"


def test_outcomes_find_the_mass_held_at_obstacle_0_and_at_the_goal():
    """The best policy of each trial, run on the true system: the straight controller (it
    pushes at the goal through obstacle 0, the true cost 77.2 of the point mass's docs) is
    held at obstacle 0; the reference policy (21.3) grazes it and ends at the goal."""
    import pandas as pd

    from mbmf.envs.point_mass import REFERENCE_THETA
    from mbmf.task import make_task, rollout

    straight = np.array([1.0, 0, -0.5, 0, 0, 1.0, 0, -0.5])
    task = make_task("point-mass")
    J = {
        name: rollout(task, t).cost
        for name, t in [("straight", straight), ("ref", REFERENCE_THETA)]
    }
    assert J["straight"] == pytest.approx(77.2, abs=0.05) and J["ref"] == pytest.approx(
        21.3, abs=0.01
    )
    rows = [  # a worse first policy in each trial: the best one is classed
        ("a", "MB", "mb", "obstacle-blind", np.zeros(8), 84.5),
        ("a", "MB", "mb", "obstacle-blind", straight, J["straight"]),
        ("b", "MF", "mf", "gp", straight, J["straight"]),
        ("b", "MF", "mf", "gp", REFERENCE_THETA, J["ref"]),
    ]
    frame = pd.DataFrame(
        [
            dict(task="point-mass", key=k, label=lab, method=m, model=mod, seed=100,
                 theta=tuple(t), cost=c, iteration=i)
            for i, (k, lab, m, mod, t, c) in enumerate(rows)
        ]
    )  # fmt: skip
    out = bias.point_mass_outcomes(frame).set_index("label")
    assert out.loc["MB", "outcome"] == "held at obstacle 0"
    assert out.loc["MB", "steps_at_0"] >= bias.HELD_STEPS and out.loc["MB", "goal_distance"] > 1
    assert out.loc["MB", "cost"] == J["straight"]
    last = bias.point_mass_outcomes(frame, policy="last").set_index("label")
    assert last.loc["MB", "cost"] == J["straight"] and last.loc["MF", "cost"] == J["ref"]
    first_wins = frame.assign(iteration=frame["iteration"].to_numpy()[::-1])  # best comes first
    last = bias.point_mass_outcomes(first_wins, policy="last").set_index("label")
    assert last.loc["MB", "cost"] == 84.5 and last.loc["MB", "outcome"] == "elsewhere"
    with pytest.raises(ValueError, match="policy must be"):
        bias.point_mass_outcomes(frame, policy="first")
    assert out.loc["MF", "outcome"] == "goal" and out.loc["MF", "model"] == "-"
    assert 0 < out.loc["MF", "steps_at_0"] < bias.HELD_STEPS
    assert out.loc["MF", "goal_distance"] == pytest.approx(0.035, abs=0.001)  # its docs
    counts = bias.outcome_counts(bias.point_mass_outcomes(frame))
    assert counts.loc[("MB", "obstacle-blind"), "held at obstacle 0"] == 1
    assert counts.loc[("MF", "-"), "goal"] == 1 and counts.to_numpy().sum() == 2
    assert bias.point_mass_outcomes(frame[frame["task"] == "arm-push"]).empty


def test_surface_check_replays_the_last_proposal_of_an_mbmf_trial():
    """scripts/bias_surface_check.py fits the last iteration's response surface again from a
    stored trial: its acquisition proposes exactly the stored policy, and it reads the real
    cost, the prior and the surface at the policies it is given (the obstacle-blind prior is
    exact at the reference policy, which touches no cylinder)."""
    import importlib.util
    import sys
    from pathlib import Path

    from mbmf.config import Config
    from mbmf.envs.point_mass import REFERENCE_THETA
    from mbmf.loop import run_trial
    from mbmf.task import make_task, rollout

    path = Path(__file__).resolve().parents[1] / "scripts" / "bias_surface_check.py"
    spec = importlib.util.spec_from_file_location("bias_surface_check", path)
    check = importlib.util.module_from_spec(spec)
    sys.modules["bias_surface_check"] = check
    spec.loader.exec_module(check)

    settings = {**_TINY, "iterations": 3, "polish": 30}
    config = Config(
        task="point-mass", method="mbmf", F=10, model="obstacle-blind", seed=100, **settings
    )
    result = run_trial(config)
    rows = {r["policy"]: r for r in check.check_trial(config, result, REFERENCE_THETA)}
    assert rows["proposal"]["replay_gap"] == 0.0
    assert rows["proposal"]["J"] == pytest.approx(result.records[-1].cost, rel=1e-9)
    task = make_task("point-mass")
    assert rows["optimum"]["J"] == pytest.approx(rollout(task, REFERENCE_THETA).cost, rel=1e-9)
    assert rows["optimum"]["J_L"] == pytest.approx(rows["optimum"]["J"], rel=1e-6)
    assert rows["best"]["J"] == pytest.approx(min(r.cost for r in result.records), rel=1e-9)
    assert np.isfinite([rows[k]["log_ei"] for k in rows]).all()
