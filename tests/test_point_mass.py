"""Tests of the point-mass task (paper Section 6.1): environment, task, contact, reference."""

from __future__ import annotations

import ctypes.util
import dataclasses
import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mbmf
from mbmf.envs import point_mass as pm
from mbmf.task import rollout

ENV_ID = "mbmf/PointMass-v0"
REPO = Path(__file__).resolve().parents[1]

# Straight-to-goal PD controller a = 4 (g - p) - 2 v in the task's scaled features
# (position and velocity in units of 0.5): W = [[2, 0, -1, 0], [0, 2, 0, -1]].
STRAIGHT_PD_THETA = np.array([2.0, 0.0, -1.0, 0.0, 0.0, 2.0, 0.0, -1.0])
CONTACT_TOL = 5e-3
"""Largest overlap (m) of mass and obstacle allowed by MuJoCo's soft contacts at impact."""


@pytest.fixture(scope="module")
def task() -> mbmf.Task:
    return mbmf.make_task("point-mass")


def _min_clearance(positions: np.ndarray) -> np.ndarray:
    """Per obstacle, the smallest gap between mass surface and cylinder, shape (n_obstacles,)."""
    d = np.linalg.norm(positions[:, None, :] - pm.POINT_MASS_OBSTACLES[None, :, :2], axis=-1)
    return (d - pm.POINT_MASS_OBSTACLES[None, :, 2] - pm.POINT_MASS_RADIUS).min(axis=0)


# ------------------------------------------------------------------ API conformance
def test_check_env_unwrapped_passes_without_warnings() -> None:
    env = gym.make(ENV_ID)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in caught] == []


def test_check_env_on_made_env() -> None:
    env = gym.make(ENV_ID)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    env.close()
    # The only complaint is the generic one about checking a wrapped environment.
    others = [str(w.message) for w in caught if "unwrapped" not in str(w.message)]
    assert others == []


def test_task_make_env_is_gym_make_with_time_limit(task: mbmf.Task) -> None:
    env = task.make_env(render_mode="rgb_array", width=64, height=48)
    try:
        assert env.spec is not None and env.spec.id == ENV_ID
        assert env.spec.max_episode_steps == pm.POINT_MASS_HORIZON == task.horizon
        obs, _ = env.reset(seed=0)
        np.testing.assert_array_equal(obs, task.start_state)
        assert env.render().shape == (48, 64, 3)
        for k in range(task.horizon):
            _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
            assert not terminated
            assert truncated == (k == task.horizon - 1)
    finally:
        env.close()


def test_task_shapes_and_box(task: mbmf.Task) -> None:
    assert (task.state_dim, task.action_dim, task.n_features, task.n_params) == (4, 2, 4, 8)
    states = np.random.default_rng(0).standard_normal((3, 7, 4))
    assert pm.point_mass_cost(states).shape == (3, 7)
    assert pm.point_mass_features(states).shape == (3, 7, 4)
    assert task.policy(np.ones(8), states).shape == (3, 7, 2)
    np.testing.assert_array_equal(task.theta_low, -3.0)
    np.testing.assert_array_equal(task.theta_high, 3.0)
    # The initial policies (Algorithm 1, line 1): theta ~ N(0, I), clipped to the box.
    thetas = task.sample_theta(np.random.default_rng(1), 10_000)
    assert thetas.shape == (10_000, 8)
    assert np.all((thetas >= task.theta_low) & (thetas <= task.theta_high))
    assert abs(np.mean(np.abs(thetas) < 3.0) - 0.9973) < 0.002  # P(|z| < 3), the rest clipped
    np.testing.assert_allclose(thetas.mean(0), 0.0, atol=0.05)
    np.testing.assert_allclose(thetas.std(0), 1.0, atol=0.03)


def test_xml_layout_matches_constants() -> None:
    env = pm.PointMassEnv()
    m = env.model
    assert m.opt.timestep == pytest.approx(pm.POINT_MASS_TIMESTEP)
    assert env.dt == pytest.approx(pm.POINT_MASS_DT) == pytest.approx(0.05)
    for i, (x, y, r) in enumerate(pm.POINT_MASS_OBSTACLES):
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_{i}")
        assert gid >= 0
        assert m.geom_type[gid] == mujoco.mjtGeom.mjGEOM_CYLINDER
        np.testing.assert_allclose(m.geom_pos[gid][:2], [x, y])
        assert m.geom_size[gid][0] == pytest.approx(r)
        assert m.geom_contype[gid] & m.geom_conaffinity[m.geom("mass").id]
    assert m.geom("mass").size[0] == pytest.approx(pm.POINT_MASS_RADIUS)
    np.testing.assert_allclose(m.site("start").pos[:2], pm.POINT_MASS_START)
    np.testing.assert_allclose(m.site("goal").pos[:2], pm.POINT_MASS_GOAL)
    floor = m.geom("floor").id
    assert m.geom_contype[floor] == 0 and m.geom_conaffinity[floor] == 0
    np.testing.assert_allclose(m.actuator_gear[:, 0], pm.POINT_MASS_MAX_FORCE)
    np.testing.assert_allclose(m.dof_damping, pm.POINT_MASS_DAMPING)
    np.testing.assert_allclose(m.actuator_ctrlrange, [[-1, 1], [-1, 1]])
    east = m.geom("wall_east")
    assert east.pos[0] - east.size[0] == pytest.approx(pm.POINT_MASS_ARENA_HALF_WIDTH)
    env.close()


