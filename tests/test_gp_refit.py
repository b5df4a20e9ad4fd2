"""Refits of the dynamics GPs (``refit="best"``) and their linear prior mean (``mean="linear"``).

The chain test is the issue's criterion: a model refitted after every new rollout ends within
2% of the log marginal likelihood of a fresh fit on the same data. It runs at a CI-sized
setting (:data:`CHAIN`: numpy fit, 30 inducing inputs, at most 300 points, 1 restart, 100
iterations per start; the first fit, of fewer transitions than inducing inputs, is an exact
GPy GP); the legacy ``"warm"`` chain fails the same criterion
(``refit_chain(..., "warm", **CHAIN)``; ``scripts/gp_refit_study.py lml`` measures both).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
from conftest import toy_transitions

from mbmf.config import Config
from mbmf.models import GPDynamics
from mbmf.models import gp as G
from mbmf.task import make_task, rollout
from mbmf.types import Transitions

CHAIN = {"max_points": 300, "inducing": 30, "max_iters": 100, "restarts": 1, "fit_backend": "numpy"}
"""The CI-sized setting of the chain test (the paper's is 1000 points, 100 inducing inputs,
2 restarts and 200 iterations; the criterion is the same)."""


def _rollouts(task_name: str, seed: int, n: int) -> list[Transitions]:
    """``n`` rollouts of policies ``theta ~ N(0, I)`` (in the box) drawn from ``seed``."""
    task = make_task(task_name)
    rng = np.random.default_rng(seed)
    return [rollout(task, th, seed=seed).transitions() for th in task.sample_theta(rng, n)]


def refit_chain(
    task_name: str, seed: int, n: int, refit: str, **kw
) -> tuple[GPDynamics, float, float]:
    """A model fitted after each of ``n`` rollouts in turn, and a fresh one on all of them.

    Returns the chain's model and the log marginal likelihoods (sums over outputs) of the
    chain's last fit and of the fresh fit (the same ``refit``, so the same bounds; its own
    random starts)."""
    parts = _rollouts(task_name, seed, n)
    model = GPDynamics(refit=refit, **kw)
    for k in range(1, n + 1):
        info = model.fit(Transitions.concatenate(parts[:k]), np.random.default_rng([seed, k]))
    fresh = GPDynamics(refit=refit, **kw)
    ref = fresh.fit(Transitions.concatenate(parts), np.random.default_rng([seed, 10_000]))
    return model, info.log_likelihood, ref.log_likelihood


SCHEDULES = {
    "every refit all starts": {},
    "restart growth 25% + progress stop, native kernels": {
        "restart_growth": 0.25,
        "stop": "progress",
        "kernels": "native",
    },
}
"""The refit schedules the chain test holds to the criterion: 0.2's (numpy kernels), and the
defaults since version 0.3.1 (all starts only after the data grew by a quarter,
``Config.gp_restart_growth``; the fit stopped on the bound's progress; the compiled kernels,
``Config.gp_kernels``)."""


@pytest.mark.parametrize("schedule", list(SCHEDULES))
@pytest.mark.parametrize("seed", [100, 101])
@pytest.mark.parametrize("task_name", ["point-mass", "arm-push"])
def test_best_refit_chain_ends_within_two_percent_of_a_fresh_fit(task_name, seed, schedule):
    _, chain, fresh = refit_chain(task_name, seed, 18, "best", **CHAIN, **SCHEDULES[schedule])
    assert np.isfinite(chain) and np.isfinite(fresh)
    assert chain >= fresh - 0.02 * abs(fresh), (chain, fresh)


def _record_starts(monkeypatch) -> list[tuple[np.ndarray, int]]:
    """Replace the numpy fit by one that records each start and its iteration budget."""
    import mbmf.models.vfe as V

    calls, real = [], V.fit_vfe

    def recording(h0, X, y, Z, bounds, max_iters, **kw):
        calls.append((np.array(h0), max_iters, bounds))
        return real(h0, X, y, Z, bounds, max_iters, **kw)

    monkeypatch.setattr(V, "fit_vfe", recording)
    return calls


def _sparse_data(seed: int, n: int = 120) -> Transitions:
    rng = np.random.default_rng(seed)
    data = toy_transitions(rng, n)
    noise = 1e-2 * rng.standard_normal(data.next_states.shape)
    return Transitions(data.states, data.actions, data.next_states + noise)


def test_best_refit_optimises_default_previous_and_random_starts_with_the_full_budget(
    monkeypatch,
):
    model = GPDynamics(max_points=120, inducing=20, restarts=2, max_iters=30, fit_backend="numpy")
    best = GPDynamics(
        max_points=120, inducing=20, restarts=2, max_iters=30, fit_backend="numpy", refit="best"
    )
    for m in (model, best):
        m.fit(_sparse_data(0), np.random.default_rng(0))
    previous = [p.copy() for p in best._params]
    calls = _record_starts(monkeypatch)
    best.fit(_sparse_data(1), np.random.default_rng(1))
    per_output = len(calls) // best.n_state
    assert per_output == 1 + 1 + 2  # GPy's default, the previous optimum, 2 random starts
    D = best.predictor.X.shape[2]
    default = G._clip_to_bounds(np.array([1.0, *np.ones(D), 1e-2]), D, G._BEST_BOUNDS)
    for i in range(best.n_state):
        (h_def, it, bounds), (h_prev, *_) = calls[per_output * i : per_output * i + 2]
        np.testing.assert_allclose(h_def, default)
        np.testing.assert_allclose(h_prev, G._clip_to_bounds(previous[i], D, G._BEST_BOUNDS))
        assert it == 30 and bounds[0] == G._BEST_VARIANCE_BOUNDS
    # The legacy refit: the previous optimum alone, 50 iterations, the 0.1 bounds.
    calls.clear()
    model.fit(_sparse_data(1), np.random.default_rng(1))
    assert len(calls) == model.n_state
    assert all(it == 50 and b[-1] == G._NOISE_BOUNDS for _, it, b in calls)


@pytest.mark.parametrize("backend", ["gpy", "numpy"])
def test_best_refit_is_never_below_a_fresh_fit_with_the_same_draws(backend):
    """A "best" refit optimises the fresh fit's starts (the same random draws from the same
    rng) and the previous optimum besides, and keeps the highest value: never worse."""
    kw = {"max_points": 120, "inducing": 20, "restarts": 1, "max_iters": 40}
    chained = GPDynamics(fit_backend=backend, refit="best", **kw)
    chained.fit(_sparse_data(2, 80), np.random.default_rng(2))
    refit = chained.fit(_sparse_data(3), np.random.default_rng(3))
    fresh = GPDynamics(fit_backend=backend, refit="best", **kw).fit(
        _sparse_data(3), np.random.default_rng(3)
    )
    assert refit.log_likelihood >= fresh.log_likelihood - 1e-9 * abs(fresh.log_likelihood)
    # The reported value is that of the kept hyperparameters.
    total = sum(float(np.ravel(gp.log_likelihood())[0]) for gp in chained.models)
    assert refit.log_likelihood == pytest.approx(total, rel=1e-6)
    # Reproducible from the rng: the same fit again gives the same hyperparameters.
    again = GPDynamics(fit_backend=backend, refit="best", **kw)
    again.fit(_sparse_data(2, 80), np.random.default_rng(2))
    again.fit(_sparse_data(3), np.random.default_rng(3))
    for p, q in zip(chained._params, again._params, strict=True):
        np.testing.assert_array_equal(p, q)


@pytest.mark.parametrize("backend", ["gpy", "numpy"])
def test_best_fit_stays_within_its_bounds_and_the_gpy_models_carry_them(backend):
    model = GPDynamics(
        max_points=120, inducing=20, restarts=1, max_iters=40, refit="best", fit_backend=backend
    )
    model.fit(_sparse_data(4), np.random.default_rng(4))
    (vlo, vhi), (llo, lhi), (nlo, nhi) = G._BEST_BOUNDS
    for h, gp in zip(model._params, model.models, strict=True):
        assert vlo <= h[0] <= vhi and nlo <= h[-1] <= nhi
        assert np.all((llo <= h[1:-1]) & (h[1:-1] <= lhi))
        for param, (lo, hi) in [
            (gp.likelihood.variance, (nlo, nhi)),
            (gp.kern.variance, (vlo, vhi)),
        ]:
            (transform,) = list(param.constraints.properties())
            assert (transform.lower, transform.upper) == (lo, hi)


def test_a_hyperparameter_at_a_bound_is_warned_under_best_only(caplog):
    best, warm = GPDynamics(refit="best"), GPDynamics()
    D = 3
    h_floor = np.array([1.0, 1.0, 1.0, 1.0, G._BEST_NOISE_BOUNDS[0]])
    with caplog.at_level(logging.DEBUG, logger="mbmf.models.gp"):
        best._log_at_bounds(0, h_floor)
        warm._log_at_bounds(1, np.array([1.0, *np.ones(D), G._NOISE_BOUNDS[0]]))
        best._log_at_bounds(2, np.array([1.0, 1.0, 1.0, 1.0, 0.1]))  # inside: nothing
        best._log_at_bounds(3, np.array([1.0, 1e3, 1.0, 1.0, 0.1]))  # input switched off
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "GP output 0: noise" in warnings[0].getMessage()
    assert "lower bound" in warnings[0].getMessage()
    debug = [r.getMessage() for r in caplog.records if r.levelno == logging.DEBUG]
    assert any("output 1" in m for m in debug) and any("output 3" in m for m in debug)
    assert not any("output 2" in r.getMessage() for r in caplog.records)


def test_a_bound_is_warned_once_per_model_and_later_at_debug_level(caplog):
    # A trial refits 20-25 times; the same hyperparameter at the same bound is one warning.
    best = GPDynamics(refit="best")
    noise_floor = np.array([1.0, 1.0, 1.0, 1.0, G._BEST_NOISE_BOUNDS[0]])
    variance_cap = np.array([G._BEST_BOUNDS[0][1], 1.0, 1.0, 1.0, 0.1])
    with caplog.at_level(logging.DEBUG, logger="mbmf.models.gp"):
        best._log_at_bounds(0, noise_floor)
        best._log_at_bounds(0, noise_floor)  # a later refit, the same bound: debug
        best._log_at_bounds(1, noise_floor)  # another output: warned
        best._log_at_bounds(0, variance_cap)  # another hyperparameter: warned
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warned == [
        "GP output 0: noise = 0.0001 at its lower bound 0.0001",
        "GP output 1: noise = 0.0001 at its lower bound 0.0001",
        "GP output 0: signal variance = 10 at its upper bound 10",
    ]
    debug = [r.getMessage() for r in caplog.records if r.levelno == logging.DEBUG]
    assert debug == ["GP output 0: noise = 0.0001 at its lower bound 0.0001"]
    # A model unpickled from before the attribute existed warns as a new one.
    state = dict(best.__dict__)
    del state["_warned"]
    restored = GPDynamics.__new__(GPDynamics)
    restored.__setstate__(state)
    assert restored._warned == set()


@pytest.mark.parametrize(("inducing", "backend"), [(None, "gpy"), (30, "numpy")])
def test_linear_mean_recovers_linear_dynamics(inducing, backend):
    """On exactly linear dynamics the linear mean is the whole model: predictions far
    outside the training inputs stay exact, where a zero-mean GP reverts to its mean."""
    rng = np.random.default_rng(5)
    S, A = rng.normal(size=(150, 4)), rng.uniform(-1, 1, size=(150, 2))
    M = rng.normal(size=(6, 4)) * 0.1
    data = Transitions(S, A, S + np.concatenate([S, A], 1) @ M + 0.02)
    kw = {"max_points": 150, "inducing": inducing, "restarts": 0, "fit_backend": backend}
    lin = GPDynamics(mean="linear", refit="best", **kw)
    zero = GPDynamics(refit="best", **kw)
    lin.fit(data, np.random.default_rng(0))
    zero.fit(data, np.random.default_rng(0))
    Sf, Af = 4.0 * rng.normal(size=(50, 4)), rng.uniform(-1, 1, size=(50, 2))
    truth = Sf + np.concatenate([Sf, Af], 1) @ M + 0.02
    err_lin = np.abs(lin.predict(Sf, Af)[0] - truth).max()
    err_zero = np.abs(zero.predict(Sf, Af)[0] - truth).max()
    assert err_lin < 1e-3 < err_zero
    np.testing.assert_allclose(lin.predict_gpy(Sf, Af)[0], lin.predict(Sf, Af)[0], atol=1e-8)


def test_dynamics_model_takes_the_refit_and_mean_from_the_config():
    model = GPDynamics.from_config(Config(gp_refit="best", gp_mean="linear"))
    assert model.refit == "best" and model.mean == "linear"
    assert model.bounds == G._BEST_BOUNDS
    legacy = GPDynamics.from_config(Config(gp_refit="warm"))  # the 0.1 default
    assert GPDynamics.from_config(Config()).refit == "best"  # the default since 0.2.0
    assert legacy.refit == "warm" and legacy.mean == "zero" and legacy.linear is None
    assert legacy.bounds == (G._VARIANCE_BOUNDS, G._LENGTHSCALE_BOUNDS, G._NOISE_BOUNDS)
    with pytest.raises(ValueError, match="refit must be"):
        GPDynamics(refit="cold")
    with pytest.raises(ValueError, match="mean must be"):
        GPDynamics(mean="quadratic")


def test_warm_start_is_a_refit_from_the_given_hyperparameters(monkeypatch):
    """GPDynamics.warm_start: the next fit starts from the given hyperparameters (as a
    refit of a model that fitted them does), and hyperparameters returns copies."""
    data = _sparse_data(3)
    donor = GPDynamics(refit="best", **CHAIN)
    donor.fit(data, np.random.default_rng(0))
    h = donor.hyperparameters
    h[0][0] = -1.0  # a copy: the model is untouched
    assert donor.hyperparameters[0][0] > 0
    calls = _record_starts(monkeypatch)
    model = GPDynamics(refit="best", **CHAIN)
    model.warm_start(donor.hyperparameters)
    model.fit(data, np.random.default_rng(1))
    n_out = data.states.shape[1]
    starts_per_gp = len(calls) // n_out
    assert starts_per_gp == 2 + CHAIN["restarts"]  # GPy's default, the given ones, random
    D = calls[0][0].size - 2
    for i in range(n_out):
        given = calls[i * starts_per_gp + 1][0]
        np.testing.assert_allclose(
            given, G._clip_to_bounds(donor.hyperparameters[i], D, G._BEST_BOUNDS)
        )
    with pytest.raises(ValueError, match="one equal-length vector per output GP"):
        model.warm_start([np.ones(3), np.ones(4)])


def test_restart_growth_optimises_all_starts_only_after_the_data_grew(monkeypatch):
    """``restart_growth=0.5``: the first fit and a refit on 50% more transitions than the
    last all-starts fit optimise every start; a refit on less growth starts from the
    previous hyperparameters alone, with the full budget and the "best" bounds."""
    kw = {"max_points": 400, "inducing": 20, "restarts": 2, "max_iters": 30}
    model = GPDynamics(fit_backend="numpy", refit="best", restart_growth=0.5, **kw)
    data = _sparse_data(4, 300)
    calls = _record_starts(monkeypatch)
    n_out = data.states.shape[1]

    def starts_after_fit(n: int) -> int:
        calls.clear()
        part = Transitions(data.states[:n], data.actions[:n], data.next_states[:n])
        model.fit(part, np.random.default_rng(n))
        assert len(calls) % n_out == 0
        return len(calls) // n_out

    assert starts_after_fit(100) == 1 + 2  # first fit: GPy's default and 2 random starts
    previous = model.hyperparameters
    assert starts_after_fit(140) == 1  # 40% more: the previous hyperparameters alone
    D = calls[0][0].size - 2
    for i in range(n_out):
        h0, iters, bounds = calls[i]
        np.testing.assert_allclose(h0, G._clip_to_bounds(previous[i], D, G._BEST_BOUNDS))
        assert iters == 30 and tuple(bounds[0]) == G._BEST_VARIANCE_BOUNDS
    assert starts_after_fit(149) == 1
    assert starts_after_fit(150) == 2 + 2  # 50% more than at 100: every start
    assert starts_after_fit(200) == 1  # 33% more than at 150
    assert starts_after_fit(225) == 4
    # warm_start: the next refit optimises every start.
    model.warm_start(model.hyperparameters)
    assert starts_after_fit(230) == 4
    # 0 (the default): every refit optimises every start.
    model.restart_growth = 0.0
    assert starts_after_fit(231) == 4
    with pytest.raises(ValueError, match="restart_growth must be at least 0"):
        GPDynamics(restart_growth=-0.1)
