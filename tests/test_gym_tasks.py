"""A user's own task: stock Gymnasium environments through ``Task.from_env``, the validation
of a hand-made :class:`~mbmf.task.Task`, termination in the model-based cost, and
``run_task`` with a preset, a custom model and a store."""

from __future__ import annotations

import dataclasses
import logging

import gymnasium as gym
import numpy as np
import pytest
from conftest import TINY as _TINY

from mbmf.config import Config, preset_settings
from mbmf.model_cost import ModelCost, draw_common_noise
from mbmf.models import DynamicsModel
from mbmf.results import ResultStore, comparable
from mbmf.sweep import run_task
from mbmf.task import FixedStart, Task, rollout

# Tiny settings: seconds per trial, every part of the loop exercised.
TINY = dict(_TINY, n_particles=2, direct_maxfun=20, polish=20, gp_max_points=60, gp_inducing=10)


def reacher_cost(s: np.ndarray) -> np.ndarray:
    """Squared distance of fingertip and target (the last two entries of Reacher-v5's obs)."""
    return 100.0 * np.sum(s[..., 8:10] ** 2, axis=-1)


@pytest.fixture(scope="module")
def reacher() -> Task:
    return Task.from_env("Reacher-v5", horizon=20, cost=reacher_cost, name="reacher-test")


# ------------------------------------------------------------------ Task.from_env
def test_from_env_fixes_the_start_and_scales_the_features(reacher):
    assert (reacher.state_dim, reacher.action_dim) == (10, 2)
    assert reacher.n_params == 2 * 11  # standardised observation and a constant
    theta = np.random.default_rng(0).standard_normal(reacher.n_params)
    a, b = rollout(reacher, theta, seed=1), rollout(reacher, theta, seed=2)
    # Every trial seed starts at the same state, the particles' s_0.
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_allclose(a.states[0], reacher.start_state)
    # Standardised features: of order one where random actions take the arm (the spread
    # they were scaled by), a constant last.
    env = reacher.make_env()
    rng = np.random.default_rng(7)
    states = [env.reset()[0]]
    for _ in range(reacher.horizon):
        states.append(env.step(rng.uniform(-1, 1, 2).astype(np.float32))[0])
    phi = reacher.features(np.asarray(states))
    assert np.all(np.abs(phi[:, :-1]) < 5) and np.all(phi[:, -1] == 1.0)
    assert 0.3 < np.std(phi[:, 6:8]) < 3  # the joint velocities: raw std about 5-10 rad/s
    assert np.std(np.asarray(states)[:, 6:8]) > 3
    np.testing.assert_array_equal(reacher.action_low, [-1.0, -1.0])
    assert np.all(reacher.theta_high == 3.0) and np.all(reacher.theta_low == -3.0)


def test_fixed_start_ignores_the_callers_seed():
    env = FixedStart(gym.make("InvertedPendulum-v5"), start_seed=4)
    first = env.reset(seed=0)[0]
    np.testing.assert_array_equal(env.reset(seed=123)[0], first)
    np.testing.assert_array_equal(gym.make("InvertedPendulum-v5").reset(seed=4)[0], first)
    assert not np.array_equal(gym.make("InvertedPendulum-v5").reset(seed=5)[0], first)


def test_from_env_sets_the_time_limit_to_the_horizon():
    # Reacher-v5 registers a TimeLimit of 50 steps; a horizon of 80 must not be cut short.
    task = Task.from_env("Reacher-v5", horizon=80, cost=reacher_cost, feature_scale=None)
    ro = rollout(task, np.zeros(task.n_params))
    assert ro.n_steps == 80 and ro.states.shape == (81, 10)


@pytest.mark.parametrize("method", ["mf", "mb", "mbmf"])
def test_a_stock_mujoco_environment_runs_each_method(reacher, method):
    result = run_task(reacher, method=method, seed=0, **TINY)
    assert len(result.records) == TINY["n_init"] + TINY["iterations"]
    assert np.isfinite(result.final_cost)
    if method != "mf":
        assert all(np.isfinite(r.model_cost) for r in result.records[TINY["n_init"] :])


