"""Algorithm 1 of the paper, and its baselines as the same loop.

``run_trial`` reads as Algorithm 1 (MBMF) from top to bottom; the baselines of Section 6.1
differ only in the prior of the response surface or in the proposal:

* **MF**: BO with a constant prior mean (no model);
* **MB**: refit ``f_L`` every iteration and run ``argmin J_L`` found by DIRECT;
* **MB+MF(K)**: MB for ``K`` iterations, then BO initialised with every cost seen;
* **MBMF(F)**: BO whose prior mean is ``J_L``; ``f_L`` refitted every ``F`` iterations.

One iteration is one execution on the real system. The trial seed fixes the initial
policies (so all methods of a trial start from the same data), the common random numbers of
``J_L`` and every restart; each random stream is derived from ``(seed, stream, iteration)``,
so MB+MF(K) with seed ``s`` repeats MB with seed ``s`` exactly for its first ``K`` iterations
(and can reuse it: ``prefix=``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from mbmf.acquisition import propose
from mbmf.config import Config
from mbmf.model_cost import ModelCost, draw_common_noise
from mbmf.models import DynamicsModel, GPDynamics
from mbmf.policy_search import search
from mbmf.surface import ResponseSurface
from mbmf.task import (
    SimulationDivergedError,
    Task,
    make_task,
    register_task,
    rollout,
    task_names,
)
from mbmf.types import Transitions

__all__ = [
    "IterationRecord",
    "TrialResult",
    "dynamics_model",
    "first_model_cost",
    "run_trial",
    "run_task",
]

log = logging.getLogger(__name__)

# Random streams, each derived from (trial entropy, stream, iteration).
_INIT, _NOISE, _MODEL, _SURFACE, _RANDOM, _POLISH = range(6)
_N_STARTS = 3
"""Best observed policies that the local polish of a policy search also starts from."""


@dataclass(frozen=True)
class IterationRecord:
    """One execution on the real system."""

    iteration: int
    """0 for the initial policies, then 1 .. ``iterations``."""
    phase: str
    """``"init"``, ``"mb"`` (policy from ``argmin J_L``), ``"bo"`` (EI, constant prior) or
    ``"mbmf"`` (EI, model prior) or ``"random"`` (random search)."""
    theta: tuple[float, ...]
    """The policy parameters that were run."""
    cost: float
    """Observed cost ``J(theta)`` on the real system (NaN if the simulation diverged)."""
    best_cost: float
    """Lowest observed cost so far (including this one)."""
    model_cost: float
    """``J_L(theta)`` under the model the proposal used (NaN where there is none)."""
    model_cost_se: float
    """Monte-Carlo standard error of :attr:`model_cost`."""
    model_refit: bool
    """Whether the dynamics model was refitted after this execution."""
    diverged: bool
    """The simulation returned a non-finite state or cost."""
    n_transitions: int
    """Transitions in D1 after this execution."""
    t_model: float
    """Seconds spent fitting the dynamics model in this iteration."""
    t_surface: float
    """Seconds spent fitting the response surface."""
    t_acquisition: float
    """Seconds spent in DIRECT (acquisition or model-cost search)."""
    t_rollout: float
    """Seconds spent on the real system."""
    n_jl: int = 0
    """``J_L`` values actually propagated in this iteration (cache misses)."""


@dataclass
class TrialResult:
    """Everything a trial produced."""

    config: Config
    records: list[IterationRecord] = field(default_factory=list)
    numerics: dict[str, str] | None = field(default=None, compare=False)
    """The fingerprint of the numerics that computed it (:func:`mbmf.numerics.fingerprint`;
    ``None``: not known, e.g. a trial stored before 0.2.0). Not compared: equal trials from
    other machines are equal."""

    @property
    def best_costs(self) -> np.ndarray:
        """Best observed cost after each iteration ``0 .. iterations`` (0: initial data)."""
        out = []
        for r in self.records:
            if r.iteration == 0:
                if out:
                    out[0] = r.best_cost
                else:
                    out.append(r.best_cost)
            else:
                out.append(r.best_cost)
        return np.asarray(out)

    @property
    def final_cost(self) -> float:
        """Best observed cost after the last iteration (what Tables 1 and 2 report)."""
        return float(self.records[-1].best_cost)

    @property
    def best_theta(self) -> np.ndarray:
        """Parameters of the best policy run."""
        costs = np.array([r.cost if np.isfinite(r.cost) else np.inf for r in self.records])
        return np.asarray(self.records[int(np.argmin(costs))].theta)


class _Streams:
    def __init__(self, entropy: int) -> None:
        self.entropy = int(entropy)

    def __call__(self, stream: int, iteration: int = 0) -> np.random.Generator:
        ss = np.random.SeedSequence(self.entropy, spawn_key=(stream, iteration))
        return np.random.default_rng(ss)


def run_trial(
    config: Config,
    *,
    task: Task | None = None,
    rng: np.random.Generator | None = None,
    prefix: TrialResult | None = None,
    model_factory: Callable[[Config], DynamicsModel] | None = None,
    progress: bool = False,
    blas_threads: int | None = 1,
    batched: bool = True,
) -> TrialResult:
    """Run one trial of ``config.method`` (Algorithm 1 and its baselines).

    Args:
        config: the trial configuration.
        task: the task object (default: ``make_task(config.task)``).
        rng: if given, the trial's randomness is drawn from it instead of ``config.seed``.
        prefix: an MB trial of the same task and seed whose first ``K`` iterations an
            MB+MF(K) trial reuses instead of recomputing them (identical by construction).
        model_factory: builds the dynamics model (Remark 2); default :class:`GPDynamics`.
        progress: show a progress bar over the iterations.
        blas_threads: BLAS threads during the trial (``None``: leave as is). One thread
            is the default: the GP matrices are small, trials run in parallel across
            processes, and a fixed thread count keeps results bit-identical between serial
            and parallel runs.
        batched: evaluate all points of a DIRECT iteration (and so all their ``J_L``) in one
            call. ``False`` evaluates one policy at a time: the same results, slower.

    Returns:
        The :class:`TrialResult` with one record per execution.
    """
    from mbmf.numerics import fingerprint

    args = (config, task, rng, prefix, model_factory, progress, batched)
    if blas_threads is None:
        result = _run_trial(*args)
    else:
        with threadpool_limits(limits=blas_threads, user_api="blas"):
            result = _run_trial(*args)
    result.numerics = fingerprint()
    return result


def first_model_cost(config: Config, thetas: np.ndarray, *, task: Task | None = None) -> np.ndarray:
    """``J_L`` of the first dynamics model of the trial ``config`` at ``thetas``: the model
    fitted on the trial's initial rollouts and ``J_L`` with its common random numbers, as
    the loop builds them (Algorithm 1, lines 1-5), without the rest of the trial. Used to
    check a re-run on other numerics up to its first decision (:mod:`mbmf.numerics`).

    Args:
        config: a model-based configuration (``config.uses_model``).
        thetas: ``(B, d)`` policy parameters.

    Returns:
        ``(B,)`` model-based costs.
    """
    if not config.uses_model:
        raise ValueError(f"{config.label} uses no dynamics model")
    from mbmf.models import make_model

    task = task if task is not None else make_task(config.task)
    streams = _Streams(config.seed)
    with threadpool_limits(limits=1, user_api="blas"):
        D1 = [
            rollout(task, theta, seed=config.seed).transitions()
            for theta in task.sample_theta(streams(_INIT), config.n_init)
        ]
        noise = draw_common_noise(streams(_NOISE), task.horizon, config.n_particles, task.state_dim)
        model = make_model(config)
        model.fit(Transitions.concatenate(D1), streams(_MODEL, 0))
        return np.asarray(ModelCost(task, model, noise)(np.atleast_2d(thetas)), float)


def dynamics_model(cfg: Config, cls: type[GPDynamics] = GPDynamics) -> GPDynamics:
    """The trials' dynamics model for ``cfg`` (the default ``model_factory``): one GP per
    state dimension (Section 6.2) with the configuration's data bound, restarts, inducing
    inputs, fit, refit starts (``gp_refit``) and prior mean (``gp_mean``); ``cls`` a subclass
    of :class:`GPDynamics` to build instead."""
    return cls(
        max_points=cfg.gp_max_points,
        restarts=cfg.gp_restarts,
        inducing=cfg.gp_inducing or None,
        fit_backend=cfg.gp_fit,
        refit=cfg.gp_refit,
        mean=cfg.gp_mean,
    )


def _run_trial(config, task, rng, prefix, model_factory, progress, batched) -> TrialResult:
    task = task if task is not None else make_task(config.task)
    if rng is not None and prefix is not None:
        raise ValueError("prefix= replays a trial of config.seed; it cannot be combined with rng=")
    entropy = int(rng.integers(2**63)) if rng is not None else config.seed
    streams = _Streams(entropy)
    method, F, K = config.method, config.F, config.K
    lo, hi = task.theta_low, task.theta_high
    if model_factory is None:
        from mbmf.models import make_model

        model_factory = make_model
    result = TrialResult(config=config)
    D1: list[Transitions] = []  # dynamics data (s_k, a_k, s_{k+1})
    D2_theta: list[np.ndarray] = []  # response-surface data (theta, J(theta))
    D2_cost: list[float] = []
    model = model_factory(config) if config.uses_model else None
    J_L: ModelCost | None = None
    noise = draw_common_noise(streams(_NOISE), task.horizon, config.n_particles, task.state_dim)
    reuse = _check_prefix(prefix, config)

    def observe(theta: np.ndarray, iteration: int, phase: str, **timing) -> IterationRecord:
        """Algorithm 1, lines 9-11: run theta, add its data to D1 and D2."""
        t0 = time.perf_counter()
        try:
            ro = rollout(task, theta, seed=config.seed)
            cost, diverged = ro.cost, False
            D1.append(ro.transitions())
        except SimulationDivergedError as err:
            log.warning("%s; recorded as NaN, penalised in D2 with the worst cost", err)
            cost, diverged = float("nan"), True
            if err.partial is not None and len(err.partial):
                D1.append(err.partial)  # the finite transitions before the divergence
        D2_theta.append(np.asarray(theta, float))
        D2_cost.append(cost)  # NaN for a diverged run: penalised when the surface is fitted
        best = min(
            [r.best_cost for r in result.records[-1:] if np.isfinite(r.best_cost)]
            + ([cost] if np.isfinite(cost) else []),
            default=float("nan"),
        )
        record = IterationRecord(
            iteration=iteration,
            phase=phase,
            theta=tuple(float(x) for x in theta),
            cost=float(cost),
            best_cost=float(best),
            model_cost=timing.pop("model_cost", float("nan")),
            model_cost_se=timing.pop("model_cost_se", float("nan")),
            model_refit=False,
            diverged=diverged,
            n_transitions=sum(len(t) for t in D1),
            t_rollout=time.perf_counter() - t0,
            **{k: timing.get(k, 0.0) for k in ("t_model", "t_surface", "t_acquisition")},
            n_jl=timing.get("n_jl", 0),
        )
        result.records.append(record)
        return record

    def refit_model(iteration: int) -> float:
        """Algorithm 1, lines 4-5 and 13-14: train f_L on D1 and (re)define J_L."""
        nonlocal J_L
        t0 = time.perf_counter()
        if not D1:
            raise RuntimeError(
                "no finite transitions to fit the dynamics model: every rollout so far diverged"
            )
        model.fit(Transitions.concatenate(D1), streams(_MODEL, iteration))
        if J_L is None or getattr(model, "learns", True):
            J_L = ModelCost(task, model, noise)  # same common random numbers every refit
        # (a model that does not learn from D1, e.g. a simulator, keeps J_L and its cache)
        return time.perf_counter() - t0

    def mark_refit(t_model: float) -> None:
        last = result.records[-1]
        result.records[-1] = _replace(last, model_refit=True, t_model=last.t_model + t_model)

    # Algorithm 1, lines 1-3: sample policies theta ~ N(0, I), run them, fill D1 and D2.
    for theta in task.sample_theta(streams(_INIT), config.n_init):
        observe(theta, 0, "init")
    if not any(np.isfinite(D2_cost)):
        raise RuntimeError(
            f"{task.name}: every one of the {config.n_init} initial policies diverged (see the "
            "warnings above): no cost to learn from; check the task's simulation and policy box"
        )
    # Lines 4-5: train the dynamics model on D1 and define J_L.
    if config.uses_model and not (reuse and K > 0) and _phase(method, 1, K) != "bo":
        mark_refit(refit_model(0))
    elif reuse and K > 0:  # the replayed MB iterations carry MB's own model fits
        src = prefix.records[config.n_init - 1]
        result.records[-1] = _replace(
            result.records[-1], model_refit=src.model_refit, t_model=src.t_model
        )

    bar = _progress(config, progress)
    for it in range(1, config.iterations + 1):
        phase = _phase(method, it, K)
        if reuse and it <= K:  # MB+MF(K): the first K iterations are MB's, replayed.
            src = prefix.records[config.n_init - 1 + it]
            observe(
                np.asarray(src.theta),
                it,
                "mb",
                model_cost=src.model_cost,
                model_cost_se=src.model_cost_se,
                t_acquisition=src.t_acquisition,
                n_jl=src.n_jl,
            )
            if src.model_refit and it < K:
                result.records[-1] = _replace(
                    result.records[-1], model_refit=True, t_model=src.t_model
                )
            bar.update()
            continue
        t_surface = t_acq = 0.0
        n_before = J_L.n_evaluations if J_L is not None else 0
        if phase == "random":
            # Random search (the tables' reference): a fresh theta ~ N(0, I) in the box.
            theta_new = task.sample_theta(streams(_RANDOM, it), 1)[0]
        elif phase == "mb":
            # MB: the policy that minimises the model-based cost, found by DIRECT.
            t0 = time.perf_counter()
            # DIRECT, then local polish (also from the best policies seen); polish=0: DIRECT.
            res = search(
                J_L,
                lo,
                hi,
                config.direct_maxfun,
                config.polish,
                starts=_best_thetas(D2_theta, D2_cost, _N_STARTS),
                batch=batched,
                rng=streams(_POLISH, it),
            )
            theta_new, t_acq = res.x, time.perf_counter() - t0
        else:
            # Line 7: the response surface on D2, prior mean J_L (MBMF) or constant (MF).
            t0 = time.perf_counter()
            surface = ResponseSurface(
                lo,
                hi,
                prior=J_L if phase == "mbmf" else None,
                restarts=config.surface_restarts,
                lengthscale_prior=bool(config.surface_lengthscale_prior),
                bounds=config.surface_bounds,
                warp=config.surface_warp,
            )
            surface.fit(np.stack(D2_theta), _penalised(D2_cost), streams(_SURFACE, it))
            t_surface = time.perf_counter() - t0
            # Line 8: theta' = argmin of the acquisition (maximum expected improvement).
            t0 = time.perf_counter()
            theta_new, _ = propose(
                surface,
                config.direct_maxfun,
                batch=batched,
                acquisition=config.acquisition,
                polish=config.polish,
                starts=_best_thetas(D2_theta, D2_cost, _N_STARTS),
                rng=streams(_POLISH, it),
            )
            t_acq = time.perf_counter() - t0
        theta_new = np.clip(theta_new, lo, hi)
        jl, jl_se = (
            J_L.evaluate(theta_new) if J_L is not None and phase != "bo" else (np.nan, np.nan)
        )
        n_jl = (J_L.n_evaluations - n_before) if J_L is not None else 0
        # Lines 9-11: evaluate theta' on the real system, add the data to D1 and D2.
        observe(
            theta_new,
            it,
            phase,
            model_cost=float(jl),
            model_cost_se=float(jl_se),
            t_surface=t_surface,
            t_acquisition=t_acq,
            n_jl=n_jl,
        )
        # Lines 12-14: every F iterations (MB: every iteration) refit f_L, redefine J_L.
        if it < config.iterations and _needs_model_after(method, it, K, F):
            mark_refit(refit_model(it))
        bar.update()
    bar.close()
    return result


def run_task(
    task: Task,
    method: str = "mbmf",
    *,
    preset: str | None = None,
    model: str | Callable[[Config], DynamicsModel] | None = None,
    model_name: str | None = None,
    store=None,
    progress: bool = False,
    **fields,
) -> TrialResult:
    """Run one trial on a user's own :class:`~mbmf.task.Task` (registered under its name).

    Args:
        task: the task (e.g. :meth:`Task.from_env`); its ``name`` identifies it in the store.
        method: ``"mf"``, ``"mb"``, ``"mb+mf"``, ``"mbmf"`` or ``"random"``.
        preset: start from the settings of :data:`mbmf.config.PRESETS` (``fields`` win).
        model: the dynamics model ``f_L`` (Remark 2): a registered name
            (:func:`mbmf.models.model_names`) or a factory ``factory(config) ->
            DynamicsModel``, registered under ``model_name`` (required then: the name is the
            model's part of the store key, so its trials never collide with the GP's).
        model_name: see ``model``.
        store: a :class:`~mbmf.results.ResultStore` or a folder: a trial stored there is
            loaded instead of run, and a trial run is stored (an interrupted study resumes).
            MB+MF takes its first ``K`` iterations from the stored MB trial if there is one.
        progress: a progress bar over the iterations.
        **fields: any other :class:`~mbmf.config.Config` field (``F``, ``iterations``,
            ``seed``, ...).

    The registrations of the task (and of a model factory) live in this process: for
    parallel sweeps (joblib, dask), register them in a module the workers import
    (:func:`mbmf.task.register_task`, :func:`mbmf.models.register_model`).

    Example::

        task = mbmf.Task.from_env("Reacher-v5", horizon=50, cost=my_cost)
        result = run_task(task, method="mbmf", F=5, iterations=20, seed=0, store="my-results")
    """
    from mbmf.config import preset_settings
    from mbmf.models.registry import register_model
    from mbmf.results import ResultStore

    if task.name in task_names() and make_task(task.name) is not task:
        log.warning("run_task: task name %r replaces a registered task", task.name)
    register_task(task.name, lambda: task)
    settings = {**(preset_settings(preset) if preset is not None else {}), **fields}
    if callable(model):
        if not model_name:
            raise ValueError(
                "run_task: a model factory needs model_name= (it names the model in the "
                "store key, so its trials never collide with those of another model)"
            )
        register_model(model_name, model)
        settings["model"] = model_name
    elif model is not None:
        if model_name is not None and model_name != model:
            raise ValueError("run_task: give model_name only with a model factory")
        settings["model"] = model
    config = Config(task=task.name, method=method, **settings)
    if store is None:
        return run_trial(config, task=task, progress=progress)
    from mbmf.experiments import SweepError, run_sweep

    store = store if isinstance(store, ResultStore) else ResultStore(store)
    try:  # the sweep's store logic: load, MB prefix first (stored), store at once
        (result,) = run_sweep([config], store, jobs=1, progress=progress)
    except SweepError as err:
        raise err.failures[0][1] from None  # the trial's own error, not the sweep's summary
    return result


# ---------------------------------------------------------------------- helpers
def _penalised(costs: list[float]) -> np.ndarray:
    """D2's costs with every diverged (NaN) run replaced by the worst finite cost so far."""
    y = np.asarray(costs, dtype=float)
    finite = np.isfinite(y)
    if not finite.any():
        raise RuntimeError(
            "every rollout so far diverged: no finite cost to fit the response surface to"
        )
    return np.where(finite, y, y[finite].max())


