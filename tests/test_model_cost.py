"""The Monte-Carlo model-based cost J_L against the straightforward GPy reference."""

from __future__ import annotations

import numpy as np
import pytest

import mbmf
from mbmf.model_cost import ModelCost, draw_common_noise, reference_model_cost
from mbmf.models import GPDynamics
from mbmf.types import Transitions


@pytest.fixture(scope="module", params=[None, 40], ids=["exact", "sparse"])
def setup(request):
    """The point mass and a dynamics model fitted on 4 random rollouts: exact GPs, or the
    sparse (VFE) GPs of the paper-scale runs."""
    task = mbmf.make_task("point-mass")
    rng = np.random.default_rng(0)
    parts = [mbmf.rollout(task, th).transitions() for th in task.sample_theta(rng, 4)]
    model = GPDynamics(max_points=120, restarts=0, inducing=request.param)
    model.fit(Transitions.concatenate(parts), np.random.default_rng(1))
    noise = draw_common_noise(np.random.default_rng(2), task.horizon, 8, task.state_dim)
    return task, model, noise


def test_fast_equals_reference(setup):
    task, model, noise = setup
    jl = ModelCost(task, model, noise)
    thetas = task.sample_theta(np.random.default_rng(3), 3)
    fast_m, fast_s = jl.evaluate(thetas)
    for b in range(3):
        ref_m, ref_s = reference_model_cost(task, model, noise, thetas[b])
        np.testing.assert_allclose(fast_m[b], ref_m, rtol=1e-6)
        np.testing.assert_allclose(fast_s[b], ref_s, rtol=1e-5)


def test_batched_equals_single_and_is_deterministic(setup):
    task, model, noise = setup
    thetas = task.sample_theta(np.random.default_rng(4), 5)
    batch = ModelCost(task, model, noise, cache=False)(thetas)
    single = np.array([ModelCost(task, model, noise, cache=False)(t) for t in thetas])
    np.testing.assert_allclose(batch, single, rtol=1e-10)
    again = ModelCost(task, model, noise, cache=False)(thetas)
    np.testing.assert_array_equal(batch, again)
    # Small chunks (memory bound) give the same values.
    chunked = ModelCost(task, model, noise, cache=False, max_rows=8)(thetas)
    np.testing.assert_allclose(chunked, batch, rtol=1e-10)


def test_cache_computes_each_theta_once(setup):
    task, model, noise = setup
    jl = ModelCost(task, model, noise)
    thetas = task.sample_theta(np.random.default_rng(5), 4)
    first = jl(thetas)
    assert jl.n_evaluations == 4
    second = jl(np.concatenate([thetas, thetas[:2]]))
    assert jl.n_evaluations == 4
    np.testing.assert_array_equal(second[:4], first)


def test_common_random_numbers(setup):
    task, model, _ = setup
    theta = task.sample_theta(np.random.default_rng(6), 1)[0]
    a = draw_common_noise(np.random.default_rng(7), task.horizon, 8, task.state_dim)
    b = draw_common_noise(np.random.default_rng(8), task.horizon, 8, task.state_dim)
    va, vb = ModelCost(task, model, a)(theta), ModelCost(task, model, b)(theta)
    assert va != vb  # the noise really drives the particles
    assert ModelCost(task, model, a)(theta) == va


def test_trajectories_are_the_particles_behind_j_l(setup):
    task, model, noise = setup
    jl = ModelCost(task, model, noise)
    theta = task.sample_theta(np.random.default_rng(9), 1)[0]
    traj = jl.trajectories(theta)
    assert traj.shape == (8, task.horizon + 1, task.state_dim)
    np.testing.assert_array_equal(traj[:, 0], np.broadcast_to(task.start_state, (8, 4)))
    # J_L is the particles' mean summed running cost (Eq. 2) over these trajectories.
    per_particle = task.running_cost(traj[:, 1:]).sum(1)
    np.testing.assert_allclose(per_particle.mean(), jl(theta), rtol=1e-12)


def test_bad_shapes(setup):
    task, model, noise = setup
    with pytest.raises(ValueError, match="columns"):
        ModelCost(task, model, noise)(np.zeros((2, task.n_params + 1)))
    with pytest.raises(ValueError, match="noise"):
        ModelCost(task, model, noise[:, :, :2])
