"""GP dynamics model: one GPy GP per state dimension (Section 6.2 of the paper).

Each GP maps the normalised input ``z = (s_k, a_k)`` to the normalised state change
``(s_{k+1} - s_k)_i`` with a squared-exponential ARD kernel; hyperparameters maximise the
log marginal likelihood (ML-II) with restarts that keep the best snapshot.

Prediction is done by :class:`GPPredictor`, a plain-numpy copy of the fitted posterior that
evaluates all GPs for a whole batch of inputs with BLAS-3 operations (one GEMM for the
squared distances and one GEMM ``k(Z, X) @ [L^{-T} | alpha]`` that yields the mean and
the variance together). It reproduces ``GPy.core.GP.predict`` (mean and variance including the
likelihood noise) to round-off; ``tests/test_gp_dynamics.py`` checks this.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import GPy
import numpy as np
from scipy.linalg import solve_triangular

from mbmf.models.base import FitInfo
from mbmf.models.kernels import check_kernels, exp_inplace
from mbmf.types import Transitions

if TYPE_CHECKING:
    from mbmf.config import Config

__all__ = ["GPDynamics", "GPPredictor", "PREDICT_STAGES", "TINY_KERNEL", "farthest_point_subset"]

log = logging.getLogger(__name__)

# Bounds in normalised units (inputs z-scored, outputs standardised): the 0.1 bounds,
# kept by ``refit="warm"`` (the stored trials' behaviour).
_LENGTHSCALE_BOUNDS = (1e-2, 1e3)
_VARIANCE_BOUNDS = (1e-4, 1e2)
_NOISE_BOUNDS = (1e-6, 1.0)

# The bounds of ``refit="best"`` (same units). The targets have unit variance; measured on
# the point mass (design seed 101, 12 rollouts, 100 inducing inputs), the VFE bound keeps
# rising with the signal variance's ceiling (10, 20, 100, 1e4: bound 385, 427, 498, 545)
# while the held-out one-step error rises with it (nRMSE 0.66, 0.71, 0.94, 1.86): large
# amplitudes fit contact jumps, so the ceiling is 10 (it binds, logged; linear trends are
# the linear mean's job). A noise floor of 1e-6 lets an exact GP interpolate contact jumps
# (its likelihood then explodes on the next data): here it is 1e-4 of the targets' variance
# (a 1% noise sd); the fitted noise was 3e-3 to 0.14. A lengthscale below 0.05 (z-scored
# inputs) makes neighbouring training inputs independent, i.e. it fits noise.
_BEST_LENGTHSCALE_BOUNDS = (5e-2, 1e3)
_BEST_VARIANCE_BOUNDS = (1e-4, 10.0)
_BEST_NOISE_BOUNDS = (1e-4, 10.0)

_LEGACY_BOUNDS = (_VARIANCE_BOUNDS, _LENGTHSCALE_BOUNDS, _NOISE_BOUNDS)
_BEST_BOUNDS = (_BEST_VARIANCE_BOUNDS, _BEST_LENGTHSCALE_BOUNDS, _BEST_NOISE_BOUNDS)
"""``(signal variance, lengthscale, noise)`` bounds of ``refit="warm"`` and ``"best"``."""

STOP_RULES: dict[str, tuple[int, float]] = {
    "budget": (0, 0.0),
    "progress": (10, 1e-4),
}
"""When an L-BFGS-B run of the numpy dynamics fit stops besides its iteration budget
(``GPDynamics(stop=...)``, ``Config.gp_stop``): ``(window, gain)``, stop once the bound has
risen by less than ``gain`` per training point over the last ``window`` iterations
(:func:`mbmf.models.vfe.fit_vfe`). ``"budget"`` (no such stop) is the 0.2 behaviour."""

_AT_BOUND = 1e-2
"""A hyperparameter within this relative distance (in log) of a bound is "at" it (logged)."""

_RIDGE = 1e-6
"""Ridge penalty per training point of the linear prior mean (``mean="linear"``) on the
weights of the z-scored inputs (not the bias): conditioning only (a constant input is a zero
column), far below the data's own weight."""

TINY_KERNEL = 1e-290
"""Kernel values below this are set to zero before the GEMMs of :meth:`GPPredictor.predict`.

Particles far from every training input have kernel values that underflow into the
subnormal range, and subnormal operands slow a GEMM down many times over. A zeroed term
``k w`` is below ``1e-290 |w|`` (``|w|`` at most about 1e6 for these posteriors), so a GP's
mean changes at most in bits below about ``1e-265`` and its variance (at least the noise)
not at all; a prediction of :class:`GPDynamics` changes only if a next-state component is
itself that small. Stored trials re-run bit-identically (``tests/test_stored_results.py``)."""

PREDICT_STAGES = ("inputs", "log-kernel GEMM", "flush", "exp", "GEMM", "row sums", "assemble")
"""The stages of :meth:`GPPredictor.predict`, as ``mbmf.bench`` times them (``flush`` only
where some kernel values are tiny)."""

_LOG_FLOOR = -700.0
"""Log-kernel values are raised to this before the exp where some are below
``log(TINY_KERNEL)``: ``exp(-700)`` is a normal number below :data:`TINY_KERNEL` (zeroed
after the exp), whereas numpy's exp of arguments whose result underflows takes a slow path
many times slower than its vectorised one."""


