"""The model-based cost ``J_L(theta)`` (Algorithm 1, line 5; Section 5).

The trajectory distribution of the policy ``pi(.; theta)`` under the learned dynamics
``f_L`` is approximated by ``P`` Monte-Carlo particles: every particle starts at ``s_0`` and
at each step moves to a sample of the model's Gaussian predictive,
``s_{k+1} = mu(s_k, a_k) + sqrt(var(s_k, a_k)) * eps_k`` (one GP per state dimension, Section
6.2, "We use Monte-Carlo simulation to find the trajectory distribution"). ``J_L`` is the mean
over particles of ``sum_k l(s_{k+1})`` (Eq. 2). A particle that reaches a terminal state
(``Task.terminal``) stays there, as the real rollout does when the episode terminates.

The standard-normal draws ``eps`` are fixed once per trial (common random numbers) and kept
between model refits, so ``J_L`` is a deterministic, smooth-in-the-model function of
``theta`` that DIRECT can optimise. Following Remark 1, ``J_L`` is only computed at the
``theta`` the optimiser asks for; every value is cached until the model is refitted.
All policies of a batch and all their particles are propagated together.
"""

from __future__ import annotations

import logging

import numpy as np

from mbmf.models.base import DynamicsModel
from mbmf.task import Task

__all__ = ["ModelCost", "draw_common_noise", "reference_model_cost", "DIVERGED_COST"]

log = logging.getLogger(__name__)

DIVERGED_COST = 1e6
"""Value given to a model rollout whose predicted cost is not finite (logged)."""


def draw_common_noise(
    rng: np.random.Generator, horizon: int, n_particles: int, state_dim: int
) -> np.ndarray:
    """Standard-normal draws shared by every evaluation of ``J_L``: ``(T, P, n)``."""
    return rng.standard_normal((horizon, n_particles, state_dim))


