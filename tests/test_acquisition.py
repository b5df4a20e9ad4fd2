"""Log expected improvement, the flat-acquisition fallback, and DIRECT + local polish."""

from __future__ import annotations

import logging
import math
from decimal import Decimal, getcontext, localcontext

import numpy as np
import pytest

from mbmf.acquisition import (
    Proposal,
    expected_improvement,
    log_expected_improvement,
    log_h,
    propose,
)
from mbmf.config import Config
from mbmf.direct import minimize
from mbmf.policy_search import search


# ------------------------------------------------------------------ high-precision reference
def _pi() -> Decimal:
    """pi at the context's precision (Machin: 16 atan(1/5) - 4 atan(1/239))."""

    def atan_inv(n: int) -> Decimal:
        x = Decimal(1) / n
        x2, term, s, k = x * x, x, x, 1
        tiny = Decimal(10) ** (-(getcontext().prec + 5))
        while True:
            term *= -x2
            k += 2
            t = term / k
            if abs(t) < tiny:
                return s
            s += t

    return 16 * atan_inv(5) - 4 * atan_inv(239)


def log_h_reference(z: float) -> float:
    """``log(phi(z) + z Phi(z))`` in decimal arithmetic with enough digits to survive every
    cancellation: ``Phi(z) = 1/2 + phi(z) sum_n z^(2n+1) / (2n+1)!!`` (Abramowitz & Stegun
    26.2.11, convergent for every z). ``Phi(z)`` is about ``10^(-z^2 / 2 / ln 10)`` and the
    final sum a further ``z^2`` smaller, so ``60 + z^2 / (2 ln 10)`` digits suffice."""
    digits = 60 + int(z * z / 2 / math.log(10))
    with localcontext() as ctx:
        ctx.prec = digits
        zd = Decimal(z)  # the exact binary value of z
        phi = (-(zd * zd) / 2).exp() / (2 * _pi()).sqrt()
        z2, t, s, n = zd * zd, zd, zd, 0
        tiny = Decimal(10) ** (-(digits + 10))
        while True:
            n += 1
            t = t * z2 / (2 * n + 1)
            if n > z2 and abs(t) < tiny * max(abs(s), 1):
                break
            s += t
        h = phi + zd * (Decimal(1) / 2 + phi * s)
        return float(h.ln())


Z_GRID = np.r_[np.linspace(-40.0, 40.0, 81), -38.7, -1.0 - 1e-9, -1.0, -1.0 + 1e-9, 1e-8]


def test_log_h_matches_high_precision_reference():
    ref = np.array([log_h_reference(float(z)) for z in Z_GRID])
    got = log_h(Z_GRID)
    # Relative error on log EI, measured against max(1, |log EI|) where log EI crosses 0.
    err = np.abs(got - ref) / np.maximum(1.0, np.abs(ref))
    assert err.max() < 1e-8, (Z_GRID[np.argmax(err)], err.max())
    # The deep tail is exactly where plain EI is 0: log EI must still be finite and right.
    assert expected_improvement(np.array([40.0]), np.array([1.0]), 0.0)[0] == 0.0
    assert np.isfinite(got).all()


def test_log_h_reference_agrees_with_the_tail_asymptotics():
    # h(z) ~ phi(z) / z^2 (1 - 3/z^2 + 15/z^4 - 105/z^6 + 945/z^8 - ...) as z -> -inf (the
    # Mills-ratio series): an independent check of the decimal reference; the truncated
    # series errs by about its next term, 10395/z^10.
    for z in (-30.0, -40.0):
        asym = (
            -z * z / 2
            - 0.5 * math.log(2 * math.pi)
            - 2 * math.log(-z)
            + math.log1p(-3 / z**2 + 15 / z**4 - 105 / z**6 + 945 / z**8)
        )
        assert abs(log_h_reference(z) - asym) < 2 * 10395 / z**10


def test_log_h_is_finite_and_increasing_far_into_the_tail():
    z = -np.logspace(0, 150, 300)[::-1]
    v = log_h(z)
    assert np.isfinite(v[z > -1e150]).all()
    assert np.all(np.diff(v[np.isfinite(v)]) > 0)