def _best_thetas(thetas: list[np.ndarray], costs: list[float], n: int) -> np.ndarray:
    """The ``n`` observed policies of lowest finite cost, best first: ``(<= n, d)``."""
    y = np.asarray(costs, dtype=float)
    order = [i for i in np.argsort(np.where(np.isfinite(y), y, np.inf), kind="stable")]
    keep = [i for i in order if np.isfinite(y[i])][:n]
    return np.stack([thetas[i] for i in keep]) if keep else np.empty((0, len(thetas[0])))


def _phase(method: str, it: int, K: int) -> str:
    if method == "mb" or (method == "mb+mf" and it <= K):
        return "mb"
    if method in ("mbmf", "random"):
        return method
    return "bo"


def _needs_model_after(method: str, it: int, K: int, F: int = 1) -> bool:
    """Does the method refit the dynamics model after iteration ``it``?"""
    if method == "mb":
        return True
    if method == "mb+mf":
        return it < K
    if method == "mbmf":
        return it % F == 0
    return False


def _check_prefix(prefix: TrialResult | None, config: Config) -> bool:
    if prefix is None:
        return False
    if config.method != "mb+mf":
        raise ValueError("prefix= is only used by mb+mf trials")
    want = config.replace(method="mb", K=0).to_dict()
    have = prefix.config.to_dict()
    for key in ("iterations",):
        want.pop(key)
        have.pop(key)
    if want != have or len(prefix.records) < config.n_init + config.K:
        raise ValueError("prefix must be an MB trial with the same settings and seed")
    return True


def _replace(record: IterationRecord, **changes) -> IterationRecord:
    from dataclasses import replace

    return replace(record, **changes)


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(config: Config, enabled: bool):
    if not enabled:
        return _NoBar()
    from mbmf._progress import progress_bar

    return progress_bar(
        total=config.iterations,
        desc=f"{config.task} {config.label} seed {config.seed}",
        leave=False,
    )
