"""Policy search: DIRECT over the box, then local polishing of its best points.

Every policy search of the loop (the acquisition of BO and MBMF, MB's ``argmin J_L``) is a
global search with DIRECT-L (:func:`mbmf.direct.minimize`). DIRECT finds the right basin
quickly but converges slowly inside it: with 500 evaluations of the *true* point-mass cost
it ends at 25.3-28.2 against the optimum 21.30. :func:`search` therefore spends a second
budget, ``polish``, on local searches started from the best few distinct DIRECT points (and
from optional extra ``starts``, e.g. the best policies observed so far) and keeps the best
point of all.

The local method is a small CMA-ES (Hansen 2016, "The CMA Evolution Strategy: A Tutorial",
with the default weights and learning rates) in the unit cube of the box, samples projected
onto the box. It uses no gradients (the costs are discontinuous at contact), adapts its
step size and its search distribution to narrow curved valleys, and asks for a whole
population at a time: the populations of all concurrent runs are evaluated in *one* call
``f(X)``, which suits ``J_L`` and the acquisition (expensive per call, cheap per point in
a batch). It is deterministic given its inputs (``rng`` defaults to a fixed seed).

``polish=0`` is DIRECT alone: :func:`search` returns :func:`mbmf.direct.minimize`'s result
unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mbmf.direct import DirectResult, _call, minimize

__all__ = ["search", "local_search"]

#: Seed of the local searches' random stream when no ``rng`` is given.
DEFAULT_SEED = 20170314

#: Initial CMA-ES step size in the unit cube of the box.
SIGMA0 = 0.2

#: Initial step size of the final local restarts (unit cube).
SIGMA_LOCAL = 0.005

#: A run has converged when its steps are below this (unit cube).
TOL_X = 1e-9

#: Distinct starts: at least this far apart (infinity norm, unit cube).
MIN_SEPARATION = 0.1


def search(
    f: Callable[[NDArray[np.float64]], Any],
    lo: ArrayLike,
    hi: ArrayLike,
    maxfun: int,
    polish: int = 0,
    starts: ArrayLike | None = None,
    batch: bool = True,
    rng: np.random.Generator | None = None,
    *,
    n_starts: int = 4,
    vol_tol: float = 0.0,
) -> DirectResult:
    """Minimise ``f`` over ``[lo, hi]``: DIRECT for ``maxfun`` evaluations, then ``polish``
    evaluations of local search.

    Args:
        f: ``batch=True``: ``(B, d) -> (B,)``; otherwise ``(d,) -> float``.
        lo, hi: ``(d,)`` corners of the box.
        maxfun: DIRECT's budget (:func:`mbmf.direct.minimize`, ``vol_tol=0``).
        polish: evaluations of local search after DIRECT; 0 returns DIRECT's result as is.
        starts: optional ``(k, d)`` extra start points (clipped to the box; evaluated once,
            from the polish budget, and used as starts only if among the best distinct points).
        batch: evaluate many points per call of ``f``.
        rng: random stream of the local searches (default: a fixed seed).
        n_starts: how many distinct good points the local searches start from.
        vol_tol: DIRECT's volume tolerance.

    Returns:
        A :class:`~mbmf.direct.DirectResult`: ``x``, ``fun`` the best point of DIRECT and the
        polish; ``X``, ``y`` and ``nfev`` every evaluation of both; ``nit``, ``status`` and
        ``success`` DIRECT's.
    """
    res = minimize(f, lo, hi, maxfun=maxfun, vol_tol=vol_tol, batch=batch)
    if polish <= 0:
        return res
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    X0, y0 = res.X, res.y
    n_extra = 0
    if starts is not None:
        S = np.clip(np.atleast_2d(np.asarray(starts, float)), lo, hi)[:polish]
        if S.size:
            yS = _call(f, S, batch)
            X0, y0, n_extra = np.vstack([X0, S]), np.r_[y0, yS], len(S)
    out = local_search(
        f,
        lo,
        hi,
        X0,
        y0,
        polish - n_extra,
        batch=batch,
        rng=rng,
        n_starts=n_starts,
    )
    X = np.vstack([X0, out[0]]) if len(out[0]) else X0
    y = np.r_[y0, out[1]]
    yy = np.where(np.isfinite(y), y, np.inf)
    i = int(np.argmin(yy))
    if not np.isfinite(yy[i]) or yy[i] >= res.fun:
        x, fun = res.x, res.fun  # no improvement: DIRECT's point (ties keep DIRECT's)
    else:
        x, fun = X[i].copy(), float(yy[i])
    for arr in (X, y, x):
        arr.setflags(write=False)
    n_polish = len(y) - res.nfev
    return DirectResult(
        x=x,
        fun=float(fun),
        nfev=res.nfev + n_polish,
        nit=res.nit,
        n_batches=res.n_batches + out[2] + (1 if n_extra and batch else n_extra),
        message=f"{res.message} Polished with {n_polish} evaluations.",
        success=res.success,
        status=res.status,
        X=X,
        y=y,
    )


def local_search(
    f: Callable[[NDArray[np.float64]], Any],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    X0: NDArray[np.float64],
    y0: NDArray[np.float64],
    budget: int,
    *,
    batch: bool = True,
    rng: np.random.Generator | None = None,
    n_starts: int = 4,
    sigma0: float = SIGMA0,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """CMA-ES runs from the best ``n_starts`` distinct points of ``(X0, y0)``.

    Half the budget runs all starts side by side (one call of ``f`` per generation for all
    of them, initial step ``sigma0``: wide enough to leave a plateau); up to 7/8 of the
    budget continues the run that reached the lowest value; the last eighth restarts from the
    best point seen with the small step ``SIGMA_LOCAL``, quartered at every further restart.

    Returns:
        ``(X, y, n_calls)``: every point evaluated (in order) and the number of calls.
    """
    rng = rng if rng is not None else np.random.default_rng(DEFAULT_SEED)
    width = hi - lo
    d = lo.size
    yy = np.where(np.isfinite(y0), y0, np.inf)
    picked: list[int] = []
    for j in np.argsort(yy, kind="stable"):
        if not np.isfinite(yy[j]):
            break
        u = (X0[j] - lo) / width
        if all(np.max(np.abs(u - (X0[k] - lo) / width)) > MIN_SEPARATION for k in picked):
            picked.append(int(j))
        if len(picked) == n_starts:
            break
    if not picked:
        picked = [int(np.argmin(yy))]
    runs = [_CMA((X0[j] - lo) / width, float(yy[j]), sigma0, rng) for j in picked]
    Xs: list[NDArray] = []
    ys: list[NDArray] = []
    n_calls = 0
    used = 0

    def generation(active: list[_CMA], remaining: int) -> int:
        nonlocal n_calls
        asks = []
        for run in active:
            lam = min(run.lam, remaining - sum(len(a) for a in asks))
            if lam < 1:
                break
            asks.append(run.ask()[:lam])
        if not asks:
            return 0
        U = np.vstack(asks)
        X = lo + U * width
        y = _call(f, X, batch)
        n_calls += 1 if batch else len(X)
        Xs.append(X)
        ys.append(y)
        k = 0
        for run, A in zip(active, asks, strict=False):
            run.tell(A, np.where(np.isfinite(y[k : k + len(A)]), y[k : k + len(A)], np.inf))
            k += len(A)
        return len(X)

    # 1. All starts side by side (half the budget), 2. the best run continued (to 7/8),
    # 3. local restarts from the best point seen, with a small and then shrinking step.
    phase1 = budget // 2 if len(runs) > 1 else 0
    phase2 = budget - budget // 8

    def drive(active_runs, stop: int) -> None:
        nonlocal used
        while used < stop:
            active = [r for r in active_runs if not r.converged]
            if not active:
                return
            n = generation(active, stop - used)
            if n == 0:
                return
            used += n

    drive(runs, phase1)
    best = min(runs, key=lambda r: r.fbest)
    drive([best], phase2)
    sigma = SIGMA_LOCAL
    while used < budget and sigma >= TOL_X:
        run = min(runs, key=lambda r: r.fbest)
        local = _CMA(run.xbest, run.fbest, sigma, rng)
        runs.append(local)
        drive([local], budget)
        sigma = sigma / 4
    if not Xs:
        return np.empty((0, d)), np.empty(0), 0
    return np.vstack(Xs), np.concatenate(ys), n_calls


class _CMA:
    """(mu/mu_w, lambda)-CMA-ES in the unit cube (Hansen 2016, default parameters); samples
    are projected onto the cube and the projected points enter the update."""

    def __init__(self, x0: NDArray, f0: float, sigma: float, rng: np.random.Generator) -> None:
        d = x0.size
        self.d, self.rng = d, rng
        self.lam = 4 + int(3 * math.log(d))
        self.mu = self.lam // 2
        w = math.log((self.lam + 1) / 2) - np.log(np.arange(1, self.mu + 1))
        self.w = w / w.sum()
        self.mueff = 1.0 / np.sum(self.w**2)
        self.cc = (4 + self.mueff / d) / (d + 4 + 2 * self.mueff / d)
        self.cs = (self.mueff + 2) / (d + self.mueff + 5)
        self.c1 = 2 / ((d + 1.3) ** 2 + self.mueff)
        self.cmu = min(
            1 - self.c1, 2 * (self.mueff - 2 + 1 / self.mueff) / ((d + 2) ** 2 + self.mueff)
        )
        self.damps = 1 + 2 * max(0.0, math.sqrt((self.mueff - 1) / (d + 1)) - 1) + self.cs
        self.chin = math.sqrt(d) * (1 - 1 / (4 * d) + 1 / (21 * d * d))
        self.m = np.clip(np.asarray(x0, float), 0.0, 1.0)
        self.sigma0 = self.sigma = float(sigma)
        self.C = np.eye(d)
        self.B = np.eye(d)
        self.D = np.ones(d)
        self.pc = np.zeros(d)
        self.ps = np.zeros(d)
        self.xbest, self.fbest = self.m.copy(), float(f0)
        self.history: list[float] = []
        self.patience = 10 + math.ceil(30 * d / self.lam)
        self.converged = False

    def ask(self) -> NDArray:
        Z = self.rng.standard_normal((self.lam, self.d))
        return np.clip(self.m + self.sigma * (Z * self.D) @ self.B.T, 0.0, 1.0)

    def tell(self, U: NDArray, y: NDArray) -> None:
        order = np.argsort(y, kind="stable")
        if y[order[0]] < self.fbest:
            self.xbest, self.fbest = U[order[0]].copy(), float(y[order[0]])
        self.history.append(float(y[order[0]]))
        mu = min(self.mu, len(U))
        w = self.w[:mu] / self.w[:mu].sum()
        sel = U[order[:mu]]
        old = self.m
        self.m = w @ sel
        Y = (sel - old) / self.sigma
        ym = w @ Y
        # C^(-1/2) ym
        invsq = self.B @ ((self.B.T @ ym) / self.D)
        self.ps = (1 - self.cs) * self.ps + math.sqrt(self.cs * (2 - self.cs) * self.mueff) * invsq
        hsig = float(
            np.linalg.norm(self.ps) / math.sqrt(1 - (1 - self.cs) ** 2) / self.chin
            < 1.4 + 2 / (self.d + 1)
        )
        self.pc = (1 - self.cc) * self.pc + hsig * math.sqrt(
            self.cc * (2 - self.cc) * self.mueff
        ) * ym
        self.C = (
            (1 - self.c1 - self.cmu) * self.C
            + self.c1 * (np.outer(self.pc, self.pc) + (1 - hsig) * self.cc * (2 - self.cc) * self.C)
            + self.cmu * (Y.T * w) @ Y
        )
        self.sigma *= math.exp((self.cs / self.damps) * (np.linalg.norm(self.ps) / self.chin - 1))
        self.sigma = min(self.sigma, 0.5)
        self.C = (self.C + self.C.T) / 2
        ev, self.B = np.linalg.eigh(self.C)
        self.D = np.sqrt(np.maximum(ev, 1e-20))
        # Hansen's TolX and TolFun (also over the recent generations' best values): a run
        # that has shrunk to nothing or sits on a plateau gives its budget to the others.
        recent = self.history[-self.patience :]
        spread = max(np.ptp(y[np.isfinite(y)]) if np.isfinite(y).any() else 0.0, np.ptp(recent))
        scale = 1e-12 * (1.0 + abs(self.fbest)) if math.isfinite(self.fbest) else 0.0
        if self.sigma * self.D.max() < TOL_X or (
            len(self.history) >= self.patience and spread <= scale
        ):
            self.converged = True
