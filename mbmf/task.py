"""Task descriptions: what the learning code needs to know about a system.

A :class:`Task` bundles everything Algorithm 1 of the paper needs from an environment
besides the (unknown) dynamics themselves:

* how to build the real system (a Gymnasium environment factory),
* the fixed start state ``s_0`` and the horizon ``T`` (Eq. 2 of the paper),
* the running cost ``l(s)`` as a *batched pure function of states*, so that the
  model-based cost ``J_L`` can score trajectories predicted by a learned model,
* a linear policy ``a = clip(W phi(s))`` with its feature map ``phi`` and the box of
  policy parameters ``theta = vec(W)`` over which DIRECT and BO search (Section 6.1,
  "In our experiments, we employ linear policies").

The same class describes a user's own Gymnasium environment; see :func:`make_task` for
the registered ones and :func:`rollout` for running a policy on the real system.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from mbmf.types import Rollout, Transitions

__all__ = [
    "Task",
    "SimulationDivergedError",
    "register_task",
    "make_task",
    "task_names",
    "rollout",
]


log = logging.getLogger(__name__)


class SimulationDivergedError(RuntimeError):
    """Raised when the real system returns a non-finite state or cost.

    ``partial`` holds the finite transitions before the divergence (possibly empty).
    """

    def __init__(self, message: str, partial: Transitions | None = None) -> None:
        super().__init__(message)
        self.partial = partial


@dataclass(frozen=True)
class Task:
    """Everything the learners need to know about one control task.

    The policy is linear in the features: ``a = clip(W @ phi(s), action_low, action_high)``
    with ``W = theta.reshape(action_dim, n_features)`` (row-major).
    """

    name: str
    """Short name, e.g. ``"point-mass"``."""
    make_env: Callable[..., gym.Env]
    """Factory of the real system; accepts ``render_mode=None`` as keyword."""
    horizon: int
    """Number of control steps ``T`` per episode."""
    start_state: np.ndarray
    """Fixed start state ``s_0``, shape ``(n,)``."""
    running_cost: Callable[[np.ndarray], np.ndarray]
    """Pure, batched ``l(s)``: states of shape ``(..., n)`` -> costs of shape ``(...)``.

    The episode cost is ``J = sum_{k=1}^{T} l(s_k)`` over the states reached after each
    action (Eq. 2 with the terminal cost folded into the last step)."""
    features: Callable[[np.ndarray], np.ndarray]
    """Pure, batched policy features ``phi(s)``: ``(..., n)`` -> ``(..., p)``."""
    action_low: np.ndarray
    """Lower action bound, shape ``(m,)``."""
    action_high: np.ndarray
    """Upper action bound, shape ``(m,)``."""
    theta_low: np.ndarray
    """Lower corner of the policy-parameter box, shape ``(m * p,)``."""
    theta_high: np.ndarray
    """Upper corner of the policy-parameter box, shape ``(m * p,)``."""
    description: str = ""
    """One paragraph on why the features can express a good controller."""
    env_kwargs: dict = field(default_factory=dict)
    """Keyword arguments passed to :attr:`make_env`."""

    def __post_init__(self) -> None:
        s0 = np.asarray(self.start_state, dtype=float)
        if s0.ndim != 1:
            raise ValueError(f"Task {self.name!r}: start_state must be 1-D, got shape {s0.shape}")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f"Task {self.name!r}: horizon must be a positive integer")
        lo, hi = np.asarray(self.theta_low, float), np.asarray(self.theta_high, float)
        if lo.shape != hi.shape or lo.ndim != 1 or np.any(lo >= hi):
            raise ValueError(f"Task {self.name!r}: theta box must satisfy theta_low < theta_high")
        phi = np.asarray(self.features(s0[None]))
        if phi.ndim != 2 or phi.shape[0] != 1:
            raise ValueError(f"Task {self.name!r}: features must map (B, n) to (B, p)")
        # The model-based cost calls both on (batch, particles, n) arrays.
        S3 = np.broadcast_to(s0, (2, 3, s0.size))
        if np.shape(self.features(S3)) != (2, 3, phi.shape[1]):
            raise ValueError(
                f"Task {self.name!r}: features must be batched over leading axes: "
                f"(2, 3, n) -> (2, 3, p), got {np.shape(self.features(S3))}"
            )
        if np.shape(self.running_cost(S3)) != (2, 3):
            raise ValueError(
                f"Task {self.name!r}: running_cost must be batched over leading axes: "
                f"(2, 3, n) -> (2, 3), got {np.shape(self.running_cost(S3))}"
            )
        if lo.size != self.action_dim * phi.shape[1]:
            raise ValueError(
                f"Task {self.name!r}: theta has {lo.size} entries but the policy needs "
                f"action_dim * n_features = {self.action_dim} * {phi.shape[1]}"
            )
        for attr in ("start_state", "action_low", "action_high", "theta_low", "theta_high"):
            object.__setattr__(self, attr, np.asarray(getattr(self, attr), dtype=float))

    @property
    def state_dim(self) -> int:
        """``n``, the dimension of the state the learner sees."""
        return int(self.start_state.shape[0])

    @property
    def action_dim(self) -> int:
        """``m``, the dimension of the action."""
        return int(np.asarray(self.action_low).shape[0])

    @property
    def n_features(self) -> int:
        """``p``, the number of policy features."""
        return int(np.asarray(self.features(np.asarray(self.start_state)[None])).shape[1])

    @property
    def n_params(self) -> int:
        """``d = m * p``, the number of policy parameters."""
        return int(np.asarray(self.theta_low).shape[0])

    def policy(self, theta: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Batched linear policy.

        Args:
            theta: ``(..., d)`` policy parameters, broadcast against ``states``.
            states: ``(..., n)``.

        Returns:
            Actions of shape ``(..., m)``, clipped to the action bounds.
        """
        theta = np.asarray(theta, dtype=float)
        W = theta.reshape(*theta.shape[:-1], self.action_dim, -1)
        phi = np.asarray(self.features(np.asarray(states, dtype=float)))
        a = np.einsum("...ij,...j->...i", W, phi)
        return np.clip(a, self.action_low, self.action_high)

    def clip_theta(self, theta: np.ndarray) -> np.ndarray:
        """Project parameters into the policy box."""
        return np.clip(theta, self.theta_low, self.theta_high)

    def sample_theta(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Initial policies of Algorithm 1, line 1: ``theta ~ N(0, I)``, clipped to the box.

        Returns an array of shape ``(n, d)``.
        """
        return self.clip_theta(rng.standard_normal((n, self.n_params)))


_REGISTRY: dict[str, Callable[[], Task]] = {}


def register_task(name: str, factory: Callable[[], Task]) -> None:
    """Make a task available to :func:`make_task` (and the configs) under ``name``."""
    _REGISTRY[name] = factory


def task_names() -> list[str]:
    """Names of the registered tasks."""
    return sorted(_REGISTRY)


def make_task(name: str | Task) -> Task:
    """Return the registered task called ``name`` (a :class:`Task` is returned as is)."""
    if isinstance(name, Task):
        return name
    try:
        factory = _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(task_names())}") from None
    return factory()


def rollout(
    task: Task,
    theta: np.ndarray,
    *,
    seed: int | None = 0,
    env: gym.Env | None = None,
    render: bool = False,
) -> Rollout:
    """Run the linear policy ``theta`` for ``task.horizon`` steps on the real system.

    Args:
        task: the task.
        theta: ``(d,)`` policy parameters (used as given: clip to the box beforehand if wanted).
        seed: passed to ``env.reset(seed=...)``; the same seed gives the same rollout.
        env: an already built environment to reuse (it is reset, not closed).
        render: also collect ``env.render()`` frames (needs ``render_mode="rgb_array"``).

    Returns:
        A :class:`~mbmf.types.Rollout` with the transitions ``(s_k, a_k, s_{k+1})``, the
        per-step costs ``l(s_{k+1})`` and the total cost ``J(theta)``.

    Raises:
        SimulationDivergedError: if the simulator returns a non-finite state or cost.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (task.n_params,):
        raise ValueError(f"theta must have shape ({task.n_params},), got {theta.shape}")
    if not np.all(np.isfinite(theta)):
        raise ValueError("theta contains NaN or infinity")
    own_env = env is None
    if own_env:
        kwargs = dict(task.env_kwargs)
        if render:
            kwargs["render_mode"] = "rgb_array"
        env = task.make_env(**kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        T, n, m = task.horizon, task.state_dim, task.action_dim
        if not np.allclose(obs, task.start_state, rtol=1e-6, atol=1e-8):
            log.warning(
                "%s: reset() returned %s but the task's start_state is %s; the model-based "
                "cost starts its particles at start_state",
                task.name,
                np.asarray(obs).tolist(),
                task.start_state.tolist(),
            )
        states = np.empty((T + 1, n))
        actions = np.empty((T, m))
        states[0] = obs
        n_steps = T
        frames = [env.render()] if render else []
        for k in range(T):
            a = task.policy(theta, states[k])
            actions[k] = a
            obs, _, terminated, truncated, _ = env.step(a.astype(env.action_space.dtype))
            if not np.all(np.isfinite(obs)):
                raise SimulationDivergedError(
                    f"{task.name}: non-finite state at step {k + 1} for theta={theta.tolist()}",
                    Transitions(states[:k], actions[:k], states[1 : k + 1]),
                )
            states[k + 1] = obs
            if render:
                frames.append(env.render())
            if (terminated or truncated) and k + 1 < T:
                # Absorbing end: the last state is held for the cost of the rest of the
                # horizon; only the real transitions go to the dynamics data.
                states[k + 2 :] = obs
                actions[k + 1 :] = np.clip(0.0, task.action_low, task.action_high)
                n_steps = k + 1
                break
    finally:
        if own_env:
            env.close()
    costs = np.asarray(task.running_cost(states[1:]), dtype=float)
    total = float(costs.sum())
    if not np.isfinite(total):
        raise SimulationDivergedError(
            f"{task.name}: non-finite cost for theta={theta.tolist()}",
            Transitions(states[:-1], actions, states[1:]),
        )
    return Rollout(
        theta=theta.copy(),
        states=states,
        actions=actions,
        costs=costs,
        cost=total,
        frames=np.asarray(frames) if render else None,
        n_steps=n_steps,
    )
