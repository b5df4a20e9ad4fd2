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


# ------------------------------------------------- bounds and warp (Config.surface_bounds/_warp)
def _fixed_data():
    rng = np.random.default_rng(7)
    X = rng.uniform(-3, 3, size=(8, 3))
    y = (X**2).sum(1) + 20 + np.sin(3 * X[:, 0])
    return X, y, rng.uniform(-3, 3, size=(4, 3))


# Computed with the 0.1 implementation of ResponseSurface (commit 04ab2a5) on _fixed_data,
# BLAS on one thread as conftest sets it.
_LEGACY = {
    "constant": (
        [0.9467906122375432, 0.26217431848627015, 0.09743426893750859],
        [27.61933578388407, 29.027332571715153, 27.10982835586682, 30.64618320758326],
        [3.060262218326582, 4.05953440867691, 3.418718308223902, 2.588902190475515],
    ),
    "model": (
        [0.8961766974540035, 0.5927589844777587, 0.0025253883372181917],
        [28.14123141813814, 25.862477231476113, 28.707649961354573, 29.2502206292518],
        [0.8327603470689479, 1.6311297177958235, 1.1222231403048977, 0.567594400276515],
    ),
}


@pytest.mark.parametrize("kind", ["constant", "model"])
@pytest.mark.parametrize("explicit", [False, True], ids=["defaults", "legacy-none"])
def test_legacy_settings_give_the_old_numbers(kind, explicit):
    """The 0.1 settings fit the stored hyperparameters and predictions, to round-off: the
    bits differ between CPUs (1e-15 relative seen), so the tolerance is that of an
    optimum of the marginal likelihood, sqrt(machine epsilon) relative, not bit-identity."""
    X, y, Xt = _fixed_data()
    prior = None if kind == "constant" else (lambda T: 0.5 * (T**2).sum(1) + 30)
    kw = dict(bounds="legacy", warp="none") if explicit else {}
    s = ResponseSurface(np.full(3, -3.0), np.full(3, 3.0), prior=prior, restarts=2, **kw)
    s.fit(X, y, np.random.default_rng(3))
    mu, sd = s.predict(Xt)
    params, want_mu, want_sd = _LEGACY[kind]
    tol = dict(rtol=1.5e-8, atol=0.0)  # sqrt(2.2e-16)
    np.testing.assert_allclose(s.gp.param_array, params, **tol)
    np.testing.assert_allclose(mu, want_mu, **tol)
    np.testing.assert_allclose(sd, want_sd, **tol)
    assert s.y_best == -1.67603496451054  # an observed cost, standardised: no optimiser


def _branin_data(n: int = 8):
    rng = np.random.default_rng(0)
    X = LO + rng.uniform(size=(n, 2)) * (HI - LO)
    return X, branin(X)


def test_standard_bounds_free_a_fit_the_legacy_bounds_trap():
    # A prior far too pessimistic (a large constant bias): the residual about it is ~170
    # standard deviations of the observed costs, beyond the legacy variance bound (100).
    X, y = _branin_data()

    def pessimistic(T):
        return branin(T) + 1e4

    at = {}
    for bounds in ("legacy", "standard"):
        s = ResponseSurface(LO, HI, prior=pessimistic, bounds=bounds, lengthscale_prior=False)
        s.fit(X, y, np.random.default_rng(1))
        at[bounds] = s.at_bounds
        if bounds == "standard":
            mu, _ = s.predict(X)
    assert at["legacy"] == ["variance", "lengthscale", "noise"]
    assert "variance" not in at["standard"] and len(at["standard"]) < 3
    # The constant residual is learned: the surface reproduces the observed costs.
    np.testing.assert_allclose(mu, y, rtol=1e-3, atol=0.5)


