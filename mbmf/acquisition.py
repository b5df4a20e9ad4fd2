"""Expected improvement and its maximisation with DIRECT (Algorithm 1, line 8).

Two acquisitions (``Config.acquisition``):

* ``"ei"``: expected improvement in plain floating point (the 0.1 behaviour). It underflows
  to exactly 0 wherever the posterior mean lies more than about 38 standard deviations above
  the incumbent, and DIRECT, finding every value equal, returns its first point: the centre
  of the box.
* ``"logei"``: the logarithm of the same quantity computed stably everywhere (Ament et al.
  2023, "Unexpected improvements to expected improvement for Bayesian optimization", as
  BoTorch's ``LogExpectedImprovement``). Its maximiser is the EI maximiser wherever EI is
  representable, and it still ranks points where EI underflows. If it is flat all the same
  (every value DIRECT saw equal, or none finite), :func:`propose` logs a warning and proposes
  the minimiser of the posterior mean instead, and says so in its result (``fallback``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.special import erfc, erfcx, ndtr

from mbmf.direct import DirectResult, minimize
from mbmf.surface import ResponseSurface

__all__ = [
    "Proposal",
    "expected_improvement",
    "log_expected_improvement",
    "log_h",
    "propose",
]

log = logging.getLogger(__name__)

_SQRT2 = np.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_LOG_SQRT_PI_DIV_2 = 0.5 * math.log(math.pi / 2.0)
_LOG_H_BOUND = -1.0
"""Above this ``z``, ``log(phi(z) + z Phi(z))`` is computed directly (no cancellation
worse than a factor 3)."""
_NEG_INV_SQRT_EPS = -1e6
"""Below this ``z`` the leading order ``log phi(z) - 2 log|z|`` is exact in float64."""


def expected_improvement(
    mean: np.ndarray, std: np.ndarray, best: float, xi: float = 0.0
) -> np.ndarray:
    """Expected improvement for *minimisation* (Mockus 1975; Section 4.2 of the paper).

    ``EI = (best - mu - xi) * Phi(z) + sigma * phi(z)`` with ``z = (best - mu - xi) / sigma``.

    Args:
        mean: ``(B,)`` posterior means.
        std: ``(B,)`` posterior standard deviations (``> 0``).
        best: the best (lowest) observed value, in the same units.
        xi: optional exploration margin.

    Returns:
        ``(B,)`` non-negative expected improvements.
    """
    mean = np.asarray(mean, float)
    std = np.maximum(np.asarray(std, float), 1e-300)
    gap = best - mean - xi
    z = gap / std
    cdf = 0.5 * erfc(-z / _SQRT2)
    pdf = _INV_SQRT_2PI * np.exp(-0.5 * z * z)
    return np.maximum(gap * cdf + std * pdf, 0.0)


def _log1mexp(w: np.ndarray) -> np.ndarray:
    """``log(1 - exp(w))`` for ``w < 0`` (Maechler 2012)."""
    w = np.asarray(w, float)
    with np.errstate(divide="ignore"):
        return np.where(w > -math.log(2.0), np.log(-np.expm1(w)), np.log1p(-np.exp(w)))


def log_h(z: np.ndarray) -> np.ndarray:
    """``log(phi(z) + z Phi(z))``, the log of EI at unit standard deviation, stable for every
    finite ``z`` (BoTorch's ``_log_ei_helper``, Ament et al. 2023, Eq. 9).

    * ``z > -1``: directly, ``log(phi(z) + z Phi(z))``.
    * ``-1e6 < z <= -1``: ``log phi(z) + log(1 - exp(w))`` with
      ``w = log(|z| Phi(z) / phi(z)) = log(|z| erfcx(-z / sqrt 2)) + log sqrt(pi / 2)``
      (the scaled complementary error function keeps ``Phi(z) / phi(z)`` finite) and a
      stable ``log1mexp``.
    * ``z <= -1e6``: the leading order ``log phi(z) - 2 log |z|`` (``1 - exp(w) ~ z^-2``).
    """
    z = np.asarray(z, float)
    upper = np.maximum(z, _LOG_H_BOUND)
    with np.errstate(divide="ignore", over="ignore"):
        log_upper = np.log(_INV_SQRT_2PI * np.exp(-0.5 * upper * upper) + upper * ndtr(upper))
    lower = np.minimum(z, _LOG_H_BOUND)
    mid = np.maximum(lower, _NEG_INV_SQRT_EPS)
    w = np.log(erfcx(-mid / _SQRT2) * np.abs(mid)) + _LOG_SQRT_PI_DIV_2
    with np.errstate(over="ignore"):  # z beyond -1e154: log EI is -inf in float64
        log_phi = -0.5 * lower * lower - _LOG_SQRT_2PI
    tail = np.where(lower > _NEG_INV_SQRT_EPS, _log1mexp(w), -2.0 * np.log(np.abs(lower)))
    return np.where(z > _LOG_H_BOUND, log_upper, log_phi + tail)


def log_expected_improvement(
    mean: np.ndarray, std: np.ndarray, best: float, xi: float = 0.0
) -> np.ndarray:
    """``log EI`` for *minimisation*, accurate where EI itself underflows.

    ``log EI = log sigma + log h(z)``, ``h(z) = phi(z) + z Phi(z)``,
    ``z = (best - mu - xi) / sigma`` (:func:`log_h`). Where plain EI is representable,
    ``exp(log EI)`` equals :func:`expected_improvement` to rounding; far above the
    incumbent it stays finite (about ``-z^2 / 2``) instead of ``log 0``.

    Args and units as :func:`expected_improvement`. Returns ``(B,)`` values.
    """
    mean = np.asarray(mean, float)
    std = np.maximum(np.asarray(std, float), 1e-300)
    z = (best - mean - xi) / std
    return np.log(std) + log_h(z)


@dataclass(frozen=True, eq=False)
class Proposal(DirectResult):
    """:func:`propose`'s search result (``x``, ``fun`` in the unit cube of the surface, the
    acquisition negated), with how the proposal was made."""

    acquisition: str = "ei"
    """The acquisition maximised: ``"ei"`` or ``"logei"``."""
    fallback: bool = False
    """The acquisition was flat (or nowhere finite): the proposal is the minimiser of the
    posterior mean, not of the acquisition."""


def propose(
    surface: ResponseSurface,
    maxfun: int,
    batch: bool = True,
    *,
    acquisition: str = "ei",
    polish: int = 0,
    starts: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, DirectResult]:
    """``theta' = argmax_theta EI(theta)`` over the policy box, found by DIRECT.

    DIRECT works in the unit cube of the surface; with ``batch`` every point of one DIRECT
    iteration is scored in one call (and so is the prior mean ``J_L`` behind it), otherwise
    one point at a time.

    Args:
        surface: the fitted response surface.
        maxfun: DIRECT's budget.
        batch: score a whole DIRECT iteration per call.
        acquisition: ``"ei"`` (plain EI, the 0.1 behaviour, nothing else changes) or
            ``"logei"`` (log EI; a flat acquisition falls back to the posterior mean's
            minimiser, with a warning).
        polish: evaluations of local search after DIRECT (:func:`mbmf.policy_search.search`);
            0: DIRECT alone.
        starts: ``(k, d)`` extra start points of the polish, in policy coordinates (e.g. the
            best policies observed so far).
        rng: random stream of the polish (default: a fixed seed).

    Returns:
        ``(theta', result)`` with ``theta'`` of shape ``(d,)``; ``result`` a
        :class:`~mbmf.direct.DirectResult` (a :class:`Proposal` unless the acquisition is
        ``"ei"`` without polish).
    """
    if acquisition not in ("ei", "logei"):
        raise ValueError(f"acquisition must be 'ei' or 'logei'; got {acquisition!r}")
    d = surface.lower.shape[0]
    if acquisition == "ei" and polish <= 0:  # the 0.1 code path, unchanged
        return _propose_ei(surface, maxfun, batch)
    score = expected_improvement if acquisition == "ei" else log_expected_improvement

    def neg_acq(U: np.ndarray) -> np.ndarray:
        mu, sd = surface.predict_unit(U)
        return -score(mu, sd, surface.y_best)

    def neg_mean(U: np.ndarray) -> np.ndarray:
        return surface.predict_unit(U)[0]

    S = None if starts is None else surface.to_unit(np.atleast_2d(starts))
    res = _search(neg_acq, d, maxfun, polish, S, batch, rng)
    fallback = False
    if _flat(res):
        log.warning(
            "%s is flat over all %d points the search evaluated (max %s): proposing the "
            "minimiser of the posterior mean instead",
            "log EI" if acquisition == "logei" else "EI",
            res.nfev,
            -np.nanmin(res.y) if np.isfinite(res.y).any() else "not finite",
        )
        res = _search(neg_mean, d, maxfun, polish, S, batch, rng)
        fallback = True
    out = Proposal(
        **{k: getattr(res, k) for k in _FIELDS}, acquisition=acquisition, fallback=fallback
    )
    return surface.from_unit(res.x), out


_FIELDS = tuple(DirectResult.__dataclass_fields__)


def _flat(res: DirectResult) -> bool:
    """Every value the search saw is equal, or none is finite."""
    y = res.y
    fin = np.isfinite(y)
    if not fin.any() or not math.isfinite(res.fun):
        return True
    return bool(np.all(y == y[0]))


def _search(fn, d, maxfun, polish, starts, batch, rng) -> DirectResult:
    from mbmf.policy_search import search

    return search(fn, np.zeros(d), np.ones(d), maxfun, polish, starts, batch=batch, rng=rng)


def _propose_ei(
    surface: ResponseSurface, maxfun: int, batch: bool
) -> tuple[np.ndarray, DirectResult]:
    def neg_ei(U: np.ndarray) -> np.ndarray:
        mu, sd = surface.predict_unit(U)
        return -expected_improvement(mu, sd, surface.y_best)

    def neg_ei_one(u: np.ndarray) -> float:
        return float(neg_ei(u[None])[0])

    d = surface.lower.shape[0]
    res = minimize(
        neg_ei if batch else neg_ei_one,
        np.zeros(d),
        np.ones(d),
        maxfun=maxfun,
        vol_tol=0.0,
        batch=batch,
    )
    return surface.from_unit(res.x), res
