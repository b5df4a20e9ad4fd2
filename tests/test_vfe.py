"""The numpy VFE bound and its gradient (mbmf.models.vfe) against GPy and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from mbmf.models import GPDynamics
from mbmf.models import gp as G
from mbmf.models.vfe import fit_vfe, vfe_bound
from mbmf.types import Transitions


def _data(seed: int, N: int = 300, D: int = 4, M: int = 40):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(N, D))
    y = np.sin(2 * X[:, 0]) + 0.5 * X[:, 1] ** 2 + 0.05 * rng.normal(size=N)
    y = (y - y.mean()) / y.std()
    gp = G._make_gp(X, y[:, None], M)
    return X, y, np.asarray(gp.inducing_inputs.values), gp, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bound_equals_gpys_log_likelihood_and_gradient_equals_finite_differences(seed):
    X, y, Z, gp, rng = _data(seed)
    D = X.shape[1]
    h = np.array([rng.uniform(0.3, 3.0), *rng.uniform(0.3, 5.0, D), rng.uniform(1e-3, 0.3)])
    G._set_hyp(gp, h)
    F, grad = vfe_bound(np.log(h), X, y, Z)
    assert F == pytest.approx(float(np.ravel(gp.log_likelihood())[0]), rel=1e-10)
    eps = 1e-5
    numeric = np.array(
        [
            (
                vfe_bound(np.log(h) + eps * e, X, y, Z)[0]
                - vfe_bound(np.log(h) - eps * e, X, y, Z)[0]
            )
            / (2 * eps)
            for e in np.eye(len(h))
        ]
    )
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6 * np.abs(grad).max())


@pytest.mark.parametrize("seed", [0, 1])
def test_numpy_posterior_equals_gpys(seed):
    """GPPredictor.from_vfe (the posterior in numpy) against from_gpy of the same model."""
    from mbmf.models.gp import GPPredictor

    X, y, Z, gp, rng = _data(seed)
    D = X.shape[1]
    h = np.array([rng.uniform(0.3, 3.0), *rng.uniform(0.3, 5.0, D), rng.uniform(1e-3, 0.3)])
    G._set_hyp(gp, h)
    ours = GPPredictor.from_vfe([h], X, y[:, None], Z)
    ref = GPPredictor.from_gpy([gp])
    np.testing.assert_allclose(ours.W, ref.W, rtol=1e-8, atol=1e-10 * np.abs(ref.W).max())
    np.testing.assert_array_equal(ours.X, ref.X)
    Xq = rng.normal(size=(200, D)) * 2.0
    for got, want in zip(ours.predict(Xq), ref.predict(Xq), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-12)


def test_fit_reaches_gpys_optimum_within_the_bounds():
    X, y, Z, gp, _ = _data(3)
    D = X.shape[1]
    start = np.array([1.0, *[2.0] * D, 0.05])
    bounds = [G._VARIANCE_BOUNDS, *[G._LENGTHSCALE_BOUNDS] * D, G._NOISE_BOUNDS]
    h, F = fit_vfe(start, X, y, Z, bounds, max_iters=500)
    assert all(lo <= v <= hi for v, (lo, hi) in zip(h, bounds, strict=True))
    assert F == pytest.approx(vfe_bound(np.log(h), X, y, Z)[0], rel=1e-12)
    G._set_hyp(gp, start)
    gp.optimize(max_iters=500)
    gpy_F = float(np.ravel(gp.log_likelihood())[0])
    assert F >= gpy_F - 1e-3 * abs(gpy_F)


def test_dynamics_with_the_numpy_fit_matches_the_gpy_fit():
    rng = np.random.default_rng(4)
    S = rng.normal(size=(400, 3))
    A = rng.uniform(-1, 1, size=(400, 2))
    S1 = S + 0.1 * np.tanh(S @ rng.normal(size=(3, 3))) + 0.05 * A @ rng.normal(size=(2, 3))
    data = Transitions(S, A, S1)
    fits = {}
    for backend in ("gpy", "numpy"):
        model = GPDynamics(max_points=400, inducing=50, restarts=1, fit_backend=backend)
        info = model.fit(data, np.random.default_rng(0))
        fits[backend] = (model, info)
    (gpy, gpy_info), (ours, ours_info) = fits["gpy"], fits["numpy"]
    assert ours_info.log_likelihood >= gpy_info.log_likelihood - 1e-3 * abs(gpy_info.log_likelihood)
    mean_g, var_g = gpy.predict(S[:50], A[:50])
    mean_n, var_n = ours.predict(S[:50], A[:50])
    np.testing.assert_allclose(mean_n, mean_g, atol=0.02 * np.abs(S1 - S).max())
    # A warm refit with more data works too.
    more = Transitions(np.vstack([S, S[:40]]), np.vstack([A, A[:40]]), np.vstack([S1, S1[:40]]))
    assert np.isfinite(ours.fit(more, np.random.default_rng(1)).log_likelihood)
    with pytest.raises(ValueError, match="fit_backend must be"):
        GPDynamics(fit_backend="torch")


def test_numpy_fit_builds_no_gpy_model_until_asked_and_falls_back_on_failure(monkeypatch, caplog):
    rng = np.random.default_rng(5)
    S = rng.normal(size=(300, 2))
    A = rng.uniform(-1, 1, size=(300, 1))
    S1 = S + 0.1 * np.sin(S) + 0.05 * A
    data = Transitions(S, A, S1)
    model = GPDynamics(max_points=300, inducing=30, restarts=1, fit_backend="numpy")
    first = model.fit(data, np.random.default_rng(0))
    assert model._models == [] and len(model._params) == 2
    # The bound reported is the bound of the hyperparameters kept, GPy's log-likelihood.
    total = sum(float(np.ravel(gp.log_likelihood())[0]) for gp in model.models)
    assert first.log_likelihood == pytest.approx(total, rel=1e-6)
    before = [p.copy() for p in model._params]

    def fail(*args, **kwargs):
        raise np.linalg.LinAlgError("not positive definite")

    monkeypatch.setattr("mbmf.models.vfe.fit_vfe", fail)
    with caplog.at_level("WARNING", logger="mbmf.models.gp"):
        info = model.fit(data, np.random.default_rng(1))
    assert info.fell_back and "keeping the previous hyperparameters" in caplog.text
    for kept, old in zip(model._params, before, strict=True):
        np.testing.assert_array_equal(kept, old)
    assert np.all(np.isfinite(model.predict(S[:5], A[:5])[1]))


def test_numpy_fit_switches_to_sparse_once_the_data_exceed_the_inducing_inputs():
    """Fewer transitions than inducing inputs: an exact GPy GP (as with fit_backend="gpy");
    beyond: the numpy sparse fit, whose GPy models are built on demand as sparse ones."""
    import GPy

    rng = np.random.default_rng(6)
    S = rng.normal(size=(200, 2))
    A = rng.uniform(-1, 1, size=(200, 1))
    S1 = S + 0.1 * np.sin(S) + 0.05 * A + 1e-3 * rng.normal(size=S.shape)
    model = GPDynamics(max_points=200, inducing=30, restarts=0, fit_backend="numpy")
    model.fit(Transitions(S[:25], A[:25], S1[:25]), np.random.default_rng(0))
    assert model._train is None and all(type(g) is GPy.models.GPRegression for g in model.models)
    model.fit(Transitions(S, A, S1), np.random.default_rng(1))  # warm start from the exact fit
    assert model._train is not None and model._models == []
    assert all(isinstance(g, GPy.models.SparseGPRegression) for g in model.models)
    mean, var = model.predict(S[:20], A[:20])
    mean_ref, var_ref = model.predict_gpy(S[:20], A[:20])
    np.testing.assert_allclose(mean, mean_ref, rtol=1e-6, atol=1e-6 * float(model.y_std.min()))
    np.testing.assert_allclose(var, var_ref, rtol=1e-4, atol=1e-9)  # round-off near the floor


def test_the_progress_stop_truncates_the_same_iterates_and_keeps_the_bound():
    # The stop on the bound's progress (Config.gp_stop="progress") runs the iterates of the
    # fit without it up to its stop, and it stops where the bound has flattened.
    X, y, Z, _, _ = _data(5)
    D = X.shape[1]
    start = np.array([1.0, *[1.0] * D, 1e-2])
    bounds = [G._BEST_VARIANCE_BOUNDS, *[G._BEST_LENGTHSCALE_BOUNDS] * D, G._BEST_NOISE_BOUNDS]
    full, stopped = [], []
    h_full, F_full = fit_vfe(start, X, y, Z, bounds, 200, trace=full)
    window, gain = G.STOP_RULES["progress"]
    h, F = fit_vfe(
        start, X, y, Z, bounds, 200, stop_window=window, stop_gain=gain * len(X), trace=stopped
    )
    assert window < len(stopped) < len(full)
    assert stopped == full[: len(stopped)]  # the same iterates, bit for bit
    assert stopped[-1][1] - stopped[-1 - window][1] < gain * len(X)  # flat when it stopped
    assert all(
        b - a >= gain * len(X)
        for (_, a), (_, b) in zip(stopped[: -window - 1], stopped[window:-1], strict=True)
    )
    assert F == pytest.approx(stopped[-1][1], rel=1e-12)
    assert F >= F_full - 1e-3 * abs(F_full)
    # The bound evaluations so far are counted: increasing, at most the budget.
    evals = [n for n, _ in full]
    assert evals == sorted(evals) and evals[-1] <= 200


def test_screened_starts_give_each_start_the_screen_then_continue_the_best(monkeypatch):
    X, y, Z, _, _ = _data(6, N=200)
    D = X.shape[1]
    calls, real = [], fit_vfe

    def recording(h0, X, y, Z, bounds, max_iters, **kw):
        out = real(h0, X, y, Z, bounds, max_iters, **kw)
        calls.append((np.array(h0), max_iters, out))
        return out

    monkeypatch.setattr("mbmf.models.vfe.fit_vfe", recording)
    start = np.array([1.0, *[1.0] * D, 1e-2])
    rng = np.random.default_rng(0)
    h, F = G._optimise_numpy(X, y, Z, start, 2, 100, rng, bounds=G._BEST_BOUNDS, screen=20)
    assert [it for _, it, _ in calls] == [20, 20, 20, 80]
    screened = [out[1] for _, _, out in calls[:3]]
    best = calls[int(np.argmax(screened))][2][0]
    np.testing.assert_allclose(calls[3][0], G._clip_to_bounds(best, D, G._BEST_BOUNDS))
    assert calls[3][2][1] >= max(screened)  # the continuation only climbs
    # What is returned is the continuation's optimum kept strictly inside the bounds.
    assert F == pytest.approx(vfe_bound(np.log(h), X, y, Z)[0], rel=1e-12)
    assert F == pytest.approx(calls[3][2][1], rel=1e-5)
    # The screen at or above the budget, or a single start, is no screen.
    calls.clear()
    G._optimise_numpy(X, y, Z, start, 0, 100, np.random.default_rng(0), screen=20)
    assert [it for _, it, _ in calls] == [100]


def test_stop_and_screen_are_checked():
    with pytest.raises(ValueError, match="stop must be one of budget, progress"):
        GPDynamics(stop="early")
    with pytest.raises(ValueError, match="screen must be at least 0"):
        GPDynamics(screen=-1)
    from mbmf.config import GP_STOP_RULES

    assert tuple(G.STOP_RULES) == GP_STOP_RULES
