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

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from mbmf.types import Rollout, Transitions

__all__ = [
    "Task",
    "FixedStart",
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
    make_env: Callable[..., gym.Env] | None
    """Factory of the real system; accepts ``render_mode=None`` as keyword. ``None``: a task
    description without an environment (:meth:`without_env`), whose executions come from
    outside (:class:`mbmf.asktell.AskTell`)."""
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
    terminal: Callable[[np.ndarray], np.ndarray] | None = None
    """Optional pure, batched ``done(s)``: states ``(..., n)`` -> booleans ``(...)``, true
    where the environment ends an episode (``terminated``). The real rollout holds the last
    state for the rest of the horizon (:func:`rollout`); with ``terminal`` given, the
    model-based cost does the same for each particle whose predicted state is terminal.
    ``None``: the episodes never end before the horizon."""

    def __post_init__(self) -> None:
        where = f"Task {self.name!r}"
        s0 = np.asarray(self.start_state, dtype=float)
        if s0.ndim != 1:
            raise ValueError(f"{where}: start_state must be 1-D, got shape {s0.shape}")
        if not np.all(np.isfinite(s0)):
            raise ValueError(f"{where}: start_state must be finite, got {s0.tolist()}")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise ValueError(f"{where}: horizon must be a positive integer, got {self.horizon!r}")
        a_lo, a_hi = _bound_pair(where, "action", self.action_low, self.action_high, "(m,)")
        lo, hi = _bound_pair(where, "theta", self.theta_low, self.theta_high, "(d,)", strict=True)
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
        if self.terminal is not None and np.shape(self.terminal(S3)) != (2, 3):
            raise ValueError(
                f"Task {self.name!r}: terminal must be batched over leading axes: "
                f"(2, 3, n) -> (2, 3), got {np.shape(self.terminal(S3))}"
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

    def without_env(self) -> Task:
        """This task without its environment: what the learner needs of a system it does
        not step itself (the running cost, the policy features, the action and parameter
        bounds, the horizon and the start state), for :class:`mbmf.asktell.AskTell`."""
        return dataclasses.replace(self, make_env=None, env_kwargs={})

    @classmethod
    def from_env(
        cls,
        env: str | Callable[..., gym.Env],
        *,
        horizon: int,
        cost: Callable[[np.ndarray], np.ndarray],
        name: str | None = None,
        features: Callable[[np.ndarray], np.ndarray] | None = None,
        feature_scale: str | np.ndarray | None = "auto",
        theta_bound: float = 3.0,
        terminal: Callable[[np.ndarray], np.ndarray] | None = None,
        start_seed: int = 0,
        env_kwargs: dict | None = None,
        description: str = "",
    ) -> Task:
        """A task on any Gymnasium environment with a bounded ``Box`` action space.

        What the paper's tasks fix by construction, this sets up for a stock environment:

        * **The start.** Gymnasium environments reset to a random state; Algorithm 1 needs the
          fixed ``s_0`` from which the particles of ``J_L`` start. Every episode therefore
          resets with ``start_seed`` (:class:`FixedStart`), whatever seed the trial gives,
          and ``start_state`` is that reset's observation.
        * **The time limit.** The environment is built with ``max_episode_steps=horizon``, so
          it never truncates an episode the task still counts.
        * **Termination.** A terminated episode holds its last state for the rest of the
          horizon (:func:`rollout`); give ``terminal(s)`` so that the model-based cost does
          the same (``Task.terminal``).
        * **Feature scale.** The initial policies are ``theta ~ N(0, I)`` (Algorithm 1,
          line 1), so the features should be of order one. By default the policy features
          are the observation standardised by the mean and spread of the states of 10
          episodes of uniformly random actions from the start (``feature_scale="auto"``,
          seeded by ``start_seed``), plus a constant 1; ``feature_scale`` may instead be an
          array ``(n,)`` to divide the observation by, or ``None`` (the raw observation).
          A ``features`` callable is used as given.

        Args:
            env: a registered environment id (``"Reacher-v5"``) or a factory taking
                ``render_mode=`` as keyword.
            horizon: control steps ``T`` per episode.
            cost: pure, batched running cost ``l(s)``: ``(..., n) -> (...)``.
            name: the task's name (default: the id, or the factory's name).
            features: pure, batched policy features ``(..., n) -> (..., p)``.
            feature_scale: see above.
            theta_bound: the policy box is ``[-theta_bound, theta_bound]`` in every entry.
            terminal: pure, batched ``done(s)``: ``(..., n) -> (...)`` booleans.
            start_seed: the seed of every reset.
            env_kwargs: keyword arguments of the environment.
            description: one paragraph on the task.

        Raises:
            ValueError: naming what the environment or an argument lacks.
        """
        where = f"Task.from_env({env!r})"
        if not (isinstance(env, str) or callable(env)):
            raise ValueError(f"{where}: env must be an environment id or a factory")
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"{where}: horizon must be a positive integer, got {horizon!r}")
        if not (np.isfinite(theta_bound) and theta_bound > 0):
            raise ValueError(f"{where}: theta_bound must be positive, got {theta_bound!r}")
        factory = _EnvFactory(env, int(horizon), start_seed, env_kwargs or {})
        probe = factory()
        try:
            a_space, o_space = probe.action_space, probe.observation_space
            if not isinstance(a_space, gym.spaces.Box) or len(a_space.shape) != 1:
                raise ValueError(f"{where}: the action space must be a 1-D Box, got {a_space}")
            a_lo, a_hi = np.asarray(a_space.low, float), np.asarray(a_space.high, float)
            if not (np.all(np.isfinite(a_lo)) and np.all(np.isfinite(a_hi))):
                raise ValueError(f"{where}: the action space must be bounded, got {a_space}")
            if not isinstance(o_space, gym.spaces.Box) or len(o_space.shape) != 1:
                raise ValueError(f"{where}: the observation space must be a 1-D Box, got {o_space}")
            s0 = np.asarray(probe.reset()[0], dtype=float)
            if not np.all(np.isfinite(s0)):
                raise ValueError(f"{where}: reset() returned a non-finite state {s0.tolist()}")
            if features is None:
                if isinstance(feature_scale, str):
                    if feature_scale != "auto":
                        raise ValueError(
                            f"{where}: feature_scale must be 'auto', an array or None; "
                            f"got {feature_scale!r}"
                        )
                    mean, scale = _random_action_spread(probe, horizon, start_seed)
                elif feature_scale is None:
                    mean, scale = np.zeros_like(s0), np.ones_like(s0)
                else:
                    scale = np.asarray(feature_scale, float)
                    if scale.shape != s0.shape or not np.all(np.isfinite(scale) & (scale > 0)):
                        raise ValueError(
                            f"{where}: feature_scale must be positive and of shape {s0.shape}"
                        )
                    mean = np.zeros_like(s0)
                features = _Standardised(mean, scale)
        finally:
            probe.close()
        p = np.asarray(features(s0[None])).shape[-1]
        d = a_lo.size * p
        if name is None:
            name = env if isinstance(env, str) else getattr(env, "__name__", type(env).__name__)
        return cls(
            name=str(name),
            make_env=factory,
            horizon=int(horizon),
            start_state=s0,
            running_cost=cost,
            features=features,
            action_low=a_lo,
            action_high=a_hi,
            theta_low=np.full(d, -float(theta_bound)),
            theta_high=np.full(d, float(theta_bound)),
            description=description,
            terminal=terminal,
        )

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


class FixedStart(gym.Wrapper):
    """Every reset starts from the same state: the environment is reset with ``start_seed``,
    whatever seed the caller passes (:meth:`Task.from_env`)."""

    def __init__(self, env: gym.Env, start_seed: int = 0) -> None:
        super().__init__(env)
        self.start_seed = int(start_seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self.env.reset(seed=self.start_seed, options=options)


class _EnvFactory:
    """A picklable factory of the wrapped environment (sweeps run in other processes)."""

    def __init__(self, env, horizon: int, start_seed: int, env_kwargs: dict) -> None:
        self.env, self.horizon, self.start_seed = env, int(horizon), int(start_seed)
        self.env_kwargs = dict(env_kwargs)

    def __call__(self, render_mode: str | None = None, **kwargs) -> gym.Env:
        kwargs = {**self.env_kwargs, **kwargs}
        if isinstance(self.env, str):
            env = gym.make(
                self.env, max_episode_steps=self.horizon, render_mode=render_mode, **kwargs
            )
        else:
            env = self.env(render_mode=render_mode, **kwargs)
        return FixedStart(env, self.start_seed)


class _Standardised:
    """Picklable features ``[(s - mean) / scale, 1]``."""

    def __init__(self, mean: np.ndarray, scale: np.ndarray) -> None:
        self.mean, self.scale = np.asarray(mean, float), np.asarray(scale, float)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        z = (np.asarray(s, float) - self.mean) / self.scale
        return np.concatenate([z, np.ones(z.shape[:-1] + (1,))], axis=-1)


def _random_action_spread(
    env: gym.Env, horizon: int, seed: int, episodes: int = 10
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and spread (std; 1 where it is below 1e-8) of the states of ``episodes``
    episodes of uniform random actions from the fixed start."""
    rng = np.random.default_rng(seed)
    lo, hi = env.action_space.low, env.action_space.high
    states = []
    for _ in range(episodes):
        obs, _ = env.reset()
        states.append(np.asarray(obs, float))
        for _ in range(horizon):
            a = rng.uniform(lo, hi).astype(env.action_space.dtype)
            obs, _, terminated, truncated, _ = env.step(a)
            states.append(np.asarray(obs, float))
            if terminated or truncated:
                break
    S = np.asarray(states)
    S = S[np.all(np.isfinite(S), axis=1)]
    mean, std = S.mean(0), S.std(0)
    return mean, np.where(std > 1e-8, std, 1.0)


def _vector(where: str, name: str, value) -> np.ndarray:
    """``value`` as a finite 1-D float array, or a :class:`ValueError` naming the field."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} must be a 1-D array of numbers, got {value!r}") from None
    if v.ndim != 1 or v.size == 0:
        raise ValueError(
            f"{where}: {name} must be a 1-D array (one entry per dimension), got shape {v.shape}"
        )
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{where}: {name} must be finite, got {v.tolist()}")
    return v


def _bound_pair(
    where: str, kind: str, low, high, shape: str, strict: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of a box as finite 1-D arrays of one shape with ``low <= high``
    (``low < high`` if ``strict``), or a :class:`ValueError` naming the field."""
    lo, hi = _vector(where, f"{kind}_low", low), _vector(where, f"{kind}_high", high)
    if lo.shape != hi.shape:
        raise ValueError(
            f"{where}: {kind}_low and {kind}_high must have the same shape {shape}, got "
            f"{lo.shape} and {hi.shape}"
        )
    if np.any(lo >= hi) if strict else np.any(lo > hi):
        rule = (
            f"the {kind} box must satisfy {kind}_low < {kind}_high"
            if strict
            else f"{kind}_low must not exceed {kind}_high"
        )
        raise ValueError(f"{where}: {rule}, got {lo.tolist()} and {hi.tolist()}")
    return lo, hi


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
    if own_env and task.make_env is None:
        raise ValueError(
            f"task {task.name!r} has no environment (Task.without_env): its executions come "
            "from outside, through mbmf.asktell.AskTell"
        )
    if own_env:
        kwargs = dict(task.env_kwargs)
        if render:
            kwargs["render_mode"] = "rgb_array"
        env = task.make_env(**kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        T, n, m = task.horizon, task.state_dim, task.action_dim
        if np.shape(obs) != (n,):
            raise ValueError(
                f"{task.name}: reset() returned an observation of shape {np.shape(obs)}; the "
                f"task's start_state has shape ({n},)"
            )
        if not np.all(np.isfinite(obs)):
            raise ValueError(
                f"{task.name}: reset() returned a non-finite state {np.asarray(obs).tolist()}: "
                "the environment cannot start an episode"
            )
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
            if truncated and not terminated and k + 1 < T:
                raise ValueError(
                    f"{task.name}: the environment truncated the episode after {k + 1} steps, "
                    f"before the task's horizon of {T} (a TimeLimit shorter than the horizon: "
                    "build the environment with max_episode_steps >= horizon, as "
                    "Task.from_env does)"
                )
            if terminated and k + 1 < T:
                # Absorbing end: the last state is held for the cost of the rest of the
                # horizon; only the real transitions go to the dynamics data. The model-based
                # cost holds a particle the same way where task.terminal says it is done.
                if task.terminal is None:
                    log.warning(
                        "%s: the episode terminated after %d of %d steps but the task has no "
                        "terminal(s) predicate, so the model-based cost does not know where "
                        "episodes end (give Task(terminal=...))",
                        task.name,
                        k + 1,
                        T,
                    )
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