def test_exp_log_ei_equals_ei_where_ei_is_representable():
    rng = np.random.default_rng(0)
    mu = rng.normal(0, 5, 2000)
    sd = np.exp(rng.normal(0, 1, 2000))
    best = 0.3
    ei = expected_improvement(mu, sd, best)
    lei = log_expected_improvement(mu, sd, best)
    ok = ei > 1e-200
    assert ok.sum() > 1500
    np.testing.assert_allclose(np.exp(lei[ok]), ei[ok], rtol=1e-9)
    assert np.all(np.isfinite(lei))


def test_log_ei_with_xi_and_zero_std():
    np.testing.assert_allclose(
        log_expected_improvement(np.array([1.0]), np.array([2.0]), 1.5, xi=0.5),
        np.log(expected_improvement(np.array([1.0]), np.array([2.0]), 1.5, xi=0.5)),
        rtol=1e-12,
    )
    # a zero std is floored (as in plain EI): far above the incumbent log EI is -inf
    assert log_expected_improvement(np.array([1.0]), np.array([0.0]), 0.0)[0] == -np.inf


# ------------------------------------------------------------------ propose and its fallback
class _Bowl:
    """A stand-in response surface on the unit square: posterior mean a bowl with its
    minimum at ``(0.3, 0.7)``, far above the incumbent, and a constant posterior std."""

    def __init__(self, sd: float) -> None:
        self.lower, self.upper = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
        self.y_best = 0.0
        self.sd = sd

    def to_unit(self, thetas):
        return (np.asarray(thetas, float) - self.lower) / (self.upper - self.lower)

    def from_unit(self, U):
        return self.lower + np.asarray(U, float) * (self.upper - self.lower)

    def predict_unit(self, U):
        U = np.atleast_2d(U)
        mu = 100.0 + np.sum((U - [0.3, 0.7]) ** 2, axis=1)
        return mu, np.full(len(U), self.sd)


BOWL_MIN = np.array([-0.4, 0.4])  # (0.3, 0.7) in the box [-1, 1]^2


def test_plain_ei_underflows_and_returns_the_box_centre():
    # The defect logei fixes: EI is exactly 0 everywhere, DIRECT returns its first point.
    theta, res = propose(_Bowl(1e-3), maxfun=200)
    assert np.all(res.y == 0.0)
    np.testing.assert_array_equal(theta, [0.0, 0.0])


def test_logei_ranks_points_where_ei_underflows(caplog):
    with caplog.at_level(logging.WARNING, logger="mbmf.acquisition"):
        theta, res = propose(_Bowl(1e-3), maxfun=200, acquisition="logei")
    assert isinstance(res, Proposal) and not res.fallback and res.acquisition == "logei"
    assert not caplog.records
    np.testing.assert_allclose(theta, BOWL_MIN, atol=0.05)


def test_flat_acquisition_falls_back_to_the_posterior_mean_minimiser(caplog):
    # std 0: log EI is -inf at every point, no point is better than another.
    with caplog.at_level(logging.WARNING, logger="mbmf.acquisition"):
        theta, res = propose(_Bowl(0.0), maxfun=200, acquisition="logei")
    assert res.fallback
    assert any("flat" in r.getMessage() for r in caplog.records)
    np.testing.assert_allclose(theta, BOWL_MIN, atol=0.05)
    assert np.abs(theta).max() > 0.3  # not the box centre


def test_flat_plain_ei_with_polish_also_falls_back(caplog):
    with caplog.at_level(logging.WARNING, logger="mbmf.acquisition"):
        theta, res = propose(_Bowl(1e-3), maxfun=100, polish=100)
    assert res.fallback and caplog.records
    np.testing.assert_allclose(theta, BOWL_MIN, atol=0.02)


def test_default_propose_is_the_old_direct_call():
    s = _Bowl(0.3)
    theta, res = propose(s, maxfun=150)

    def neg_ei(U):
        mu, sd = s.predict_unit(U)
        return -expected_improvement(mu, sd, s.y_best)

    old = minimize(neg_ei, np.zeros(2), np.ones(2), maxfun=150, vol_tol=0.0)
    np.testing.assert_array_equal(res.X, old.X)
    np.testing.assert_array_equal(theta, s.from_unit(old.x))
    assert type(res) is type(old)


