"""Side-by-side benchmark of the hot path: ``python -m mbmf.bench [--quick] [--json FILE]``.

Everything is measured in one run, so that a shared, noisy machine affects both sides of a
comparison alike:

* ``J_L(theta)`` of the package (batched over policies and particles) against the
  straightforward reference (GPy ``predict`` for each GP at each step, one policy at a time),
  same model, same particles, same noise draws; their agreement and the speed-up;
* the floating-point rate of the hot path against this machine's own GEMM rate (one BLAS
  thread, as the trials run);
* the rate of the hot path's main GEMM alone at its own (thin) shape, which is what this
  BLAS reaches on those matrices, and where the rest of the hot path's time goes (its
  stages timed inside ``J_L``);
* for sparse GPs, how far the fast path and GPy's ``predict`` each are from the same
  posterior evaluated in extended precision (``numpy.longdouble``), which tells their
  round-off apart;
* ``J_L`` with and without the zeroing of tiny kernel values (:data:`mbmf.models.gp.TINY_KERNEL`),
  which must give identical values;
* the bound on that speed-up set by the hardware: the reference's time over the time the
  hot path's GEMMs would take at this machine's own GEMM rate (both sides do the same
  arithmetic, so a speed-up above the bound would need fewer operations, not faster ones);
* the wall time of one MBMF and one MB iteration at the package's default (paper-scale)
  settings and at the ``fast`` preset (:data:`mbmf.config.PRESETS`), on both tasks, broken
  down into model fit, surface fit and acquisition;
* how ``J_L``'s cost grows with the dynamics data set (100 to 3000 transitions) and the
  number of particles, with the fitted power law, for exact and sparse GPs, and the accuracy
  of the sparse model against the exact one.

``--quick`` measures the same at small sizes (:data:`QUICK`; the iterations at the fast preset
only), in about a minute on two cores.

``--trials [--candidate FIELD=VALUE ...] [--baseline [FIELD=VALUE ...]] [--task T] [--seed S]``
runs whole MB and MBMF (F=1) trials instead, version :data:`BASELINE_VERSION`'s defaults (or
the baseline settings; ``--baseline`` alone: this version's) against this version's (or the
candidate settings), one after the other on the same design seed, and breaks each down into
the dynamics refits, the policy searches and the surface fits (:func:`bench_trials`).
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

import mbmf
from mbmf.config import Config, preset_settings
from mbmf.loop import run_trial
from mbmf.model_cost import ModelCost, draw_common_noise, reference_model_cost
from mbmf.models import GPDynamics
from mbmf.models import kernels as _kernels
from mbmf.models.gp import PREDICT_STAGES, GPPredictor, floor_log_kernel, zero_tiny
from mbmf.paths import figures_dir
from mbmf.results import comparable
from mbmf.task import Task, make_task, rollout
from mbmf.types import Transitions

__all__ = ["FULL", "QUICK", "Sizes", "main", "run_benchmark"]


@dataclass(frozen=True)
class Sizes:
    """The sizes of one benchmark run: the same measurements, smaller for ``--quick``."""

    gemm_n: int  # GEMM matrices (n x n)
    jl_points: int  # transitions of the J_L models (the sparse one; exact: at most exact_points)
    exact_points: int
    jl_batch: int  # policies per batched J_L call, at 20 particles and a sparse GP
    jl_reference: int  # policies evaluated by the one-at-a-time reference
    presets: tuple[str, ...]  # the presets whose iterations are timed
    iterations: int  # timed iterations per trial
    unzeroed: bool  # time an MBMF iteration without the zeroing too
    scaling_sizes: tuple[int, ...]  # data-set sizes of the scaling study
    scaling_particles: tuple[int, ...]
    scaling_rows: int  # batch x particles of a scaling call
    accuracy_tasks: tuple[str, ...]
    accuracy_train: int
    accuracy_exact: int
    refit_tasks: tuple[str, ...]
    refit_rollouts: int
    refit_restarts: int | None  # restarts of the first fit (None: GPDynamics's default)
    inducing: int  # inducing inputs of the scaling, accuracy and refit models (0: the default's)
    min_time: float  # seconds of repeated calls per side-by-side timing


FULL = Sizes(
    gemm_n=2000,
    jl_points=0,  # 0: the default settings' gp_max_points
    exact_points=1000,
    jl_batch=256,
    jl_reference=5,
    presets=("paper", "fast"),
    iterations=4,
    unzeroed=True,
    scaling_sizes=(100, 300, 1000, 3000),
    scaling_particles=(5, 10, 20, 40),
    scaling_rows=2048,
    accuracy_tasks=("point-mass", "arm-push"),
    accuracy_train=1000,
    accuracy_exact=300,
    refit_tasks=("point-mass", "arm-push"),
    refit_rollouts=25,
    refit_restarts=None,
    inducing=0,
    min_time=2.0,
)
QUICK = Sizes(
    gemm_n=1000,
    jl_points=200,
    exact_points=150,
    jl_batch=16,
    jl_reference=1,
    presets=("fast",),
    iterations=1,
    unzeroed=False,
    scaling_sizes=(100, 300),
    scaling_particles=(5, 10, 20),
    scaling_rows=256,
    accuracy_tasks=("point-mass",),
    accuracy_train=200,
    accuracy_exact=100,
    refit_tasks=("point-mass",),
    refit_rollouts=5,
    refit_restarts=0,
    inducing=30,
    min_time=0.5,
)


def _timeit(fn, min_time: float = 0.3, max_reps: int = 50) -> float:
    """Best-of-repeats wall time of ``fn()`` in seconds (one warm-up call)."""
    fn()
    best, total, reps = np.inf, 0.0, 0
    while total < min_time and reps < max_reps:
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        best, total, reps = min(best, dt), total + dt, reps + 1
    return best


def _timeit_pair(fa, fb, min_time: float = 2.0, min_reps: int = 3, max_reps: int = 20):
    """Best wall times of ``fa()`` and ``fb()`` called in turn, the order swapped every
    round (after one warm-up call each), so that the noise of a shared machine and any
    advantage of going first or second fall on both alike."""
    fa(), fb()
    fns = (fa, fb)
    best, total, reps = [np.inf, np.inf], 0.0, 0
    while reps < min_reps or (total < min_time and reps < max_reps):
        for j in (0, 1) if reps % 2 == 0 else (1, 0):
            t0 = time.perf_counter()
            fns[j]()
            dt = time.perf_counter() - t0
            best[j], total = min(best[j], dt), total + dt
        reps += 1
    return best[0], best[1]


def gemm_gflops(n: int = 2000) -> float:
    """Achieved fp64 GEMM rate (GFLOP/s) of ``n x n`` matrices with the current BLAS threads."""
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((n, n)), rng.standard_normal((n, n))
    return 2.0 * n**3 / _timeit(lambda: a @ b, min_time=1.0, max_reps=10) / 1e9


def collect(task: Task, n_transitions: int, seed: int = 0) -> Transitions:
    """Transitions from random policies ``theta ~ N(0, I)`` on the real system."""
    rng = np.random.default_rng(seed)
    n_roll = int(np.ceil(n_transitions / task.horizon))
    parts = [rollout(task, th).transitions() for th in task.sample_theta(rng, n_roll)]
    data = Transitions.concatenate(parts)
    return Transitions(*(x[:n_transitions] for x in (data.states, data.actions, data.next_states)))


def predictor_flops(model: GPDynamics, rows: int) -> float:
    """Floating-point operations of one batched prediction of ``rows`` inputs (GEMMs only)."""
    p = model.predictor
    n_out, N, D = p.X.shape
    per_gp = 2.0 * rows * N * (D + 2) + 2.0 * rows * N * (N + 1) + 2.0 * rows * N
    return n_out * per_gp


def bench_jl(
    task: Task,
    model: GPDynamics,
    n_particles: int,
    batch: int,
    n_ref: int,
    gemm: float,
    min_time: float = 2.0,
) -> dict:
    """Fast ``J_L`` against the GPy reference on the same model and noise; ``gemm`` is the
    machine's GEMM rate (GFLOP/s), which bounds the speed-up at equal arithmetic."""
    noise = draw_common_noise(np.random.default_rng(1), task.horizon, n_particles, task.state_dim)
    thetas = task.sample_theta(np.random.default_rng(2), batch)
    fast = ModelCost(task, model, noise, cache=False)
    # The same J_L without zeroing tiny kernel values, timed side by side.
    plain_model = copy.copy(model)
    plain_model.predictor = StagedPredictor(model.predictor, zeroing=False)
    plain = ModelCost(task, plain_model, noise, cache=False)
    t_fast, t_plain = (
        t / batch for t in _timeit_pair(lambda: fast(thetas), lambda: plain(thetas), min_time)
    )
    values = fast(thetas)
    t0 = time.perf_counter()
    ref = np.array([reference_model_cost(task, model, noise, th)[0] for th in thetas[:n_ref]])
    t_ref = (time.perf_counter() - t0) / n_ref
    rows = batch * n_particles
    flops = task.horizon * predictor_flops(model, rows) / batch
    out = {
        "n_points": int(model.predictor.X.shape[1]),
        "n_particles": n_particles,
        "batch": batch,
        "jl_fast_ms": 1e3 * t_fast,
        "jl_reference_ms": 1e3 * t_ref,
        "jl_speedup_vs_gpy": t_ref / t_fast,
        "max_rel_diff": _max_rel(values[:n_ref], ref),
        "hot_path_gflops": flops / t_fast / 1e9,
        # The reference against the hot path's GEMMs alone at the GEMM rate.
        "jl_speedup_bound": t_ref / (flops / (gemm * 1e9)),
        # The rate of the hot path's main GEMM alone, at its own shape.
        "shape_gemm_gflops": shape_gemm_gflops(model, min(rows, fast.max_rows)),
        "jl_no_flush_ms": 1e3 * t_plain,
        "flush_identical": bool(np.array_equal(plain(thetas), values)),
        # The same on policies drawn across the whole search box, as DIRECT samples them,
        # whose particles leave the data.
        **_box_policies(task, fast, plain, batch, min_time),
        **stage_times(fast, thetas, 5 if min_time >= 2.0 else 2),
        **_native_pair(task, model, noise, thetas, fast, min_time),
    }
    if model.predictor.quadratic and np.finfo(np.longdouble).eps < np.finfo(float).eps:
        exact = ExtendedPrecisionPosterior(model)
        hp = np.array([reference_model_cost(task, exact, noise, th)[0] for th in thetas[:n_ref]])
        out["gpy_vs_extended_precision"] = _max_rel(ref, hp)
        out["fast_vs_extended_precision"] = _max_rel(values[:n_ref], hp)
        if "jl_native_ms" in out:  # the compiled exp's J_L against the same value
            other = copy.copy(model)
            other.predictor = replace(model.predictor, kernels="native")
            native = ModelCost(task, other, noise, cache=False)(thetas[:n_ref])
            out["native_vs_extended_precision"] = _max_rel(native, hp)
        out["longdouble_eps"] = float(np.finfo(np.longdouble).eps)
    return out


