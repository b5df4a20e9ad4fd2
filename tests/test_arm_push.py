"""Tests of the arm-push task (paper Section 6.1, Fig. 4): :mod:`mbmf.envs.arm_push`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

# isort: off
import mbmf  # first: mbmf._gl picks MUJOCO_GL (egl, else osmesa) before MuJoCo is imported

# isort: on
import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from mbmf.envs.arm_push import (
    ARM_PUSH_BOX_HALF_SIZE,
    ARM_PUSH_BOX_START,
    ARM_PUSH_DT,
    ARM_PUSH_GOAL,
    ARM_PUSH_GOAL_TOLERANCE,
    ARM_PUSH_HORIZON,
    ARM_PUSH_ID,
    ARM_PUSH_LINK_LENGTHS,
    ARM_PUSH_MAX_TORQUE,
    ARM_PUSH_START_ANGLES,
    ARM_PUSH_TIMESTEP,
    DRIVEN_JOINTS,
    PASSIVE_JOINT,
    REFERENCE_THETA,
    ArmPushEnv,
    arm_push_cost,
    arm_push_features,
    arm_push_task,
)
from mbmf.task import rollout

REPO = Path(__file__).resolve().parents[1]
ZERO_COST = ARM_PUSH_HORIZON * float(np.sum((ARM_PUSH_BOX_START - ARM_PUSH_GOAL) ** 2))


@pytest.fixture(scope="module")
def task() -> mbmf.Task:
    return arm_push_task()


def _constant_theta(task: mbmf.Task, shoulder: float, elbow: float) -> np.ndarray:
    """Parameters of the constant policy ``a = (shoulder, elbow)`` (bias column only)."""
    W = np.zeros((task.action_dim, task.n_features))
    W[:, -1] = [shoulder, elbow]
    return W.ravel()


# ----------------------------------------------------------------------------- API, model
def test_check_env() -> None:
    env = ArmPushEnv()
    check_env(env, skip_render_check=True)
    env.close()


def test_registration_and_kwargs_pass_through(task: mbmf.Task) -> None:
    env = task.make_env(render_mode="rgb_array", width=64, height=48)
    try:
        assert env.spec is not None and env.spec.id == ARM_PUSH_ID
        assert env.spec.max_episode_steps == ARM_PUSH_HORIZON
        assert env.unwrapped.render_mode == "rgb_array"
        assert (env.unwrapped.width, env.unwrapped.height) == (64, 48)
        obs, _ = env.reset(seed=0)
        np.testing.assert_array_equal(obs, task.start_state)
        truncated = False
        for k in range(ARM_PUSH_HORIZON):
            _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
            assert not terminated
            assert truncated == (k == ARM_PUSH_HORIZON - 1)
        assert truncated
    finally:
        env.close()
    assert "arm-push" in mbmf.task_names()
    assert mbmf.make_task("arm-push").n_params == 12


def test_constants_match_xml() -> None:
    env = ArmPushEnv()
    m = env.model
    assert m.opt.timestep == pytest.approx(ARM_PUSH_TIMESTEP)
    assert env.dt == pytest.approx(ARM_PUSH_DT)
    lengths = [2 * m.geom(f"link{i}").size[1] for i in (1, 2, 3)]  # capsule half-length
    np.testing.assert_allclose(lengths, ARM_PUSH_LINK_LENGTHS)
    np.testing.assert_allclose(m.body("box").pos[:2], ARM_PUSH_BOX_START)
    np.testing.assert_allclose(m.geom("box").size[:2], ARM_PUSH_BOX_HALF_SIZE)
    np.testing.assert_allclose(m.site("goal").pos[:2], ARM_PUSH_GOAL)
    np.testing.assert_allclose(m.actuator_gear[:, 0], ARM_PUSH_MAX_TORQUE)
    np.testing.assert_allclose(m.key("start").qpos[:3], ARM_PUSH_START_ANGLES)
    env.close()


def test_passive_joint_has_no_actuator_but_moves() -> None:
    env = ArmPushEnv()
    m = env.model
    assert m.njnt == 6 and m.nu == 2
    assert np.all(m.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    driven = {m.joint(int(j)).name for j in m.actuator_trnid[:, 0]}
    assert driven == set(DRIVEN_JOINTS)
    assert PASSIVE_JOINT not in driven
    wrist = m.joint(PASSIVE_JOINT)
    assert wrist.type[0] == mujoco.mjtJoint.mjJNT_HINGE
    np.testing.assert_allclose(m.jnt_axis[wrist.id], [0, 0, 1])
    assert m.dof_damping[wrist.dofadr[0]] > 0
    # Driving the elbow alone swings the wrist through the chain.
    env.reset(seed=0)
    q3 = []
    for _ in range(10):
        obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
        q3.append(obs[2])
    assert np.max(np.abs(q3)) > 0.05
    env.close()


def test_observation_layout(task: mbmf.Task) -> None:
    env = ArmPushEnv()
    obs, info = env.reset(seed=0)
    assert obs.shape == (8,) and obs.dtype == np.float64
    np.testing.assert_array_equal(obs[:3], ARM_PUSH_START_ANGLES)
    np.testing.assert_array_equal(obs[3:6], 0.0)
    np.testing.assert_array_equal(obs[6:8], ARM_PUSH_BOX_START)
    assert info["cost"] == pytest.approx(float(np.sum((ARM_PUSH_BOX_START - ARM_PUSH_GOAL) ** 2)))
    assert info["box_yaw"] == 0.0
    # Box centre in the observation = box body position in the world.
    for _ in range(30):
        obs, *_ = env.step(np.array([1.0, 0.0], dtype=np.float32))
    mujoco.mj_forward(env.model, env.data)
    np.testing.assert_allclose(obs[6:8], env.data.body("box").xpos[:2], atol=1e-12)
    env.close()


# ----------------------------------------------------------------------------- seeding
def test_same_seed_same_rollout(task: mbmf.Task) -> None:
    theta = task.sample_theta(np.random.default_rng(7), 1)[0]
    a = rollout(task, theta, seed=3)
    b = rollout(task, theta, seed=3)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.cost == b.cost


def test_reset_noise_is_seeded() -> None:
    env = ArmPushEnv(reset_noise_scale=0.1)
    o1, _ = env.reset(seed=5)
    o2, _ = env.reset(seed=5)
    o3, _ = env.reset(seed=6)
    np.testing.assert_array_equal(o1, o2)
    assert not np.allclose(o1, o3)
    np.testing.assert_array_equal(o1[6:8], ARM_PUSH_BOX_START)  # noise on the arm only
    o4, _ = ArmPushEnv().reset(seed=5)  # default: no noise, fixed start
    np.testing.assert_array_equal(o4[:6], np.r_[ARM_PUSH_START_ANGLES, np.zeros(3)])
    env.close()


# ----------------------------------------------------------------------------- contact
def test_zero_policy_leaves_the_box(task: mbmf.Task) -> None:
    r = rollout(task, np.zeros(task.n_params))
    np.testing.assert_allclose(r.states[:, 6:8], np.tile(ARM_PUSH_BOX_START, (51, 1)), atol=1e-9)
    assert r.cost == pytest.approx(ZERO_COST)
    # Swinging away from the box does not move it either.
    r = rollout(task, _constant_theta(task, -1.0, 0.0))
    np.testing.assert_allclose(r.states[-1, 6:8], ARM_PUSH_BOX_START, atol=1e-9)


def test_arm_driven_into_box_moves_it(task: mbmf.Task) -> None:
    r = rollout(task, _constant_theta(task, 1.0, 0.0))
    displacement = np.linalg.norm(r.states[:, 6:8] - ARM_PUSH_BOX_START, axis=-1)
    assert displacement[0] == 0.0
    assert displacement.max() > 0.3
    # The box moves only after the arm has swung up to it (non-contact, then contact).
    first = int(np.argmax(displacement > 1e-6))
    assert 2 <= first <= 25
    assert r.states[first, 0] > ARM_PUSH_START_ANGLES[0] + 0.2


# ----------------------------------------------------------------------------- cost
def test_cost_matches_hand_computation(task: mbmf.Task) -> None:
    env = ArmPushEnv()
    env.reset(seed=0)
    gx, gy = ARM_PUSH_GOAL
    total = 0.0
    rng = np.random.default_rng(0)
    for _ in range(12):
        obs, reward, *_ = env.step(np.array([1.0, rng.uniform(-1, 1)], dtype=np.float32))
        bx, by = obs[6], obs[7]
        hand = (bx - gx) ** 2 + (by - gy) ** 2
        assert reward == pytest.approx(-hand, rel=1e-12, abs=1e-15)
        total += hand
    env.close()

    theta = _constant_theta(task, 1.0, 0.3)
    r = rollout(task, theta)
    hand = [(s[6] - gx) ** 2 + (s[7] - gy) ** 2 for s in r.states[1:]]
    np.testing.assert_allclose(r.costs, hand, rtol=1e-12)
    assert r.cost == pytest.approx(sum(hand), rel=1e-12)


def test_cost_and_features_are_batched() -> None:
    states = np.random.default_rng(1).standard_normal((3, 4, 8))
    c = arm_push_cost(states)
    assert c.shape == (3, 4)
    np.testing.assert_allclose(c[1, 2], np.sum((states[1, 2, 6:8] - ARM_PUSH_GOAL) ** 2))
    phi = arm_push_features(states)
    assert phi.shape == (3, 4, 6)
    np.testing.assert_allclose(phi[..., -1], 1.0)
    np.testing.assert_allclose(phi[..., 2:5], states[..., 0:3])
    np.testing.assert_allclose(phi[..., 0:2], (states[..., 6:8] - ARM_PUSH_GOAL) / 0.5)


def test_task_definition(task: mbmf.Task) -> None:
    assert task.state_dim == 8 and task.action_dim == 2 and task.n_features == 6
    assert task.n_params == 12 and task.horizon == ARM_PUSH_HORIZON
    # The initial policies: theta ~ N(0, I) clipped to the box, mostly inside it.
    thetas = task.sample_theta(np.random.default_rng(0), 2000)
    assert thetas.shape == (2000, 12)
    assert np.all((thetas >= task.theta_low) & (thetas <= task.theta_high))
    inside = np.all((thetas > task.theta_low) & (thetas < task.theta_high), axis=1)
    assert inside.mean() > 0.9
    np.testing.assert_allclose(thetas.mean(0), 0.0, atol=0.1)
    np.testing.assert_allclose(thetas.std(0), 1.0, atol=0.1)  # N(0, I), not uniform


def test_sample_theta_is_the_generators_normal_draws_clipped_to_the_box(task: mbmf.Task) -> None:
    draws = task.sample_theta(np.random.default_rng(1), 2000)
    normal = np.random.default_rng(1).standard_normal((2000, task.n_params))
    np.testing.assert_array_equal(draws, np.clip(normal, task.theta_low, task.theta_high))
    assert np.any(draws == task.theta_high) and np.any(draws == task.theta_low)  # some clipped
    other = task.sample_theta(np.random.default_rng(2), 2000)
    assert not np.array_equal(draws, other)  # the generator passed in decides the draws


# ----------------------------------------------------------------------------- input checks
@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.zeros(3), r"shape \(2,\)"),
        (np.zeros((1, 2)), r"shape \(2,\)"),
        (np.array([np.nan, 0.0]), "finite"),
        (np.array([0.0, np.inf]), "finite"),
        ("left", "numeric"),
    ],
)
def test_bad_action_raises(action: object, match: str) -> None:
    env = ArmPushEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    env.close()


def test_out_of_range_action_is_clipped() -> None:
    a, b = ArmPushEnv(), ArmPushEnv()
    a.reset(seed=0)
    b.reset(seed=0)
    for _ in range(5):
        oa, *_ = a.step(np.array([5.0, -7.0]))
        ob, *_ = b.step(np.array([1.0, -1.0]))
        np.testing.assert_array_equal(oa, ob)


def test_bad_render_arguments_raise() -> None:
    with pytest.raises(ValueError, match=r"off-screen buffer 1024x1024.*width <= 1024"):
        ArmPushEnv(render_mode="rgb_array", width=2000, height=100)
    with pytest.raises(ValueError, match="off-screen buffer"):
        gym.make(ARM_PUSH_ID, height=4096)
    with pytest.raises(ValueError, match="render_mode"):
        ArmPushEnv(render_mode="human")
    with pytest.raises(ValueError, match="positive"):
        ArmPushEnv(width=0)


# ----------------------------------------------------------------------------- rendering
def _check_frame(frame: np.ndarray, height: int, width: int) -> None:
    assert frame.shape == (height, width, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # not blank
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    assert np.sum((r > 150) & (g < 90) & (b < 90)) > 10  # the red box
    assert np.sum((g > 150) & (r < 120) & (b < 120)) > 10  # the green goal
    assert np.sum((b > 150) & (r < 150)) > 10  # the blue arm


def test_render_rgb_array() -> None:
    env = gym.make(ARM_PUSH_ID, render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    _check_frame(env.render(), 120, 160)
    env.close()
    assert ArmPushEnv().render() is None  # no render_mode: warns, returns None


def test_render_osmesa_subprocess() -> None:
    code = (
        "import gymnasium as gym, mbmf\n"
        "env = gym.make('mbmf/ArmPush-v0', render_mode='rgb_array', width=96, height=80)\n"
        "env.reset(seed=0)\n"
        "f = env.render()\n"
        "import numpy as np\n"
        "np.save(__import__('sys').argv[1], f)\n"
    )
    out = REPO / ".pytest_cache" / "arm_push_osmesa_frame.npy"
    out.parent.mkdir(exist_ok=True)
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    proc = subprocess.run(
        [sys.executable, "-c", code, str(out)],
        env=env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    _check_frame(np.load(out), 80, 96)


# ----------------------------------------------------------------------------- solvability
def test_reference_theta_pushes_box_to_goal(task: mbmf.Task) -> None:
    assert REFERENCE_THETA.shape == (task.n_params,)
    assert np.all(REFERENCE_THETA >= task.theta_low) and np.all(REFERENCE_THETA <= task.theta_high)
    r = rollout(task, REFERENCE_THETA, seed=0)
    final_distance = np.linalg.norm(r.states[-1, 6:8] - ARM_PUSH_GOAL)
    assert final_distance < ARM_PUSH_GOAL_TOLERANCE
    assert r.cost < 0.45 * ZERO_COST
    # It stays near the line x = 1.5 while pushing (it moves "vertically").
    assert np.max(np.abs(r.states[:, 6] - ARM_PUSH_GOAL[0])) < 0.2