# ------------------------------------------------------------------ DIRECT + local polish
def _quadratic(d: int, cond: float, seed: int = 1):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    A = Q @ np.diag(np.logspace(0, math.log10(cond), d)) @ Q.T
    c = rng.uniform(-0.7, 0.7, d)  # off DIRECT's grid

    def f(X):
        E = np.atleast_2d(X) - c
        return np.einsum("bi,ij,bj->b", E, A, E)

    return f, c


def test_polish_zero_is_direct_exactly():
    f, _ = _quadratic(4, 100.0)
    lo, hi = -np.ones(4), np.ones(4)
    a = search(f, lo, hi, 300, 0, starts=np.zeros((2, 4)))
    b = minimize(f, lo, hi, maxfun=300, vol_tol=0.0)
    for k in ("x", "X", "y"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert (a.fun, a.nfev, a.nit, a.n_batches, a.message) == (
        b.fun,
        b.nfev,
        b.nit,
        b.n_batches,
        b.message,
    )


def test_polish_finds_an_ill_conditioned_minimum_direct_misses():
    f, c = _quadratic(8, 100.0)
    lo, hi = -np.ones(8), np.ones(8)
    direct = minimize(f, lo, hi, maxfun=500, vol_tol=0.0)
    res = search(f, lo, hi, 500, 2000)
    assert direct.fun > 0.1  # DIRECT alone is far off
    # The polish (CMA-ES) ends far below it. How far depends on the last bits of its path,
    # which differ between CPUs (5.9e-5 on one, below 1e-5 on another): the bound is 100
    # times below DIRECT's, and since the Hessian's smallest eigenvalue is 1 it puts theta
    # within sqrt(1e-3) of the minimiser.
    assert res.fun < 1e-3
    np.testing.assert_allclose(res.x, c, atol=math.sqrt(1e-3))
    assert res.nfev <= direct.nfev + 2000
    assert len(res.y) == res.nfev and res.fun == np.min(res.y)
    np.testing.assert_array_equal(res.X[: direct.nfev], direct.X)  # DIRECT's run first
    # deterministic given its inputs
    again = search(f, lo, hi, 500, 2000)
    np.testing.assert_array_equal(again.X, res.X)


def test_polish_uses_extra_starts_and_unbatched_calls_agree():
    # A narrow well DIRECT cannot see; a start next to it finds it.
    well = np.array([0.61, -0.53, 0.17])

    def f(X):
        X = np.atleast_2d(X)
        return np.sum(X**2, axis=1) - 5.0 * np.exp(-np.sum((X - well) ** 2, axis=1) / 1e-3)

    lo, hi = -np.ones(3), np.ones(3)
    plain = search(f, lo, hi, 200, 300)
    assert plain.fun > -1.0
    res = search(f, lo, hi, 200, 300, starts=[well + 0.02])
    assert res.fun < -4.0  # the well bottoms out near -4.32
    one = search(lambda x: float(f(x)[0]), lo, hi, 200, 300, starts=[well + 0.02], batch=False)
    np.testing.assert_array_equal(one.X, res.X)
    assert one.n_batches > res.n_batches


def test_loop_runs_with_logei_and_polish():
    from mbmf.loop import run_trial

    tiny = dict(
        iterations=2,
        n_init=2,
        n_particles=4,
        direct_maxfun=60,
        gp_max_points=60,
        gp_restarts=0,
        surface_restarts=0,
    )
    for method in ("mf", "mb"):
        r = run_trial(Config(method=method, seed=3, acquisition="logei", polish=40, **tiny))
        new = [rec for rec in r.records if rec.iteration > 0]
        assert len(new) == 2
        assert all(np.abs(rec.theta).max() > 0 for rec in new)


@pytest.mark.parametrize("bad", ["EI", "pi"])
def test_unknown_acquisition_is_rejected(bad):
    with pytest.raises(ValueError, match="acquisition"):
        propose(_Bowl(1.0), maxfun=50, acquisition=bad)
