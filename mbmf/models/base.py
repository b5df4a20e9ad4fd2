"""The interface every dynamics model implements (Remark 2 of the paper: the approach is
agnostic to the function approximator used for the dynamics)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from mbmf.types import Transitions

__all__ = ["DynamicsModel", "FitInfo"]


@dataclass(frozen=True)
class FitInfo:
    """What happened in one call of :meth:`DynamicsModel.fit`."""

    n_points: int
    """Transitions the model was trained on (after any subset selection)."""
    log_likelihood: float
    """Sum over outputs of the log marginal likelihood (NaN if not applicable)."""
    fell_back: bool = False
    """True if the fit failed and the previous hyperparameters were kept."""


@runtime_checkable
class DynamicsModel(Protocol):
    """A probabilistic one-step model of the system ``s_{k+1} = f(s_k, a_k)`` (Eq. 1).

    ``predict`` returns a Gaussian over the next state per input, independent across state
    dimensions; the Monte-Carlo model cost (:mod:`mbmf.model_cost`) samples from it.
    """

    def fit(self, data: Transitions, rng: np.random.Generator) -> FitInfo:
        """Train on the transitions ``data`` (data set D1); ``rng`` drives any restarts."""
        ...

    def predict(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean and variance of the next state.

        Args:
            states: ``(B, n)``.
            actions: ``(B, m)``.

        Returns:
            ``(mean, var)``, each ``(B, n)``.
        """
        ...
