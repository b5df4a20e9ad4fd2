"""Plain data containers shared across the package."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Rollout", "Transitions"]


@dataclass(frozen=True)
class Rollout:
    """One execution of a policy on the real system (one iteration of Algorithm 1).

    Shapes: ``T`` steps, state dimension ``n``, action dimension ``m``, parameters ``d``.
    """

    theta: np.ndarray
    """``(d,)`` policy parameters that were run."""
    states: np.ndarray
    """``(T + 1, n)`` visited states ``s_0 .. s_T``."""
    actions: np.ndarray
    """``(T, m)`` applied actions ``a_0 .. a_{T-1}``."""
    costs: np.ndarray
    """``(T,)`` running costs ``l(s_1) .. l(s_T)``."""
    cost: float
    """``J(theta) = costs.sum()`` (Eq. 2)."""
    frames: np.ndarray | None = None
    """``(T + 1, H, W, 3)`` rendered frames, if requested."""
    n_steps: int | None = None
    """Steps the system really took (fewer than ``T`` if the episode ended early; the last
    state is then held for the rest of the horizon's cost). ``None`` means all ``T``."""

    def transitions(self) -> Transitions:
        """The real transitions ``(s_k, a_k, s_{k+1})`` of this rollout (data set D1)."""
        k = self.actions.shape[0] if self.n_steps is None else self.n_steps
        return Transitions(self.states[:k], self.actions[:k], self.states[1 : k + 1])


@dataclass(frozen=True)
class Transitions:
    """A batch of transitions ``(s_k, a_k, s_{k+1})``: the dynamics data set D1."""

    states: np.ndarray
    """``(N, n)``."""
    actions: np.ndarray
    """``(N, m)``."""
    next_states: np.ndarray
    """``(N, n)``."""

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @staticmethod
    def concatenate(parts: list[Transitions]) -> Transitions:
        """Stack several batches into one."""
        return Transitions(
            np.concatenate([p.states for p in parts]),
            np.concatenate([p.actions for p in parts]),
            np.concatenate([p.next_states for p in parts]),
        )