def _native_pair(
    task: Task,
    model: GPDynamics,
    noise: np.ndarray,
    thetas: np.ndarray,
    fast: ModelCost,
    min_time: float,
) -> dict:
    """``J_L`` with the kernel's exp in numpy (``fast``) and in the compiled loops
    (``Config.gp_kernels="native"``, the same posterior), timed side by side (ms per policy),
    and their largest relative difference; empty where :mod:`mbmf._native` is not built."""
    if _kernels.native is None:
        return {}
    other = copy.copy(model)
    other.predictor = replace(model.predictor, kernels="native")
    native = ModelCost(task, other, noise, cache=False)
    t_numpy, t_native = _timeit_pair(lambda: fast(thetas), lambda: native(thetas), min_time)
    # The exp alone, in place on log-kernel values of J_L's range, side by side.
    x = -np.random.default_rng(4).uniform(0.0, 30.0, 100_000)
    buf = np.empty_like(x)

    def numpy_exp():
        np.copyto(buf, x)
        np.exp(buf, out=buf)

    def native_exp():
        np.copyto(buf, x)
        _kernels.native.exp_inplace(buf)

    e_numpy, e_native = _timeit_pair(numpy_exp, native_exp, min_time / 4)
    return {
        "jl_numpy_exp_ms": 1e3 * t_numpy / len(thetas),
        "jl_native_ms": 1e3 * t_native / len(thetas),
        "native_vs_numpy": _max_rel(native(thetas), fast(thetas)),
        "native_path": _kernels.native.path(),
        # ns per element, the copy included
        "exp_numpy_ns": 1e9 * e_numpy / x.size,
        "exp_native_ns": 1e9 * e_native / x.size,
    }


def _box_policies(
    task: Task, fast: ModelCost, plain: ModelCost, batch: int, min_time: float = 2.0
) -> dict:
    """``J_L`` with and without zeroing tiny kernel values on ``batch`` policies uniform in
    the policy box (ms per policy) and whether the two agree bit for bit."""
    rng = np.random.default_rng(3)
    thetas = rng.uniform(task.theta_low, task.theta_high, (batch, task.n_params))
    t_fast, t_plain = _timeit_pair(lambda: fast(thetas), lambda: plain(thetas), min_time)
    return {
        "box_jl_ms": 1e3 * t_fast / batch,
        "box_jl_no_flush_ms": 1e3 * t_plain / batch,
        "box_flush_identical": bool(np.array_equal(fast(thetas), plain(thetas))),
    }


def _max_rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), np.finfo(float).tiny)))


