"""Tests of the batched DIRECT-L (:mod:`mbmf.direct`) against :func:`scipy.optimize.direct`.

Comparison with scipy's locally biased mode (through ``tests/direct_scipy.py``; same ``maxfun``,
same tolerances):

* both best values are within ``1e-3 * max(1, |f*|)`` of the known global minimum ``f*`` and of
  each other (10-D Rosenbrock, which DIRECT cannot solve with 2000 evaluations: ours is within
  1 % of scipy's value and at most scipy's value + 1 %);
* evaluation counts: when both runs stop on ``maxfun``, ``0.9 <= nfev_ours / nfev_scipy <= 1.1``
  (each overshoots ``maxfun`` by at most one iteration); when a run stops on ``vol_tol`` /
  ``len_tol`` first, ``0.3 <= nfev_ours / nfev_scipy <= 1.1`` (never noticeably more
  expensive).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from direct_scipy import minimize_scipy

from mbmf.direct import DirectResult, minimize

# --------------------------------------------------------------------------------------------
# Standard test functions, vectorised: (B, d) -> (B,)
# --------------------------------------------------------------------------------------------


def branin(X: np.ndarray) -> np.ndarray:
    x, y = X[:, 0], X[:, 1]
    b, c = 5.1 / (4 * np.pi**2), 5 / np.pi
    return (y - b * x**2 + c * x - 6) ** 2 + 10 * (1 - 1 / (8 * np.pi)) * np.cos(x) + 10


def camel(X: np.ndarray) -> np.ndarray:
    x, y = X[:, 0], X[:, 1]
    return (4 - 2.1 * x**2 + x**4 / 3) * x**2 + x * y + (-4 + 4 * y**2) * y**2


def goldstein_price(X: np.ndarray) -> np.ndarray:
    x, y = X[:, 0], X[:, 1]
    a = 1 + (x + y + 1) ** 2 * (19 - 14 * x + 3 * x**2 - 14 * y + 6 * x * y + 3 * y**2)
    b = 30 + (2 * x - 3 * y) ** 2 * (18 - 32 * x + 12 * x**2 + 48 * y - 36 * x * y + 27 * y**2)
    return a * b


_ALPHA = np.array([1.0, 1.2, 3.0, 3.2])
_H3A = np.array([[3, 10, 30], [0.1, 10, 35], [3, 10, 30], [0.1, 10, 35]], dtype=float)
_H3P = 1e-4 * np.array(
    [[3689, 1170, 2673], [4699, 4387, 7470], [1091, 8732, 5547], [381, 5743, 8828]], dtype=float
)
_H6A = np.array(
    [
        [10, 3, 17, 3.5, 1.7, 8],
        [0.05, 10, 17, 0.1, 8, 14],
        [3, 3.5, 1.7, 10, 17, 8],
        [17, 8, 0.05, 10, 0.1, 14],
    ]
)
_H6P = 1e-4 * np.array(
    [
        [1312, 1696, 5569, 124, 8283, 5886],
        [2329, 4135, 8307, 3736, 1004, 9991],
        [2348, 1451, 3522, 2883, 3047, 6650],
        [4047, 8828, 8732, 5743, 1091, 381],
    ],
    dtype=float,
)


def hartmann3(X: np.ndarray) -> np.ndarray:
    return -np.sum(_ALPHA * np.exp(-np.sum(_H3A * (X[:, None, :] - _H3P) ** 2, axis=2)), axis=1)


def hartmann6(X: np.ndarray) -> np.ndarray:
    return -np.sum(_ALPHA * np.exp(-np.sum(_H6A * (X[:, None, :] - _H6P) ** 2, axis=2)), axis=1)


_SA = np.array([[4, 4, 4, 4], [1, 1, 1, 1], [8, 8, 8, 8], [6, 6, 6, 6], [3, 7, 3, 7]], float)
_SC = np.array([0.1, 0.2, 0.2, 0.4, 0.4])


def shekel5(X: np.ndarray) -> np.ndarray:
    return -np.sum(1.0 / (np.sum((X[:, None, :] - _SA) ** 2, axis=2) + _SC), axis=1)


_SHIFT = np.linspace(-1.3, 2.1, 10)


def sphere10(X: np.ndarray) -> np.ndarray:
    return np.sum((X - _SHIFT) ** 2, axis=1)


def rosenbrock(X: np.ndarray) -> np.ndarray:
    return np.sum(100 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1 - X[:, :-1]) ** 2, axis=1)


# name, f, lower, upper, f*, maxfun, extra options
LOW_DIM = [
    ("branin", branin, [-5, 0], [10, 15], 0.397887357729738, 1000),
    ("six-hump camel", camel, [-3, -2], [3, 2], -1.031628453489877, 1000),
    ("goldstein-price", goldstein_price, [-2, -2], [2, 2], 3.0, 1000),
    ("hartmann3", hartmann3, [0] * 3, [1] * 3, -3.862782147820756, 1000),
    ("hartmann6", hartmann6, [0] * 6, [1] * 6, -3.322368011391339, 2000),
    ("shekel5", shekel5, [0] * 4, [10] * 4, -10.153199679058231, 2000),
]


def _check_nfev_ratio(ours: DirectResult, ref: DirectResult) -> None:
    ratio = ours.nfev / ref.nfev
    if ours.status == 1 and ref.status == 1:
        assert 0.9 <= ratio <= 1.1, (ours.nfev, ref.nfev)
    else:
        assert 0.3 <= ratio <= 1.1, (ours.nfev, ref.nfev, ours.status, ref.status)


@pytest.mark.parametrize("case", LOW_DIM, ids=[c[0] for c in LOW_DIM])
def test_matches_scipy_on_standard_functions(case):
    _, f, lo, hi, fstar, maxfun = case
    ours = minimize(f, lo, hi, maxfun=maxfun)
    ref = minimize_scipy(f, lo, hi, maxfun=maxfun, locally_biased=True)
    tol = 1e-3 * max(1.0, abs(fstar))
    assert abs(ours.fun - fstar) <= tol
    assert abs(ref.fun - fstar) <= tol
    assert abs(ours.fun - ref.fun) <= tol
    assert ours.fun == pytest.approx(float(f(ours.x[None, :])[0]), rel=0, abs=0)
    _check_nfev_ratio(ours, ref)


def test_matches_scipy_on_10d_shifted_sphere():
    kw = dict(maxfun=2000, vol_tol=0.0)
    ours = minimize(sphere10, [-5] * 10, [5] * 10, **kw)
    ref = minimize_scipy(sphere10, [-5] * 10, [5] * 10, **kw)
    assert ours.fun <= 1e-5 and ref.fun <= 1e-5
    np.testing.assert_allclose(ours.x, _SHIFT, atol=5e-3)
    _check_nfev_ratio(ours, ref)


def test_matches_scipy_on_10d_rosenbrock():
    kw = dict(maxfun=2000, vol_tol=0.0)
    ours = minimize(rosenbrock, [-2] * 10, [2.5] * 10, **kw)
    ref = minimize_scipy(rosenbrock, [-2] * 10, [2.5] * 10, **kw)
    start = float(rosenbrock(np.full((1, 10), 0.25))[0])  # value at the centre
    assert ours.fun < start / 4
    assert ours.fun <= ref.fun * 1.01
    assert ours.fun == pytest.approx(ref.fun, rel=1e-2)
    _check_nfev_ratio(ours, ref)


# --------------------------------------------------------------------------------------------
# Batching
# --------------------------------------------------------------------------------------------


class Recorder:
    def __init__(self, f, batch=True):
        self.f, self.batch, self.sizes, self.calls = f, batch, [], 0

    def __call__(self, X):
        self.calls += 1
        if self.batch:
            assert X.ndim == 2
            self.sizes.append(X.shape[0])
            return self.f(X)
        assert X.ndim == 1
        return float(self.f(X[None, :])[0])


@pytest.mark.parametrize("case", [LOW_DIM[0], LOW_DIM[3], LOW_DIM[5]], ids=lambda c: c[0])
def test_batched_and_pointwise_paths_are_identical(case):
    _, f, lo, hi, _, _ = case
    kw = dict(maxfun=500)
    a = minimize(Recorder(f, batch=True), lo, hi, batch=True, **kw)
    rec = Recorder(f, batch=False)
    b = minimize(rec, lo, hi, batch=False, **kw)
    assert rec.calls == b.nfev
    for field in ("fun", "nfev", "nit", "n_batches", "status", "message", "success"):
        assert getattr(a, field) == getattr(b, field), field
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.y, b.y)


def test_one_call_per_iteration():
    d = 6
    rec = Recorder(hartmann6)
    res = minimize(rec, [0] * d, [1] * d, maxfun=800)
    assert rec.calls == res.n_batches == res.nit
    assert sum(rec.sizes) == res.nfev == res.X.shape[0] == res.y.shape[0]
    assert rec.sizes[0] == 2 * d + 1  # centre + 2 points per coordinate
    assert all(s % 2 == 0 for s in rec.sizes[1:])
    assert max(rec.sizes[1:]) > 2  # several rectangles / sides per call
    # values are the function's at the recorded points, in order
    np.testing.assert_array_equal(res.y, hartmann6(res.X))


def test_batching_calls_once_per_iteration():
    """Batched DIRECT scores all points of an iteration in one call (scipy's: one per point),
    which is what saves the per-call overhead (measured by ``mbmf.bench``, not here)."""
    calls = []

    def counted(X):
        calls.append(np.atleast_2d(X).shape[0])
        return sphere10(X)

    ours = minimize(counted, [-5] * 10, [5] * 10, maxfun=300, vol_tol=0.0)
    assert ours.n_batches == ours.nit == len(calls) < ours.nfev / 5
    assert sum(calls) == ours.nfev
    calls.clear()
    ref = minimize_scipy(counted, [-5] * 10, [5] * 10, maxfun=300, vol_tol=0.0)
    assert ref.n_batches == ref.nfev == len(calls)


# --------------------------------------------------------------------------------------------
# Budgets, bounds, stopping rules
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("maxfun", [1, 20, 57, 100, 333, 1000])
def test_maxfun_respected(maxfun):
    d = 4
    rec = Recorder(shekel5)
    res = minimize(rec, [0] * d, [10] * d, maxfun=maxfun, vol_tol=0, len_tol=0)
    assert res.status == 1 and not res.success
    assert res.nfev >= maxfun
    # overshoot by at most the last iteration's batch (scipy's rule: stop once nfev >= maxfun)
    assert res.nfev - rec.sizes[-1] < max(maxfun, 2 * d + 2)


@pytest.mark.parametrize("maxiter", [1, 2, 3, 5, 8])
def test_maxiter_respected_and_consistent_with_scipy(maxiter):
    ours = minimize(branin, [-5, 0], [10, 15], maxfun=10_000, maxiter=maxiter)
    ref = minimize_scipy(branin, [-5, 0], [10, 15], maxfun=10_000, maxiter=maxiter)
    assert ours.nit == ref.nit == maxiter
    assert ours.status == ref.status == 2
    assert ours.n_batches == maxiter
    if maxiter <= 5:  # both sample exactly the same points in the first iterations
        assert ours.nfev == ref.nfev
        np.testing.assert_array_equal(ours.X, ref.X)


def test_points_inside_bounds():
    rng = np.random.default_rng(0)
    lo = np.array([1e6, -3.0, -1e-3, 0.0])
    hi = np.array([1e6 + 1.0, 5.0, 1e-3, 1e4])
    target = lo + rng.uniform(size=4) * (hi - lo)

    def f(X):
        return np.sum(((X - target) / (hi - lo)) ** 2, axis=1)

    res = minimize(f, lo, hi, maxfun=600)
    assert np.all(res.X > lo) and np.all(res.X < hi)
    assert np.all(res.x >= lo) and np.all(res.x <= hi)
    assert res.fun < 1e-3


def test_stopping_rules():
    r = minimize(branin, [-5, 0], [10, 15], maxfun=10_000, len_tol=1e-3)
    assert r.status == 5 and r.success
    r = minimize(hartmann6, [0] * 6, [1] * 6, maxfun=10_000)
    assert r.status == 4 and r.success


def test_result_is_frozen():
    r = minimize(branin, [-5, 0], [10, 15], maxfun=50)
    assert isinstance(r, DirectResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.fun = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        r.X[0, 0] = 0.0


# --------------------------------------------------------------------------------------------
# Non-finite values and bad input
# --------------------------------------------------------------------------------------------


def test_non_finite_values_are_handled():
    def f(X):
        y = np.sum((X - 0.3) ** 2, axis=1)
        y[X[:, 0] > 0.5] = np.nan
        y[X[:, 0] < -0.5] = np.inf
        y[X[:, 1] < -0.8] = -np.inf
        return y

    r = minimize(f, [-1, -1], [1, 1], maxfun=500)
    assert np.isfinite(r.fun) and r.fun < 1e-6
    np.testing.assert_allclose(r.x, [0.3, 0.3], atol=1e-3)
    assert np.isnan(r.y).any() and np.isposinf(r.y).any() and np.isneginf(r.y).any()
    assert r.fun == np.min(r.y[np.isfinite(r.y)])


def test_no_finite_value_at_all():
    rec = Recorder(lambda X: np.full(X.shape[0], np.nan))
    r = minimize(rec, [0, 0, 0], [1, 1, 1], maxfun=100)
    assert r.fun == np.inf and not r.success and "No finite" in r.message
    assert r.nfev >= 100 and r.status == 1
    assert all(s <= 6 for s in rec.sizes[1:])  # only the largest rectangle is divided


@pytest.mark.parametrize("backend", [minimize, minimize_scipy])
@pytest.mark.parametrize(
    ("lower", "upper", "kwargs", "match"),
    [
        ([0, 1], [1, 1], {}, "lower must be < upper"),
        ([0, 2], [1, 1], {}, "lower must be < upper"),
        ([0, 0], [1, 1, 1], {}, "same shape"),
        ([[0, 0]], [[1, 1]], {}, "1-D"),
        ([0, -np.inf], [1, 1], {}, "finite"),
        ([], [], {}, "empty"),
        ([0, 0], [1, 1], {"maxfun": 0}, "maxfun must be >= 1"),
        ([0, 0], [1, 1], {"maxfun": 10.5}, "maxfun must be an int"),
        ([0, 0], [1, 1], {"maxiter": 0}, "maxiter must be >= 1"),
        ([0, 0], [1, 1], {"eps": -1.0}, "eps"),
        ([0, 0], [1, 1], {"len_tol": 2.0}, "len_tol"),
        ([0, 0], [1, 1], {"vol_tol": -1.0}, "vol_tol"),
        ([0, 0], [1, 1], {"batch": 1}, "batch"),
    ],
)
def test_bad_input_raises(backend, lower, upper, kwargs, match):
    with pytest.raises(ValueError, match=match):
        backend(branin, lower, upper, **kwargs)


def test_wrong_output_shape_raises():
    with pytest.raises(ValueError, match="shape"):
        minimize(lambda X: np.zeros((X.shape[0], 2)), [0, 0], [1, 1])
