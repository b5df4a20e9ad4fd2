"""The BO response surface ``J_hat(theta)`` with the model-based prior mean (Section 5).

A GP over policy parameters is fitted to D2 = {(theta, J(theta))}. For MBMF its *prior mean*
is the model-based cost ``J_L`` (Algorithm 1, line 7): far from the observed policies the
surface follows the model's prediction, near them it follows the observed costs. For MF the
prior mean is a constant (the mean of the observed costs), i.e. plain BO.

Units. Inputs are mapped to the unit cube of the policy box; costs are standardised with the
mean ``c`` and standard deviation ``s`` of the observed costs, ``y = (J - c) / s``. GPy never
sees the original units, so the prior mean is handed to GPy in the same standardised units,
``m(u) = (J_L(theta(u)) - c) / s`` (using GPy's own ``normalizer`` instead would silently
put the mean function in the wrong units).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable

import GPy
import numpy as np

__all__ = ["FixedMean", "ResponseSurface"]

log = logging.getLogger(__name__)


class _NoJacobianNotice(logging.Filter):
    """paramz notes, at every step, that the bounded transform has no log-Jacobian. With a
    prior set in the original parameter space that is what a MAP estimate wants."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "log Jacobian for transformation" not in record.getMessage()


logging.getLogger("paramz.transformations").addFilter(_NoJacobianNotice())


class FixedMean(GPy.core.Mapping):
    """A GPy mean function with no parameters: ``m(U) = fn(U)``.

    ``update_gradients`` is a no-op (the prior mean is fixed while the surface's kernel
    hyperparameters are fitted); ``gradients_X`` returns zeros (DIRECT needs no gradients).

    Args:
        fn: ``(B, d) -> (B,)`` in the GP's input and output units.
        input_dim: ``d``.
    """

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], input_dim: int) -> None:
        super().__init__(input_dim=input_dim, output_dim=1, name="model_prior")
        self.fn = fn

    def f(self, X: np.ndarray) -> np.ndarray:
        return np.asarray(self.fn(np.asarray(X)), dtype=float).reshape(-1, 1)

    def update_gradients(self, dL_dF: np.ndarray, X: np.ndarray) -> None:
        pass

    def gradients_X(self, dL_dF: np.ndarray, X: np.ndarray) -> np.ndarray:
        return np.zeros_like(X)