def test_fit_with_every_hyperparameter_at_a_bound_is_logged_and_avoided(caplog):
    # A perfect prior and plain ML-II: the likelihood sends every hyperparameter to a bound.
    X, y = _branin_data()
    s = ResponseSurface(LO, HI, prior=branin, bounds="standard", lengthscale_prior=False)
    with caplog.at_level("WARNING", logger="mbmf.surface"):
        s.fit(X, y, np.random.default_rng(1))
    assert len(s.at_bounds) < 3 or "no start ended inside" in caplog.text
    assert "at a bound" in caplog.text
    # The surface is still the prior where it has no data.
    mu, _ = s.predict(X)
    np.testing.assert_allclose(mu, y, rtol=1e-6)


def test_log_warp_posterior_mean_is_a_possible_cost():
    # An optimistic, partly negative prior (a deep bump): without the warp the posterior mean
    # goes below zero, an impossible cost; with it, it never does.
    X, y = _branin_data()

    def biased(T):
        d2 = (((T - np.array([0.0, 12.0])) / 1.5) ** 2).sum(1)
        return branin(T) - 60.0 * np.exp(-0.5 * d2)

    Xt = LO + np.random.default_rng(5).uniform(size=(500, 2)) * (HI - LO)
    plain = ResponseSurface(LO, HI, prior=biased, bounds="standard")
    plain.fit(X, y, np.random.default_rng(1))
    assert plain.predict(Xt)[0].min() < 0
    for prior in (biased, None):
        s = ResponseSurface(LO, HI, prior=prior, bounds="standard", warp="log")
        s.fit(X, y, np.random.default_rng(1))
        mu, sd = s.predict(Xt)
        assert mu.min() >= 0 and np.all(sd > 0)
        assert np.all(np.isfinite(mu)) and np.all(np.isfinite(sd))


@pytest.mark.parametrize("with_prior", [False, True], ids=["constant", "model"])
def test_log_warp_predict_returns_the_training_costs(with_prior):
    X, _ = _branin_data()

    def smooth(T):
        return 5.0 + ((T - np.array([2.0, 7.0])) ** 2).sum(1) / 10

    y = smooth(X)
    prior = (lambda T: 2.0 * smooth(T) + 1.0) if with_prior else None
    s = ResponseSurface(LO, HI, prior=prior, bounds="standard", warp="log")
    s.fit(X, y, np.random.default_rng(1))
    mu, sd = s.predict(X)
    np.testing.assert_allclose(mu, y, rtol=1e-2)
    assert np.all(sd < 0.05 * y)
    # The acquisition's units are the standardised log costs.
    z = (np.log(y + s.eps) - s.offset) / s.scale
    assert s.y_best == pytest.approx(z.min())
    mu_u, _ = s.predict_unit(s.to_unit(X))
    np.testing.assert_allclose(mu_u, z, atol=0.05)


def test_log_warp_rejects_negative_costs_and_bad_names():
    with pytest.raises(ValueError, match="costs >= 0"):
        ResponseSurface(LO, HI, warp="log").fit(
            np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([1.0, -1.0]), np.random.default_rng(0)
        )
    with pytest.raises(ValueError, match="bounds"):
        ResponseSurface(LO, HI, bounds="tight")
    with pytest.raises(ValueError, match="warp"):
        ResponseSurface(LO, HI, warp="sqrt")


def test_surface_settings_reach_the_surface_for_every_method(monkeypatch):
    import mbmf.loop as loop_module
    from mbmf.config import Config
    from mbmf.loop import run_trial

    seen = []
    real = loop_module.ResponseSurface

    def spy(*args, **kwargs):
        seen.append((kwargs["prior"] is not None, kwargs["bounds"], kwargs["warp"]))
        return real(*args, **kwargs)

    monkeypatch.setattr(loop_module, "ResponseSurface", spy)
    tiny = dict(iterations=1, n_init=2, n_particles=4, direct_maxfun=40, gp_max_points=60)
    tiny.update(gp_restarts=0, surface_restarts=0, surface_bounds="standard", surface_warp="log")
    for method in ("mf", "mbmf"):
        r = run_trial(Config(method=method, seed=6, **tiny))
        assert np.all(np.isfinite([rec.cost for rec in r.records]))
    assert seen == [(False, "standard", "log"), (True, "standard", "log")]