def test_from_env_names_what_the_environment_lacks():
    with pytest.raises(ValueError, match="action space must be a 1-D Box, got Discrete"):
        Task.from_env("CartPole-v1", horizon=10, cost=lambda s: s[..., 0])
    with pytest.raises(ValueError, match="feature_scale must be 'auto', an array or None"):
        Task.from_env("Reacher-v5", horizon=10, cost=reacher_cost, feature_scale="big")
    with pytest.raises(ValueError, match=r"feature_scale must be positive and of shape \(10,\)"):
        Task.from_env("Reacher-v5", horizon=10, cost=reacher_cost, feature_scale=np.ones(3))
    with pytest.raises(ValueError, match="horizon must be a positive integer"):
        Task.from_env("Reacher-v5", horizon=0, cost=reacher_cost)


# ------------------------------------------------------------------ termination
class _Drift(DynamicsModel):
    """s' = s + 1 in every dimension, no variance: the closed forms below."""

    def fit(self, data, rng):
        return None

    def predict(self, states, actions):
        return states + 1.0, np.zeros_like(states)


def _counter_task(terminal=None) -> Task:
    return Task(
        name="counter",
        make_env=lambda **kw: None,
        horizon=6,
        start_state=np.zeros(1),
        running_cost=lambda s: s[..., 0],
        features=lambda s: np.ones(s.shape[:-1] + (1,)),
        action_low=np.array([-1.0]),
        action_high=np.array([1.0]),
        theta_low=np.array([-1.0]),
        theta_high=np.array([1.0]),
        terminal=terminal,
    )


def test_model_cost_holds_a_particle_at_a_terminal_state():
    noise = draw_common_noise(np.random.default_rng(0), 6, 3, 1)
    free = ModelCost(_counter_task(), _Drift(), noise)
    # States 1..6: J_L = 1 + 2 + ... + 6.
    assert free(np.zeros(1)) == pytest.approx(21.0)
    held = ModelCost(_counter_task(terminal=lambda s: s[..., 0] >= 3), _Drift(), noise)
    # States 1, 2, 3 (terminal), then held at 3: 1 + 2 + 3 * 4.
    assert held(np.zeros(1)) == pytest.approx(15.0)
    np.testing.assert_array_equal(held.trajectories(np.zeros(1))[0, :, 0], [0, 1, 2, 3, 3, 3, 3])


class _Ending(gym.Env):
    """A 1-D counter that terminates at 3, or is truncated after ``limit`` steps."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def __init__(self, limit=100, render_mode=None, start=0.0):
        self.limit, self.start = limit, start

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s, self.k = np.array([self.start]), 0
        return self.s.copy(), {}

    def step(self, a):
        self.s, self.k = self.s + 1.0, self.k + 1
        return self.s.copy(), 0.0, bool(self.s[0] >= 3), self.k >= self.limit, {}


def test_a_terminated_rollout_holds_its_state_and_warns_without_a_predicate(caplog):
    task = dataclasses.replace(_counter_task(), make_env=lambda **kw: _Ending())
    with caplog.at_level(logging.WARNING, logger="mbmf.task"):
        ro = rollout(task, np.zeros(1))
    np.testing.assert_array_equal(ro.states[:, 0], [0, 1, 2, 3, 3, 3, 3])
    assert ro.cost == 15.0 and ro.n_steps == 3
    assert "no terminal(s) predicate" in caplog.text
    # With the predicate, J_L and J agree on the same dynamics.
    told = dataclasses.replace(task, terminal=lambda s: s[..., 0] >= 3)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="mbmf.task"):
        assert rollout(told, np.zeros(1)).cost == 15.0
    assert caplog.text == ""
    noise = draw_common_noise(np.random.default_rng(0), 6, 2, 1)
    assert ModelCost(told, _Drift(), noise)(np.zeros(1)) == pytest.approx(15.0)


def test_a_time_limit_shorter_than_the_horizon_is_an_error():
    task = dataclasses.replace(_counter_task(), make_env=lambda **kw: _Ending(limit=2))
    with pytest.raises(ValueError, match="truncated the episode after 2 steps, before the task's"):
        rollout(task, np.zeros(1))


def test_a_non_finite_reset_is_named():
    task = dataclasses.replace(_counter_task(), make_env=lambda **kw: _Ending(start=np.nan))
    with pytest.raises(ValueError, match=r"reset\(\) returned a non-finite state"):
        rollout(task, np.zeros(1))


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"action_low": -1.0, "action_high": 1.0}, "action_low must be a 1-D array"),
        ({"action_low": np.array([1.0]), "action_high": np.array([-1.0])}, "must not exceed"),
        ({"action_high": np.array([1.0, 2.0])}, "must have the same shape"),
        ({"start_state": np.array([np.nan])}, "start_state must be finite"),
        ({"theta_low": -1.0, "theta_high": 1.0}, "theta_low must be a 1-D array"),
        ({"theta_high": np.array([np.inf])}, "theta_high must be finite"),
        ({"theta_low": np.array([1.0]), "theta_high": np.array([1.0])}, "theta_low < theta_high"),
        ({"horizon": 2.5}, "horizon must be a positive integer"),
        ({"terminal": lambda s: True}, "terminal must be batched"),
        ({"theta_low": -np.ones(2), "theta_high": np.ones(2)}, "theta has 2 entries"),
    ],
)
def test_a_hand_made_task_names_its_bad_field(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(_counter_task(), **change)


def test_every_initial_policy_diverging_is_an_error_not_a_nan_result():
    class _Exploding(_Ending):
        def step(self, a):
            return np.array([np.nan]), 0.0, False, False, {}

    task = dataclasses.replace(
        _counter_task(), name="exploding", make_env=lambda **kw: _Exploding()
    )
    with pytest.raises(RuntimeError, match="every one of the 2 initial policies diverged"):
        run_task(task, method="mb", seed=0, **TINY)


# ------------------------------------------------------------------ run_task
class _Zero(DynamicsModel):
    """f_L(s, a) = s with a little variance: a custom model of the user's."""

    def fit(self, data, rng):
        return None

    def predict(self, states, actions):
        return states.copy(), np.full_like(states, 1e-4)


