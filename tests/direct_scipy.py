"""Reference for the tests of :mod:`mbmf.direct`: :func:`mbmf.direct.minimize`'s interface on top
of :func:`scipy.optimize.direct` (``from direct_scipy import minimize_scipy``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mbmf.direct import STATUS_MAXITER, DirectResult, ObjectiveFn, _call, _check_inputs


def minimize_scipy(
    func: ObjectiveFn,
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    maxfun: int = 1000,
    maxiter: int | None = None,
    eps: float = 1e-4,
    locally_biased: bool = True,
    vol_tol: float = 1e-16,
    len_tol: float = 1e-6,
    f_min: float = -math.inf,
    f_min_rtol: float = 1e-4,
    batch: bool = True,
    callback: Callable[[NDArray[np.float64]], Any] | None = None,
) -> DirectResult:
    """:func:`mbmf.direct.minimize`'s interface on :func:`scipy.optimize.direct` (one point per
    call), plus scipy's options ``locally_biased``, ``f_min``, ``f_min_rtol`` and ``callback``.

    ``func`` is called with ``(1, d)`` arrays (``batch=True``) or ``(d,)`` arrays
    (``batch=False``).  ``maxiter`` has :func:`~mbmf.direct.minimize`'s meaning (scipy 1.17's
    ``direct(maxiter=m)`` performs one iteration less and reports ``nit=m``, so scipy is called
    with ``maxiter + 1`` and ``nit`` is reported accordingly; ``None`` means no limit).  The
    callback receives the best point so far and its return value is ignored.  Non-finite values
    are passed to scipy unchanged (scipy does not treat them specially); ``y`` keeps them.
    ``n_batches == nfev``.
    """
    from scipy.optimize import direct

    lo, hi = _check_inputs(func, lower, upper, maxfun, maxiter, eps, vol_tol, len_tol, batch)
    if not (0.0 <= f_min_rtol <= 1.0):
        raise ValueError(f"f_min_rtol must be between 0 and 1, got {f_min_rtol!r}")
    if math.isnan(f_min):
        raise ValueError("f_min must not be NaN")
    if not isinstance(locally_biased, bool | np.bool_):
        raise ValueError("locally_biased must be True or False")
    if callback is not None and not callable(callback):
        raise ValueError("callback must be callable or None")
    maxfun = int(maxfun)
    d = lo.size
    xs: list[NDArray[np.float64]] = []
    ys: list[float] = []
    best = [math.inf, -1]

    def f1(x: NDArray[np.float64]) -> float:
        x = np.array(x, dtype=np.float64)
        v = float(_call(func, x[None, :], bool(batch))[0])
        if v < best[0]:
            best[0], best[1] = v, len(ys)
        xs.append(x)
        ys.append(v)
        return v

    cb = None
    if callback is not None:

        def cb(_x: Any) -> None:
            callback(xs[best[1]].copy() if best[1] >= 0 else np.array(_x, dtype=np.float64))

    # scipy runs maxiter - 2 division iterations for maxiter >= 2 (see the docstring).
    sp_maxiter = maxfun + 2 if maxiter is None else int(maxiter) + 1
    res = direct(
        f1,
        list(zip(lo.tolist(), hi.tolist(), strict=True)),
        eps=float(eps),
        maxfun=maxfun,
        maxiter=sp_maxiter,
        locally_biased=bool(locally_biased),
        f_min=float(f_min),
        f_min_rtol=float(f_min_rtol),
        vol_tol=float(vol_tol),
        len_tol=float(len_tol),
        callback=cb,
    )
    status = int(res.status)
    nit = int(res.nit)
    message = str(res.message)
    if status == STATUS_MAXITER:
        nit = sp_maxiter - 1
        message = f"Number of iterations is larger than maxiter={maxiter}"
    X = np.array(xs, dtype=np.float64).reshape(-1, d)
    y = np.array(ys, dtype=np.float64)
    x = np.array(res.x, dtype=np.float64)
    for arr in (X, y, x):
        arr.setflags(write=False)
    return DirectResult(
        x=x,
        fun=float(res.fun),
        nfev=int(res.nfev),
        nit=nit,
        n_batches=len(ys),
        message=message,
        success=bool(res.success),
        status=status,
        X=X,
        y=y,
    )
