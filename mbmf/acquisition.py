"""Expected improvement and its minimisation with DIRECT (Algorithm 1, line 8)."""

from __future__ import annotations

import numpy as np
from scipy.special import erfc

from mbmf.direct import DirectResult, minimize
from mbmf.surface import ResponseSurface

__all__ = ["expected_improvement", "propose"]

_SQRT2 = np.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)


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


def propose(
    surface: ResponseSurface, maxfun: int, batch: bool = True
) -> tuple[np.ndarray, DirectResult]:
    """``theta' = argmax_theta EI(theta)`` over the policy box, found by DIRECT.

    DIRECT works in the unit cube of the surface; with ``batch`` every point of one DIRECT
    iteration is scored in one call (and so is the prior mean ``J_L`` behind it), otherwise
    one point at a time.

    Returns:
        ``(theta', result)`` with ``theta'`` of shape ``(d,)``.
    """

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