class StagedPredictor:
    """:meth:`mbmf.models.gp.GPPredictor.predict` run stage by stage (its methods, in its
    order), so that the benchmark can time each stage (``stages``: seconds added per stage
    of :data:`~mbmf.models.gp.PREDICT_STAGES`) and run it without zeroing tiny kernel values
    (``zeroing=False``: the same results, slower where particles leave the data). Every
    other attribute is the predictor's."""

    def __init__(
        self, predictor: GPPredictor, stages: dict[str, float] | None = None, zeroing: bool = True
    ) -> None:
        self.predictor, self.stages, self.zeroing = predictor, stages, zeroing

    def __getattr__(self, name: str):
        if name == "predictor":  # not set yet (e.g. while unpickling)
            raise AttributeError(name)
        return getattr(self.predictor, name)

    def predict(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, t = self.predictor, [time.perf_counter()]

        def lap(stage: str) -> None:
            now = time.perf_counter()
            if self.stages is not None:
                self.stages[stage] = self.stages.get(stage, 0.0) + now - t[0]
            t[0] = now

        Zaug = p.inputs(Z)
        lap("inputs")
        Kx = p.log_kernel(Zaug)
        lap("log-kernel GEMM")
        for i in range(p.n_out):
            K = Kx[i]
            # The predictor's own exp (numpy's or the compiled one, :attr:`GPPredictor.kernels`),
            # with the floor and the flush as separate stages: elementwise, so the same bits as
            # the compiled path's fused pass.
            if self.zeroing and p.may_underflow(Zaug, i):
                floor_log_kernel(K)
                lap("flush")
                _kernels.exp_inplace(K, p.kernels)
                lap("exp")
                zero_tiny(K)
                lap("flush")
            else:
                _kernels.exp_inplace(K, p.kernels)
                lap("exp")
        G = p.project(Kx)
        lap("GEMM")
        quad = p.quadratic_form(Kx, G)
        lap("row sums")
        out = p.assemble(G, quad)
        lap("assemble")
        return out


def stage_times(cost: ModelCost, thetas: np.ndarray, repeats: int = 5) -> dict:
    """Where ``J_L``'s time goes: the stages of
    :meth:`mbmf.models.gp.GPPredictor.predict` timed inside ``cost(thetas)``
    (:class:`StagedPredictor`), in ms per policy, from the fastest of ``repeats`` calls; the
    rest (features, policy, sampling, running cost, normalisation) is ``"outside the GPs"``.
    The staged run must give the predictor's own results bit for bit (checked)."""
    values = cost(thetas)  # warm-up
    model = cost.model
    staged = copy.copy(cost)
    staged.model = copy.copy(model)
    best = None
    for _ in range(repeats):
        stages: dict[str, float] = {}
        staged.model.predictor = StagedPredictor(model.predictor, stages)
        t0 = time.perf_counter()
        out = staged(thetas)
        total = time.perf_counter() - t0
        if not np.array_equal(out, values):
            raise AssertionError("the staged predictor differs from GPPredictor.predict")
        if best is None or total < best[0]:
            best = (total, stages)
    total, stages = best
    ordered = {k: stages.get(k, 0.0) for k in PREDICT_STAGES}
    ordered["outside the GPs"] = total - sum(stages.values())
    per = 1e3 / len(thetas)
    return {"stages_ms": {k: v * per for k, v in ordered.items()}, "stages_total_ms": total * per}


class ExtendedPrecisionPosterior:
    """The posterior of fitted sparse GPy GPs evaluated in ``numpy.longdouble``.

    GPy's ``predict`` and :class:`~mbmf.models.gp.GPPredictor` both evaluate
    ``k(z) a`` and ``k** - k(z) A k(z)^T`` (``a``, ``A`` GPy's ``woodbury_vector`` and
    ``woodbury_inv``) in float64, where the difference loses digits to cancellation. Here
    the kernel is built from the exact differences ``z - x`` and both forms are summed in
    extended precision from the same float64 posterior, then rounded to float64: the value
    that both approximate. Offers ``predict_gpy`` so that
    :func:`~mbmf.model_cost.reference_model_cost` can roll it out. Meaningful only where
    ``numpy.longdouble`` is wider than float64 (x86-64: 64-bit mantissa); the benchmark
    skips it elsewhere. After a numpy fit it evaluates the GPy models rebuilt from the
    fitted hyperparameters (:attr:`~mbmf.models.gp.GPDynamics.models`), as
    ``predict_gpy`` does.
    """

    def __init__(self, model: GPDynamics) -> None:
        ld = np.longdouble
        self.model = model
        self.parts = []
        for gp in model.models:
            D = gp.X.shape[1]
            ell = (np.asarray(gp.kern.lengthscale, float) * np.ones(D)).astype(ld)
            self.parts.append(
                (
                    np.asarray(gp.Z, float).astype(ld) / ell,
                    ell,
                    np.asarray(gp.posterior.woodbury_vector, float)[:, 0].astype(ld),
                    np.asarray(gp.posterior.woodbury_inv, float).astype(ld),
                    ld(float(gp.kern.variance.values[0])),
                    ld(float(gp.likelihood.variance.values[0])),
                )
            )

    def predict_gpy(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance of ``s_{k+1}`` like :meth:`GPDynamics.predict_gpy`."""
        m = self.model
        Zn = m.normalise_inputs(states, actions).astype(np.longdouble)
        mean = np.empty((Zn.shape[0], len(self.parts)))
        var = np.empty_like(mean)
        for i, (X, ell, a, A, s2, noise) in enumerate(self.parts):
            k = s2 * np.exp(-0.5 * (((Zn / ell)[:, None, :] - X[None]) ** 2).sum(-1))
            mean[:, i] = (k @ a).astype(float)
            quad = np.einsum("bj,jk,bk->b", k, A, k)
            var[:, i] = (np.maximum(s2 - quad, np.longdouble(1e-15)) + noise).astype(float)
        return states + m.y_mean + mean * m.y_std, var * m.y_std**2


def shape_gemm_gflops(model: GPDynamics, rows: int) -> float:
    """Rate (GFLOP/s) of the hot path's main GEMM alone, ``(rows x N) @ (N x N + 1)`` with
    ``N`` the GP's training (or inducing) points, on random data of that shape: what this
    BLAS reaches on the hot path's shapes, against the square GEMM of :func:`gemm_gflops`."""
    N = model.predictor.X.shape[1]
    rng = np.random.default_rng(0)
    a, b = rng.random((rows, N)), rng.random((N, N + 1))
    return 2.0 * rows * N * (N + 1) / _timeit(lambda: a @ b, min_time=0.3, max_reps=200) / 1e9


def bench_iterations(
    task_name: str, iterations: int, seed: int = 0, preset: str = "paper", unzeroed: bool = False
) -> dict:
    """Per-iteration wall time of MBMF (F=1) and MB at the settings of ``preset``.

    With ``unzeroed``, MBMF runs a second time right after with tiny kernel values left as
    they are (``"mbmf, no zeroing"``; ``"identical"``: whether its records equal the first
    run's, as they must).
    """
    out = {}
    settings = preset_settings(preset)
    runs = [("mbmf", None), ("mb", None)]
    if unzeroed:
        runs.insert(1, ("mbmf, no zeroing", _unzeroed_model))
    results = {}
    for name, factory in runs:
        method = name.split(",")[0]
        cfg = Config(
            task=task_name, method=method, F=1, iterations=iterations, seed=seed, **settings
        )
        res = results[name] = run_trial(cfg, model_factory=factory)
        its = [r for r in res.records if r.iteration > 0]
        parts = {
            k: float(np.mean([getattr(r, k) for r in its]))
            for k in ("t_model", "t_surface", "t_acquisition", "t_rollout")
        }
        parts["total"] = float(sum(parts.values()))
        parts["n_jl"] = float(np.mean([r.n_jl for r in its]))
        out[name] = parts
    if unzeroed:
        same = comparable(results["mbmf"]) == comparable(results["mbmf, no zeroing"])
        out["mbmf, no zeroing"]["identical"] = bool(same)
    return out


class _UnzeroedGPDynamics(GPDynamics):
    """:class:`GPDynamics` whose predictor leaves tiny kernel values as they are."""

    def fit(self, data: Transitions, rng: np.random.Generator):
        info = super().fit(data, rng)
        self.predictor = StagedPredictor(self.predictor, zeroing=False)
        return info


def _unzeroed_model(cfg: Config) -> GPDynamics:
    """The trials' dynamics model (:meth:`GPDynamics.from_config`) without the zeroing."""
    return _UnzeroedGPDynamics.from_config(cfg)


def bench_scaling(
    task: Task, sizes: list[int], particles: list[int], inducing: int, call_rows: int = 2048
) -> dict:
    """``J_L`` time per policy against data-set size and particle count, with power laws;
    ``call_rows`` (policies x particles) per batched call where one policy is cheap."""
    data = collect(task, max(sizes), seed=3)
    rows = []
    for kind, ind in (("exact", None), ("sparse", inducing)):
        for n in sizes:
            sub = Transitions(data.states[:n], data.actions[:n], data.next_states[:n])
            model = GPDynamics(max_points=n, restarts=0, max_iters=0, inducing=ind)
            model.fit(sub, np.random.default_rng(0))  # cost does not depend on the values
            for p in particles if n == sizes[len(sizes) // 2] else [particles[-2]]:
                # Enough policies to amortise the per-step overhead, few where one is slow.
                batch = max(1, call_rows // p) if (ind or n <= 300) else 8
                noise = draw_common_noise(np.random.default_rng(1), task.horizon, p, task.state_dim)
                thetas = task.sample_theta(np.random.default_rng(2), batch)
                jl = ModelCost(task, model, noise, cache=False)
                t = _timeit(lambda jl=jl, thetas=thetas: jl(thetas), 0.2, 3) / batch
                rows.append({"model": kind, "n_transitions": n, "n_particles": p, "jl_ms": 1e3 * t})
    laws = {}
    for kind in ("exact", "sparse"):
        pn = [r for r in rows if r["model"] == kind and r["n_particles"] == particles[-2]]
        pp = [
            r for r in rows if r["model"] == kind and r["n_transitions"] == sizes[len(sizes) // 2]
        ]
        laws[kind] = {
            "exponent_in_transitions": _slope(
                [r["n_transitions"] for r in pn], [r["jl_ms"] for r in pn]
            ),
            "exponent_in_particles": _slope(
                [r["n_particles"] for r in pp], [r["jl_ms"] for r in pp]
            ),
        }
    return {"rows": rows, "power_laws": laws}


def _slope(x, y) -> float:
    if len(x) < 2:
        return float("nan")
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def bench_sparse_accuracy(task: Task, n_train: int, inducing: int, exact_points: int) -> dict:
    """One-step accuracy and ``J_L`` fidelity of the sparse model against the exact one."""
    train = collect(task, n_train, seed=4)
    test = collect(task, 500, seed=5)
    thetas = task.sample_theta(np.random.default_rng(6), 30)
    J = np.array([rollout(task, th).cost for th in thetas])
    noise = draw_common_noise(np.random.default_rng(1), task.horizon, 20, task.state_dim)
    out = {}
    for kind, kw in (
        ("exact", dict(max_points=exact_points)),
        ("sparse", dict(max_points=n_train, inducing=inducing)),
    ):
        model = GPDynamics(restarts=0, max_iters=100, **kw)
        t0 = time.perf_counter()
        model.fit(train, np.random.default_rng(0))
        t_fit = time.perf_counter() - t0
        mu, _ = model.predict(test.states, test.actions)
        scale = (test.next_states - test.states).std(0)
        nrmse = np.sqrt(((mu - test.next_states) ** 2).mean(0)) / np.where(scale > 0, scale, 1)
        jl = ModelCost(task, model, noise)(thetas)
        from scipy.stats import spearmanr

        out[kind] = {
            "n_points": int(model.predictor.X.shape[1]),
            "fit_s": t_fit,
            "one_step_nrmse_mean": float(nrmse.mean()),
            "spearman_jl_vs_true_cost": float(spearmanr(jl, J)[0]),
        }
    return out


def bench_refit(
    task: Task, n_rollouts: int, inducing: int, max_points: int, restarts: int | None = None
) -> dict:
    """Dynamics-model fits with GPy's optimiser against :func:`mbmf.models.vfe.fit_vfe`,
    side by side on the same data: the first fit (with restarts) on 3 rollouts, then warm
    refits as the data grow one rollout at a time (as in MB and MBMF(F=1)). Every warm refit
    of both starts from the same hyperparameters (those of GPy's previous fit), so each pair
    is one comparison, not two diverging chains."""
    rng = np.random.default_rng(0)
    parts = [rollout(task, th).transitions() for th in task.sample_theta(rng, n_rollouts)]
    extra = {} if restarts is None else {"restarts": restarts}
    models = {b: GPDynamics(max_points=max_points, inducing=inducing, fit_backend=b, **extra)
              for b in ("gpy", "numpy")}  # fmt: skip
    out = {b: {"refit_times": [], "refit_log_likelihoods": []} for b in models}
    for backend, model in models.items():
        t0 = time.perf_counter()
        first = model.fit(Transitions.concatenate(parts[:3]), np.random.default_rng(1))
        out[backend]["first_fit_s"] = time.perf_counter() - t0
        out[backend]["first_fit_log_likelihood"] = first.log_likelihood
    for n in range(4, n_rollouts + 1):
        data = Transitions.concatenate(parts[:n])
        start = models["gpy"].hyperparameters
        for backend, model in models.items():
            model.warm_start(start)
            t0 = time.perf_counter()
            info = model.fit(data, np.random.default_rng(n))
            out[backend]["refit_times"].append(time.perf_counter() - t0)
            out[backend]["refit_log_likelihoods"].append(info.log_likelihood)
    for backend in models:
        out[backend]["refit_s_mean"] = float(np.mean(out[backend].pop("refit_times")))
    g, n = out["gpy"], out["numpy"]
    out["first_fit_speedup"] = g["first_fit_s"] / n["first_fit_s"]
    out["refit_speedup"] = g["refit_s_mean"] / n["refit_s_mean"]
    diff = np.subtract(n["refit_log_likelihoods"], g["refit_log_likelihoods"])
    tol = 1e-6 * np.abs(g["refit_log_likelihoods"])
    out["log_likelihood_diff_min"] = float(diff.min())  # numpy minus GPy, per refit
    out["log_likelihood_diff_max"] = float(diff.max())
    out["numpy_better_refits"] = int((diff > tol).sum())
    out["gpy_better_refits"] = int((-diff > tol).sum())
    return out


def run_refit(quick: bool, log=print) -> dict:
    """:func:`bench_refit` at the default settings on the tasks of the sizes (:data:`FULL`:
    both, :data:`QUICK`: the point mass), each summarised in a line."""
    cfg, sizes = Config(), QUICK if quick else FULL
    out = {}
    for name in sizes.refit_tasks:
        r = bench_refit(
            make_task(name),
            sizes.refit_rollouts,
            sizes.inducing or cfg.gp_inducing or 100,
            cfg.gp_max_points,
            sizes.refit_restarts,
        )
        g, n = r["gpy"], r["numpy"]
        log(
            f"{name}: first fit GPy {g['first_fit_s']:.2f} s, numpy {n['first_fit_s']:.2f} s "
            f"({r['first_fit_speedup']:.1f}x); warm refits GPy {g['refit_s_mean']:.2f} s, "
            f"numpy {n['refit_s_mean']:.2f} s ({r['refit_speedup']:.1f}x); log-likelihood "
            f"numpy - GPy from {r['log_likelihood_diff_min']:.2f} to "
            f"{r['log_likelihood_diff_max']:.2f} (better: numpy {r['numpy_better_refits']}, "
            f"GPy {r['gpy_better_refits']} of {len(g['refit_log_likelihoods'])} refits)"
        )
        out[name] = r
    return out


def plot_scaling(scaling: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = scaling["rows"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for kind, style in (("exact", "o-"), ("sparse", "s--")):
        p_ref = max(
            r["n_particles"]
            for r in rows
            if r["model"] == kind and sum(q["n_particles"] == r["n_particles"] for q in rows) > 2
        )
        pn = sorted(
            (r["n_transitions"], r["jl_ms"])
            for r in rows
            if r["model"] == kind and r["n_particles"] == p_ref
        )
        axes[0].loglog(*zip(*pn, strict=True), style, label=f"{kind} GP ({p_ref} particles)")
        n_mid = sorted({r["n_transitions"] for r in rows})[
            len({r["n_transitions"] for r in rows}) // 2
        ]
        pp = sorted(
            (r["n_particles"], r["jl_ms"])
            for r in rows
            if r["model"] == kind and r["n_transitions"] == n_mid
        )
        axes[1].loglog(*zip(*pp, strict=True), style, label=f"{kind} GP ({n_mid} transitions)")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for ax, key in ((axes[0], "n_transitions"), (axes[1], "n_particles")):
        ax.set_xticks(sorted({r[key] for r in rows}))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
    axes[0].set_xlabel("dynamics data set (transitions)")
    axes[1].set_xlabel("particles")
    for ax in axes:
        ax.set_ylabel("J_L per policy (ms)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Cost of the model-based cost J_L (point mass, 50 steps)")
    fig.tight_layout()
    from mbmf.plots import save

    save(fig, path.stem, dpi=120, folder=path.parent)  # PNG and PDF, no timestamps
    plt.close(fig)


def machine_info() -> dict:
    """Python version, processor, CPU count and the BLAS libraries loaded (for the JSON)."""
    return {
        "python": platform.python_version(),
        "processor": platform.processor() or platform.machine(),
        "cpus": _cpu_count(),
        "blas": [
            {k: i.get(k) for k in ("internal_api", "version", "architecture", "num_threads")}
            for i in threadpool_info()
        ],
    }


def jl_particle_runs(kind: str, sparse: bool, version: str | None = None) -> list[tuple[str, int]]:
    """The ``J_L`` measurements of a dynamics model of ``kind``: ``(name, particles)`` at the
    paper preset's particles of ``version`` (default: this version) and, for the sparse
    model, also at the fast preset's when they differ (version 0.1.0: 20 and 8; since
    0.3.0 both presets use 4, so one run)."""
    paper = Config(**preset_settings("paper", version)).n_particles
    fast = Config(**preset_settings("fast", version)).n_particles
    runs = [(kind, paper)]
    if sparse and fast != paper:
        runs.append((f"{kind}, fast preset", fast))
    return runs


def run_benchmark(quick: bool = False, log=print) -> dict:
    """Run every part of the benchmark at the sizes :data:`FULL` (or :data:`QUICK`: the
    same measurements, smaller, the iterations at the fast preset only); returns the
    JSON-ready dictionary."""
    cfg, sizes = Config(), QUICK if quick else FULL
    point = make_task("point-mass")
    result: dict = {
        "quick": quick,
        "machine": machine_info(),
        "settings": cfg.to_dict(),
    }
    with threadpool_limits(limits=1, user_api="blas"):
        result["gemm_gflops"] = gemm_gflops(sizes.gemm_n)
        log(f"GEMM (1 BLAS thread): {result['gemm_gflops']:.1f} GFLOP/s")
        n = sizes.jl_points or cfg.gp_max_points
        data = collect(point, n)
        jl = {}
        for kind, ind in (("sparse", cfg.gp_inducing or None), ("exact", None)):
            points = n if ind else min(n, sizes.exact_points)
            model = GPDynamics(max_points=points, restarts=0, max_iters=50, inducing=ind)
            model.fit(data, np.random.default_rng(0))
            for name, n_particles in jl_particle_runs(kind, sparse=bool(ind)):
                jl[name] = bench_jl(
                    point,
                    model,
                    n_particles,
                    # About a second per batched call: the exact GP costs 100x more.
                    sizes.jl_batch * cfg.n_particles // n_particles // (1 if ind else 16),
                    n_ref=sizes.jl_reference,
                    gemm=result["gemm_gflops"],
                    min_time=sizes.min_time,
                )
                r = jl[name]
                log(
                    f"J_L {name} GP ({r['n_points']} points, {n_particles} particles): "
                    f"{r['jl_fast_ms']:.2f} ms vs GPy reference {r['jl_reference_ms']:.1f} ms "
                    f"= {r['jl_speedup_vs_gpy']:.0f}x (bound at the GEMM rate "
                    f"{r['jl_speedup_bound']:.0f}x), max rel diff {r['max_rel_diff']:.1e}, "
                    f"{r['hot_path_gflops']:.1f} GFLOP/s (its GEMM alone at its shape "
                    f"{r['shape_gemm_gflops']:.1f})"
                )
                log(
                    "  stages (ms per policy): "
                    + ", ".join(f"{k} {v:.3f}" for k, v in r["stages_ms"].items())
                    + f"; without zeroing tiny kernel values {r['jl_no_flush_ms']:.2f} ms, "
                    f"identical: {r['flush_identical']}; policies across the box "
                    f"{r['box_jl_ms']:.2f} ms, without zeroing {r['box_jl_no_flush_ms']:.2f} ms, "
                    f"identical: {r['box_flush_identical']}"
                )
                if "jl_native_ms" in r:
                    log(
                        f"  the kernel's exp compiled (gp_kernels='native', "
                        f"{r['native_path']}): {r['jl_numpy_exp_ms']:.2f} -> "
                        f"{r['jl_native_ms']:.2f} ms per policy "
                        f"({r['jl_numpy_exp_ms'] / r['jl_native_ms']:.2f}x), max rel diff "
                        f"{r['native_vs_numpy']:.1e}; the exp alone {r['exp_numpy_ns']:.2f} -> "
                        f"{r['exp_native_ns']:.2f} ns per element"
                    )
                if r["stages_total_ms"] > 1.1 * r["jl_fast_ms"]:
                    log(
                        f"  note: the stage timing ran {r['stages_total_ms'] / r['jl_fast_ms']:.2f}"
                        "x slower than the timed J_L (a noisy patch of the machine)"
                    )
                if "gpy_vs_extended_precision" in r:
                    log(
                        f"  against extended precision: GPy {r['gpy_vs_extended_precision']:.1e}"
                        f", fast {r['fast_vs_extended_precision']:.1e}"
                        + (
                            f", native {r['native_vs_extended_precision']:.1e}"
                            if "native_vs_extended_precision" in r
                            else ""
                        )
                    )
        result["jl"] = jl
        default = "sparse" if cfg.gp_inducing else "exact"
        result["jl_speedup_vs_gpy"] = jl[default]["jl_speedup_vs_gpy"]
        result["hot_path_gflops"] = jl[default]["hot_path_gflops"]
        result["jl_speedup_bound"] = jl[default]["jl_speedup_bound"]
        result["hot_path_fraction_of_gemm"] = result["hot_path_gflops"] / result["gemm_gflops"]
        its = {}
        for preset in sizes.presets:
            for task_name in ("point-mass", "arm-push"):
                t = bench_iterations(
                    task_name,
                    sizes.iterations,
                    preset=preset,
                    unzeroed=sizes.unzeroed and (preset, task_name) == ("paper", "point-mass"),
                )
                its.setdefault(preset, {})[task_name] = t
                log(
                    f"{task_name}, {preset} preset: MBMF iteration {t['mbmf']['total']:.2f} s, "
                    f"MB iteration {t['mb']['total']:.2f} s"
                )
                if "mbmf, no zeroing" in t:
                    u = t["mbmf, no zeroing"]
                    log(
                        f"  MBMF without zeroing tiny kernel values {u['total']:.2f} s "
                        f"(acquisition {u['t_acquisition']:.2f} s against "
                        f"{t['mbmf']['t_acquisition']:.2f} s), identical: {u['identical']}"
                    )
        result["iterations"] = its
        result["fast_preset"] = preset_settings("fast")
        for preset, prefix in (("paper", ""), ("fast", "fast_preset_")):
            for method in ("mbmf", "mb") if preset in its else ():
                result[f"{prefix}{method}_iteration_s"] = {
                    k: v[method]["total"] for k, v in its[preset].items()
                }
        result["scaling"] = bench_scaling(
            point,
            list(sizes.scaling_sizes),
            list(sizes.scaling_particles),
            sizes.inducing or cfg.gp_inducing or 100,
            sizes.scaling_rows,
        )
        log(f"scaling laws: {json.dumps(result['scaling']['power_laws'])}")
        result["sparse_accuracy"] = {
            name: bench_sparse_accuracy(
                make_task(name),
                sizes.accuracy_train,
                sizes.inducing or cfg.gp_inducing or 100,
                sizes.accuracy_exact,
            )
            for name in sizes.accuracy_tasks
        }
        log(f"sparse vs exact: {json.dumps(result['sparse_accuracy'])}")
        result["refit"] = run_refit(quick, log)
    path = figures_dir() / ("bench_scaling_quick.png" if quick else "bench_scaling.png")
    plot_scaling(result["scaling"], path)
    result["plot"] = path.name
    return result


def to_markdown(r: dict) -> str:
    """The benchmark's tables as Markdown (``docs/performance.md`` is made with this)."""
    m = r["machine"]
    blas = ", ".join(f"{b['internal_api']} {b['version']} ({b['architecture']})" for b in m["blas"])
    s = r["settings"]
    lines = [
        f"Measured by `python -m mbmf.bench{' --quick' if r['quick'] else ''}` on "
        f"{m['cpus']} CPUs ({m['processor']}), Python {m['python']}, BLAS: {blas}; every "
        "number below comes from that one run, the hot path and BLAS on one thread.",
        "",
        "Settings (the package defaults, i.e. the paper-scale runs): "
        f"{s['n_particles']} particles, DIRECT budget {s['direct_maxfun']}, dynamics GPs on "
        f"at most {s['gp_max_points']} transitions with {s['gp_inducing']} inducing inputs "
        "(0 = exact).",
        "",
        "## J_L against the straightforward GPy reference",
        "",
        "| dynamics model | points | particles | J_L fast (ms) | GPy reference (ms) "
        "| speed-up | bound at the GEMM rate | max rel. diff | hot path GFLOP/s | of GEMM "
        "| its GEMM alone at its shape (GFLOP/s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind, j in r["jl"].items():
        shape = j.get("shape_gemm_gflops")
        lines.append(
            f"| {kind} | {j['n_points']} | {j['n_particles']} | {j['jl_fast_ms']:.2f} | "
            f"{j['jl_reference_ms']:.1f} | {_times(j['jl_speedup_vs_gpy'])} | "
            f"{_times(j['jl_speedup_bound'])} | {j['max_rel_diff']:.1e} | "
            f"{j['hot_path_gflops']:.1f} | {j['hot_path_gflops'] / r['gemm_gflops']:.0%} | "
            + (f"{shape:.1f} ({shape / r['gemm_gflops']:.0%}) |" if shape else "- |")
        )
    fast = ", ".join(f"{k}={v}" for k, v in r["fast_preset"].items())
    lines += [
        "",
        f"GEMM on this machine (fp64, one thread): {r['gemm_gflops']:.1f} GFLOP/s. The bound "
        "is the GPy reference's time over the time of the hot path's GEMMs at that rate: "
        "the largest speed-up possible without doing less arithmetic.",
        "",
    ]
    if all("stages_ms" in j for j in r["jl"].values()):
        lines += _stage_table(r["jl"]) + [""] + _round_off_table(r["jl"]) + [""]
    lines += [
        "## One iteration at the default settings and at the fast preset",
        "",
        f"The fast preset: {fast} (`mbmf.config.PRESETS`).",
        "",
        "| task | preset | method | total (s) | model fit | surface fit | acquisition / search "
        "| real system | J_L evaluated |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for preset, tasks in r["iterations"].items():
        for task, its in tasks.items():
            for method, t in its.items():
                label = method.upper() + (
                    "" if t.get("identical", True) else " (**records differ**)"
                )
                lines.append(
                    f"| {task} | {preset} | {label} | {t['total']:.2f} | "
                    f"{t['t_model']:.2f} | {t['t_surface']:.2f} | {t['t_acquisition']:.2f} | "
                    f"{t['t_rollout']:.3f} | {t['n_jl']:.0f} |"
                )
    lines += [
        "",
        "## How J_L's cost grows",
        "",
        "| model | transitions | particles | J_L per policy (ms) |",
        "|---|---|---|---|",
    ]
    for row in r["scaling"]["rows"]:
        lines.append(
            f"| {row['model']} | {row['n_transitions']} | {row['n_particles']} | "
            f"{row['jl_ms']:.2f} |"
        )
    lines += ["", "Fitted power laws (J_L time ~ transitions^a x particles^b):", ""]
    for kind, law in r["scaling"]["power_laws"].items():
        lines.append(
            f"- {kind}: a = {law['exponent_in_transitions']:.2f}, "
            f"b = {law['exponent_in_particles']:.2f}"
        )
    lines += [
        "",
        f"![J_L scaling](../figures/{r['plot']})",
        "",
        "## Sparse against exact dynamics GPs",
        "",
        "| task | model | points | fit (s) | one-step nRMSE | Spearman(J_L, true J) |",
        "|---|---|---|---|---|---|",
    ]
    for task, acc in r["sparse_accuracy"].items():
        for kind, a in acc.items():
            lines.append(
                f"| {task} | {kind} | {a['n_points']} | {a['fit_s']:.1f} | "
                f"{a['one_step_nrmse_mean']:.3f} | {a['spearman_jl_vs_true_cost']:.2f} |"
            )
    if "refit" in r:
        lines += [
            "",
            "## Dynamics-model fits: GPy's optimiser against the numpy VFE fit",
            "",
            "| task | first fit GPy (s) | numpy (s) | speed-up | warm refit GPy (s) | numpy (s) "
            "| speed-up | log-lik. numpy - GPy (min, max) | refits better: numpy / GPy |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for task, f in r["refit"].items():
            g, n = f["gpy"], f["numpy"]
            lines.append(
                f"| {task} | {g['first_fit_s']:.2f} | {n['first_fit_s']:.2f} | "
                f"{f['first_fit_speedup']:.1f}x | {g['refit_s_mean']:.2f} | "
                f"{n['refit_s_mean']:.2f} | {f['refit_speedup']:.1f}x | "
                f"{f['log_likelihood_diff_min']:.2f}, {f['log_likelihood_diff_max']:.2f} | "
                f"{f['numpy_better_refits']} / {f['gpy_better_refits']} |"
            )
    return "\n".join(lines) + "\n"


def _times(x: float) -> str:
    """A speed-up factor: one decimal below 10x."""
    return f"{x:.1f}x" if x < 10 else f"{x:.0f}x"


def _stage_table(jl: dict) -> list[str]:
    """Where J_L's time goes, per dynamics model (ms per policy and share)."""
    kinds = list(jl)
    stages = list(next(iter(jl.values()))["stages_ms"])
    lines = [
        "### Where J_L's time goes",
        "",
        "The predictor's stages timed inside one batched J_L call, ms per policy (share of "
        "the call). The GEMM is `k(Z, X) @ [A | alpha]`; the log-kernel GEMM is the thin "
        "one that gives `log k`; outside the GPs: features, policy, sampling, running cost.",
        "",
        "| stage | " + " | ".join(kinds) + " |",
        "|---|" + "---|" * len(kinds),
    ]
    for stage in stages:
        cells = []
        for k in kinds:
            ms, total = jl[k]["stages_ms"][stage], jl[k]["stages_total_ms"]
            cells.append(f"{ms:.3f} ({ms / total:.0%})")
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    lines.append("| total | " + " | ".join(f"{jl[k]['stages_total_ms']:.3f}" for k in kinds) + " |")
    return lines


def _round_off_table(jl: dict) -> list[str]:
    """Agreement with GPy, each side against extended precision, and the tiny-kernel
    zeroing measured side by side."""
    lines = [
        "### Round-off, and the zeroing of tiny kernel values",
        "",
        "Max relative difference of J_L over the reference policies. Extended precision: the "
        "same sparse posterior evaluated in `numpy.longdouble` "
        "(`mbmf.bench.ExtendedPrecisionPosterior`), the value both float64 evaluations "
        "approximate. Zeroing: J_L with kernel values below 1e-290 set to zero (the default) "
        "and without, timed side by side, on the benchmark's policies (theta ~ N(0, I)) and "
        "on as many drawn uniformly across the policy box, as DIRECT samples it, whose "
        "particles leave the data.",
        "",
        "| dynamics model | fast vs GPy | GPy vs extended precision | fast vs extended "
        "precision | J_L without zeroing (ms) | with (ms) | identical | policies across the "
        "box: without (ms) | with (ms) | identical |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for kind, j in jl.items():
        g, f = j.get("gpy_vs_extended_precision"), j.get("fast_vs_extended_precision")
        lines.append(
            f"| {kind} | {j['max_rel_diff']:.1e} | "
            + (f"{g:.1e} | {f:.1e} | " if g is not None else "- | - | ")
            + f"{j['jl_no_flush_ms']:.2f} | {j['jl_fast_ms']:.2f} | "
            + ("yes" if j["flush_identical"] else "**no**")
            + f" | {j['box_jl_no_flush_ms']:.2f} | {j['box_jl_ms']:.2f} | "
            + ("yes" if j["box_flush_identical"] else "**no**")
            + " |"
        )
    native = {kind: j for kind, j in jl.items() if "jl_native_ms" in j}
    if native:
        lines += [
            "",
            "`J_L` with the kernel's exp in numpy (the default) and compiled "
            '(`Config.gp_kernels="native"`, `mbmf/_native.c`), the same posterior, timed '
            "side by side:",
            "",
            "| dynamics model | numpy exp (ms) | native (ms) | ratio | code path | max rel diff "
            "| numpy vs extended precision | native vs extended precision "
            "| the exp alone, ns per element: numpy | native |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for kind, j in native.items():
            ext = [j.get(k) for k in ("fast_vs_extended_precision", "native_vs_extended_precision")]
            lines.append(
                f"| {kind} | {j['jl_numpy_exp_ms']:.2f} | {j['jl_native_ms']:.2f} | "
                f"{j['jl_numpy_exp_ms'] / j['jl_native_ms']:.2f}x | {j['native_path']} | "
                f"{j['native_vs_numpy']:.1e} | "
                + " | ".join("-" if e is None else f"{e:.1e}" for e in ext)
                + f" | {j['exp_numpy_ns']:.2f} | {j['exp_native_ns']:.2f} |"
            )
    return lines


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


TRIAL_PARTS = {"refits": "t_model", "search": "t_acquisition", "surface": "t_surface"}
"""The per-trial breakdown of :func:`bench_trials`: record field summed over a trial."""

BASELINE_VERSION = "0.2.0"
"""The version whose defaults :func:`bench_trials` measures the candidate against: the
trials before the 0.3 speed-up (``config.preset_settings("paper", BASELINE_VERSION)``)."""

CANDIDATE: dict[str, int | str] = {}
"""The settings :func:`bench_trials` compares with the baseline unless told others: this
version's defaults (since 0.3.0 the stop on the bound's progress, 4 particles and all-starts
refits only after the data grew by a quarter; docs/performance.md)."""


def parse_settings(items: list[str]) -> dict[str, bool | int | float | str]:
    """``["gp_stop=progress", "n_particles=4"]`` -> Config settings, each value as its
    field's type (:func:`mbmf.config.parse_value`); a :class:`mbmf.config.ConfigError`
    names a wrong field or value."""
    from mbmf.config import ConfigError, parse_value

    out: dict[str, bool | int | float | str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"expected FIELD=VALUE with a Config field; got {item!r}")
        out[name] = parse_value(name, value)
    Config(**out)  # checks the values
    return out


def bench_trials(
    tasks: tuple[str, ...] = ("point-mass", "arm-push"),
    methods: tuple[str, ...] = ("mb", "mbmf"),
    seed: int = 100,
    candidate: dict | None = None,
    iterations: dict[str, int] | None = None,
    log=print,
    base: dict | None = None,
    baseline: dict | None = None,
) -> dict:
    """Whole trials at the ``baseline`` settings (default: version :data:`BASELINE_VERSION`'s
    defaults) against ``candidate`` (default :data:`CANDIDATE`, this version's defaults),
    one after the other on the same seed (a design seed), so that both sides see the same
    machine: per side the seconds of the refits, the policy searches and the surface fits
    summed over the trial (:data:`TRIAL_PARTS`), the total and the final best cost. MBMF
    runs with ``F=1`` (its refit every iteration, the most model work). ``iterations``:
    per task (default the paper's); ``base``: settings of both sides (tests: small ones)."""
    from mbmf.config import preset_settings
    from mbmf.paper import PAPER

    candidate = CANDIDATE if candidate is None else candidate
    if baseline is None:
        baseline = preset_settings("paper", BASELINE_VERSION)
    out: dict = {
        "seed": seed,
        "baseline": dict(baseline),
        "candidate": dict(candidate),
        "trials": {},
    }
    for task_name in tasks:
        its = (iterations or {}).get(task_name, PAPER[task_name].iterations)
        for method in methods:
            row = {}
            for side, settings in (("baseline", baseline), ("candidate", candidate)):
                cfg = Config(
                    task=task_name,
                    method=method,
                    F=1,
                    iterations=its,
                    seed=seed,
                    **{**(base or {}), **settings},
                )
                t0 = time.process_time()
                res = run_trial(cfg)
                cpu = time.process_time() - t0
                parts = {
                    name: float(sum(getattr(r, field) for r in res.records))
                    for name, field in TRIAL_PARTS.items()
                }
                row[side] = {**parts, "total": cpu, "final_cost": float(res.final_cost)}
                row[side]["config"] = cfg.to_dict()
            name = f"{task_name} {cfg.label}"  # MBMF (F=1)
            out["trials"][name] = row
            d, c = row["baseline"], row["candidate"]
            log(
                f"{name}: total {d['total']:.0f} s -> {c['total']:.0f} s "
                f"({d['total'] / c['total']:.2f}x), refits {d['refits']:.0f} -> "
                f"{c['refits']:.0f} s, search {d['search']:.0f} -> {c['search']:.0f} s, "
                f"final cost {d['final_cost']:.2f} -> {c['final_cost']:.2f}"
            )
    return out


def _settings_text(settings: dict) -> str:
    return ", ".join(f"`{k}={v}`" for k, v in settings.items()) or "this version's defaults"


def trials_markdown(r: dict) -> str:
    """The table of :func:`bench_trials` (records written before the baseline was named
    hold a ``"default"`` side: the defaults of their version)."""
    before = _settings_text(r["baseline"]) if "baseline" in r else "the default settings"
    lines = [
        f"Whole trials, design seed {r['seed']}, one BLAS thread, CPU seconds ({before} -> "
        f"{_settings_text(r['candidate'])}):",
        "",
        "| trial | refits | search | surface | total | ratio | final cost |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, row in r["trials"].items():
        d, c = row.get("baseline", row.get("default")), row["candidate"]
        cells = [f"{d[k]:.0f} -> {c[k]:.0f}" for k in (*TRIAL_PARTS, "total")]
        ratio = d["total"] / c["total"]
        cost = f"{d['final_cost']:.2f} -> {c['final_cost']:.2f}"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {ratio:.2f}x | {cost} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mbmf.bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--quick", action="store_true", help="small sizes, about a minute")
    parser.add_argument("--json", type=Path, help="write the results to this JSON file")
    parser.add_argument("--markdown", type=Path, help="write the tables to this Markdown file")
    parser.add_argument("--from-json", type=Path, help="do not measure: render this JSON")
    parser.add_argument(
        "--refit-only",
        action="store_true",
        help="only the dynamics-model fits, GPy's optimiser against the numpy VFE fit",
    )
    parser.add_argument(
        "--trials",
        action="store_true",
        help=f"only whole trials (MB, MBMF F=1, both tasks): {BASELINE_VERSION}'s defaults "
        "against a candidate",
    )
    parser.add_argument(
        "--candidate",
        nargs="+",
        metavar="FIELD=VALUE",
        help="--trials: the candidate settings (default: this version's defaults)",
    )
    parser.add_argument(
        "--baseline",
        nargs="*",
        metavar="FIELD=VALUE",
        help=f"--trials: the baseline settings (default: {BASELINE_VERSION}'s defaults); "
        "given alone, this version's defaults",
    )
    parser.add_argument("--seed", type=int, default=100, help="--trials: the (design) seed")
    parser.add_argument("--task", action="append", help="--trials: a task (repeatable)")
    args = parser.parse_args(argv)
    if args.trials:
        from mbmf.config import ConfigError

        try:
            candidate = parse_settings(args.candidate) if args.candidate else CANDIDATE
        except ConfigError as err:
            parser.error(f"--candidate: {err}")
        try:
            baseline = None if args.baseline is None else parse_settings(args.baseline)
        except ConfigError as err:
            parser.error(f"--baseline: {err}")
        with threadpool_limits(limits=1, user_api="blas"):
            r = bench_trials(
                tuple(args.task or ("point-mass", "arm-push")),
                seed=args.seed,
                candidate=candidate,
                baseline=baseline,
                log=lambda line: print(line, flush=True),
            )
        r["machine"] = machine_info()
        print(trials_markdown(r))
        if args.json:
            args.json.write_text(json.dumps(r, indent=2) + "\n")
            print(f"wrote {args.json}")
        return 0
    if args.from_json and not args.from_json.is_file():
        parser.error(f"--from-json: no such file: {args.from_json}")
    if args.refit_only:
        if args.from_json or args.markdown:
            parser.error("--refit-only takes --quick and --json only")
        with threadpool_limits(limits=1, user_api="blas"):
            refits = run_refit(args.quick, lambda line: print(line, flush=True))
        if args.json:
            record = {"machine": machine_info(), "quick": args.quick, "refit": refits}
            args.json.write_text(json.dumps(record, indent=2) + "\n")
            print(f"wrote {args.json}")
        return 0
    if args.from_json:
        result = json.loads(args.from_json.read_text())
        plot_scaling(result["scaling"], figures_dir() / result["plot"])
    else:
        print(f"mbmf {mbmf.__version__} benchmark{' (quick)' if args.quick else ''}")
        result = run_benchmark(quick=args.quick)
    if args.markdown:
        args.markdown.write_text(to_markdown(result))
        print(f"wrote {args.markdown}")
    if args.json and not args.from_json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