class ResponseSurface:
    """GP response surface over the policy box, optionally with a prior-mean function.

    Args:
        lower, upper: ``(d,)`` corners of the policy box.
        prior: ``(B, d) -> (B,)`` prior mean in cost units (``J_L``), or ``None`` for a
            constant prior (MF).
        ard: one lengthscale per parameter (else one shared lengthscale).
        restarts: random restarts of the hyperparameter fit (best snapshot kept).
        max_iters: optimiser iterations per restart.
        lengthscale_prior: MAP with a dimension-scaled log-normal prior on the lengthscale
            (in unit-cube coordinates) instead of plain ML-II. Used identically for MF and
            MBMF.
    """

    LENGTHSCALE_BOUNDS = (0.02, 100.0)
    VARIANCE_BOUNDS = (1e-3, 1e2)
    NOISE_BOUNDS = (1e-6, 1.0)

    def __init__(
        self,
        lower: np.ndarray,
        upper: np.ndarray,
        prior: Callable[[np.ndarray], np.ndarray] | None = None,
        *,
        ard: bool = False,
        restarts: int = 2,
        max_iters: int = 200,
        lengthscale_prior: bool = True,
    ) -> None:
        self.lengthscale_prior = lengthscale_prior
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.prior = prior
        self.ard = ard
        self.restarts = int(restarts)
        self.max_iters = int(max_iters)
        self.gp: GPy.models.GPRegression | None = None
        self.offset = 0.0
        self.scale = 1.0
        self.y_best = np.inf
        self._params: np.ndarray | None = None

    # ------------------------------------------------------------------ units
    def to_unit(self, thetas: np.ndarray) -> np.ndarray:
        """``(B, d)`` policy parameters -> unit-cube coordinates."""
        return (np.asarray(thetas, float) - self.lower) / (self.upper - self.lower)

    def from_unit(self, U: np.ndarray) -> np.ndarray:
        """Unit-cube coordinates -> ``(B, d)`` policy parameters."""
        return self.lower + np.asarray(U, float) * (self.upper - self.lower)

    def _prior_unit(self, U: np.ndarray) -> np.ndarray:
        return (np.asarray(self.prior(self.from_unit(U))) - self.offset) / self.scale

    # ------------------------------------------------------------------ fitting
    def fit(self, thetas: np.ndarray, costs: np.ndarray, rng: np.random.Generator) -> None:
        """Fit to D2 (Algorithm 1, line 7): ``thetas`` ``(N, d)``, ``costs`` ``(N,)``.

        Hyperparameters are MAP (ML-II with the lengthscale prior) from GPy's default start,
        the previous fit of this surface if refitted, and ``restarts`` random starts from
        ``rng``; the best value snapshot is kept. (The loop builds a new surface each
        iteration, for every method alike.)
        """
        thetas = np.atleast_2d(np.asarray(thetas, float))
        costs = np.asarray(costs, float).ravel()
        if thetas.shape[0] != costs.shape[0] or thetas.shape[0] == 0:
            raise ValueError("need one cost per theta and at least one observation")
        if not np.all(np.isfinite(costs)):
            raise ValueError("costs fed to the response surface must be finite")
        self.offset = float(costs.mean())
        std = float(costs.std())
        self.scale = std if std > 1e-12 else 1.0
        Y = ((costs - self.offset) / self.scale)[:, None]
        U = self.to_unit(thetas)
        d = U.shape[1]
        kern = GPy.kern.RBF(d, ARD=self.ard, lengthscale=np.sqrt(d))
        mf = FixedMean(self._prior_unit, d) if self.prior is not None else None
        gp = GPy.models.GPRegression(U, Y, kern, noise_var=1e-3, mean_function=mf)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self.lengthscale_prior:
                # Dimension-scaled log-normal prior (Hvarfner et al., 2024): with a handful of
                # observations in d dimensions ML-II alone drives the lengthscale to its lower
                # bound; the prior keeps the surface able to generalise. Set before the bounds
                # (GPy's set_prior would otherwise replace them with a positivity constraint).
                prior = GPy.priors.LogGaussian(np.sqrt(2.0) + 0.5 * np.log(d), np.sqrt(3.0))
                gp.kern.lengthscale.set_prior(prior, warning=False)
            gp.kern.lengthscale.constrain_bounded(*self.LENGTHSCALE_BOUNDS, warning=False)
            gp.kern.variance.constrain_bounded(*self.VARIANCE_BOUNDS, warning=False)
            gp.likelihood.variance.constrain_bounded(*self.NOISE_BOUNDS, warning=False)
        n_ell = d if self.ard else 1
        starts = [gp.param_array.copy()]
        if self._params is not None and self._params.size == gp.param_array.size:
            starts.append(self._params)
        for _ in range(self.restarts):
            starts.append(
                np.concatenate(
                    [
                        [np.exp(rng.uniform(np.log(0.1), np.log(10.0)))],
                        np.exp(rng.uniform(np.log(0.1), np.log(10.0), size=n_ell)),
                        [np.exp(rng.uniform(np.log(1e-5), np.log(1e-1)))],
                    ]
                )
            )
        best, best_ll = None, -np.inf
        for p in starts:
            try:
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    gp[:] = self._inside_bounds(p, n_ell)
                    gp.optimize(messages=False, max_iters=self.max_iters)
                    ll = -float(gp.objective_function())  # log posterior (up to a constant)
            except (np.linalg.LinAlgError, ValueError, FloatingPointError) as err:
                log.debug("surface restart failed: %s", err)
                continue
            if np.isfinite(ll) and ll > best_ll:
                best, best_ll = gp.param_array.copy(), ll
        if best is None:
            raise RuntimeError("response-surface fit failed from every start")
        gp[:] = best
        self.gp = gp
        self._params = best
        self.y_best = float(Y.min())

    def _inside_bounds(self, p: np.ndarray, n_ell: int) -> np.ndarray:
        lo = np.r_[
            self.VARIANCE_BOUNDS[0],
            np.full(n_ell, self.LENGTHSCALE_BOUNDS[0]),
            self.NOISE_BOUNDS[0],
        ]
        hi = np.r_[
            self.VARIANCE_BOUNDS[1],
            np.full(n_ell, self.LENGTHSCALE_BOUNDS[1]),
            self.NOISE_BOUNDS[1],
        ]
        return np.clip(np.asarray(p, float), lo * 1.0001, hi * 0.9999)

    # --------------------------------------------------------------- prediction
    def predict_unit(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and std of the latent cost in standardised units: ``(B,)`` each."""
        if self.gp is None:
            raise RuntimeError("ResponseSurface.predict called before fit")
        mu, var = self.gp.predict_noiseless(np.atleast_2d(U))
        return mu[:, 0], np.sqrt(np.maximum(var[:, 0], 1e-18))

    def predict(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and std of ``J(theta)`` in cost units: ``(B, d) -> (B,), (B,)``."""
        mu, sd = self.predict_unit(self.to_unit(thetas))
        return self.offset + self.scale * mu, self.scale * sd
