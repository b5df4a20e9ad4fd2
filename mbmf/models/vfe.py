"""The collapsed variational bound of a sparse GP (VFE; Titsias, 2009) and its gradient, in numpy.

GPy evaluates the same bound (``SparseGPRegression`` with fixed inducing inputs, VarDTC) but
spends most of a warm-started ML-II fit in its parameter framework rather than in the
linear algebra. :func:`vfe_bound` evaluates the bound and its exact gradient with respect to
the log hyperparameters in ``O(N M^2)`` BLAS-3 work, and :func:`fit_vfe` maximises it with
L-BFGS-B on the log hyperparameters within the same bounds as GPy's fit. Checked against
GPy's own ``log_likelihood`` and against finite differences (tests/test_vfe.py).

The kernel is the squared exponential with ARD lengthscales (GPy's ``RBF(ARD=True)``):
``k(x, x') = s * exp(-0.5 * sum_d (x_d - x'_d)^2 / l_d^2)``; the hyperparameters are
``h = [s, l_1 .. l_D, noise]`` and the optimisation variable is ``log h``.

The bound (``K_mm`` with GPy's jitter of 1e-8 on the diagonal, ``Q = K_nm K_mm^-1 K_mn``)::

    F = log N(y | 0, Q + noise I) - tr(K_nn - Q) / (2 noise)
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.optimize import minimize

from mbmf.models.kernels import se_correlation

__all__ = ["vfe_bound", "vfe_posterior", "fit_vfe"]

JITTER = 1e-8
"""Added to the diagonal of ``K_mm`` (GPy's VarDTC ``const_jitter``)."""


def vfe_bound(
    log_h: np.ndarray, X: np.ndarray, y: np.ndarray, Z: np.ndarray, kernels: str = "numpy"
) -> tuple[float, np.ndarray]:
    """The VFE bound ``F`` and its gradient with respect to ``log h``.

    Args:
        log_h: ``(D + 2,)`` log of ``[signal variance, lengthscales (D), noise variance]``.
        X: ``(N, D)`` training inputs; y: ``(N,)`` targets; Z: ``(M, D)`` inducing inputs.
        kernels: how the kernel matrices are computed (:data:`mbmf.models.kernels.KERNELS`).

    Returns:
        ``(F, dF/dlog_h)``; ``F`` is GPy's ``log_likelihood()`` of the same model.
    """
    N, D = X.shape
    M = Z.shape[0]
    s = float(np.exp(log_h[0]))
    ell = np.exp(log_h[1 : 1 + D])
    noise = float(np.exp(log_h[1 + D]))
    Xs, Zs = X / ell, Z / ell
    Cmm = se_correlation(Zs, Zs, kernels)
    Cmn = se_correlation(Zs, Xs, kernels)
    Kmm = s * Cmm
    Kmm[np.diag_indices(M)] += JITTER
    Kmn = s * Cmn
    Lm = np.linalg.cholesky(Kmm)
    # The inverse of the M x M factor once, then GEMMs (M << N): V = Lm^-1 K_mn, Q = V^T V.
    Linv = solve_triangular(Lm, np.eye(M), lower=True)
    V = Linv @ Kmn
    VVt = V @ V.T
    B = np.eye(M) + VVt / noise
    LB = np.linalg.cholesky(B)
    Vy = V @ y
    c = solve_triangular(LB, Vy, lower=True) / np.sqrt(noise)
    yy = float(y @ y)
    trQ = float(np.trace(VVt))
    F = (
        -0.5 * N * np.log(2.0 * np.pi)
        - 0.5 * N * np.log(noise)
        - np.log(np.diag(LB)).sum()
        - 0.5 * (yy - float(c @ c)) / noise
        - 0.5 * (N * s - trQ) / noise
    )

    # S = Q + noise I (never formed, N x N); alpha = S^-1 y = (y - V^T B^-1 V y / noise) / noise.
    Binv = cho_solve((LB, True), np.eye(M))
    alpha = (y - V.T @ (Binv @ Vy) / noise) / noise
    tr_Sinv = (N - M + np.trace(Binv)) / noise
    # With P = K_mm^-1 K_mn = Lm^-T V and W = alpha alpha^T - S^-1 (S^-1 by Woodbury):
    #   dF/dK_mn = P W + P / noise = Pa alpha^T + R V,      R = Lm^-T (I - B^-1) / noise,
    #   dF/dK_mm = -P W P^T / 2 - P P^T / (2 noise)
    #            = -(Pa Pa^T - Lm^-T (I - B^-1) Lm^-1 + Lm^-T (B - I) Lm^-1) / 2,
    # where Pa = P alpha; every term is O(M^2 N) or O(M^3).
    Pa = Linv.T @ (V @ alpha)
    ImBinv = np.eye(M) - Binv
    R = Linv.T @ ImBinv / noise
    dKmn = np.outer(Pa, alpha) + R @ V
    dKmm = -0.5 * (np.outer(Pa, Pa) - Linv.T @ (ImBinv - (B - np.eye(M))) @ Linv)
    dKmm = 0.5 * (dKmm + dKmm.T)
    dKnn_diag = -0.5 / noise
    # dF/dnoise = tr(W) / 2 + tr(K_nn - Q) / (2 noise^2).
    d_noise = 0.5 * (float(alpha @ alpha) - tr_Sinv) + 0.5 * (N * s - trQ) / noise**2

    Smn = dKmn * Kmn  # (M, N): dK/dlog s = K (jitter aside)
    Smm = dKmm * (Kmm - JITTER * np.eye(M))
    grad = np.empty(D + 2)
    grad[0] = Smn.sum() + Smm.sum() + dKnn_diag * N * s
    # dK_ij/dlog l_d = K_ij (a_id - b_jd)^2 with inputs scaled by l: sum_ij S_ij (a - b)^2.
    grad[1 : 1 + D] = _weighted_sqdist_sum(Smn, Zs, Xs) + _weighted_sqdist_sum(Smm, Zs, Zs)
    grad[1 + D] = d_noise * noise
    return float(F), grad


def vfe_posterior(
    h: np.ndarray, X: np.ndarray, y: np.ndarray, Z: np.ndarray, kernels: str = "numpy"
) -> tuple[np.ndarray, np.ndarray]:
    """The sparse posterior on the inducing inputs, in GPy's (VarDTC) form.

    Args:
        h: ``(D + 2,)`` hyperparameters ``[signal variance, lengthscales (D), noise]``.
        X: ``(N, D)`` training inputs; y: ``(N,)`` targets; Z: ``(M, D)`` inducing inputs.
        kernels: as for :func:`vfe_bound`.

    Returns:
        ``(woodbury_inv, woodbury_vector)``, ``(M, M)`` and ``(M,)``: the predictive mean at
        ``x`` is ``k(x, Z) @ woodbury_vector`` and the latent variance is
        ``k(x, x) - k(x, Z) @ woodbury_inv @ k(Z, x)``, with
        ``woodbury_inv = K_mm^-1 - (K_mm + K_mn K_nm / noise)^-1`` and
        ``woodbury_vector = (K_mm + K_mn K_nm / noise)^-1 K_mn y / noise``
        (GPy's ``posterior.woodbury_inv`` and ``woodbury_vector`` of the same model).
    """
    D = X.shape[1]
    M = Z.shape[0]
    s, ell, noise = float(h[0]), np.asarray(h[1 : 1 + D], float), float(h[1 + D])
    Xs, Zs = X / ell, Z / ell
    Kmm = s * se_correlation(Zs, Zs, kernels)
    Kmm[np.diag_indices(M)] += JITTER
    Kmn = s * se_correlation(Zs, Xs, kernels)
    Lm = np.linalg.cholesky(Kmm)
    V = solve_triangular(Lm, Kmn, lower=True)  # Lm^-1 K_mn
    B = np.eye(M) + (V @ V.T) / noise
    LB = np.linalg.cholesky(B)
    Binv = cho_solve((LB, True), np.eye(M))
    Linv = solve_triangular(Lm, np.eye(M), lower=True)
    woodbury_inv = Linv.T @ (np.eye(M) - Binv) @ Linv
    woodbury_inv = 0.5 * (woodbury_inv + woodbury_inv.T)
    woodbury_vector = Linv.T @ (Binv @ (V @ y)) / noise
    return woodbury_inv, woodbury_vector


def _weighted_sqdist_sum(S: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``sum_ij S_ij (A_id - B_jd)^2`` for every d: ``(D,)``."""
    return (S.sum(1) @ (A * A)) + (S.sum(0) @ (B * B)) - 2.0 * np.einsum("id,id->d", A, S @ B)


def fit_vfe(
    h0: np.ndarray,
    X: np.ndarray,
    y: np.ndarray,
    Z: np.ndarray,
    bounds: list[tuple[float, float]],
    max_iters: int,
    *,
    stop_window: int = 0,
    stop_gain: float = 0.0,
    trace: list[tuple[int, float]] | None = None,
    kernels: str = "numpy",
) -> tuple[np.ndarray, float]:
    """Maximise the bound from ``h0`` within ``bounds`` (of ``h``), as GPy does: L-BFGS-B on
    unconstrained ``x`` with ``h = lo + (hi - lo) / (1 + exp(-x))`` (GPy's ``Logistic``
    transform of a bounded parameter) with the same limits (``max_iters`` iterations and
    evaluations) and tolerances, so the steps are those of GPy's own fit up to round-off.

    Args:
        stop_window, stop_gain: if ``stop_window > 0``, also stop once the bound has risen
            by less than ``stop_gain`` over the last ``stop_window`` iterations (a stop on
            the bound's progress; :data:`mbmf.models.gp.STOP_RULES`). The iterates up to
            the stop are those of the run without it.
        trace: if given, ``(evaluations so far, bound)`` is appended at every iteration.
        kernels: as for :func:`vfe_bound`.

    Returns:
        ``(h, F)``: the hyperparameters found and their bound.
    """
    lo, hi = np.array(bounds, dtype=float).T
    h0 = np.clip(np.asarray(h0, dtype=float), lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))
    u0 = (h0 - lo) / (hi - lo)
    x0 = np.log(u0) - np.log1p(-u0)
    nfev = [0]

    def to_h(x):
        return lo + (hi - lo) / (1.0 + np.exp(-x))

    def objective(x):
        nfev[0] += 1
        h = to_h(x)
        F, g_log = vfe_bound(np.log(h), X, y, Z, kernels)
        dh_dx = (h - lo) * (hi - h) / (hi - lo)
        return -F, -(g_log / h) * dh_dx

    history: list[float] = []
    w = int(stop_window)

    def callback(intermediate_result):
        history.append(-float(intermediate_result.fun))
        if trace is not None:
            trace.append((nfev[0], history[-1]))
        if w > 0 and len(history) > w and history[-1] - history[-1 - w] < stop_gain:
            raise StopIteration

    # GPy (paramz) caps both the iterations and the evaluations at max_iters.
    options = {"maxiter": int(max_iters), "maxfun": int(max_iters)}
    watch = trace is not None or w > 0
    res = minimize(
        objective,
        x0,
        jac=True,
        method="L-BFGS-B",
        options=options,
        callback=callback if watch else None,
    )
    h = np.clip(to_h(res.x), lo, hi)
    return h, float(-res.fun)
