"""The trial loop: all four methods on both tasks and on a user's own environment."""

from __future__ import annotations

import dataclasses
import logging

import GPy
import gymnasium as gym
import numpy as np
import pytest
from conftest import TINY as _TINY

import mbmf
from mbmf.config import Config, ConfigError
from mbmf.loop import run_trial
from mbmf.models import GPDynamics
from mbmf.sweep import run_task
from mbmf.task import SimulationDivergedError, Task, rollout

TINY = dict(_TINY, iterations=3, direct_maxfun=60, gp_max_points=60)


class Cart(gym.Env):
    """A 1-D cart defined only here: state (x, v), force in [-1, 1], goal x = 1."""

    def __init__(self, render_mode=None, blow_up: bool = False):
        self.observation_space = gym.spaces.Box(-1e3, 1e3, (2,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.blow_up = blow_up

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = np.zeros(2)
        return self.s.copy(), {}

    def step(self, a):
        x, v = self.s
        v = 0.9 * v + 0.1 * float(np.clip(a[0], -1, 1))
        self.s = np.array([x + 0.1 * v, v])
        if self.blow_up and self.s[0] < -0.05:  # driving away from the goal diverges
            self.s[:] = np.nan
        cost = (self.s[0] - 1.0) ** 2
        return self.s.copy(), -cost, False, False, {}


def cart_task(blow_up: bool = False) -> Task:
    return Task(
        name="cart" + ("-nan" if blow_up else ""),
        make_env=lambda **kw: Cart(blow_up=blow_up, **kw),
        horizon=20,
        start_state=np.zeros(2),
        running_cost=lambda S: (S[..., 0] - 1.0) ** 2,
        features=lambda S: np.concatenate(
            [1.0 - S[..., :1], S[..., 1:], np.ones_like(S[..., :1])], -1
        ),
        action_low=np.array([-1.0]),
        action_high=np.array([1.0]),
        theta_low=-3 * np.ones(3),
        theta_high=3 * np.ones(3),
    )


def check_records(result, cfg):
    recs = result.records
    assert len(recs) == cfg.n_init + cfg.iterations
    assert [r.iteration for r in recs] == [0] * cfg.n_init + list(range(1, cfg.iterations + 1))
    best = np.array([r.best_cost for r in recs])
    assert np.all(np.isfinite(best)) and np.all(np.diff(best) <= 0)
    np.testing.assert_allclose(best, np.minimum.accumulate([r.cost for r in recs]))
    lo, hi = mbmf.make_task(cfg.task).theta_low, mbmf.make_task(cfg.task).theta_high
    for r in recs:
        assert np.all(np.asarray(r.theta) >= lo) and np.all(np.asarray(r.theta) <= hi)
    assert result.best_costs.shape == (cfg.iterations + 1,)


@pytest.mark.parametrize("task", ["point-mass", "arm-push"])
@pytest.mark.parametrize(
    "method,extra", [("mf", {}), ("mb", {}), ("mb+mf", {"K": 1}), ("mbmf", {"F": 2})]
)
def test_tiny_runs_on_both_tasks(task, method, extra):
    cfg = Config(task=task, method=method, seed=3, **TINY, **extra)
    result = run_trial(cfg)
    check_records(result, cfg)
    phases = [r.phase for r in result.records[cfg.n_init :]]
    want = {"mf": ["bo"] * 3, "mb": ["mb"] * 3, "mb+mf": ["mb", "bo", "bo"], "mbmf": ["mbmf"] * 3}[
        method
    ]
    assert phases == want
    if cfg.uses_model:
        assert result.records[cfg.n_init - 1].model_refit  # line 4: model trained on D1
        jl = [r.model_cost for r in result.records[cfg.n_init :] if r.phase != "bo"]
        assert np.all(np.isfinite(jl))
    if method == "mbmf":  # F=2: refit after iteration 2 only (not after the last)
        assert [r.model_refit for r in result.records[cfg.n_init :]] == [False, True, False]


def test_mb_proposes_the_minimiser_of_j_l():
    """MB's proposals minimise J_L: with the true simulator as the model (J_L = J) and the
    search polished from the best policies seen, each proposal's J_L is at most the best
    cost so far and below the median of random policies. (A loop that ran any other policy,
    e.g. a random theta, fails this; the runs-without-error tests would not notice.)"""
    cfg = Config(task="point-mass", method="mb", model="oracle", seed=3, **dict(TINY, polish=40))
    records = run_trial(cfg).records
    task = mbmf.make_task("point-mass")
    randoms = task.sample_theta(np.random.default_rng(11), 20)
    random_costs = [rollout(task, th).cost for th in randoms]
    for previous, r in zip(records[cfg.n_init - 1 : -1], records[cfg.n_init :], strict=True):
        assert r.phase == "mb"
        np.testing.assert_allclose(r.model_cost, r.cost, rtol=1e-12)  # the oracle: J_L = J
        assert r.model_cost <= previous.best_cost + 1e-9
        assert r.model_cost < np.median(random_costs)


def test_all_methods_start_from_the_same_initial_data():
    first = {}
    for method in ("mf", "mb", "mbmf"):
        r = run_trial(Config(method=method, seed=5, **TINY))
        first[method] = [(r_.theta, r_.cost) for r_ in r.records[: TINY["n_init"]]]
    assert first["mf"] == first["mb"] == first["mbmf"]


def test_random_search_draws_fresh_policies_from_the_initial_distribution():
    cfg = Config(method="random", seed=5, iterations=12, n_init=2)
    r = run_trial(cfg)
    mf = run_trial(Config(method="mf", seed=5, **TINY))
    assert [x.theta for x in r.records[:2]] == [x.theta for x in mf.records[:2]]
    assert [x.phase for x in r.records] == ["init"] * 2 + ["random"] * 12
    thetas = np.array([x.theta for x in r.records])
    assert len({tuple(t) for t in thetas}) == len(thetas)  # no policy repeats
    # theta ~ N(0, I) clipped to [-3, 3]: 14 x 8 draws with mean near 0 and std near 1.
    assert abs(thetas.mean()) < 0.3 and 0.8 < thetas.std() < 1.2
    assert np.all(np.isnan([x.model_cost for x in r.records]))
    costs = [x.cost for x in r.records]
    assert r.final_cost == min(costs) and r.config.label == "Random"
    assert not r.config.uses_model


def strip_times(result):
    """Records without the timings, as dicts (np.testing.assert_equal treats NaN == NaN)."""
    return [
        dataclasses.asdict(
            dataclasses.replace(r, t_model=0, t_surface=0, t_acquisition=0, t_rollout=0)
        )
        for r in result.records
    ]


def test_same_seed_same_records_and_rng_controls_outcome():
    cfg = Config(method="mbmf", seed=7, **TINY)
    np.testing.assert_equal(strip_times(run_trial(cfg)), strip_times(run_trial(cfg)))
    a = run_trial(cfg, rng=np.random.default_rng(1))
    b = run_trial(cfg, rng=np.random.default_rng(1))
    c = run_trial(cfg, rng=np.random.default_rng(2))
    np.testing.assert_equal(strip_times(a), strip_times(b))
    assert [r.theta for r in a.records] != [r.theta for r in c.records]


def test_mb_plus_mf_repeats_mb_prefix_and_can_reuse_it():
    base = dict(TINY, iterations=4)
    mb = run_trial(Config(method="mb", seed=2, **base))
    mix = run_trial(Config(method="mb+mf", K=2, seed=2, **base))
    n = base["n_init"] + 2
    assert [r.theta for r in mix.records[:n]] == [r.theta for r in mb.records[:n]]
    reused = run_trial(Config(method="mb+mf", K=2, seed=2, **base), prefix=mb)
    assert [(r.theta, r.cost, r.phase) for r in reused.records] == [
        (r.theta, r.cost, r.phase) for r in mix.records
    ]
    with pytest.raises(ValueError, match="same settings"):
        run_trial(Config(method="mb+mf", K=2, seed=3, **base), prefix=mb)


def test_users_own_environment_runs():
    from gymnasium.utils.env_checker import check_env

    check_env(Cart(), skip_render_check=True)
    for method in ("mf", "mbmf"):
        result = run_task(cart_task(), method=method, seed=0, **TINY)
        check_records(result, result.config)
        assert result.config.task == "cart" and result.config.method == method
        # MBMF really used its model-based prior on the user's task.
        used_model = [r.n_jl > 0 for r in result.records[TINY["n_init"] :]]
        assert all(used_model) if method == "mbmf" else not any(used_model)


def test_diverging_simulation_is_reported_not_fed_to_gp(caplog):
    task = cart_task(blow_up=True)
    with pytest.raises(SimulationDivergedError) as err:
        mbmf.rollout(task, np.array([0.0, 0.0, -1.0]))
    assert 0 < len(err.value.partial) < task.horizon
    assert np.all(np.isfinite(err.value.partial.next_states))
    with caplog.at_level(logging.WARNING, logger="mbmf.loop"):
        result = run_task(task, method="mbmf", seed=0, **dict(TINY, n_init=6, iterations=2))
    diverged = [r for r in result.records if r.diverged]
    assert diverged  # seed 0: some initial draws N(0, I) push the cart backwards
    assert all(np.isnan(r.cost) for r in diverged)
    # Only the finite transitions before the divergence enter D1.
    before = [0] + [r.n_transitions for r in result.records[:-1]]
    for n_before, r in zip(before, result.records, strict=True):
        if r.diverged:
            with pytest.raises(SimulationDivergedError) as again:
                mbmf.rollout(task, np.asarray(r.theta), seed=0)
            assert r.n_transitions - n_before == len(again.value.partial) < task.horizon
    assert "non-finite" in caplog.text
    assert np.all(np.isfinite([r.best_cost for r in result.records]))


@pytest.mark.parametrize(
    "changes,field",
    [
        ({"F": 0}, "F"),
        ({"K": -1}, "K"),
        ({"method": "mb+mf", "K": 3}, "K"),
        ({"method": "mb+mf", "K": 5}, "K"),
        ({"method": "mb+mf", "K": 0}, "K must be at least 1 for mb\\+mf"),
        ({"gp_inducing": 1}, "gp_inducing"),
        ({"task": "nope"}, "task"),
        ({"method": "ppo"}, "method"),
        ({"F": 2.5}, "F"),
        ({"iterations": "10"}, "iterations"),
        ({"direct_maxfun": 0}, "direct_maxfun"),
        ({"n_particles": True}, "n_particles"),
    ],
)
def test_bad_configuration_names_the_field(changes, field):
    with pytest.raises(ConfigError, match=field):
        Config(**{**TINY, **changes})


def test_surface_lengthscale_prior_switch_reaches_the_surface(monkeypatch):
    """surface_lengthscale_prior=0 fits the response surface by plain ML-II."""
    import mbmf.loop as loop_module

    seen = []
    real = loop_module.ResponseSurface

    def spy(*args, **kwargs):
        seen.append(kwargs["lengthscale_prior"])
        return real(*args, **kwargs)

    monkeypatch.setattr(loop_module, "ResponseSurface", spy)
    with_prior = run_trial(Config(method="mf", seed=6, **TINY))
    ml2 = run_trial(Config(method="mf", seed=6, surface_lengthscale_prior=0, **TINY))
    assert seen == [True] * TINY["iterations"] + [False] * TINY["iterations"]
    n = TINY["n_init"]
    assert [r.theta for r in ml2.records[:n]] == [r.theta for r in with_prior.records[:n]]
    assert [r.theta for r in ml2.records[n:]] != [r.theta for r in with_prior.records[n:]]


def test_config_normalises_unused_fields_and_labels():
    assert Config(method="mf", F=10, K=4).F == 1
    assert Config(method="MBMF", F=10).label == "MBMF (F=10)"
    assert Config(method="mb+mf", K=5).label == "MB+MF (K=5)"
    # The dynamics fit's stop and screen are unused where no GP is learned.
    fit = {"gp_stop": "progress", "gp_screen": 25, "gp_restart_growth": 25}
    assert Config(method="mf", **fit).gp_stop == "budget"
    assert Config(method="mb", model="oracle", **fit).gp_screen == 0
    assert Config(method="mb", model="oracle", **fit).gp_restart_growth == 0
    assert Config(method="mb", **fit).gp_restart_growth == 25
    assert Config(method="mb", **fit).gp_stop == "progress"
    with pytest.raises(ConfigError, match="gp_stop must be one of budget, progress; got 'x'"):
        Config(gp_stop="x")
    with pytest.raises(ConfigError, match="gp_screen"):
        Config(gp_screen=-1)
    with pytest.raises(ConfigError, match="gp_restart_growth"):
        Config(gp_restart_growth=-5)


@pytest.mark.parametrize("method", ["mb", "mbmf"])
def test_batching_does_not_change_results(method):
    # Batched J_L (all points of a DIRECT iteration at once) against one policy at a time:
    # the same computation in another order, so equal up to floating-point round-off.
    cfg = Config(method=method, seed=4, **dict(TINY, gp_max_points=120, gp_inducing=30))
    on, off = run_trial(cfg, batched=True), run_trial(cfg, batched=False)
    for a, b in zip(on.records, off.records, strict=True):
        np.testing.assert_allclose(a.theta, b.theta, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.cost, b.cost, rtol=1e-9)
        np.testing.assert_allclose(a.model_cost, b.model_cost, rtol=1e-9, equal_nan=True)
    assert on.records[-1].n_jl > 0


def test_sparse_dynamics_model_runs_in_the_loop():
    cfg = Config(method="mb", seed=1, **dict(TINY, gp_max_points=100, gp_inducing=20))
    models = []

    def factory(c: Config) -> GPDynamics:
        models.append(GPDynamics(max_points=c.gp_max_points, inducing=c.gp_inducing))
        return models[-1]

    result = run_trial(cfg, model_factory=factory)
    check_records(result, cfg)
    assert len(models) == 1
    for gp in models[0].models:
        assert isinstance(gp, GPy.core.SparseGP) and gp.Z.shape[0] == 20


def test_first_rollout_diverging_does_not_break_bo_methods():
    # Seed 2: the first initial policy of the cart diverges (no finite cost yet to penalise
    # it with); the surface uses the worst finite cost once there is one.
    task = cart_task(blow_up=True)
    for method in ("mf", "mbmf"):
        result = run_task(task, method=method, seed=2, **dict(TINY, n_init=4, iterations=2))
        assert result.records[0].diverged
        assert np.isfinite(result.final_cost)


class EarlyEnd(Cart):
    """Ends the episode once the cart passes x = 0.05."""

    def step(self, a):
        obs, r, _, trunc, info = super().step(a)
        return obs, r, bool(obs[0] > 0.05), trunc, info


def test_early_termination_holds_state_for_cost_but_not_for_dynamics_data():
    task = dataclasses.replace(cart_task(), name="cart-end", make_env=lambda **kw: EarlyEnd(**kw))
    ro = mbmf.rollout(task, np.array([3.0, 0.0, 3.0]))
    assert ro.n_steps < task.horizon
    assert len(ro.transitions()) == ro.n_steps
    np.testing.assert_array_equal(
        ro.states[ro.n_steps :],
        np.broadcast_to(ro.states[ro.n_steps], (task.horizon + 1 - ro.n_steps, 2)),
    )
    np.testing.assert_allclose(ro.cost, ((ro.states[1:, 0] - 1.0) ** 2).sum())


def test_task_rejects_unbatched_callbacks():
    with pytest.raises(ValueError, match="running_cost must be batched"):
        dataclasses.replace(cart_task(), running_cost=lambda S: (S[:, 0] - 1.0) ** 2)


def test_prefix_and_rng_cannot_be_combined():
    mb = run_trial(Config(method="mb", seed=0, **TINY))
    with pytest.raises(ValueError, match="rng"):
        run_trial(
            Config(method="mb+mf", K=1, seed=0, **TINY), prefix=mb, rng=np.random.default_rng(0)
        )
