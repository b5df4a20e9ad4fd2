"""The easy case: with the true simulator as the dynamics model (the ``oracle``, no model
bias), the model-based methods must find the optimum, and the acquisition must never pick
the next experiment because it was flat (issue 13). Settings: the ``revised`` preset."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from mbmf.config import PRESETS, Config
from mbmf.envs.arm_push import REFERENCE_THETA as ARM_REFERENCE
from mbmf.envs.point_mass import REFERENCE_THETA
from mbmf.loop import run_trial
from mbmf.model_cost import ModelCost, draw_common_noise
from mbmf.models import make_model
from mbmf.policy_search import search
from mbmf.task import make_task, rollout

OPTIMUM = rollout(make_task("point-mass"), REFERENCE_THETA, seed=0).cost  # 21.30
ARM_OPTIMUM = rollout(make_task("arm-push"), ARM_REFERENCE, seed=0).cost  # 18.46
WITHIN = 1.05 * OPTIMUM
REVISED = PRESETS["revised"]


def test_polishing_improves_on_direct_alone_on_the_true_cost():
    # MB's search at the revised budgets (DIRECT, then polishing), on J_L = J: polishing
    # gains on DIRECT's best point, and DIRECT alone, even with the 0.1 budget of 500,
    # stays far from the optimum (25-28 in the measurements, docs/method.md).
    cfg = Config(task="point-mass", method="mb", model="oracle", **REVISED)
    task = make_task("point-mass")
    J_L = ModelCost(task, make_model(cfg), draw_common_noise(np.random.default_rng(0), 50, 1, 4))
    res = search(J_L, task.theta_low, task.theta_high, cfg.direct_maxfun, cfg.polish)
    direct = search(J_L, task.theta_low, task.theta_high, cfg.direct_maxfun, 0)
    assert res.fun < direct.fun - 1.0
    assert rollout(task, res.x, seed=0).cost == pytest.approx(res.fun, rel=1e-9)
    alone = search(J_L, task.theta_low, task.theta_high, 500, 0)
    assert alone.fun > WITHIN


@pytest.mark.parametrize(
    ("task_name", "iterations", "optimum"),
    [("point-mass", 25, OPTIMUM), ("arm-push", 3, ARM_OPTIMUM)],
)
def test_mb_with_the_oracle_ends_within_five_percent_of_the_optimum(task_name, iterations, optimum):
    # The criterion for the search: with the true simulator as the model, MB (its
    # searches start from the best policies run so far too) ends within 5% of the optimum.
    cfg = Config(
        task=task_name, method="mb", model="oracle", iterations=iterations, seed=100, **REVISED
    )
    assert run_trial(cfg).final_cost <= 1.05 * optimum


def test_mbmf_with_the_oracle_reaches_the_optimum_and_never_falls_back(caplog):
    cfg = Config(
        task="point-mass", method="mbmf", F=10, model="oracle", iterations=6, seed=100, **REVISED
    )
    with caplog.at_level(logging.WARNING, logger="mbmf.acquisition"):
        result = run_trial(cfg)
    assert result.final_cost <= WITHIN
    assert not [r for r in caplog.records if "flat" in r.getMessage()]
    thetas = np.array([r.theta for r in result.records])
    assert not np.any(np.all(thetas == 0.0, axis=1))  # never the box centre
    for r in result.records[cfg.n_init :]:  # the prior is the true cost
        assert r.model_cost == pytest.approx(r.cost, rel=1e-9)


def test_surface_at_the_proposals_of_a_short_mbmf_trial(monkeypatch):
    # The learned model (a short MBMF trial, revised settings): at every proposal the
    # surface's posterior mean is a possible cost (costs are sums of squared distances,
    # >= 0) and no fit ends with every hyperparameter at a bound.
    import mbmf.loop as loop

    seen = []
    real = loop.propose

    def spy(surface, *args, **kwargs):
        theta, res = real(surface, *args, **kwargs)
        seen.append((surface, np.asarray(theta)))
        return theta, res

    monkeypatch.setattr(loop, "propose", spy)
    settings = {**REVISED, "polish": 200, "direct_maxfun": 100, "gp_max_points": 200}
    cfg = Config(task="point-mass", method="mbmf", F=2, iterations=4, seed=101, **settings)
    run_trial(cfg)
    assert len(seen) == 4
    for surface, theta in seen:
        mean, _ = surface.predict(theta[None])
        assert mean[0] >= 0.0
        assert len(surface.at_bounds) < 3