def test_run_task_with_a_custom_model_stores_it_under_its_own_key_and_resumes(reacher, tmp_path):
    store = ResultStore(tmp_path)
    kw = dict(seed=1, **TINY)
    gp = run_task(reacher, "mb", store=store, **kw)
    zero = dict(model=lambda cfg: _Zero(), model_name="zero")
    custom = run_task(reacher, "mb", store=store, **zero, **kw)
    assert custom.config.model == "zero" and gp.config.model == "gp"
    assert store.path(custom.config) != store.path(gp.config)
    assert len(store.configs()) == 2
    # Resumes: the stored trial is loaded, not run (a factory that fails shows it).
    again = run_task(
        reacher, "mb", model=lambda cfg: 1 / 0, model_name="zero", store=tmp_path, **kw
    )
    assert [r.cost for r in again.records] == [r.cost for r in custom.records]
    with pytest.raises(ValueError, match="a model factory needs model_name"):
        run_task(reacher, "mb", model=lambda cfg: _Zero(), **kw)
    # A trial that fails raises its own error (not the sweep's summary), and is not stored.
    with pytest.raises(ZeroDivisionError):
        run_task(reacher, "mb", model=lambda cfg: 1 / 0, model_name="boom", store=store, **kw)
    assert len(store.configs()) == 2


def test_run_task_mb_mf_stores_its_mb_prefix_and_equals_the_run_without_a_store(reacher, tmp_path):
    store = ResultStore(tmp_path)
    kw = dict(seed=2, K=1, **TINY)
    stored = run_task(reacher, "mb+mf", store=store, **kw)
    assert sorted(c.method for c in store.configs()) == ["mb", "mb+mf"]
    assert comparable(stored) == comparable(run_task(reacher, "mb+mf", **kw))


def test_run_task_takes_a_preset_and_lets_fields_win(reacher):
    result = run_task(reacher, "random", preset="fast", seed=0, iterations=1, n_init=1)
    fast = preset_settings("fast")
    expect = Config(task="reacher-test", method="random", seed=0, iterations=1, n_init=1, **fast)
    assert result.config == expect


def test_run_sweep_runs_a_registered_custom_model_under_its_own_key_and_resumes(reacher, tmp_path):
    from mbmf.models import register_model
    from mbmf.sweep import run_sweep

    calls = []

    def factory(cfg):
        calls.append(cfg.seed)
        return _Zero()

    register_model("zero-sweep", factory)
    run_task(reacher, "random", seed=0, iterations=1, n_init=1)  # registers the task
    store = ResultStore(tmp_path)
    configs = [
        Config(task="reacher-test", method="mb", model=m, seed=s, **TINY)
        for m in ("zero-sweep", "gp")
        for s in (0, 1)
    ]
    first = run_sweep(configs, store, jobs=1, progress=False)
    assert calls == [0, 1] and len({store.path(c) for c in configs}) == 4
    assert [r.config for r in first] == configs
    again = run_sweep(configs, store, jobs=1, progress=False)  # all stored: nothing runs
    assert calls == [0, 1]
    assert [comparable(r) for r in again] == [comparable(r) for r in first]