def farthest_point_subset(Z: np.ndarray, m: int, keep_last: int = 0) -> np.ndarray:
    """Indices of ``m`` rows of ``Z`` chosen greedily to cover the data (k-centre).

    The last ``keep_last`` rows (the newest data) are always kept; the rest are added one
    at a time, each the point farthest from those already chosen. Deterministic.

    Args:
        Z: ``(N, D)`` inputs (already normalised).
        m: subset size, ``m <= N``.
        keep_last: how many of the newest rows to force into the subset.

    Returns:
        Sorted integer indices, shape ``(m,)``.
    """
    N = Z.shape[0]
    if m >= N:
        return np.arange(N)
    keep_last = min(keep_last, m)
    chosen = list(range(N - keep_last, N)) if keep_last else [0]
    d2 = np.min(((Z[:, None, :] - Z[None, chosen, :]) ** 2).sum(-1), axis=1)
    d2[chosen] = -1.0
    while len(chosen) < m:
        j = int(np.argmax(d2))
        chosen.append(j)
        d2 = np.minimum(d2, ((Z - Z[j]) ** 2).sum(-1))
        d2[chosen] = -1.0
    return np.sort(np.asarray(chosen))


@dataclass(frozen=True)
class GPPredictor:
    """Fitted posterior of ``n_out`` independent SE-ARD GPs sharing their inputs.

    Shapes: ``N`` training inputs of dimension ``D``; ``n_out`` outputs.
    """

    X: np.ndarray
    """``(n_out, N, D)`` training inputs divided by each GP's lengthscales."""
    Xsq: np.ndarray
    """``(n_out, N)`` squared norms of the rows of :attr:`X`."""
    W: np.ndarray
    """``(n_out, N, N + 1)``: ``[L^{-T} | alpha]`` with ``L`` the Cholesky factor of
    ``K_y = K + (noise + jitter) I`` and ``alpha = K_y^{-1} y`` (GPy's ``woodbury_chol``
    and ``woodbury_vector``)."""
    lengthscale: np.ndarray
    """``(n_out, D)``."""
    variance: np.ndarray
    """``(n_out,)`` signal variances."""
    noise: np.ndarray
    """``(n_out,)`` likelihood noise variances."""
    quadratic: bool = False
    """``W[:, :, :N]`` holds a symmetric ``A`` with ``var = k** - k A k^T`` (sparse GPs)
    instead of ``L^{-T}`` with ``var = k** - |k L^{-T}|^2`` (exact GPs)."""
    kernels: str = "numpy"
    """How :meth:`predict` evaluates the kernel's exp (:data:`mbmf.models.kernels.KERNELS`;
    ``Config.gp_kernels``)."""

    @classmethod
    def from_gpy(cls, models: list[GPy.core.GP], kernels: str = "numpy") -> GPPredictor:
        """Copy the posteriors of fitted GPy models (one per output, same inputs).

        Exact GPs store ``L^{-T}`` (stable square form of the variance); sparse GPs store
        GPy's ``woodbury_inv`` on the inducing inputs (quadratic form, as GPy computes it).
        """
        parts, quadratic = [], False
        for gp in models:
            ell = np.asarray(gp.kern.lengthscale, dtype=float) * np.ones(gp.X.shape[1])
            alpha = np.asarray(gp.posterior.woodbury_vector)[:, 0]
            if isinstance(gp, GPy.core.SparseGP):
                quadratic = True
                X = np.asarray(gp.Z) / ell
                M = np.asarray(gp.posterior.woodbury_inv)
            else:
                L = np.asarray(gp.posterior.woodbury_chol)
                M = solve_triangular(L, np.eye(L.shape[0]), lower=True).T
                X = np.asarray(gp.X) / ell
            variance = float(gp.kern.variance.values[0])
            parts.append((X, M, alpha, ell, variance, float(gp.likelihood.variance.values[0])))
        return cls._stack(parts, quadratic, kernels)

    @classmethod
    def from_vfe(
        cls,
        hyps: list[np.ndarray],
        X: np.ndarray,
        Y: np.ndarray,
        Z: np.ndarray,
        kernels: str = "numpy",
    ) -> GPPredictor:
        """The posteriors of sparse (VFE) GPs computed in numpy, one per column of ``Y``.

        Args:
            hyps: per output, ``[signal variance, lengthscales (D), noise]``.
            X: ``(N, D)`` training inputs; Y: ``(N, n_out)`` targets; Z: ``(M, D)``
                inducing inputs shared by every output.
            kernels: how the posterior's kernel matrices and the predictions' exp are
                computed (:data:`mbmf.models.kernels.KERNELS`).

        The same predictor as :meth:`from_gpy` of GPy ``SparseGPRegression`` models with
        these hyperparameters, up to round-off (``tests/test_vfe.py``).
        """
        from mbmf.models.vfe import vfe_posterior

        D = X.shape[1]
        parts = []
        for i, h in enumerate(hyps):
            ell = np.asarray(h[1 : 1 + D], dtype=float)
            A, alpha = vfe_posterior(h, X, Y[:, i], Z, kernels)
            parts.append((Z / ell, A, alpha, ell, float(h[0]), float(h[1 + D])))
        return cls._stack(parts, True, kernels)

    @classmethod
    def _stack(cls, parts: list[tuple], quadratic: bool, kernels: str = "numpy") -> GPPredictor:
        """A predictor from one ``(X / lengthscales, M, alpha, lengthscales, signal variance,
        noise)`` per output, ``M`` being ``L^{-T}`` (exact) or ``A`` (sparse, ``quadratic``)."""
        Xs, Ms, alphas, ells, variances, noises = zip(*parts, strict=True)
        return cls(
            np.stack(Xs),
            np.stack([(x**2).sum(1) for x in Xs]),
            np.stack(
                [np.concatenate([m, a[:, None]], axis=1) for m, a in zip(Ms, alphas, strict=True)]
            ),
            np.stack(ells),
            np.array(variances),
            np.array(noises),
            quadratic,
            kernels,
        )

    def __post_init__(self) -> None:
        ones = np.ones(self.Xsq.shape + (1,))
        logk0 = (np.log(self.variance)[:, None] - 0.5 * self.Xsq)[..., None]
        object.__setattr__(self, "Xaug", np.concatenate([self.X, logk0, ones], axis=-1))
        # log k(z, x) >= log s2 - (|z| + max|x|)^2 / 2, so a row can hold a kernel value
        # below TINY_KERNEL only if |z| > sqrt(2 (log s2 - log TINY_KERNEL)) - max|x|;
        # stored as the bound on -|z|^2 / 2 that predict compares with (+inf: any row).
        reach = np.sqrt(2.0 * np.maximum(np.log(self.variance) - np.log(TINY_KERNEL), 0.0))
        zmax = reach - np.sqrt(self.Xsq.max(1))
        object.__setattr__(self, "far", np.where(zmax > 0, -0.5 * zmax**2, np.inf))

    @property
    def n_out(self) -> int:
        return int(self.X.shape[0])

    def predict(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean and variance (with likelihood noise) of every GP.

        Args:
            Z: ``(B, D)`` inputs in the units the GPs were trained in.

        Returns:
            ``(mean, var)``, each ``(B, n_out)``.
        """
        Zaug = self.inputs(Z)
        Kx = self.log_kernel(Zaug)
        far = self.far_blocks(Zaug)
        for i in range(self.n_out):
            # Rows far from every training input hold log-kernel values that underflow,
            # where exp and the GEMM run many times slower. If any row of the block may,
            # the GP's whole block is raised to _LOG_FLOOR before the exp and every value
            # below TINY_KERNEL set to zero after it.
            floor, tiny = (_LOG_FLOOR, TINY_KERNEL) if far[i] else (-np.inf, 0.0)
            exp_inplace(Kx[i], self.kernels, floor, tiny)  # "native": the three in one pass
        G = self.project(Kx)
        return self.assemble(G, self.quadratic_form(Kx, G))

    # The stages of predict (PREDICT_STAGES), one method each: mbmf.bench times them.
    def inputs(self, Z: np.ndarray) -> np.ndarray:
        """``(n_out, B, D + 2)``: each GP's ``[z / lengthscales, 1, -|z / lengthscales|^2 / 2]``.

        log k(z, x) = log s2 - |z|^2/2 - |x|^2/2 + z.x with z, x divided by the
        lengthscales: one GEMM per GP against ``[x, log s2 - |x|^2/2, 1]`` gives it, then one
        exp. Every GP at once (stacked arrays; the same operations per GP as one GP alone).
        """
        n, B = self.X.shape[0], Z.shape[0]
        Zaug = np.empty((n, B, Z.shape[1] + 2))
        Zi = Zaug[:, :, :-2]
        np.divide(Z[None, :, :], self.lengthscale[:, None, :], out=Zi)
        Zaug[:, :, -2] = 1.0
        Zaug[:, :, -1] = -0.5 * np.einsum("ibd,ibd->ib", Zi, Zi)
        return Zaug

    def log_kernel(self, Zaug: np.ndarray) -> np.ndarray:
        """``(n_out, B, N)`` log-kernel values of the inputs (:meth:`inputs`) against the
        training inputs."""
        return Zaug @ np.swapaxes(self.Xaug, 1, 2)

    def far_blocks(self, Zaug: np.ndarray) -> np.ndarray:
        """``(n_out,)`` bool: whether some row of each GP's block may hold a kernel value
        below :data:`TINY_KERNEL` (so :meth:`predict` floors and zeroes that block)."""
        return np.any(Zaug[:, :, -1] < self.far[:, None], axis=1)

    def may_underflow(self, Zaug: np.ndarray, i: int) -> bool:
        """:meth:`far_blocks` of GP ``i`` alone."""
        return bool(np.any(Zaug[i, :, -1] < self.far[i]))

    def project(self, Kx: np.ndarray) -> np.ndarray:
        """``(n_out, B, N + 1)``: the kernel values (after the exp) times :attr:`W`."""
        return Kx @ self.W

    def quadratic_form(self, Kx: np.ndarray, G: np.ndarray) -> np.ndarray:
        """``(n_out, B)``: ``k A k^T`` (sparse) or ``|k L^{-T}|^2`` (exact).

        var = k(z, z) - |L^{-1} k|^2 (+ noise for the predictive). This is the stable form;
        GPy computes k K_y^{-1} k^T, which agrees up to round-off of order
        1e-16 * cond(K_y) * variance (visible only where var is near the noise floor).
        """
        N = self.X.shape[1]
        return np.einsum("ibj,ibj->ib", G[:, :, :N], Kx if self.quadratic else G[:, :, :N])

    def assemble(self, G: np.ndarray, quad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mean, var)``, each ``(B, n_out)`` in C order (callers reshape them per
        particle); the latent variance clipped as GPy does (at 1e-15), then the noise."""
        N = self.X.shape[1]
        mean = np.ascontiguousarray(G[:, :, N].T)
        var = np.ascontiguousarray(np.maximum(self.variance[:, None] - quad, 1e-15).T)
        var += self.noise
        return mean, var


def floor_log_kernel(K: np.ndarray) -> None:
    """Raise log-kernel values to ``_LOG_FLOOR`` in place (before the exp)."""
    np.maximum(K, _LOG_FLOOR, out=K)


def zero_tiny(K: np.ndarray) -> None:
    """Set kernel values below :data:`TINY_KERNEL` to zero in place (after the exp)."""
    K[K < TINY_KERNEL] = 0.0


class GPDynamics:
    """One GP per state dimension predicting the state change (the paper's ``f_L``).

    Args:
        max_points: the training set is bounded by a farthest-point subset of this size
            (the newest ``max_points // 4`` transitions always kept) once D1 grows beyond it,
            which keeps both the ML-II fit and prediction cost bounded.
        restarts: random restarts of the first fit (besides GPy's default start).
        refit_restarts: random restarts of later fits, which warm-start from the previous
            hyperparameters.
        max_iters: optimiser iterations per restart of the first fit.
        refit_max_iters: optimiser iterations of later (warm-started) fits.
        inducing: if given, each GP is a sparse variational GP (VFE; Titsias, 2009) with
            this many inducing inputs, fixed at a farthest-point subset of the training
            inputs; fit and prediction then cost ``O(N M^2)`` and ``O(M^2)`` per point
            instead of ``O(N^3)`` and ``O(N^2)``.
        fit_backend: ``"gpy"`` (GPy's optimiser) or ``"numpy"``: the sparse GPs' bound is
            maximised by :func:`mbmf.models.vfe.fit_vfe` (the same bound, bounds, starts,
            parametrisation and L-BFGS-B limits as GPy's) and the posterior computed by
            :func:`mbmf.models.vfe.vfe_posterior`, without building GPy models (they are
            built on demand for :attr:`models` and :meth:`predict_gpy`); exact GPs always
            use GPy. Fits differ in round-off and optimiser path, so results differ from
            ``"gpy"`` (the paper preset's setting; ``Config.gp_fit``).
        refit: ``"warm"`` (the 0.1 behaviour): later fits start only from the previous
            hyperparameters (plus ``refit_restarts`` random starts) with ``refit_max_iters``
            iterations, within the 0.1 bounds. ``"best"``: every fit optimises GPy's default
            start, the previous hyperparameters (if any) and ``restarts`` random starts, each
            with ``max_iters`` iterations, within bounds that do not trap the optimiser
            (:data:`_BEST_BOUNDS`), and keeps the start whose optimum has the highest
            log marginal likelihood (compared here, not by GPy's ``optimize_restarts``):
            never worse than a fresh fit with the same starts. A hyperparameter ending at a
            bound is logged as a warning (``"warm"``: at debug level).
        mean: the GPs' prior mean: ``"zero"`` (0.1) or ``"linear"``: a least-squares linear
            map (:data:`_RIDGE`) from the normalised ``(s, a)`` plus a bias to the normalised
            state change, fitted on all transitions at each fit; the GPs are fitted to what it
            leaves (their hyperparameters and likelihood are those of the residual GPs) and
            every prediction adds it back.
        stop: the numpy sparse fit's stop besides the iteration budget, a rule of
            :data:`STOP_RULES` (``"budget"``: none, the 0.2 behaviour; ``"progress"``).
        screen: numpy sparse fit: if positive, every start runs this many iterations and
            only the best continues to the full budget (0: every start runs it all).
        kernels: how the numpy sparse fit's bound and posterior and every prediction evaluate
            the kernel (:data:`mbmf.models.kernels.KERNELS`): ``"numpy"`` (the default) or
            ``"native"`` (the compiled, vectorised exp of :mod:`mbmf._native`; other round-off).
        restart_growth: ``refit="best"``: a refit optimises all its starts (GPy's default,
            the previous hyperparameters, ``restarts`` random ones) only once the transitions
            it is given have grown by this fraction since the last such fit (e.g. ``0.25``);
            the refits between start from the previous hyperparameters alone (the same
            budget, bounds and stop). ``0`` (the 0.2 behaviour): every refit optimises all
            starts. The first fit and the first after :meth:`warm_start` always do.
    """

    def __init__(
        self,
        max_points: int = 300,
        restarts: int = 2,
        refit_restarts: int = 0,
        max_iters: int = 200,
        inducing: int | None = None,
        refit_max_iters: int = 50,
        fit_backend: str = "gpy",
        refit: str = "warm",
        mean: str = "zero",
        stop: str = "budget",
        screen: int = 0,
        restart_growth: float = 0.0,
        kernels: str = "numpy",
    ) -> None:
        check_kernels(kernels)
        self.kernels = kernels
        if stop not in STOP_RULES:
            raise ValueError(f"stop must be one of {', '.join(STOP_RULES)}, got {stop!r}")
        if screen < 0:
            raise ValueError(f"screen must be at least 0, got {screen}")
        self.stop, self.screen = stop, int(screen)
        if not (np.isfinite(restart_growth) and restart_growth >= 0):
            raise ValueError(f"restart_growth must be at least 0, got {restart_growth}")
        self.restart_growth = float(restart_growth)
        self._n_restarted: int | None = None  # transitions at the last all-starts fit
        self._warned: set[tuple[int, int, str]] = set()  # (output, hyperparameter, bound)
        if fit_backend not in ("gpy", "numpy"):
            raise ValueError(f"fit_backend must be 'gpy' or 'numpy', got {fit_backend!r}")
        if refit not in ("warm", "best"):
            raise ValueError(f"refit must be 'warm' or 'best', got {refit!r}")
        if mean not in ("zero", "linear"):
            raise ValueError(f"mean must be 'zero' or 'linear', got {mean!r}")
        self.refit, self.mean = refit, mean
        self.bounds = _BEST_BOUNDS if refit == "best" else _LEGACY_BOUNDS
        self.linear: np.ndarray | None = None
        """``mean="linear"``: ``(D + 1, n_state)`` weights (the last row the bias) of the
        prior mean in normalised units, ``[z, 1] @ linear``; ``None`` for a zero mean."""
        self.fit_backend = fit_backend
        if max_points < 2:
            raise ValueError(f"max_points must be at least 2, got {max_points}")
        if inducing is not None and inducing < 2:
            raise ValueError(f"inducing must be at least 2, got {inducing}")
        self.inducing = None if inducing is None else int(inducing)
        self.max_points = int(max_points)
        self.restarts = int(restarts)
        self.refit_restarts = int(refit_restarts)
        self.max_iters = int(max_iters)
        self.refit_max_iters = int(refit_max_iters)
        self._params: list[np.ndarray] | None = None  # last good hyperparameters per GP
        self.predictor: GPPredictor | None = None
        self._models: list[GPy.core.GP] = []
        self._train: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # numpy fit
        self.z_mean = self.z_std = self.y_mean = self.y_std = None
        self.n_state = 0

    @classmethod
    def from_config(cls, cfg: Config) -> GPDynamics:
        """The trials' dynamics model for ``cfg`` (the ``"gp"`` model,
        :func:`mbmf.models.make_model`): one GP per state dimension (Section 6.2) with the
        configuration's data bound, restarts, inducing inputs, fit, refit starts
        (``gp_refit``), prior mean (``gp_mean``) and the fit's stop and screening of starts
        (``gp_stop``, ``gp_screen``, ``gp_restart_growth``) and its kernels (``gp_kernels``);
        a subclass builds itself."""
        return cls(
            max_points=cfg.gp_max_points,
            restarts=cfg.gp_restarts,
            inducing=cfg.gp_inducing or None,
            fit_backend=cfg.gp_fit,
            refit=cfg.gp_refit,
            mean=cfg.gp_mean,
            stop=cfg.gp_stop,
            screen=cfg.gp_screen,
            restart_growth=cfg.gp_restart_growth / 100.0,
            kernels=cfg.gp_kernels,
        )

    # ------------------------------------------------------------------ fitting
    def fit(self, data: Transitions, rng: np.random.Generator) -> FitInfo:
        """ML-II fit of one GP per state dimension on ``data`` (Algorithm 1, line 4).

        A fit that raises or returns a non-finite likelihood falls back to the previous
        hyperparameters (logged); if there are none, the error propagates.
        """
        S, A, S1 = data.states, data.actions, data.next_states
        if not (np.all(np.isfinite(S)) and np.all(np.isfinite(A)) and np.all(np.isfinite(S1))):
            raise ValueError("transitions contain NaN or infinity")
        Z = np.concatenate([S, A], axis=1)
        dY = S1 - S
        self.n_state = S.shape[1]
        # Normalisation is frozen at each fit and used by the predictor.
        self.z_mean, self.z_std = Z.mean(0), _safe_std(Z)
        self.y_mean, self.y_std = dY.mean(0), _safe_std(dY)
        Zn = (Z - self.z_mean) / self.z_std
        Yn = (dY - self.y_mean) / self.y_std
        if self.mean == "linear":
            self.linear = _least_squares(Zn, Yn)
            Yn = Yn - self._linear_part(Zn)
        idx = farthest_point_subset(Zn, self.max_points, keep_last=self.max_points // 4)
        Zn, Yn = Zn[idx], Yn[idx]

        first = self._params is None
        best_mode = self.refit == "best"
        if first or not best_mode:
            n_restarts = self.restarts if first else self.refit_restarts
            iters = self.max_iters if first else self.refit_max_iters
        elif self._restart_due(len(S)):
            n_restarts, iters = self.restarts, self.max_iters
        else:
            # A "best" refit between all-starts fits: the previous hyperparameters alone.
            best_mode, n_restarts, iters = False, 0, self.max_iters
        if first or best_mode:
            self._n_restarted = len(S)
        return self._fit_starts(Zn, Yn, idx, first, best_mode, n_restarts, iters, rng)

    def _restart_due(self, n: int) -> bool:
        """Whether a ``"best"`` refit on ``n`` transitions optimises all its starts
        (``restart_growth``)."""
        if self.restart_growth <= 0 or self._n_restarted is None:
            return True
        return n >= (1.0 + self.restart_growth) * self._n_restarted

    def _fit_starts(
        self,
        Zn: np.ndarray,
        Yn: np.ndarray,
        idx: np.ndarray,
        first: bool,
        best_mode: bool,
        n_restarts: int,
        iters: int,
        rng: np.random.Generator,
    ) -> FitInfo:
        """The fit of :meth:`fit` on the normalised, subset data, ``iters`` iterations per
        start: ``best_mode`` optimises GPy's default, the previous and ``n_restarts`` random
        starts; otherwise the previous hyperparameters (on a first fit GPy's default) and
        ``n_restarts`` random ones."""
        if self.fit_backend == "numpy" and self.inducing is not None and self.inducing < len(idx):
            return self._fit_vfe_numpy(Zn, Yn, first, n_restarts, iters, rng, best_mode)
        models, params, total_ll, fell_back = [], [], 0.0, False
        for i in range(self.n_state):
            gp = _make_gp(Zn, Yn[:, i : i + 1], self.inducing, self.bounds)
            # "best": GPy's default start first, then the previous hyperparameters.
            start = None if first or best_mode else self._params[i]
            also = [self._params[i]] if best_mode and not first else []
            try:
                best = _optimise_with_restarts(
                    gp, start, n_restarts, iters, rng, also=also, bounds=self.bounds
                )
            except (np.linalg.LinAlgError, ValueError, FloatingPointError) as err:
                best = None
                log.warning("GP fit of output %d failed (%s)", i, err)
            if best is None:
                if first:
                    raise RuntimeError(f"GP dynamics fit of output {i} failed on first fit")
                log.warning("GP output %d: keeping the previous hyperparameters", i)
                _set_hyp(gp, self._params[i])
                fell_back = True
            else:
                _set_hyp(gp, best)
            models.append(gp)
            params.append(_get_hyp(gp))
            total_ll += float(np.asarray(gp.log_likelihood()).ravel()[0])
            self._log_at_bounds(i, params[-1])
        self._models, self._train = models, None
        self._params = params
        self.predictor = GPPredictor.from_gpy(models, self.kernels)
        return FitInfo(n_points=len(idx), log_likelihood=total_ll, fell_back=fell_back)

    def _fit_vfe_numpy(
        self,
        X: np.ndarray,
        Y: np.ndarray,
        first: bool,
        n_restarts: int,
        iters: int,
        rng: np.random.Generator,
        best_mode: bool,
    ) -> FitInfo:
        """``fit_backend="numpy"`` for sparse GPs: the same starts, restarts, bounds and
        fallback as the GPy path, the bound maximised and the posterior computed in numpy."""
        D = X.shape[1]
        Z = X[farthest_point_subset(X, self.inducing)].copy()
        default = np.array([1.0, *np.ones(D), 1e-2])  # GPy's initial values (_make_gp)
        params, total_ll, fell_back = [], 0.0, False
        for i in range(self.n_state):
            start = default if first or best_mode else self._params[i]
            also = [self._params[i]] if best_mode and not first else []
            try:
                best, ll = _optimise_numpy(
                    X,
                    Y[:, i],
                    Z,
                    start,
                    n_restarts,
                    iters,
                    rng,
                    also=also,
                    bounds=self.bounds,
                    stop=self.stop,
                    screen=self.screen,
                    kernels=self.kernels,
                )
            except (np.linalg.LinAlgError, ValueError, FloatingPointError) as err:
                best = None
                log.warning("GP fit of output %d failed (%s)", i, err)
            if best is None:
                if first:
                    raise RuntimeError(f"GP dynamics fit of output {i} failed on first fit")
                log.warning("GP output %d: keeping the previous hyperparameters", i)
                from mbmf.models.vfe import vfe_bound

                best, fell_back = self._params[i], True
                try:
                    ll = vfe_bound(np.log(best), X, Y[:, i], Z, self.kernels)[0]
                except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                    ll = float("nan")  # reported only; the predictor below needs no bound
            params.append(np.array(best, dtype=float))
            total_ll += float(ll)
            self._log_at_bounds(i, params[-1])
        self._models, self._train = [], (X, Y, Z)
        self._params = params
        self.predictor = GPPredictor.from_vfe(params, X, Y, Z, self.kernels)
        return FitInfo(n_points=len(X), log_likelihood=total_ll, fell_back=fell_back)

    def __setstate__(self, state: dict) -> None:
        # A model pickled before an attribute existed (an ask/tell study file) behaves as
        # models did then.
        state.setdefault("stop", "budget")
        state.setdefault("screen", 0)
        state.setdefault("restart_growth", 0.0)
        state.setdefault("_n_restarted", None)
        state.setdefault("_warned", set())
        state.setdefault("kernels", "numpy")
        self.__dict__.update(state)

    @property
    def hyperparameters(self) -> list[np.ndarray] | None:
        """The fitted hyperparameters per output GP, ``[signal variance, lengthscales (D),
        noise]`` each (copies; ``None`` before the first fit): where the next fit
        warm-starts from."""
        return None if self._params is None else [p.copy() for p in self._params]

    def warm_start(self, hyperparameters: list[np.ndarray]) -> None:
        """Make the next fit a refit that starts from ``hyperparameters`` (one
        ``[signal variance, lengthscales (D), noise]`` per output GP, e.g. another model's
        :attr:`hyperparameters`), as if this model had fitted them."""
        params = [np.array(h, dtype=float) for h in hyperparameters]
        if not params or any(p.ndim != 1 or p.size != params[0].size for p in params):
            raise ValueError("hyperparameters must be one equal-length vector per output GP")
        self._params = params
        self._n_restarted = None  # the next refit optimises all its starts

    def _log_at_bounds(self, i: int, h: np.ndarray) -> None:
        """Log the hyperparameters of output ``i`` that ended at a bound: a warning under
        ``refit="best"``, whose bounds should not hold an optimum, except a lengthscale at
        its upper bound (ARD switching an irrelevant input off, not a trap); debug level
        otherwise and under ``"warm"`` (whose 0.1 bounds often hold one). A model warns
        once per output, hyperparameter and bound: the same one at the same bound in a later
        refit of the trial is logged at debug level (a trial refits 20-25 times)."""
        D = h.size - 2
        (vlo, vhi), (llo, lhi), (nlo, nhi) = self.bounds
        names = ["signal variance", *[f"lengthscale {d}" for d in range(D)], "noise"]
        lo = np.array([vlo, *[llo] * D, nlo])
        hi = np.array([vhi, *[lhi] * D, nhi])
        with np.errstate(divide="ignore", invalid="ignore"):
            at_lo, at_hi = np.log(h / lo) < _AT_BOUND, np.log(hi / h) < _AT_BOUND
        warn, quiet = [], []
        for j, (name, v) in enumerate(zip(names, h, strict=True)):
            if at_lo[j] or at_hi[j]:
                side, b = ("lower", lo[j]) if at_lo[j] else ("upper", hi[j])
                benign = at_hi[j] and 1 <= j <= D
                seen = (i, j, side) in self._warned
                if not benign and not seen and self.refit == "best":
                    self._warned.add((i, j, side))
                (quiet if benign or seen else warn).append(
                    f"{name} = {v:.3g} at its {side} bound {b:g}"
                )
        if warn and self.refit == "best":
            log.warning("GP output %d: %s", i, "; ".join(warn))
        elif warn or quiet:
            log.debug("GP output %d: %s", i, "; ".join(warn + quiet))

    def _linear_part(self, Zn: np.ndarray) -> np.ndarray:
        """The linear prior mean ``(B, n_state)`` at normalised inputs ``Zn``."""
        return Zn @ self.linear[:-1] + self.linear[-1]

    @property
    def models(self) -> list[GPy.core.GP]:
        """The fitted GPy models, one per state dimension (built on demand after a numpy
        fit, with its hyperparameters and inducing inputs)."""
        if not self._models and self._train is not None:
            X, Y, Z = self._train
            for i, h in enumerate(self._params):
                kern = GPy.kern.RBF(X.shape[1], ARD=True)
                gp = GPy.models.SparseGPRegression(X, Y[:, i : i + 1], kern, Z=Z.copy())
                gp.inducing_inputs.fix(warning=False)
                if self.refit == "best":
                    _constrain(gp, self.bounds)
                _set_hyp(gp, h)
                self._models.append(gp)
        return self._models

    # --------------------------------------------------------------- prediction
    def normalise_inputs(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """``(B, n), (B, m) -> (B, n + m)`` inputs in the GPs' units."""
        return (np.concatenate([states, actions], axis=-1) - self.z_mean) / self.z_std

    def predict(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance of ``s_{k+1}`` for ``(B, n)`` states and ``(B, m)`` actions."""
        if self.predictor is None:
            raise RuntimeError("GPDynamics.predict called before fit")
        Zn = self.normalise_inputs(states, actions)
        mean, var = self.predictor.predict(Zn)
        if self.linear is not None:
            mean += self._linear_part(Zn)
        return states + self.y_mean + mean * self.y_std, var * self.y_std**2

    def predict_gpy(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The same as :meth:`predict` through GPy's own ``predict`` (the reference)."""
        Zn = self.normalise_inputs(states, actions)
        mean = np.empty((Zn.shape[0], self.n_state))
        var = np.empty_like(mean)
        for i, gp in enumerate(self.models):
            mu, v = gp.predict(Zn)
            mean[:, i], var[:, i] = mu[:, 0], v[:, 0]
        if self.linear is not None:
            mean += self._linear_part(Zn)
        return states + self.y_mean + mean * self.y_std, var * self.y_std**2


def _safe_std(x: np.ndarray) -> np.ndarray:
    s = x.std(0)
    return np.where(s > 1e-8, s, 1.0)


def _least_squares(Z: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``(D + 1, n_out)`` weights of ``[Z, 1] @ W ~ Y`` by least squares with a ridge of
    :data:`_RIDGE` per row on the weights of ``Z`` (not on the bias)."""
    N, D = Z.shape
    X = np.concatenate([Z, np.ones((N, 1))], axis=1)
    reg = np.sqrt(_RIDGE * N) * np.eye(D, D + 1)
    W, *_ = np.linalg.lstsq(np.vstack([X, reg]), np.vstack([Y, np.zeros((D, Y.shape[1]))]))
    return W


def _make_gp(
    Z: np.ndarray, y: np.ndarray, inducing: int | None = None, bounds=_LEGACY_BOUNDS
) -> GPy.core.GP:
    """An SE-ARD GP on ``Z`` (``(N, D)``) and ``y`` (``(N, 1)``); sparse (variational
    DTC, Titsias 2009) with ``inducing`` fixed inducing inputs chosen by farthest-point
    selection from ``Z`` when given; hyperparameters within ``bounds``."""
    kern = GPy.kern.RBF(Z.shape[1], ARD=True)
    if inducing is not None and inducing < Z.shape[0]:
        Zind = Z[farthest_point_subset(Z, inducing)].copy()
        gp = GPy.models.SparseGPRegression(Z, y, kern, Z=Zind)
        gp.inducing_inputs.fix(warning=False)
        gp.likelihood.variance[:] = 1e-2
    else:
        gp = GPy.models.GPRegression(Z, y, kern, noise_var=1e-2)
    _constrain(gp, bounds)
    return gp


def _constrain(gp: GPy.core.GP, bounds=_LEGACY_BOUNDS) -> None:
    """Bound ``gp``'s hyperparameters: ``bounds`` is ``(variance, lengthscale, noise)``."""
    var_b, ell_b, noise_b = bounds
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gp.kern.lengthscale.constrain_bounded(*ell_b, warning=False)
        gp.kern.variance.constrain_bounded(*var_b, warning=False)
        gp.likelihood.variance.constrain_bounded(*noise_b, warning=False)


def _get_hyp(gp: GPy.core.GP) -> np.ndarray:
    """Hyperparameter values ``[signal variance, lengthscales (D), noise]`` (a copy)."""
    return np.concatenate(
        [gp.kern.variance.values, gp.kern.lengthscale.values, gp.likelihood.variance.values]
    ).astype(float)


def _set_hyp(gp: GPy.core.GP, h: np.ndarray) -> None:
    D = gp.kern.lengthscale.size
    gp.kern.variance[:] = h[0]
    gp.kern.lengthscale[:] = h[1 : 1 + D]
    gp.likelihood.variance[:] = h[1 + D]


def _optimise_with_restarts(
    gp: GPy.core.GP,
    start: np.ndarray | None,
    restarts: int,
    max_iters: int,
    rng: np.random.Generator,
    *,
    also: list[np.ndarray] = (),
    bounds=_LEGACY_BOUNDS,
) -> np.ndarray | None:
    """ML-II with restarts; returns a *copy* of the best hyperparameters (or None).

    The starts are ``start`` (``None``: the model's current values, GPy's default), then
    ``also``, then ``restarts`` random ones drawn from ``rng``; each is optimised for
    ``max_iters`` iterations and the highest log-likelihood value kept."""
    D = gp.kern.lengthscale.size
    starts = [start if start is not None else _get_hyp(gp)]
    starts.extend(also)
    for _ in range(restarts):
        starts.append(_random_start(rng, D))
    best, best_ll = None, -np.inf
    for p in starts:
        try:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                p = _clip_to_bounds(np.asarray(p, float), D, bounds)
                _set_hyp(gp, p)
                gp.optimize(messages=False, max_iters=max_iters)
            ll = float(np.asarray(gp.log_likelihood()).ravel()[0])
        except (np.linalg.LinAlgError, ValueError, FloatingPointError) as err:
            log.debug("GP restart failed: %s", err)
            continue
        if np.isfinite(ll) and ll > best_ll:
            best, best_ll = _get_hyp(gp), ll  # snapshot the values, not a reference
    return best


def _optimise_numpy(
    X: np.ndarray,
    y: np.ndarray,
    Z: np.ndarray,
    start: np.ndarray,
    restarts: int,
    max_iters: int,
    rng: np.random.Generator,
    *,
    also: list[np.ndarray] = (),
    bounds=_LEGACY_BOUNDS,
    stop: str = "budget",
    screen: int = 0,
    kernels: str = "numpy",
) -> tuple[np.ndarray | None, float]:
    """:func:`_optimise_with_restarts` for ``backend="numpy"`` on arrays: the same starts
    (the same draws from ``rng``), each maximised by :func:`mbmf.models.vfe.fit_vfe`;
    returns the best ``(h, bound)`` (``(None, -inf)`` if every start failed).

    ``stop`` names a rule of :data:`STOP_RULES` (``"budget"``: every start runs its
    ``max_iters``). ``screen > 0``: every start runs ``screen`` iterations, then only the
    best of them continues, for the rest of the ``max_iters``. ``kernels``: as for
    :class:`GPDynamics`."""
    from mbmf.models.vfe import fit_vfe, vfe_bound

    D = X.shape[1]
    per_param = [bounds[0], *[bounds[1]] * D, bounds[2]]
    window, gain = STOP_RULES[stop]
    rule = {"stop_window": window, "stop_gain": gain * len(X)} if window else {}
    starts = [np.asarray(start, float), *[np.asarray(p, float) for p in also]]
    starts += [_random_start(rng, D) for _ in range(restarts)]
    screening = 0 < screen < max_iters and len(starts) > 1
    first_iters = screen if screening else max_iters

    def run(p, iters):
        try:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return fit_vfe(
                    _clip_to_bounds(p, D, bounds),
                    X,
                    y,
                    Z,
                    per_param,
                    iters,
                    **rule,
                    kernels=kernels,
                )
        except (np.linalg.LinAlgError, ValueError, FloatingPointError) as err:
            log.debug("GP restart failed: %s", err)
            return None, -np.inf

    best, best_ll = None, -np.inf
    for p in starts:
        h, ll = run(p, first_iters)
        if h is not None and np.isfinite(ll) and ll > best_ll:
            best, best_ll = h, ll
    if screening and best is not None:
        h, ll = run(best, max_iters - screen)
        if h is not None and np.isfinite(ll) and ll >= best_ll:
            best, best_ll = h, ll
    if best is not None:
        kept = _clip_to_bounds(best, D, bounds)  # strictly inside, for the next warm start
        if not np.array_equal(kept, best):
            best_ll = vfe_bound(np.log(kept), X, y, Z, kernels)[0]  # the bound of what is kept
        best = kept
    return best, best_ll


def _random_start(rng: np.random.Generator, D: int) -> np.ndarray:
    """A random restart ``[signal variance, lengthscales (D), noise]`` (log-uniform)."""
    return np.concatenate(
        [
            [np.exp(rng.uniform(np.log(0.3), np.log(3.0)))],  # signal variance
            np.exp(rng.uniform(np.log(0.3), np.log(10.0), size=D)),  # lengthscales
            [np.exp(rng.uniform(np.log(1e-4), np.log(1e-1)))],  # noise
        ]
    )


def _clip_to_bounds(p: np.ndarray, D: int, bounds=_LEGACY_BOUNDS) -> np.ndarray:
    (vlo, vhi), (llo, lhi), (nlo, nhi) = bounds
    lo = np.concatenate([[vlo], np.full(D, llo), [nlo]])
    hi = np.concatenate([[vhi], np.full(D, lhi), [nhi]])
    # Stay strictly inside the bounds (the logistic transform is infinite on them).
    return np.clip(p, lo * 1.0001, hi * 0.9999)
