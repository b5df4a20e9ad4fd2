"""Simulator dynamics models (mbmf.models.simulator): the oracle, obstacle-blind and
mis-specified-physics models of the model-bias study."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import mbmf
from mbmf.config import Config, ConfigError
from mbmf.envs import arm_push as ap
from mbmf.envs import point_mass as pm
from mbmf.loop import run_trial
from mbmf.model_cost import ModelCost, draw_common_noise
from mbmf.models import (
    DynamicsModel,
    SimulatorDynamics,
    make_model,
    model_names,
    register_physics_factor,
)
from mbmf.results import config_key

# PD gains straight at the goal: drives head-on into obstacle 0 and sticks there (J = 77.2).
STRAIGHT = np.array([2.0, 0.0, -1.0, 0.0, 0.0, 2.0, 0.0, -1.0])
REFERENCE = {"point-mass": pm.REFERENCE_THETA, "arm-push": ap.REFERENCE_THETA}


def _policies(task_name: str) -> np.ndarray:
    task = mbmf.make_task(task_name)
    extra = [STRAIGHT] if task_name == "point-mass" else []
    rand = task.sample_theta(np.random.default_rng(7), 3)
    return np.vstack([REFERENCE[task_name], np.zeros(task.n_params), *extra, rand])


def _model_cost(task_name: str, model: str, thetas: np.ndarray, P: int = 4) -> np.ndarray:
    task = mbmf.make_task(task_name)
    noise = draw_common_noise(np.random.default_rng(0), task.horizon, P, task.state_dim)
    sim = make_model(Config(task=task_name, model=model))
    return ModelCost(task, sim, noise)(thetas)


@pytest.mark.parametrize("task_name", ["point-mass", "arm-push"])
def test_oracle_cost_is_the_true_cost(task_name):
    task = mbmf.make_task(task_name)
    thetas = _policies(task_name)
    true = np.array([mbmf.rollout(task, th, seed=0).cost for th in thetas])
    noise = draw_common_noise(np.random.default_rng(0), task.horizon, 5, task.state_dim)
    J_L = ModelCost(task, make_model(Config(task=task_name, model="oracle")), noise)
    jl, se = J_L.evaluate(thetas)
    np.testing.assert_allclose(jl, true, rtol=1e-13)
    np.testing.assert_allclose(se, 0.0, atol=1e-12)
    if task_name == "point-mass":
        np.testing.assert_allclose(true[[0, 2]], [21.3026, 77.2029], atol=1e-4)
    # The particle trajectories are the real states, bit for bit.
    traj = J_L.trajectories(thetas[0])
    assert traj.shape == (5, task.horizon + 1, task.state_dim)
    np.testing.assert_array_equal(traj[3], mbmf.rollout(task, thetas[0]).states)


def test_point_mass_predict_reproduces_real_transitions():
    task = mbmf.make_task("point-mass")
    sim = make_model(Config(model="oracle"))
    assert isinstance(sim, DynamicsModel)
    for theta in (pm.REFERENCE_THETA, STRAIGHT):  # free motion, and contact with obstacle 0
        data = mbmf.rollout(task, theta).transitions()
        mean, var = sim.predict(data.states, data.actions)
        np.testing.assert_allclose(mean, data.next_states, atol=1e-9)
        np.testing.assert_array_equal(var, 0.0)
        info = sim.fit(data, np.random.default_rng(0))
        assert info.n_points == len(data) and np.isnan(info.log_likelihood)


def test_arm_predict_is_undefined_on_the_partial_state():
    sim = make_model(Config(task="arm-push", model="oracle"))
    s0 = mbmf.make_task("arm-push").start_state[None]
    with pytest.raises(NotImplementedError, match="full state"):
        sim.predict(s0, np.zeros((1, 2)))


def test_obstacle_blind_agrees_in_free_space_and_not_at_a_cylinder():
    thetas = np.vstack([pm.REFERENCE_THETA, STRAIGHT])  # touches nothing; hits obstacle 0
    oracle = _model_cost("point-mass", "oracle", thetas)
    blind = _model_cost("point-mass", "obstacle-blind", thetas)
    np.testing.assert_allclose(blind[0], oracle[0], rtol=1e-13)
    assert oracle[1] > 77.0 and blind[1] < oracle[1] - 30.0  # goes straight through it


@pytest.mark.parametrize(
    "name", ["box-mass-x2", "box-mass-x0.5", "box-friction-x0.5", "box-friction-x2"]
)
def test_box_physics_changes_only_policies_that_push_the_box(name):
    thetas = np.vstack([ap.REFERENCE_THETA, np.zeros(12)])  # pushes the box; misses it
    oracle = _model_cost("arm-push", "oracle", thetas)
    biased = _model_cost("arm-push", name, thetas)
    assert abs(biased[0] - oracle[0]) > 0.5
    np.testing.assert_allclose(biased[1], oracle[1], rtol=1e-13)
    np.testing.assert_allclose(oracle[1], 50.0, rtol=1e-13)


def test_noise_gives_distinct_deterministic_particles():
    task = mbmf.make_task("point-mass")
    noise = draw_common_noise(np.random.default_rng(0), task.horizon, 6, task.state_dim)
    sim = SimulatorDynamics("point-mass", noise_std=0.005)
    thetas = np.vstack([pm.REFERENCE_THETA, STRAIGHT])
    costs, states = sim.rollout_costs(task, thetas, noise, return_states=True)
    assert costs.shape == (2, 6) and states.shape == (2, 6, task.horizon + 1, 4)
    assert np.unique(costs[0]).size == 6
    np.testing.assert_array_equal(sim.rollout_costs(task, thetas, noise), costs)
    np.testing.assert_allclose(task.running_cost(states[:, :, 1:]).sum(-1), costs, rtol=1e-12)
    with pytest.raises(ValueError, match="noise_std"):
        SimulatorDynamics("point-mass", noise_std=-1.0)


def test_names_keys_and_wrong_tasks():
    names = model_names()
    assert names[0] == "gp" and {"oracle", "obstacle-blind", "box-mass-x2"} <= set(names)
    keys = {config_key(Config(model=m)) for m in ("gp", "oracle", "obstacle-blind")}
    assert len(keys) == 3
    with pytest.raises(ConfigError, match="'obstacle-blind'.*'arm-push'"):
        make_model(Config(task="arm-push", model="obstacle-blind"))
    with pytest.raises(ConfigError, match="'box-mass-x2'.*'point-mass'"):
        make_model(Config(task="point-mass", model="box-mass-x2"))
    with pytest.raises(ValueError, match="no simulator"):
        SimulatorDynamics("my-task")


def test_register_physics_factor():
    name = register_physics_factor("wrist-stiffness", 4)
    assert name == "wrist-stiffness-x4" and name in model_names()
    thetas = ap.REFERENCE_THETA[None]
    assert (
        abs(_model_cost("arm-push", name, thetas) - _model_cost("arm-push", "oracle", thetas)) > 0
    )
    with pytest.raises(ValueError, match="parameter"):
        register_physics_factor("box-colour", 2)


def test_models_are_registered_on_import_in_a_fresh_process():
    code = "from mbmf.config import Config; Config(task='arm-push', model='box-friction-x2')"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_mb_trial_with_the_oracle_predicts_the_observed_cost():
    cfg = Config(
        task="point-mass", method="mb", model="oracle", iterations=2, n_init=2,
        direct_maxfun=30, n_particles=4,
    )  # fmt: skip
    result = run_trial(cfg)
    proposals = [r for r in result.records if r.phase == "mb"]
    assert len(proposals) == 2
    for r in proposals:
        np.testing.assert_allclose(r.model_cost, r.cost, rtol=1e-13)
