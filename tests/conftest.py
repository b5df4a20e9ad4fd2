"""Shared fixtures. BLAS is limited to one thread: the GP matrices here are small, and
several test processes may share the machine."""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mbmf.types import Transitions  # noqa: E402

TINY = dict(
    iterations=2,
    n_init=2,
    n_particles=4,
    direct_maxfun=40,
    gp_max_points=50,
    gp_restarts=0,
    surface_restarts=0,
)
"""The smallest settings that exercise a whole trial (``Config`` fields): a test that needs
other sizes says which, e.g. ``dict(TINY, iterations=3)``."""


def record(iteration: int, cost: float, best_cost: float, **fields):
    """A fabricated :class:`~mbmf.loop.IterationRecord` of a made-up trial: the given values,
    no model cost (NaN), no refit, no timings; ``fields`` set any other field (``phase``
    defaults to ``"init"`` at iteration 0, else ``"bo"``; ``theta`` to eight zeros)."""
    from mbmf.loop import IterationRecord

    base = dict(
        iteration=iteration,
        phase="init" if iteration == 0 else "bo",
        theta=(0.0,) * 8,
        cost=cost,
        best_cost=best_cost,
        model_cost=float("nan"),
        model_cost_se=float("nan"),
        model_refit=False,
        diverged=False,
        n_transitions=0,
        t_model=0.0,
        t_surface=0.0,
        t_acquisition=0.0,
        t_rollout=0.0,
    )
    return IterationRecord(**{**base, **fields})


def toy_transitions(rng: np.random.Generator, n: int = 200) -> Transitions:
    """A smooth 4-D system with 2 actions (double-integrator-like with a nonlinearity)."""
    S = rng.normal(size=(n, 4))
    A = rng.uniform(-1, 1, size=(n, 2))
    dt = 0.1
    S1 = S.copy()
    S1[:, :2] += dt * S[:, 2:]
    S1[:, 2:] += dt * (A - 0.3 * np.sin(S[:, :2]))
    return Transitions(S, A, S1)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