# ------------------------------------------------------------------ determinism
def test_same_seed_same_rollout(task: mbmf.Task) -> None:
    theta = task.sample_theta(np.random.default_rng(3), 1)[0]
    a, b = rollout(task, theta, seed=5), rollout(task, theta, seed=5)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.cost == b.cost
    # With start noise, the seed (through env.np_random) decides the start.
    noisy = dataclasses.replace(task, env_kwargs={"reset_noise_scale": 0.05})
    c, d, e = (rollout(noisy, theta, seed=s) for s in (7, 7, 8))
    np.testing.assert_array_equal(c.states, d.states)
    assert not np.allclose(c.states[0], e.states[0])
    assert np.all(np.abs(c.states[0] - task.start_state) <= 0.05)


# ------------------------------------------------------------------ contact
def test_straight_controller_is_stopped_by_the_first_cylinder(task: mbmf.Task) -> None:
    r = rollout(task, STRAIGHT_PD_THETA)
    pos = r.states[:, :2]
    ox, oy, orad = pm.POINT_MASS_OBSTACLES[0]
    # It heads straight at the goal, i.e. at the cylinder, pushing with full force...
    assert np.all(r.actions[5:, 0] == 1.0)
    # ...but never enters it (soft contact: the sphere overlaps the cylinder by at most
    # CONTACT_TOL at the impact, a fraction of a millimetre at rest) ...
    d = np.linalg.norm(pos - [ox, oy], axis=1)
    assert np.all(d >= orad + pm.POINT_MASS_RADIUS - CONTACT_TOL)
    assert d[-1] >= orad + pm.POINT_MASS_RADIUS - 1e-3
    # ... and stays in front of it, at rest, far from the goal.
    assert np.all(pos[:, 0] <= ox - orad - pm.POINT_MASS_RADIUS + CONTACT_TOL)
    np.testing.assert_allclose(pos[:, 1], 0.0, atol=1e-9)
    assert pos[-1, 0] > pm.POINT_MASS_START[0] + 0.04  # it did move up to the cylinder
    np.testing.assert_allclose(r.states[-10:, 2:], 0.0, atol=1e-4)
    assert np.sqrt(r.costs[-1]) > 1.2

    # The contact that stops it is with obstacle 0.
    env = pm.PointMassEnv()
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.array([1.0, 0.0]))
    pairs = {
        frozenset((env.model.geom(c.geom1).name, env.model.geom(c.geom2).name))
        for c in env.data.contact[: env.data.ncon]
    }
    assert frozenset(("mass", "obstacle_0")) in pairs
    env.close()


# ------------------------------------------------------------------ cost
def test_cost_matches_hand_computation(task: mbmf.Task) -> None:
    short = dataclasses.replace(task, horizon=6)
    theta = np.array([0.5, 1.0, -0.3, 0.2, -1.0, 0.4, 0.1, -0.5])
    r = rollout(short, theta)
    gx, gy = 0.65, 0.0
    hand = sum((x - gx) ** 2 + (y - gy) ** 2 for x, y, _, _ in r.states[1:])
    assert r.cost == pytest.approx(hand, rel=1e-12)
    assert r.costs.shape == (6,)

    # The environment's reward is minus the same running cost.
    env = pm.PointMassEnv()
    env.reset(seed=0)
    # rollout passes the actions as float32 (the action space's dtype): do the same.
    rewards = [env.step(a.astype(np.float32))[1] for a in r.actions]
    env.close()
    assert -sum(rewards) == pytest.approx(hand, rel=1e-12)


def test_zero_policy_cost() -> None:
    task = mbmf.make_task("point-mass")
    r = rollout(task, np.zeros(task.n_params))
    assert r.cost == pytest.approx(pm.POINT_MASS_HORIZON * 1.3**2)


# ------------------------------------------------------------------ rendering
def _pixel(model: mujoco.MjModel, xyz: np.ndarray, width: int, height: int) -> tuple[int, int]:
    """Row and column of a world point in the top-down camera ``top``."""
    cam = model.camera("top")
    depth = cam.pos[2] - xyz[2]
    f = 0.5 * height / np.tan(np.deg2rad(cam.fovy[0]) / 2)
    col = width / 2 + f * (xyz[0] - cam.pos[0]) / depth
    row = height / 2 - f * (xyz[1] - cam.pos[1]) / depth
    return int(row), int(col)


