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

Two settings (``Config.surface_bounds``, ``Config.surface_warp``) apply to every method alike:

* ``bounds="legacy"`` keeps the 0.1 hyperparameter bounds, fixed in the units of ``y``
  (:attr:`ResponseSurface.LENGTHSCALE_BOUNDS` and friends), bit for bit.
  ``bounds="standard"`` sets the bounds relative to the *residual* ``r = y - m(u)`` about the
  prior mean (what the zero-mean GP actually models) and to the spacing of the data; see
  :meth:`ResponseSurface.standard_bounds` for each bound and its reason.
* ``warp="log"`` models ``z = log(J + eps)`` with prior mean ``log(J_L + eps)`` (costs are
  sums of squared distances, ``J >= 0``), so the posterior in cost units is positive; see
  :meth:`ResponseSurface.fit`.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable

import GPy
import numpy as np

__all__ = ["FixedMean", "ParticleCovariance", "ResponseSurface"]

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


class ParticleCovariance(GPy.kern.Kern):
    """The model's covariance of the costs of two policies, a GPy kernel with no
    parameters: ``k(u, u') = cov_n(c_n(u), c_n(u'))`` over the ``P`` Monte-Carlo particles
    of ``J_L`` (:meth:`mbmf.model_cost.ModelCost.particles`; paired by the common random
    numbers), ``sum_n (c_n(u) - c(u)) (c_n(u') - c(u')) / (P - 1)`` with ``c`` the
    particle mean. Added to the surface's kernel by the distribution prior: the surface
    trusts ``J_L`` less where the model's own predicted costs spread (the paper's footnote
    to Section 5). Zero with one particle, and for a policy whose particles all agree (a
    deterministic model), so the prior then reduces to the mean prior exactly.

    Args:
        fn: ``(B, d) -> (B, P)`` particle costs in the GP's output units, at unit-cube
            inputs.
        input_dim: ``d``.
    """

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], input_dim: int) -> None:
        super().__init__(input_dim, None, name="particle_covariance")
        self.fn = fn

    def __deepcopy__(self, memo: dict) -> ParticleCovariance:
        # GPy copies the parts of a sum kernel; the copy must call the same ``J_L`` (its
        # cache and evaluation count), not a deep copy of it and its dynamics model.
        return ParticleCovariance(self.fn, self.input_dim)

    def deviations(self, X: np.ndarray) -> np.ndarray:
        """``(B, P)``: ``(c_n - c) / sqrt(P - 1)``, so that ``K = D D'``."""
        C = np.asarray(self.fn(np.atleast_2d(X)), dtype=float)
        P = C.shape[1]
        if P < 2:
            return np.zeros_like(C)
        D = (C - C.mean(1, keepdims=True)) / np.sqrt(P - 1)
        D[np.ptp(C, axis=1) == 0] = 0.0  # all particles equal: exactly no variance
        return D

    def K(self, X: np.ndarray, X2: np.ndarray | None = None) -> np.ndarray:
        A = self.deviations(X)
        return A @ (A if X2 is None else self.deviations(X2)).T

    def Kdiag(self, X: np.ndarray) -> np.ndarray:
        A = self.deviations(X)
        return np.einsum("bp,bp->b", A, A)

    def update_gradients_full(self, dL_dK, X, X2=None) -> None:
        pass  # no parameters

    def update_gradients_diag(self, dL_dKdiag, X) -> None:
        pass

    def gradients_X(self, dL_dK, X, X2=None) -> np.ndarray:
        return np.zeros_like(X)  # DIRECT and the polish need no input gradients

    def gradients_X_diag(self, dL_dKdiag, X) -> np.ndarray:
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
        bounds: ``"legacy"`` (the 0.1 bounds, fixed in standardised-cost units) or
            ``"standard"`` (relative to the residual about the prior and to the data
            spacing, :meth:`standard_bounds`).
        warp: ``"none"`` or ``"log"`` (model ``log(J + eps)``, prior ``log(J_L + eps)``).
        prior_band: clip the prior mean (standardised, warped units) to
            ``[min y - band, max y + band]``; ``None``: :attr:`STANDARD_PRIOR_BAND` with the
            standard bounds, no clipping with the legacy ones; ``inf``: never clip.
        prior_particles: ``(B, d) -> (B, P)`` the particle costs whose mean is ``prior``
            (cost units): the distribution prior, whose kernel adds their covariance
            (:class:`ParticleCovariance`) to the RBF kernel. Needs ``warp="none"``.
    """

    LENGTHSCALE_BOUNDS = (0.02, 100.0)
    VARIANCE_BOUNDS = (1e-3, 1e2)
    NOISE_BOUNDS = (1e-6, 1.0)

    # ---- "standard" bounds (see standard_bounds for the reasons)
    RESIDUAL_FLOOR = 1e-2
    """Floor of the residual second moment ``R2`` (units of the observed cost variance): a
    prior is never trusted to better than a tenth of the observed cost spread."""
    VARIANCE_REL = (0.05, 20.0)
    NOISE_REL = (1e-4, 0.25)
    LENGTHSCALE_SPACING = 0.5
    LENGTHSCALE_MAX_PER_SQRT_D = 10.0
    STANDARD_PRIOR_BAND = np.inf
    """Prior clipping band of the standard setting (standardised units). Measured with
    scripts/surface_check.py (seeds 100-102, n 5/10/20): a band of 1 raised the held-out
    RMSE with the true prior (0.0 -> 1.0; 2.6 at n=5) and with J + 50 (11.7 -> 12.6) and
    changed nothing elsewhere, so the standard setting does not clip."""
    LOG_EPS_REL = 1e-3
    """``eps`` of the log warp relative to the mean observed cost."""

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
        bounds: str = "legacy",
        warp: str = "none",
        prior_band: float | None = None,
        prior_particles: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        if prior_particles is not None and (prior is None or warp != "none"):
            raise ValueError("prior_particles needs a prior (J_L) and warp='none'")
        if bounds not in ("legacy", "standard"):
            raise ValueError(f"bounds must be 'legacy' or 'standard'; got {bounds!r}")
        if warp not in ("none", "log"):
            raise ValueError(f"warp must be 'none' or 'log'; got {warp!r}")
        self.lengthscale_prior = lengthscale_prior
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.prior = prior
        self.prior_particles = prior_particles
        self.ard = ard
        self.restarts = int(restarts)
        self.max_iters = int(max_iters)
        self.bounds = bounds
        self.warp = warp
        if prior_band is None:
            prior_band = self.STANDARD_PRIOR_BAND if bounds == "standard" else np.inf
        self.prior_band = float(prior_band)
        self.gp: GPy.models.GPRegression | None = None
        self.offset = 0.0
        self.scale = 1.0
        self.eps = 0.0
        self.y_best = np.inf
        self.at_bounds: list[str] = []
        """Names of the hyperparameters the last fit ended at a bound of."""
        self.hyper_bounds: dict[str, tuple[float, float]] = {}
        self._band = (-np.inf, np.inf)
        self._params: np.ndarray | None = None

    # ------------------------------------------------------------------ units
    def to_unit(self, thetas: np.ndarray) -> np.ndarray:
        """``(B, d)`` policy parameters -> unit-cube coordinates."""
        return (np.asarray(thetas, float) - self.lower) / (self.upper - self.lower)

    def from_unit(self, U: np.ndarray) -> np.ndarray:
        """Unit-cube coordinates -> ``(B, d)`` policy parameters."""
        return self.lower + np.asarray(U, float) * (self.upper - self.lower)

    def _warp(self, J: np.ndarray) -> np.ndarray:
        if self.warp == "log":
            return np.log(np.maximum(J, 0.0) + self.eps)
        return J

    def _particles_unit(self, U: np.ndarray) -> np.ndarray:
        """The prior's particle costs at unit-cube inputs in standardised units: ``(B, P)``
        (the offset cancels in their covariance; the scale does not)."""
        return np.asarray(self.prior_particles(self.from_unit(U)), dtype=float) / self.scale

    def _prior_unit(self, U: np.ndarray) -> np.ndarray:
        if self.warp == "none" and not np.isfinite(self.prior_band):
            # The 0.1 expression, kept verbatim (bit-identical legacy numbers).
            return (np.asarray(self.prior(self.from_unit(U))) - self.offset) / self.scale
        J = np.asarray(self.prior(self.from_unit(U)), dtype=float)
        m = (self._warp(J) - self.offset) / self.scale
        return np.clip(m, *self._band)

    # ------------------------------------------------------------------ bounds
    def standard_bounds(
        self, U: np.ndarray, residual: np.ndarray
    ) -> dict[str, tuple[float, float]]:
        """Hyperparameter bounds of ``bounds="standard"`` for inputs ``U`` (unit cube) and
        the residual ``r = y - m(U)`` about the prior mean (standardised units).

        * ``R2 = max(mean(r**2), RESIDUAL_FLOOR)`` is the scale the zero-mean GP models: for
          a stationary GP ``E[r**2] = variance + noise``. For MF ``R2 = 1``; under a biased
          prior it can be many times 1, which the legacy bounds (fixed in units of ``y``)
          cannot reach, so the fit was trapped at them. The floor (0.01, a residual std of
          a tenth of the observed cost spread) keeps the bounds finite for a perfect prior.
        * signal variance in ``[0.05, 20] * R2``: ``mean(r**2)`` from ``n >= 3`` points is
          within a factor ~5 of the truth at 95% (chi-square), plus room for correlation;
          the lower bound keeps a posterior std of at least ``0.22 sqrt(R2)`` away from the
          data, so the surface never degenerates to "the prior plus noise" while residuals
          are large.
        * noise variance in ``[1e-4, 0.25] * V`` with ``V = max(var(r), RESIDUAL_FLOOR)``,
          the residual's variance about its own mean: white noise cannot explain a constant
          offset of the prior (that is signal at a long lengthscale), so a biased prior must
          not widen the noise range (measured: with ``R2`` here, a prior off by a constant
          1e4 got a noise floor above the observed cost spread). The floor (noise std 1% of
          the residual scale) keeps the GP from interpolating exactly (conditioning, contact
          jumps) while allowing near-deterministic costs. The real system is deterministic, so
          noise only stands for what a smooth kernel cannot follow (contact jumps); the cap
          (noise std at most half the residual scale) keeps the surface from explaining the
          residual as noise, "the prior plus noise" with an overconfident latent posterior
          (scripts/surface_check.py: with a cap of 1 the MF surface put 2 sd around 74% of
          held-out costs, with 0.25 around 90%, at the same error).
        * lengthscale (unit cube) in ``[0.5 * s, 10 sqrt(d)]`` with ``s`` the median
          nearest-neighbour distance of the data (never below the legacy 0.02; ``0.1
          sqrt(d)`` with one point): a lengthscale far below the spacing makes every point
          an isolated spike on the prior (the 0.05-0.09 collapse); at ``10 sqrt(d)`` the
          kernel is flat over the cube's diagonal ``sqrt(d)``, longer is indistinguishable.
        """
        d = U.shape[1]
        r2 = max(float(np.mean(residual**2)), self.RESIDUAL_FLOOR)
        v = max(float(np.var(residual)), self.RESIDUAL_FLOOR)
        if U.shape[0] >= 2:
            D = np.sqrt(((U[:, None, :] - U[None, :, :]) ** 2).sum(-1))
            np.fill_diagonal(D, np.inf)
            spacing = float(np.median(D.min(1)))
        else:
            spacing = 0.2 * np.sqrt(d)
        ell_hi = self.LENGTHSCALE_MAX_PER_SQRT_D * np.sqrt(d)
        ell_lo = max(self.LENGTHSCALE_SPACING * spacing, self.LENGTHSCALE_BOUNDS[0])
        ell_lo = min(ell_lo, ell_hi / 10)
        return {
            "variance": (self.VARIANCE_REL[0] * r2, self.VARIANCE_REL[1] * r2),
            "lengthscale": (ell_lo, ell_hi),
            "noise": (self.NOISE_REL[0] * v, self.NOISE_REL[1] * v),
        }

    # ------------------------------------------------------------------ fitting
    def fit(self, thetas: np.ndarray, costs: np.ndarray, rng: np.random.Generator) -> None:
        """Fit to D2 (Algorithm 1, line 7): ``thetas`` ``(N, d)``, ``costs`` ``(N,)``.

        Hyperparameters are MAP (ML-II with the lengthscale prior) from GPy's default start,
        the previous fit of this surface if refitted, and ``restarts`` random starts from
        ``rng``; the best value snapshot is kept. (The loop builds a new surface each
        iteration, for every method alike.)

        With ``warp="log"`` the GP sees ``z = log(J + eps)``, standardised, with prior mean
        ``log(J_L + eps)`` in the same units. ``eps = LOG_EPS_REL * mean(J)`` (a thousandth
        of the cost scale) only keeps ``log`` finite for a cost of exactly 0; a monotone warp
        keeps the ordering of improvements, so EI is computed in the warped space.

        With ``bounds="standard"`` a fit that ends with a hyperparameter at a bound is
        logged; if the best fit has *every* hyperparameter at a bound, the best fit with at
        least one interior hyperparameter is kept instead when one exists (logged either
        way).
        """
        thetas = np.atleast_2d(np.asarray(thetas, float))
        costs = np.asarray(costs, float).ravel()
        if thetas.shape[0] != costs.shape[0] or thetas.shape[0] == 0:
            raise ValueError("need one cost per theta and at least one observation")
        if not np.all(np.isfinite(costs)):
            raise ValueError("costs fed to the response surface must be finite")
        legacy = self.bounds == "legacy"
        if self.warp == "log":
            if np.any(costs < 0):
                raise ValueError("the log warp needs costs >= 0")
            cmean = float(costs.mean())
            self.eps = self.LOG_EPS_REL * cmean if cmean > 0 else 1e-12
            target = self._warp(costs)
        else:
            target = costs
        self.offset = float(target.mean())
        std = float(target.std())
        self.scale = std if std > 1e-12 else 1.0
        Y = ((target - self.offset) / self.scale)[:, None]
        self._band = (float(Y.min()) - self.prior_band, float(Y.max()) + self.prior_band)
        U = self.to_unit(thetas)
        d = U.shape[1]
        if legacy:
            hb = {
                "variance": self.VARIANCE_BOUNDS,
                "lengthscale": self.LENGTHSCALE_BOUNDS,
                "noise": self.NOISE_BOUNDS,
            }
        else:
            m_train = self._prior_unit(U) if self.prior is not None else np.zeros(len(Y))
            hb = self.standard_bounds(U, Y[:, 0] - np.ravel(m_train))
        self.hyper_bounds = hb
        r2 = 1.0 if legacy else hb["variance"][0] / self.VARIANCE_REL[0]
        v = 1.0 if legacy else hb["noise"][0] / self.NOISE_REL[0]
        ell0 = np.sqrt(d) if legacy else float(np.clip(np.sqrt(d), *hb["lengthscale"]))
        kern = GPy.kern.RBF(d, ARD=self.ard, lengthscale=ell0, variance=r2)
        if self.prior_particles is not None:  # the distribution prior: RBF + particle cov
            kern = GPy.kern.Add([kern, ParticleCovariance(self._particles_unit, d)])
        mf = FixedMean(self._prior_unit, d) if self.prior is not None else None
        noise0 = 1e-3 * v
        gp = GPy.models.GPRegression(U, Y, kern, noise_var=noise0, mean_function=mf)
        rbf = gp.kern if self.prior_particles is None else gp.kern.parts[0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self.lengthscale_prior:
                # Dimension-scaled log-normal prior (Hvarfner et al., 2024): with a handful of
                # observations in d dimensions ML-II alone drives the lengthscale to its lower
                # bound; the prior keeps the surface able to generalise. Set before the bounds
                # (GPy's set_prior would otherwise replace them with a positivity constraint).
                prior = GPy.priors.LogGaussian(np.sqrt(2.0) + 0.5 * np.log(d), np.sqrt(3.0))
                rbf.lengthscale.set_prior(prior, warning=False)
            rbf.lengthscale.constrain_bounded(*hb["lengthscale"], warning=False)
            rbf.variance.constrain_bounded(*hb["variance"], warning=False)
            gp.likelihood.variance.constrain_bounded(*hb["noise"], warning=False)
        n_ell = d if self.ard else 1
        starts = [gp.param_array.copy()]
        if self._params is not None and self._params.size == gp.param_array.size:
            starts.append(self._params)
        for _ in range(self.restarts):
            starts.append(
                np.concatenate(
                    [
                        [np.exp(rng.uniform(np.log(0.1), np.log(10.0))) * r2],
                        np.exp(rng.uniform(np.log(0.1), np.log(10.0), size=n_ell)),
                        [np.exp(rng.uniform(np.log(1e-5), np.log(1e-1))) * v],
                    ]
                )
            )
        best, best_ll = None, -np.inf
        interior, interior_ll = None, -np.inf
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
            if (
                not legacy
                and np.isfinite(ll)
                and ll > interior_ll
                and len(self._at_bounds(gp.param_array, n_ell)) < 3
            ):
                interior, interior_ll = gp.param_array.copy(), ll
        if best is None:
            raise RuntimeError("response-surface fit failed from every start")
        at = self._at_bounds(best, n_ell)
        if not legacy and len(at) == 3:
            if interior is not None:
                log.warning(
                    "response surface: the best fit (log posterior %.3f) has every "
                    "hyperparameter at a bound; kept the best interior fit (%.3f)",
                    best_ll,
                    interior_ll,
                )
                best = interior
                at = self._at_bounds(best, n_ell)
            else:
                log.warning(
                    "response surface: every hyperparameter at a bound (%s) and no start "
                    "ended inside; the fit is kept",
                    ", ".join(at),
                )
        if at:
            # Some at a bound is common and benign (the noise floor for deterministic costs,
            # a lengthscale at its ceiling); every one at a bound is warned about above.
            log.debug(
                "response surface (%d points): %s at a bound (%s)",
                len(Y),
                ", ".join(at),
                self._describe(best, n_ell),
            )
        gp[:] = best
        self.gp = gp
        self._params = best
        self.at_bounds = at
        self.y_best = float(Y.min())

    def _vectors(self, n_ell: int) -> tuple[np.ndarray, np.ndarray]:
        hb = self.hyper_bounds
        lo = np.r_[hb["variance"][0], np.full(n_ell, hb["lengthscale"][0]), hb["noise"][0]]
        hi = np.r_[hb["variance"][1], np.full(n_ell, hb["lengthscale"][1]), hb["noise"][1]]
        return lo, hi

    def _at_bounds(self, p: np.ndarray, n_ell: int) -> list[str]:
        """Names of the hyperparameters within 1% (in log) of a bound."""
        lo, hi = self._vectors(n_ell)
        p = np.asarray(p, float)
        hit = (np.abs(np.log(p / lo)) < 0.01) | (np.abs(np.log(hi / p)) < 0.01)
        names = []
        if hit[0]:
            names.append("variance")
        if hit[1:-1].any():
            names.append("lengthscale")
        if hit[-1]:
            names.append("noise")
        return names

    def _describe(self, p: np.ndarray, n_ell: int) -> str:
        p = np.asarray(p, float)
        hb = self.hyper_bounds
        ell = p[1:-1]
        return (
            f"variance {p[0]:.3g} in [{hb['variance'][0]:.3g}, {hb['variance'][1]:.3g}], "
            f"lengthscale {np.min(ell):.3g}-{np.max(ell):.3g} in "
            f"[{hb['lengthscale'][0]:.3g}, {hb['lengthscale'][1]:.3g}], "
            f"noise {p[-1]:.3g} in [{hb['noise'][0]:.3g}, {hb['noise'][1]:.3g}]"
        )

    def _inside_bounds(self, p: np.ndarray, n_ell: int) -> np.ndarray:
        lo, hi = self._vectors(n_ell)
        return np.clip(np.asarray(p, float), lo * 1.0001, hi * 0.9999)

    # --------------------------------------------------------------- prediction
    def predict_unit(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and std of the latent (warped) cost in standardised units: ``(B,)``
        each. This is the space the acquisition works in, with :attr:`y_best`."""
        if self.gp is None:
            raise RuntimeError("ResponseSurface.predict called before fit")
        mu, var = self.gp.predict_noiseless(np.atleast_2d(U))
        return mu[:, 0], np.sqrt(np.maximum(var[:, 0], 1e-18))

    def prior_error(self, theta: np.ndarray, cost: float) -> float:
        """The prior's error at a newly observed policy in the units the surface expects
        it: ``|y - m(u)| / sqrt(variance + noise [+ k_particles(u, u)])``, with ``y`` the
        observed ``cost`` and ``m`` the prior mean (``J_L``) in the surface's standardised,
        warped units, and the surface's fitted signal and noise variance (the RBF part of
        its kernel models exactly ``y - m``; the distribution prior adds the model's own
        variance of the cost at ``u``). About 1 where the prior errs as it did on the data
        the surface was fitted to, e.g. by a constant offset the surface has learnt; large
        where the model is newly wrong (it has not seen where the search went).

        MBMF's automatic refit rule (``Config.refit="auto"``, beyond the paper) refits the
        dynamics model when it exceeds ``Config.refit_z``. A diverged run (``cost`` not
        finite) counts as infinitely wrong.
        """
        if self.gp is None or self.prior is None:
            raise RuntimeError("prior_error needs a fitted surface with a prior")
        if not np.isfinite(cost):
            return float("inf")
        U = self.to_unit(np.atleast_2d(theta))
        m = float(np.ravel(self._prior_unit(U))[0])
        y = (self._warp(np.asarray([cost], float))[0] - self.offset) / self.scale
        rbf = self.gp.kern if self.prior_particles is None else self.gp.kern.parts[0]
        expected = float(rbf.variance[0]) + float(self.gp.likelihood.variance[0])
        if self.prior_particles is not None:
            expected += float(self.gp.kern.parts[1].Kdiag(U)[0])
        return float(abs(y - m) / np.sqrt(expected))

    def predict(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and std of ``J(theta)`` in cost units: ``(B, d) -> (B,), (B,)``.

        With the log warp the posterior of ``log(J + eps)`` is Gaussian with mean ``m`` and
        std ``s``; returned are its median ``exp(m) - eps`` (clipped at 0; the log-normal
        mean ``exp(m + s**2/2)`` is dominated by the tail when ``s`` is large) and the half
        width of its central 68% interval, ``exp(m) sinh(s)`` (``~ exp(m) s`` for small
        ``s``, the delta method).
        """
        mu, sd = self.predict_unit(self.to_unit(thetas))
        if self.warp == "log":
            m = self.offset + self.scale * mu
            s = self.scale * sd
            return np.maximum(np.exp(m) - self.eps, 0.0), np.exp(m) * np.sinh(s)
        return self.offset + self.scale * mu, self.scale * sd
