"""Batched DIRECT-L (locally biased DIviding RECTangles) global optimisation.

The paper runs every policy search with DIRECT (Jones, Perttunen & Stuckman, 1993) in
Gablonsky's locally biased form DIRECT-L (Gablonsky & Kelley, 2001).  The objectives it is used
on -- Monte-Carlo rollouts through GP dynamics models and acquisition functions whose prior mean
is such a rollout -- are vectorised: evaluating 200 policies costs barely more than evaluating
one.  :func:`scipy.optimize.direct` asks for one point at a time, but DIRECT itself does not need
to: all points sampled in one iteration (two per longest side of every potentially optimal
hyper-rectangle) are chosen before any of them is evaluated.  :func:`minimize` therefore evaluates
each iteration with a single call ``func(X)``, ``X`` of shape ``(B, d)``.

The algorithm follows Gablonsky's DIRECT 2.0.4 code in its DIRECT-L mode (``DIRChoose``,
``DIRDivide``, ``DIRInsertList`` as found in scipy's ``_direct`` C sources) step by step; it
samples exactly the points of a literal, unbatched transliteration of that code.  scipy 1.17's
compiled ``direct`` agrees with it for the first iterations and on several problems for whole
runs, but in some iterations additionally divides a rectangle that is not potentially optimal in
the sense below, so the two sample sequences can drift apart (best values and evaluation counts
remain comparable; see ``tests/test_direct.py``).  The steps:

* The box is mapped to the unit hypercube; a hyper-rectangle is stored as its centre and the
  number of trisections ``L[i]`` of each coordinate (side lengths ``3**-L[i]``).
* *Size classes* (DIRECT-L only; the original DIRECT's half-diagonal classes are not
  implemented): the infinity norm, i.e. the longest side ``3**-min(L)``; only the best rectangle
  of each class is a candidate.
* *Potentially optimal* rectangles (Jones et al. 1993, Def. 4.1): rectangle ``j`` of size ``d_j``
  and centre value ``f_j`` is selected when some rate-of-change ``K > 0`` puts it on the lower
  right convex hull of the ``(d, f)`` cloud, ``f_j - K d_j <= f_i - K d_i`` for every other
  candidate ``i``, and promises a non-trivial improvement over the best value so far ``f_min``,
  ``f_j - K d_j <= f_min - eps |f_min|``.  As in Gablonsky's ``DIRChoose`` the candidates are
  tested from the smallest class to the largest and a rejected smaller candidate no longer
  constrains the larger ones.
* *Division* (Jones et al. 1993, Sec. 4): ``c +- delta e_i``, ``delta = 3**-(min(L) + 1)``, is
  sampled along every longest side ``i``; with ``w_i = min(f(c + delta e_i), f(c - delta e_i))``
  the rectangle is trisected along those sides in order of increasing ``w_i`` (ties by index), so
  the best new points end up in the largest new rectangles.
* Stopping rules and their order are scipy's: after each iteration ``vol_tol`` (volume
  ``3**-sum(L)`` of the rectangle holding the best point), ``len_tol`` (its size measure, see
  :func:`minimize`), then ``maxfun``; ``maxiter`` bounds the number of iterations.

References
----------
D. R. Jones, C. D. Perttunen, B. E. Stuckman.  Lipschitzian optimization without the Lipschitz
constant.  J. Optim. Theory Appl. 79(1), 157-181, 1993.

J. M. Gablonsky, C. T. Kelley.  A locally-biased form of the DIRECT algorithm.  J. Global Optim.
21, 27-37, 2001.  (Also: J. M. Gablonsky, Modifications of the DIRECT algorithm, PhD thesis,
North Carolina State University, 2001.)
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["DirectResult", "minimize"]

#: Deepest trisection count of a coordinate.  The next division would sample at a distance
#: ``3**-(_MAX_DEPTH + 1) ~ 1.6e-15`` from the centre, about the float64 spacing in [0, 1].
_MAX_DEPTH = 30

STATUS_MAXFUN = 1
STATUS_MAXITER = 2
STATUS_VOL_TOL = 4
STATUS_LEN_TOL = 5
STATUS_MAX_DEPTH = -6

ObjectiveFn = Callable[[NDArray[np.float64]], Any]


@dataclass(frozen=True, eq=False)
class DirectResult:
    """Result of :func:`minimize` (``d`` = dimension of the box)."""

    x: NDArray[np.float64]
    """``(d,)`` best point found (in the original box)."""
    fun: float
    """Best finite function value, ``func(x)``; ``inf`` if no finite value was found."""
    nfev: int
    """Number of function evaluations (points)."""
    nit: int
    """Number of iterations, the initial sampling of the centre and its ``2d`` neighbours being
    iteration 1 (Gablonsky's ``t``)."""
    n_batches: int
    """Number of evaluation rounds: calls of ``func`` with ``batch=True`` (one per iteration)."""
    message: str
    """Why the optimisation stopped (scipy's wording)."""
    success: bool
    """True when stopped by ``vol_tol`` or ``len_tol`` (scipy's convention: running out of
    ``maxfun``/``maxiter`` is not a success)."""
    status: int
    """scipy's return code: 1 maxfun, 2 maxiter, 4 vol_tol, 5 len_tol, -6 maximum depth
    (:func:`minimize` never returns scipy's 3, ``f_min`` reached, or -102, stopped by the
    callback)."""
    X: NDArray[np.float64]
    """``(nfev, d)`` all evaluated points, in evaluation order."""
    y: NDArray[np.float64]
    """``(nfev,)`` the values returned for ``X``, unmodified (non-finite values included)."""


# --------------------------------------------------------------------------------------------
# Input checking and evaluation
# --------------------------------------------------------------------------------------------


def _check_inputs(
    func: Any,
    lower: ArrayLike,
    upper: ArrayLike,
    maxfun: Any,
    maxiter: Any,
    eps: float,
    vol_tol: float,
    len_tol: float,
    batch: Any,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if not callable(func):
        raise ValueError("func must be callable")
    try:
        lo = np.array(lower, dtype=np.float64)
        hi = np.array(upper, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"lower and upper must be arrays of numbers: {exc}") from None
    if lo.ndim != 1 or hi.ndim != 1:
        raise ValueError(
            f"lower and upper must be 1-D arrays, got shapes {lo.shape} and {hi.shape}"
        )
    if lo.shape != hi.shape:
        raise ValueError(f"lower and upper must have the same shape, got {lo.shape} and {hi.shape}")
    if lo.size == 0:
        raise ValueError("lower and upper must not be empty")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("lower and upper must be finite")
    if not np.all(lo < hi):
        bad = np.flatnonzero(~(lo < hi))
        raise ValueError(
            f"lower must be < upper in every coordinate; violated at indices {bad.tolist()}"
        )
    for name, value in (("maxfun", maxfun), ("maxiter", maxiter)):
        if value is None and name == "maxiter":
            continue
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{name} must be an int, got {value!r}")
        if value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    if not (math.isfinite(eps) and eps >= 0):
        raise ValueError(f"eps must be a finite number >= 0, got {eps!r}")
    for name, value in (("vol_tol", vol_tol), ("len_tol", len_tol)):
        if not (0.0 <= value <= 1.0):
            raise ValueError(f"{name} must be between 0 and 1, got {value!r}")
    if not isinstance(batch, bool | np.bool_):
        raise ValueError("batch must be True or False")
    return lo, hi


def _call(func: ObjectiveFn, X: NDArray[np.float64], batch: bool) -> NDArray[np.float64]:
    """Evaluate ``func`` at the rows of ``X`` ``(B, d)``; returns ``(B,)`` float64 values."""
    n = X.shape[0]
    if batch:
        y = np.asarray(func(X.copy()), dtype=np.float64)
        if y.shape != (n,):
            if y.size == n:
                y = y.reshape(n)
            else:
                raise ValueError(
                    f"func must return an array of shape ({n},) for a batch of shape "
                    f"{X.shape}, got shape {y.shape}"
                )
        return y
    return np.array([np.asarray(func(x.copy())).item() for x in X], dtype=np.float64)


# --------------------------------------------------------------------------------------------
# The algorithm
# --------------------------------------------------------------------------------------------


class _Direct:
    """State of one DIRECT-L run; every point ever sampled is the centre of one rectangle.

    Arrays (``cap`` rows, the first ``n`` in use, row = evaluation order): ``C`` centres in the
    unit cube ``(cap, d)``; ``L`` trisection counts ``(cap, d)``; ``F`` working values
    ``(cap,)`` (non-finite values replaced); ``Y`` raw values; ``X`` points in the box;
    ``ok`` finite-value flags; ``kmin`` ``min(L)``, the size-class index (longest side
    ``3**-kmin``); ``stamp`` insertion order into the class lists (ties).
    """

    def __init__(
        self,
        func: ObjectiveFn,
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        *,
        eps: float,
        batch: bool,
        capacity: int,
    ) -> None:
        self.func = func
        self.lower = lower
        self.upper = upper
        self.batch = batch
        self.eps = eps
        d = lower.size
        self.d = d
        # Gablonsky's mapping x = (c + l / (u - l)) * (u - l)  (DIRpreprc / DIRinfcn).
        self.scale = upper - lower
        self.shift = lower / self.scale
        # thirds[k] = 3**-k, computed like DIRinit (repeated multiplication by 3).
        nlev = (_MAX_DEPTH + 2) * d + 2
        thirds = np.empty(nlev)
        thirds[0] = 1.0
        help2 = 3.0
        for i in range(1, nlev):
            thirds[i] = 1.0 / help2
            help2 *= 3.0
        self.thirds = thirds  # also the longest side 3**-k of size class k
        cap = max(int(capacity), 2 * d + 2)
        self.C = np.empty((cap, d))
        self.X = np.empty((cap, d))
        self.L = np.zeros((cap, d), dtype=np.int16)
        self.F = np.empty(cap)
        self.Y = np.empty(cap)
        self.ok = np.zeros(cap, dtype=bool)
        self.kmin = np.zeros(cap, dtype=np.int16)
        self.stamp = np.zeros(cap, dtype=np.int64)
        self.n = 0
        self.next_stamp = 0
        self.nfev = 0
        self.n_batches = 0
        self.fmax = -math.inf  # largest finite value so far
        self.minf = math.inf  # best finite value so far
        self.minpos = 0
        self.bad: NDArray[np.intp] = np.empty(0, dtype=np.intp)  # rows with non-finite values

    # ---------------------------------------------------------------- storage
    def _reserve(self, extra: int) -> None:
        need = self.n + extra
        cap = self.F.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in ("C", "X", "L", "F", "Y", "ok", "kmin", "stamp"):
            old = getattr(self, name)
            arr = np.zeros((new,) + old.shape[1:], dtype=old.dtype)
            arr[: self.n] = old[: self.n]
            setattr(self, name, arr)

    def _evaluate(self, C: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """Evaluate the unit-cube points ``C`` ``(B, d)`` in one round.

        Returns the points in the box ``(B, d)``, the raw values ``(B,)`` and the working values
        ``(B,)``: non-finite values are replaced by the largest finite value found so far
        (Gablonsky's ``DIRSamplef``), ``inf`` while no finite value exists.
        """
        X = (C + self.shift) * self.scale
        np.clip(X, self.lower, self.upper, out=X)
        y = _call(self.func, X, self.batch)
        self.nfev += X.shape[0]
        self.n_batches += 1
        fin = np.isfinite(y)
        allfin = bool(fin.all())
        bmax = float(y.max()) if allfin else float(y[fin].max()) if fin.any() else -math.inf
        if bmax > self.fmax:
            self.fmax = bmax
            if self.bad.size:  # keep earlier non-finite points at the (new) maximum
                self.F[self.bad] = self.fmax
        work = y.copy()
        if not allfin:
            work[~fin] = self.fmax if self.fmax > -math.inf else math.inf
        return X, y, work

    # ---------------------------------------------------------------- selection
    def _select(self) -> NDArray[np.intp]:
        """Indices of the potentially optimal rectangles, largest size class first."""
        n = self.n
        kmin = self.kmin[:n]
        order = np.lexsort((self.stamp[:n], self.F[:n], kmin))
        ks = kmin[order]
        first = np.flatnonzero(np.concatenate(([True], ks[1:] != ks[:-1])))
        heads = order[first]
        heads = heads[self.kmin[heads] < _MAX_DEPTH]
        if heads.size == 0:
            return heads
        if not math.isfinite(self.minf):
            # No finite value yet: divide only the largest rectangle (Gablonsky's DIRChoose).
            return heads[:1]
        return heads[self._hull(heads)]

    def _hull(self, heads: NDArray[np.intp]) -> list[int]:
        """Gablonsky's ``DIRChoose`` on the class heads (sorted by decreasing size).

        Returns the positions (in ``heads``) of the potentially optimal ones, ascending.
        """
        m = heads.size
        if m == 1:
            return [0]
        f = self.F[heads]
        dd = self.thirds[self.kmin[heads]]
        comp = self.ok[heads]  # non-finite centres do not constrain the others
        thresh = min(self.minf - self.eps * abs(self.minf), self.minf)
        with np.errstate(divide="ignore", invalid="ignore"):
            S = (f[:, None] - f[None, :]) / (dd[:, None] - dd[None, :])
        # Larger rectangles i < j: all must have a larger value; their slopes bound K above.
        larger = np.triu(np.ones((m, m), dtype=bool), 1) & comp[:, None]
        bad_larger = np.any(larger & (S <= 0.0), axis=0)
        helplower = np.where(larger, S, np.inf).min(axis=0)
        Sl = S.tolist()
        fl = f.tolist()
        dl = dd.tolist()
        hl_l = helplower.tolist()
        bad_l = bad_larger.tolist()
        comp_l = comp.tolist()
        alive: list[int] = []  # accepted smaller rectangles that act as comparators
        out: list[int] = []
        for j in range(m - 1, -1, -1):
            if bad_l[j]:
                continue
            row = Sl[j]
            hg = 0.0
            rejected = False
            for i in alive:
                s = row[i]
                if s <= 0.0:
                    rejected = True
                    break
                if s > hg:
                    hg = s
            if rejected:
                continue
            hl = hl_l[j]
            if hg <= hl and not (fl[j] - hl * dl[j] > thresh):
                out.append(j)
                if comp_l[j]:
                    alive.append(j)
        out.reverse()
        return out

    # ---------------------------------------------------------------- division
    def _divide(self, R: NDArray[np.intp], with_centre: bool = False) -> None:
        """Sample and trisect the rectangles ``R`` (one evaluation round).

        ``with_centre``: the round also evaluates the centre of ``R[0]`` (initialisation).
        """
        d = self.d
        Lsel = self.L[R]  # (r, d)
        k = self.kmin[R]
        M = Lsel == k[:, None]
        rows, dims = np.nonzero(M)  # rectangle-major, coordinates ascending (scipy's order)
        npair = rows.size
        m = M.sum(axis=1)
        delta = self.thirds[k.astype(np.intp) + 1]
        prow = np.repeat(rows, 2)
        pdim = np.repeat(dims, 2)
        Cnew = self.C[R[prow]]
        Cnew[np.arange(2 * npair), pdim] += np.tile((1.0, -1.0), npair) * delta[prow]
        if with_centre:
            X, y, work = self._evaluate(np.concatenate([self.C[R[:1]], Cnew]))
            c0 = R[0]
            self.X[c0], self.Y[c0], self.F[c0] = X[0], y[0], work[0]
            self.ok[c0] = np.isfinite(y[0])
            if self.ok[c0]:
                self.minf, self.minpos = float(y[0]), int(c0)
            else:
                self.bad = np.append(self.bad, c0)
            X, y, work = X[1:], y[1:], work[1:]
        else:
            X, y, work = self._evaluate(Cnew)

        # Order of the longest sides of each rectangle by w = min(f(c+), f(c-)), stable.
        w = np.minimum(work[0::2], work[1::2])
        W = np.full((R.size, d), np.nan)
        W[rows, dims] = w
        srt = np.argsort(W, axis=1, kind="stable")
        rank = np.empty_like(srt)
        np.put_along_axis(rank, srt, np.broadcast_to(np.arange(d), srt.shape), axis=1)
        s = rank[rows, dims]
        # Children of the side ranked s are trisected along the sides ranked 0..s.
        Lpair = Lsel[rows] + (rank[rows] <= s[:, None]).astype(np.int16)
        Lchild = np.repeat(Lpair, 2, axis=0)
        Lpar = Lsel + M.astype(np.int16)

        # Insertion order into the class lists: per rectangle its children, then itself.
        block = 2 * m + 1
        bstart = np.cumsum(block) - block
        pstart = np.cumsum(m) - m
        base = self.next_stamp
        jj = np.arange(2 * npair)
        child_stamp = base + bstart[prow] + 2 * (jj // 2 - pstart[prow]) + (jj & 1)
        par_stamp = base + bstart + 2 * m
        self.next_stamp = base + int(block.sum())

        nb = 2 * npair
        self._reserve(nb)
        a, b = self.n, self.n + nb
        self.C[a:b] = Cnew
        self.X[a:b] = X
        self.Y[a:b] = y
        self.F[a:b] = work
        fin = np.isfinite(y)
        self.ok[a:b] = fin
        self.L[a:b] = Lchild
        self.kmin[a:b] = Lchild.min(axis=1)
        self.stamp[a:b] = child_stamp
        self.L[R] = Lpar
        self.kmin[R] = Lpar.min(axis=1)
        self.stamp[R] = par_stamp
        self.n = b
        if not fin.all():
            self.bad = np.concatenate([self.bad, a + np.flatnonzero(~fin)])
        # New minimum: the first strictly better finite value in sampling order.
        if fin.any():
            cand = np.where(fin, y, np.inf)
            i = int(np.argmin(cand))
            if cand[i] < self.minf:
                self.minf, self.minpos = float(cand[i]), a + i

    def initialise(self) -> None:
        self._reserve(1)
        self.C[0] = 0.5
        self.L[0] = 0
        self.n = 1
        self._divide(np.array([0], dtype=np.intp), with_centre=True)

    # ---------------------------------------------------------------- measures of S_min
    def min_volume(self) -> float:
        s = int(self.L[self.minpos].sum())
        return float(self.thirds[s]) if s < self.thirds.size else 0.0

    def min_size(self) -> float:
        return float(self.thirds[self.kmin[self.minpos]])


_SUCCESS = {
    STATUS_VOL_TOL: "The volume of the hyperrectangle containing the lowest function value found "
    "is below vol_tol={}",
    STATUS_LEN_TOL: "The side length measure of the hyperrectangle containing the lowest function "
    "value found is below len_tol={}",
}


def minimize(
    func: ObjectiveFn,
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    maxfun: int = 1000,
    maxiter: int | None = None,
    eps: float = 1e-4,
    vol_tol: float = 1e-16,
    len_tol: float = 1e-6,
    batch: bool = True,
) -> DirectResult:
    """Minimise ``func`` over the box ``[lower, upper]`` with batched DIRECT-L.

    Gablonsky & Kelley's (2001) locally biased DIRECT-L form of the DIRECT of Jones, Perttunen &
    Stuckman (1993).  See the module docstring for the algorithm.  Every iteration's new points
    are evaluated in one call.

    Parameters
    ----------
    func
        ``batch=True``: maps an ``(B, d)`` array of points in the box to a ``(B,)`` array of
        values (``(B, 1)`` is accepted).  ``batch=False``: called once per point with a ``(d,)``
        array, returning a float.  Points are always strictly inside the box.
    lower, upper
        ``(d,)`` finite bounds, ``lower < upper``.
    maxfun
        Evaluation budget.  As in scipy (Gablonsky's code) it is checked after every iteration,
        and the run stops once ``nfev >= maxfun``; the last iteration can therefore overshoot by
        up to one iteration's batch, and the initialisation (``2d + 1`` points) plus one further
        iteration are always performed.
    maxiter
        Maximum number of iterations ``nit``, the initial sampling being iteration 1; ``None``
        means no limit.  (scipy 1.17's ``direct(maxiter=m)`` performs one iteration less and
        reports ``nit=m``; the tests' scipy wrapper compensates.)
    eps
        Jones's epsilon: minimal relative improvement ``f_j - K d_j <= f_min - eps |f_min|``.
    vol_tol
        Stop when the volume (relative to the box) of the rectangle containing the best point is
        ``<= vol_tol``.
    len_tol
        Stop when the size measure of that rectangle is ``<= len_tol``: its longest side in the
        unit cube, ``3**-min(L)``.  (This is the quantity scipy 1.17 compares with
        ``locally_biased=True``; its documentation calls it "half of the maximal side length".)
    batch
        See ``func``.  Both modes give identical results.

    Returns
    -------
    DirectResult
        ``x`` ``(d,)``, ``fun``, ``nfev``, ``nit``, ``n_batches``, ``message``, ``success``,
        ``status`` and the history ``X`` ``(nfev, d)``, ``y`` ``(nfev,)``.

    Notes
    -----
    Non-finite values (NaN, +-inf) are handled like Gablonsky's infeasible points: the point is
    never reported as the minimum, its rectangle is ranked with the largest finite value found
    so far (updated as that maximum grows; ``inf`` while no finite value exists), it does not
    constrain the choice of potentially optimal rectangles, and while no finite value exists
    only the largest rectangle is divided.  Gablonsky's ``DIRReplaceInf`` (borrowing the value
    of a nearby finite point) and his automatic budget extension are not implemented.  scipy's
    wrapper does not flag non-finite values at all.  ``y`` keeps the raw values.
    """
    lo, hi = _check_inputs(func, lower, upper, maxfun, maxiter, eps, vol_tol, len_tol, batch)
    maxfun = int(maxfun)
    maxiter = None if maxiter is None else int(maxiter)
    d = lo.size
    state = _Direct(
        func,
        lo,
        hi,
        eps=float(eps),
        batch=bool(batch),
        capacity=maxfun + 4 * d + 2,
    )
    state.initialise()
    nit = 1
    status = 0
    message = ""
    while status == 0:
        if maxiter is not None and nit >= maxiter:
            status = STATUS_MAXITER
            break
        R = state._select()
        if R.size == 0:
            status = STATUS_MAX_DEPTH
            break
        state._divide(R)
        nit += 1
        if state.min_volume() <= vol_tol:
            status = STATUS_VOL_TOL
        elif state.min_size() <= len_tol:
            status = STATUS_LEN_TOL
        elif state.nfev >= maxfun:
            status = STATUS_MAXFUN

    if status == STATUS_MAXFUN:
        message = f"Number of function evaluations done is larger than maxfun={maxfun}"  # scipy's
    elif status == STATUS_MAXITER:
        message = f"Number of iterations is larger than maxiter={maxiter}"
    elif status == STATUS_MAX_DEPTH:
        message = "Maximum number of levels has been reached."
    else:
        tol = {STATUS_VOL_TOL: vol_tol, STATUS_LEN_TOL: len_tol}
        message = _SUCCESS[status].format(tol[status])
    found = math.isfinite(state.minf)
    if not found:
        message += " No finite function value was found."
    n = state.n
    X = state.X[:n].copy()
    y = state.Y[:n].copy()
    x = X[state.minpos].copy()
    for arr in (X, y, x):
        arr.setflags(write=False)
    return DirectResult(
        x=x,
        fun=float(state.minf),
        nfev=state.nfev,
        nit=nit,
        n_batches=state.n_batches,
        message=message,
        success=bool(found and status >= STATUS_VOL_TOL),
        status=status,
        X=X,
        y=y,
    )