def _check_frame(frame: np.ndarray, model: mujoco.MjModel, width: int, height: int) -> None:
    assert frame.shape == (height, width, 3) and frame.dtype == np.uint8
    assert frame.std() > 20.0
    for x, y, _ in pm.POINT_MASS_OBSTACLES:
        r, c = _pixel(model, np.array([x, y, 0.1]), width, height)
        px = frame[r, c].astype(int)
        assert np.ptp(px) < 25 and 90 < px.mean() < 220, f"obstacle at ({x}, {y}) not grey: {px}"
    r, c = _pixel(model, np.r_[pm.POINT_MASS_GOAL, 0.0], width, height)
    g = frame[r - 1 : r + 2, c - 1 : c + 2].reshape(-1, 3).astype(int).mean(axis=0)
    assert g[1] > g[0] + 60 and g[1] > g[2] + 60, f"goal not green: {g}"


def test_render_frame(task: mbmf.Task) -> None:
    width, height = 200, 160
    env = gym.make(ENV_ID, render_mode="rgb_array", width=width, height=height)
    env.reset(seed=0)
    frame = env.render()
    _check_frame(frame, env.unwrapped.model, width, height)
    env.close()
    env.close()  # closing twice is fine
    r = rollout(dataclasses.replace(task, horizon=3), np.zeros(8), render=True)
    assert r.frames.shape == (4, 480, 480, 3)


_RENDER_SCRIPT = """
import numpy as np, gymnasium as gym, mbmf, os
env = gym.make("mbmf/PointMass-v0", render_mode="rgb_array", width=96, height=64)
env.reset(seed=0)
f = env.render()
print(os.environ["MUJOCO_GL"], f.shape[0], f.shape[1], float(f.std()))
env.close()
"""


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_render_backends_in_subprocess(backend: str) -> None:
    if backend == "egl" and ctypes.util.find_library("EGL") is None:
        pytest.skip("no EGL library")
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    out = subprocess.run(
        [sys.executable, "-c", _RENDER_SCRIPT],
        env=env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    name, h, w, std = out.stdout.split()
    assert (name, int(h), int(w)) == (backend, 64, 96)
    assert float(std) > 20.0


def test_render_without_mode_returns_none() -> None:
    env = pm.PointMassEnv()
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.render() is None
    env.close()


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("action", [np.zeros(3), np.zeros((1, 2)), 0.5, np.zeros(0)])
def test_wrong_action_shape_raises(action: object) -> None:
    env = pm.PointMassEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step(action)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad: float) -> None:
    env = pm.PointMassEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, bad]))


def test_out_of_range_action_is_clipped() -> None:
    a, b = pm.PointMassEnv(), pm.PointMassEnv()
    a.reset(seed=0)
    b.reset(seed=0)
    np.testing.assert_array_equal(a.step([5.0, -7.0])[0], b.step([1.0, -1.0])[0])


@pytest.mark.parametrize("size", [{"width": 1025}, {"height": 4096}])
def test_render_size_too_big_raises(size: dict) -> None:
    with pytest.raises(ValueError, match=r"off-screen buffer 1024x1024.*offwidth"):
        gym.make(ENV_ID, render_mode="rgb_array", **size)


def test_bad_render_mode_raises() -> None:
    with pytest.raises(ValueError, match="render_mode"):
        pm.PointMassEnv(render_mode="human")


def test_unknown_task_raises() -> None:
    with pytest.raises(ValueError, match="unknown task 'nope'.*point-mass"):
        mbmf.make_task("nope")


# ------------------------------------------------------------------ solvability
def test_reference_theta_solves_the_task(task: mbmf.Task) -> None:
    theta = pm.REFERENCE_THETA
    assert theta.shape == (task.n_params,)
    assert np.all(theta >= task.theta_low) and np.all(theta <= task.theta_high)
    ref = rollout(task, theta)
    zero = rollout(task, np.zeros(task.n_params))
    straight = rollout(task, STRAIGHT_PD_THETA)
    # It reaches the goal: final distance below POINT_MASS_GOAL_TOLERANCE (0.1 m) ...
    final_distance = np.sqrt(ref.costs[-1])
    assert final_distance < pm.POINT_MASS_GOAL_TOLERANCE
    # ... by going round the obstacles (never overlapping one by more than CONTACT_TOL) ...
    assert np.all(_min_clearance(ref.states[:, :2]) > -CONTACT_TOL)
    # ... passing the first cylinder on the side, ...
    assert np.max(np.abs(ref.states[:, 1])) > pm.POINT_MASS_OBSTACLES[0, 2]
    # ... at much lower cost than doing nothing or driving straight at the goal.
    assert ref.cost < 0.4 * zero.cost
    assert ref.cost < 0.4 * straight.cost
    assert straight.cost < zero.cost


def test_search_small_budget_is_seeded_and_in_the_box(task: mbmf.Task) -> None:
    from mbmf.envs.search import search

    theta, cost = search("point-mass", budget=80, seed=0)
    theta2, cost2 = search("point-mass", budget=80, seed=0)
    np.testing.assert_array_equal(theta, theta2)
    assert cost == cost2 == rollout(task, theta).cost
    assert np.all(theta >= task.theta_low) and np.all(theta <= task.theta_high)
    assert cost < rollout(task, np.zeros(task.n_params)).cost
    with pytest.raises(ValueError, match="unknown task"):
        search("nope", budget=80, seed=0)