class ModelCost:
    """``J_L(theta)``: expected cost of the linear policy under a fitted dynamics model.

    Args:
        task: the task (start state, horizon, running cost, policy).
        model: a fitted :class:`~mbmf.models.base.DynamicsModel`.
        noise: ``(T, P, n)`` common random numbers (see :func:`draw_common_noise`).
        max_rows: bound on ``batch * particles`` rows propagated at once; blocks of about
            a thousand rows keep the kernel matrices in cache (measured by ``mbmf.bench``).
        cache: keep every value computed (Remark 1).
    """

    def __init__(
        self,
        task: Task,
        model: DynamicsModel,
        noise: np.ndarray,
        *,
        max_rows: int = 1024,
        cache: bool = True,
    ) -> None:
        T, P, n = noise.shape
        if T != task.horizon or n != task.state_dim:
            raise ValueError(
                f"noise has shape {noise.shape}; expected ({task.horizon}, P, {task.state_dim})"
            )
        self.task = task
        self.model = model
        self.noise = noise
        self.n_particles = P
        self.max_rows = int(max_rows)
        self._cache: dict[bytes, tuple[float, float]] | None = {} if cache else None
        self._particles: dict[bytes, np.ndarray] = {}
        self.n_evaluations = 0
        """Number of ``theta`` actually propagated (cache misses)."""

    def __call__(self, thetas: np.ndarray) -> np.ndarray:
        """``J_L`` for a batch: ``(B, d) -> (B,)`` (or ``(d,) -> ()``)."""
        return self.evaluate(thetas)[0]

    def evaluate(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and Monte-Carlo standard error of the predicted cost.

        Args:
            thetas: ``(B, d)`` or ``(d,)`` policy parameters.

        Returns:
            ``(J_L, stderr)``, each ``(B,)`` (scalars for a single ``theta``).
        """
        thetas = np.asarray(thetas, dtype=float)
        single = thetas.ndim == 1
        thetas = np.atleast_2d(thetas)
        if thetas.shape[1] != self.task.n_params:
            raise ValueError(f"thetas must have {self.task.n_params} columns, got {thetas.shape}")
        B = thetas.shape[0]
        mean = np.empty(B)
        se = np.empty(B)
        todo = []
        if self._cache is not None:
            for b in range(B):
                hit = self._cache.get(thetas[b].tobytes())
                if hit is None:
                    todo.append(b)
                else:
                    mean[b], se[b] = hit
        else:
            todo = list(range(B))
        if todo:
            idx = np.asarray(todo)
            # De-duplicate within the batch too.
            uniq, inverse = np.unique(thetas[idx], axis=0, return_inverse=True)
            m, s, costs = self._propagate_chunked(uniq)
            mean[idx], se[idx] = m[inverse.ravel()], s[inverse.ravel()]
            if self._cache is not None:
                for j in range(uniq.shape[0]):
                    self._cache[uniq[j].tobytes()] = (float(m[j]), float(s[j]))
                    self._particles[uniq[j].tobytes()] = costs[j]
        if single:
            return mean[0], se[0]
        return mean, se

    def particles(self, thetas: np.ndarray) -> np.ndarray:
        """The particle costs ``c_n(theta) = sum_k l(s_{k+1}^n)`` whose mean is ``J_L``:
        ``(B, d) -> (B, P)``. With the common random numbers, particle ``n`` of every
        policy sees the same draws, so the columns pair the policies: their covariance
        over ``n`` is the model's covariance of the costs of two policies (the
        distribution prior, :class:`mbmf.surface.ParticleCovariance`). Cached with
        ``J_L``; a policy whose model rollout diverged has every particle at
        :data:`DIVERGED_COST` (no variance)."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        if self._cache is None:
            return self._propagate_chunked(thetas)[2]
        self.evaluate(thetas)  # fills the cache where it misses
        return np.stack([self._particles[t.tobytes()] for t in thetas])

    def trajectories(self, theta: np.ndarray) -> np.ndarray:
        """Predicted particle trajectories of one policy: ``(P, T + 1, n)``."""
        _, _, traj, _ = self._propagate(np.atleast_2d(np.asarray(theta, float)), keep=True)
        return traj[0]

    # ----------------------------------------------------------------- internals
    def _propagate_chunked(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(mean, se, particle costs)``: ``(B,)``, ``(B,)``, ``(B, P)``."""
        per = max(1, self.max_rows // self.n_particles)
        out_m, out_s, out_c = [], [], []
        for i in range(0, thetas.shape[0], per):
            m, s, _, c = self._propagate(thetas[i : i + per])
            out_m.append(m)
            out_s.append(s)
            out_c.append(c)
        return np.concatenate(out_m), np.concatenate(out_s), np.concatenate(out_c)

    def _propagate(
        self, thetas: np.ndarray, keep: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        """Propagate ``(B, d)`` policies x ``P`` particles through the model together.

        A model with ``rollout_costs(task, thetas, noise, return_states=...)`` (the
        simulator models, :mod:`mbmf.models.simulator`) runs its own full-state rollouts;
        every other model is sampled step by step through ``predict``.
        """
        B = thetas.shape[0]
        self.n_evaluations += B
        simulate = getattr(self.model, "rollout_costs", None)
        if callable(simulate):
            # A simulator model (mbmf.models.simulator): full-state rollouts of each policy
            # from the start, where the learner's state need not be the simulator's.
            out = simulate(self.task, thetas, self.noise, return_states=keep)
            total, traj = out if keep else (out, None)
        else:
            total, traj = self._propagate_model(thetas, keep)
        P = self.n_particles
        mean = total.mean(1)
        se = total.std(1, ddof=1) / np.sqrt(P) if P > 1 else np.zeros(B)
        bad = ~np.isfinite(mean)
        if np.any(bad):
            log.warning("%d model rollouts diverged; scored as %g", bad.sum(), DIVERGED_COST)
            mean[bad], se[bad] = DIVERGED_COST, 0.0
            total = np.where(bad[:, None], DIVERGED_COST, total)
        return mean, se, traj, total

    def _propagate_model(
        self, thetas: np.ndarray, keep: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Particle costs ``(B, P)`` (and trajectories ``(B, P, T + 1, n)``) by per-step
        sampling of the model's Gaussian predictive."""
        task = self.task
        B, P, n = thetas.shape[0], self.n_particles, task.state_dim
        W = thetas.reshape(B, task.action_dim, -1)  # (B, m, p)
        S = np.broadcast_to(task.start_state, (B, P, n)).copy()
        total = np.zeros((B, P))
        traj = [S.copy()] if keep else None
        # A particle whose state is terminal (task.terminal) is held there, as the real
        # rollout holds the state of an episode that terminated.
        done = None if task.terminal is None else np.zeros((B, P), dtype=bool)
        for k in range(task.horizon):
            phi = task.features(S)  # (B, P, p)
            A = np.clip(
                np.einsum("bmp,bkp->bkm", W, phi), task.action_low, task.action_high
            )  # (B, P, m)
            mu, var = self.model.predict(S.reshape(B * P, n), A.reshape(B * P, -1))
            S_next = mu.reshape(B, P, n) + np.sqrt(var).reshape(B, P, n) * self.noise[k]
            if done is not None:
                S_next = np.where(done[..., None], S, S_next)
                done |= np.asarray(task.terminal(S_next), dtype=bool)
            S = S_next
            total += task.running_cost(S)
            if keep:
                traj.append(S.copy())
        return total, (np.stack(traj, axis=2) if keep else None)


def reference_model_cost(
    task: Task, model, noise: np.ndarray, theta: np.ndarray
) -> tuple[float, float]:
    """The straightforward ``J_L(theta)``: GPy's ``predict`` for each GP at each step.

    The reference the fast path is checked and benchmarked against (same model, same
    particles, same noise draws). ``model`` must offer ``predict_gpy`` like
    :class:`~mbmf.models.gp.GPDynamics`.

    Returns:
        ``(J_L, stderr)`` for one ``(d,)`` policy.
    """
    T, P, n = noise.shape
    S = np.broadcast_to(task.start_state, (P, n)).copy()
    total = np.zeros(P)
    for k in range(T):
        A = task.policy(theta, S)
        mu, var = model.predict_gpy(S, A)
        S = mu + np.sqrt(var) * noise[k]
        total += task.running_cost(S)
    se = total.std(ddof=1) / np.sqrt(P) if P > 1 else 0.0
    return float(total.mean()), float(se)
