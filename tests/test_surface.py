"""Response surface with a model prior, expected improvement, and BO on synthetic functions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from mbmf.acquisition import expected_improvement, propose
from mbmf.surface import ResponseSurface

LO, HI = np.array([-5.0, 0.0]), np.array([10.0, 15.0])
BRANIN_MIN = 0.397887


def branin(X: np.ndarray) -> np.ndarray:
    X = np.atleast_2d(X)
    x, y = X[:, 0], X[:, 1]
    b, c, t = 5.1 / (4 * np.pi**2), 5 / np.pi, 1 / (8 * np.pi)
    return (y - b * x**2 + c * x - 6) ** 2 + 10 * (1 - t) * np.cos(x) + 10


def bo(f, prior, n_init: int, n_iter: int, seed: int) -> np.ndarray:
    """Minimal BO loop (the one of mbmf.loop, on a plain function); returns best-so-far."""
    rng = np.random.default_rng(seed)
    X = LO + rng.uniform(size=(n_init, 2)) * (HI - LO)
    y = f(X)
    for _ in range(n_iter):
        s = ResponseSurface(LO, HI, prior=prior, ard=True, restarts=1)
        s.fit(X, y, rng)
        x_new, _ = propose(s, maxfun=400)
        X = np.vstack([X, x_new])
        y = np.append(y, f(x_new[None]))
    return np.minimum.accumulate(y)


def test_ei_closed_form():
    # Hand-computed: mu = best gives EI = sigma * phi(0) = sigma / sqrt(2 pi).
    np.testing.assert_allclose(
        expected_improvement(np.array([1.0]), np.array([2.0]), 1.0),
        2.0 / np.sqrt(2 * np.pi),
        rtol=1e-12,
    )
    mu = np.array([0.0, 0.5, 2.0, -1.0])
    sd = np.array([1.0, 0.3, 0.5, 2.0])
    best = 0.7
    z = (best - mu) / sd
    want = (best - mu) * norm.cdf(z) + sd * norm.pdf(z)
    np.testing.assert_allclose(expected_improvement(mu, sd, best), want, rtol=1e-12)
    # Far above the best with a tiny std: no improvement expected.
    assert expected_improvement(np.array([100.0]), np.array([1e-3]), 0.0)[0] == 0.0
    # EI grows with the std at fixed mean, and falls as the mean rises.
    assert np.all(np.diff(expected_improvement(np.zeros(3), np.array([0.1, 1, 2]), 0.0)) > 0)
    assert np.all(np.diff(expected_improvement(np.array([-1.0, 0, 1]), np.ones(3), 0.0)) < 0)


def test_posterior_mean_equals_prior_far_from_data():
    rng = np.random.default_rng(0)
    X = LO + rng.uniform(size=(6, 2)) * 0.05 * (HI - LO)  # all in one corner

    def prior(T):
        return 3.0 * np.sin(T[:, 0]) + T[:, 1] + 100.0

    s = ResponseSurface(LO, HI, prior=prior)
    s.fit(X, branin(X), rng)
    far = np.array([[9.5, 14.0], [8.0, 12.0]])
    s.gp.kern.lengthscale.fix(0.05)  # make "far" unambiguous
    mu, sd = s.predict(far)
    np.testing.assert_allclose(mu, prior(far), rtol=1e-6)
    # And near the data it follows the observations, not the prior.
    mu_near, _ = s.predict(X[:2])
    np.testing.assert_allclose(mu_near, branin(X[:2]), rtol=1e-2)


def test_constant_prior_far_from_data_is_the_mean_cost():
    rng = np.random.default_rng(1)
    X = LO + rng.uniform(size=(6, 2)) * 0.05 * (HI - LO)
    y = branin(X)
    s = ResponseSurface(LO, HI)
    s.fit(X, y, rng)
    s.gp.kern.lengthscale.fix(0.05)
    mu, _ = s.predict(np.array([[9.5, 14.0]]))
    np.testing.assert_allclose(mu, y.mean(), rtol=1e-6)


def test_true_prior_finds_optimum_in_few_evaluations_faster_than_mf():
    mbmf = bo(branin, branin, n_init=2, n_iter=3, seed=0)
    mf = bo(branin, None, n_init=2, n_iter=3, seed=0)
    assert mbmf[-1] < BRANIN_MIN + 0.05
    assert mf[-1] > mbmf[-1] + 0.5


def test_biased_prior_still_converges_to_true_optimum():
    # Prior = truth + a deep bump that moves its minimum to the wrong place.
    bump_at = np.array([0.0, 12.0])

    def biased(T):
        d2 = (((T - bump_at) / np.array([1.5, 1.5])) ** 2).sum(1)
        return branin(T) - 60.0 * np.exp(-0.5 * d2)

    # Minimising the prior alone lands far from any true optimum ...
    grid = np.stack(np.meshgrid(np.linspace(-5, 10, 301), np.linspace(0, 15, 301)), -1)
    grid = grid.reshape(-1, 2)
    x_prior = grid[np.argmin(biased(grid))]
    assert branin(x_prior[None])[0] > 10.0
    # ... while BO with the biased prior finds a true optimum.
    best = bo(branin, biased, n_init=2, n_iter=14, seed=0)
    assert best[-1] < BRANIN_MIN + 0.1


def test_fit_rejects_nan_and_mismatched_data():
    s = ResponseSurface(LO, HI)
    with pytest.raises(ValueError, match="finite"):
        s.fit(np.zeros((2, 2)), np.array([1.0, np.nan]), np.random.default_rng(0))
    with pytest.raises(ValueError, match="one cost per theta"):
        s.fit(np.zeros((2, 2)), np.array([1.0]), np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="before fit"):
        ResponseSurface(LO, HI).predict(np.zeros((1, 2)))
