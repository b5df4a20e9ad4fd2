"""Algorithm 1 of the paper, and its baselines as the same loop.

``run_trial`` reads as Algorithm 1 (MBMF) from top to bottom; the baselines of Section 6.1
differ only in the prior of the response surface or in the proposal:

* **MF**: BO with a constant prior mean (no model);
* **MB**: refit ``f_L`` every iteration and run ``argmin J_L`` found by DIRECT;
* **MB+MF(K)**: MB for ``K`` iterations, then BO initialised with every cost seen;
* **MBMF(F)**: BO whose prior mean is ``J_L``; ``f_L`` refitted every ``F`` iterations.

Beyond the paper, MBMF options (``Config.refit``, ``Config.prior``): ``F=auto`` refits
``f_L`` after an iteration where the prior was wrong by more than the surface expects
(:meth:`~mbmf.surface.ResponseSurface.prior_error` above ``refit_z``) or once the data grew
by ``refit_growth`` percent since the last fit, and the distribution prior adds the
covariance of ``J_L``'s particle costs to the surface's kernel.

One iteration is one execution on the real system. The trial seed fixes the initial
policies (so all methods of a trial start from the same data), the common random numbers of
``J_L`` and every restart; each random stream is derived from ``(seed, stream, iteration)``,
so MB+MF(K) with seed ``s`` repeats MB with seed ``s`` exactly for its first ``K`` iterations
(and can reuse it: ``prefix=``).
"""

from __future__ import annotations

import copy
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from mbmf.acquisition import propose
from mbmf.config import Config
from mbmf.fingerprint import fingerprint
from mbmf.model_cost import ModelCost, draw_common_noise
from mbmf.models import DynamicsModel
from mbmf.policy_search import search
from mbmf.surface import ResponseSurface
from mbmf.task import (
    SimulationDivergedError,
    Task,
    make_task,
    rollout,
)
from mbmf.types import Transitions

__all__ = [
    "IterationRecord",
    "TrialResult",
    "TrialState",
    "first_model_cost",
    "run_trial",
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


def _run_trial(config, task, rng, prefix, model_factory, progress, batched) -> TrialResult:
    """Algorithm 1 with the simulator as the real system: ask, execute, tell."""
    state = TrialState(
        config, task=task, rng=rng, prefix=prefix, model_factory=model_factory, batched=batched
    )
    bar = _progress(config, progress)
    bar.update(max(state.iteration - 1, 0))  # MB+MF(K): the K iterations taken from MB's
    while not state.done:
        record = state.step(lambda theta: _execute(state.task, theta, config.seed))
        if record.iteration > 0:
            bar.update()
    bar.close()
    return state.result


def _execute(task: Task, theta: np.ndarray, seed: int) -> dict:
    """Lines 9-11: run ``theta`` on the simulator; :meth:`TrialState.tell`'s arguments."""
    with _Clock() as clock:
        try:
            ro = rollout(task, theta, seed=seed)
        except SimulationDivergedError as err:
            log.warning("%s; recorded as NaN, penalised in D2 with the worst cost", err)
            told = dict(cost=float("nan"), transitions=err.partial, diverged=True)
        else:
            told = dict(cost=ro.cost, transitions=ro.transitions())
    return {**told, "t_rollout": clock.seconds}


@dataclass(frozen=True)
class Schedule:
    """What a method does in iteration ``it`` (Section 6.1): the phase that proposes its
    policy, and whether the dynamics model is refitted after it (Algorithm 1, lines 12-14).
    Every method that uses a model (:attr:`mbmf.config.Config.uses_model`) also fits it
    once after the initial policies (lines 4-5)."""

    phase: Callable[[int, Config], str]
    refit_after: Callable[[int, Config], bool]


SCHEDULES: dict[str, Schedule] = {
    "mf": Schedule(lambda it, c: "bo", lambda it, c: False),
    "mb": Schedule(lambda it, c: "mb", lambda it, c: True),
    "mb+mf": Schedule(lambda it, c: "mb" if it <= c.K else "bo", lambda it, c: it < c.K),
    "mbmf": Schedule(lambda it, c: "mbmf", lambda it, c: it % c.F == 0),
    "random": Schedule(lambda it, c: "random", lambda it, c: False),
}
"""The methods as one table. Phases: ``"mb"`` (``argmin J_L``), ``"bo"`` (the surface with a
constant prior), ``"mbmf"`` (the surface with prior mean ``J_L``), ``"random"`` (a fresh
``theta ~ N(0, I)``). MBMF with ``refit="auto"`` refits by the prior's error instead
(:meth:`TrialState.tell`)."""


class _Clock:
    """``with _Clock() as c:`` ... ``c.seconds``: the wall time of the block."""

    seconds = 0.0

    def __enter__(self) -> _Clock:
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.seconds = time.perf_counter() - self._t0


@dataclass
class _Asked:
    """A policy handed out by :meth:`TrialState.ask` and not yet told: what the record of
    its execution takes from the proposal."""

    theta: np.ndarray
    iteration: int
    phase: str
    model_cost: float = float("nan")
    model_cost_se: float = float("nan")
    t_surface: float = 0.0
    t_acquisition: float = 0.0
    n_jl: int = 0
    surface: ResponseSurface | None = None


class TrialState:
    """One trial of Algorithm 1 (or a baseline) as a state: :meth:`ask` for the next policy
    to execute, :meth:`tell` its execution (:meth:`step`: both); ``run_trial`` drives it
    with the simulator as the real system, and :class:`mbmf.asktell.AskTell` with a system
    you run yourself.

    The state is the paper's: ``D1`` (dynamics data), ``D2`` (policies and their costs),
    the dynamics model ``f_L`` and ``J_L``, the common random numbers, and the records.
    The initial policies (Algorithm 1, lines 1-3) are asked like any other; once they are
    all told the first model is trained (lines 4-5). Each later ask is lines 7-8 (the
    surface and the acquisition; MB's ``argmin J_L``; a random draw for random search),
    each tell lines 9-14 (the data, and the refit the method's :data:`SCHEDULES` entry
    asks for).

    With ``prefix`` (an MB trial of the same settings and seed), an MB+MF(K) trial starts
    as MB's state after its ``K`` iterations (their policies executed again on the
    simulator, their model fits and proposals taken from the MB trial: identical by
    construction) and continues under its own schedule.

    Args: as :func:`run_trial` (``task`` default ``make_task(config.task)``).
    """

    def __init__(
        self,
        config: Config,
        *,
        task: Task | None = None,
        rng: np.random.Generator | None = None,
        prefix: TrialResult | None = None,
        model_factory: Callable[[Config], DynamicsModel] | None = None,
        batched: bool = True,
    ) -> None:
        self.task = task if task is not None else make_task(config.task)
        if rng is not None and prefix is not None:
            raise ValueError(
                "prefix= replays a trial of config.seed; it cannot be combined with rng="
            )
        entropy = int(rng.integers(2**63)) if rng is not None else config.seed
        self.config = config
        self.batched = batched
        self.streams = _Streams(entropy)
        if model_factory is None:
            from mbmf.models import make_model

            model_factory = make_model
        self.result = TrialResult(config=config)
        self.D1: list[Transitions] = []  # dynamics data (s_k, a_k, s_{k+1})
        self._n_fitted = 0  # transitions the model was last fitted to
        self.D2_theta: list[np.ndarray] = []  # response-surface data (theta, J(theta))
        self.D2_cost: list[float] = []
        self.model = model_factory(config) if config.uses_model else None
        self.J_L: ModelCost | None = None
        task = self.task
        self.noise = draw_common_noise(
            self.streams(_NOISE), task.horizon, config.n_particles, task.state_dim
        )
        self.initial = task.sample_theta(self.streams(_INIT), config.n_init)
        self._asked: _Asked | None = None
        if _check_prefix(prefix, config):
            self._continue_mb(prefix)

    # ---------------------------------------------------------------- progress
    @property
    def records(self) -> list[IterationRecord]:
        """The executions told so far."""
        return self.result.records

    @property
    def done(self) -> bool:
        """Whether every execution of the trial (initial policies and iterations) is told."""
        return len(self.records) >= self.config.n_init + self.config.iterations

    @property
    def iteration(self) -> int:
        """The iteration of the next execution: 0 for the initial policies, then 1 ..
        ``iterations``."""
        return max(0, len(self.records) - self.config.n_init + 1)

    @property
    def asked(self) -> np.ndarray | None:
        """The policy asked and not yet told (``None`` if none)."""
        return None if self._asked is None else self._asked.theta.copy()

    def step(self, execute: Callable[[np.ndarray], dict]) -> IterationRecord:
        """One execution: ``theta = ask()``, then ``tell(theta, **execute(theta))``."""
        theta = self.ask()
        return self.tell(theta, **execute(theta))

    # ---------------------------------------------------------------- ask
    def ask(self) -> np.ndarray:
        """The next policy parameters to execute, ``(d,)``: an initial policy (Algorithm 1,
        line 1) or the method's proposal (line 8). Asking again before a tell returns the
        same policy.

        Raises:
            RuntimeError: the trial is complete.
        """
        if self._asked is None:
            if self.done:
                raise RuntimeError(
                    f"the trial is complete: {len(self.records)} executions told "
                    f"({self.config.n_init} initial policies and {self.config.iterations} "
                    "iterations)"
                )
            n = len(self.records)
            if n < self.config.n_init:
                self._asked = _Asked(self.initial[n], 0, "init")
            else:
                self._asked = self._propose(self.iteration)
        return self._asked.theta.copy()

    def _propose(self, it: int) -> _Asked:
        """Lines 7-8 of iteration ``it`` (or the baseline's proposal)."""
        config, J_L = self.config, self.J_L
        phase = SCHEDULES[config.method].phase(it, config)
        n_before = J_L.n_evaluations if J_L is not None else 0
        surface, fit, acquire = None, _Clock(), _Clock()
        if phase == "random":  # the tables' reference: a fresh theta ~ N(0, I) in the box
            theta_new = self.task.sample_theta(self.streams(_RANDOM, it), 1)[0]
        elif phase == "mb":  # MB: theta' = argmin J_L
            with acquire:
                theta_new = self._minimise_model_cost(it)
        else:
            with fit:  # line 7: the surface on D2, prior mean J_L (MBMF) or a constant (MF)
                surface = self._fit_surface(phase, it)
            with acquire:  # line 8: theta' = argmax of the acquisition (expected improvement)
                theta_new = self._maximise_acquisition(surface, it)
        theta_new = np.clip(theta_new, self.task.theta_low, self.task.theta_high)
        asked = _Asked(theta_new, it, phase, t_surface=fit.seconds, t_acquisition=acquire.seconds)
        if J_L is not None and phase != "bo":
            jl, jl_se = J_L.evaluate(theta_new)
            asked.model_cost, asked.model_cost_se = float(jl), float(jl_se)
        if J_L is not None:
            asked.n_jl = J_L.n_evaluations - n_before
        asked.surface = surface
        return asked

    def _minimise_model_cost(self, it: int) -> np.ndarray:
        """MB's proposal: DIRECT on ``J_L``, then a local polish (also from the best policies
        seen; ``polish=0``: DIRECT alone)."""
        config, task = self.config, self.task
        return search(
            self.J_L,
            task.theta_low,
            task.theta_high,
            config.direct_maxfun,
            config.polish,
            starts=_best_thetas(self.D2_theta, self.D2_cost, _N_STARTS),
            batch=self.batched,
            rng=self.streams(_POLISH, it),
        ).x

    def _fit_surface(self, phase: str, it: int) -> ResponseSurface:
        """Line 7: the response surface on ``D2`` (diverged runs penalised), prior mean
        ``J_L`` for MBMF (and the particles' covariance for the distribution prior)."""
        config, J_L = self.config, self.J_L
        surface = ResponseSurface(
            self.task.theta_low,
            self.task.theta_high,
            prior=J_L if phase == "mbmf" else None,
            restarts=config.surface_restarts,
            lengthscale_prior=bool(config.surface_lengthscale_prior),
            bounds=config.surface_bounds,
            warp=config.surface_warp,
            prior_particles=J_L.particles
            if phase == "mbmf" and config.prior == "distribution"
            else None,
        )
        y = _penalised(self.D2_cost)
        surface.fit(np.stack(self.D2_theta), y, self.streams(_SURFACE, it))
        return surface

    def _maximise_acquisition(self, surface: ResponseSurface, it: int) -> np.ndarray:
        """Line 8: DIRECT on the acquisition, then a local polish."""
        config = self.config
        theta, _ = propose(
            surface,
            config.direct_maxfun,
            batch=self.batched,
            acquisition=config.acquisition,
            polish=config.polish,
            starts=_best_thetas(self.D2_theta, self.D2_cost, _N_STARTS),
            rng=self.streams(_POLISH, it),
        )
        return theta

    # ---------------------------------------------------------------- tell
    def tell(
        self,
        theta: np.ndarray,
        *,
        cost: float,
        transitions: Transitions | None,
        diverged: bool = False,
        t_rollout: float = 0.0,
    ) -> IterationRecord:
        """Record the execution of the policy last asked (Algorithm 1, lines 9-14): its
        cost enters ``D2``, its transitions ``D1``; after the last initial policy the first
        model is trained (lines 4-5), after an iteration the model is refitted when the
        method's schedule says so.

        Args:
            theta: the policy asked (``(d,)``, exactly as :meth:`ask` returned it).
            cost: ``J(theta)``; NaN for a diverged execution (``diverged``).
            transitions: its transitions ``(s_k, a_k, s_{k+1})`` (the finite ones before a
                divergence; ``None`` or empty: none).
            diverged: the execution failed (penalised in ``D2`` with the worst cost).
            t_rollout: seconds the execution took (stored with the record).

        Returns:
            The execution's record (as stored, with ``model_refit`` set).

        Raises:
            ValueError: nothing was asked, or ``theta`` is not the policy asked.
        """
        asked = self._asked
        if asked is None:
            raise ValueError(
                "tell() without a pending ask(): every execution is asked first, and told once"
            )
        theta = np.asarray(theta, dtype=float)
        if theta.shape != asked.theta.shape or not np.array_equal(theta, asked.theta):
            raise ValueError(
                f"tell() for a policy that was not asked: the pending policy is "
                f"{np.round(asked.theta, 6).tolist()}"
            )
        cost = float(cost)
        if not np.isfinite(cost) and not diverged:
            raise ValueError(f"cost {cost} is not finite; an execution that failed is diverged")
        if asked.iteration == 0 and len(self.records) + 1 == self.config.n_init:
            _check_some_finite(self.task, self.config, [*self.D2_cost, cost])
        # Lines 9-11: the execution's data enter D1 (its finite transitions, the ones before
        # any divergence) and D2 (NaN for a diverged run: penalised when the surface is fit).
        if transitions is not None and len(transitions):
            self.D1.append(transitions)
        self.D2_theta.append(np.asarray(asked.theta, float))
        self.D2_cost.append(cost)
        # Lines 4-5 after the initial policies, 12-14 after an iteration: refit f_L and
        # redefine J_L when the schedule says so.
        refitted = self._refit_due(asked, cost)
        with _Clock() as refit:
            if refitted:
                self._refit_model(asked.iteration)
        self._asked = None
        return self._record(
            asked,
            cost,
            diverged,
            t_rollout,
            model_refit=refitted,
            t_model=refit.seconds if refitted else 0.0,
        )

    def _refit_due(self, asked: _Asked, cost: float) -> bool:
        """Whether the model is (re)fitted after the execution just told."""
        config, it = self.config, asked.iteration
        if it == 0:  # lines 4-5, once the initial policies are all told
            return config.uses_model and len(self.records) + 1 == config.n_init
        if it >= config.iterations:
            return False  # no iteration follows the last one
        if config.refit == "auto" and asked.phase == "mbmf":
            # F=auto (beyond the paper): when the prior was newly wrong at theta', or the
            # data grew by refit_growth percent since the model was last fitted.
            if asked.surface.prior_error(asked.theta, cost) > config.refit_z:
                return True
            if not config.refit_growth or not getattr(self.model, "learns", True):
                return False  # a simulator model learns nothing from more data
            grown = sum(len(t) for t in self.D1)
            return grown * 100 >= (100 + config.refit_growth) * self._n_fitted
        return SCHEDULES[config.method].refit_after(it, config)

    def _record(self, asked: _Asked, cost, diverged, t_rollout, **fields) -> IterationRecord:
        """The record of an execution (complete: its refit included) appended to the
        trial's records."""
        records = self.result.records
        best = min(
            [r.best_cost for r in records[-1:] if np.isfinite(r.best_cost)]
            + ([cost] if np.isfinite(cost) else []),
            default=float("nan"),
        )
        record = IterationRecord(
            iteration=asked.iteration,
            phase=asked.phase,
            theta=tuple(float(x) for x in asked.theta),
            cost=float(cost),
            best_cost=float(best),
            model_cost=asked.model_cost,
            model_cost_se=asked.model_cost_se,
            diverged=bool(diverged),
            n_transitions=sum(len(t) for t in self.D1),
            t_rollout=float(t_rollout),
            t_surface=asked.t_surface,
            t_acquisition=asked.t_acquisition,
            n_jl=asked.n_jl,
            **fields,
        )
        records.append(record)
        return record

    def _refit_model(self, iteration: int) -> None:
        """Algorithm 1, lines 4-5 and 13-14: train f_L on D1 and (re)define J_L."""
        if not self.D1:
            raise RuntimeError(
                "no finite transitions to fit the dynamics model: every rollout so far diverged"
            )
        model = self.model
        data = Transitions.concatenate(self.D1)
        model.fit(data, self.streams(_MODEL, iteration))
        self._n_fitted = len(data)
        if self.J_L is None or getattr(model, "learns", True):
            self.J_L = ModelCost(self.task, model, self.noise)  # same common random numbers
        # (a model that does not learn from D1, e.g. a simulator, keeps J_L and its cache)

    def _continue_mb(self, prefix: TrialResult) -> None:
        """MB+MF(K) from MB's state after ``K`` iterations: the MB trial's policies executed
        again (the same data), with its proposals and its model fits up to iteration ``K``
        (MB refits after ``K`` too; MB+MF needs no model after it)."""
        config = self.config
        for src in prefix.records[: config.n_init + config.K]:
            asked = _Asked(
                np.asarray(src.theta),
                src.iteration,
                src.phase,
                model_cost=src.model_cost,
                model_cost_se=src.model_cost_se,
                t_acquisition=src.t_acquisition,
                n_jl=src.n_jl,
            )
            told = _execute(self.task, asked.theta, config.seed)
            if told["transitions"] is not None and len(told["transitions"]):
                self.D1.append(told["transitions"])
            self.D2_theta.append(np.asarray(asked.theta, float))
            self.D2_cost.append(float(told["cost"]))
            refit = src.model_refit and src.iteration < config.K
            self._record(
                asked,
                told["cost"],
                told.get("diverged", False),
                told["t_rollout"],
                model_refit=refit,
                t_model=src.t_model if refit else 0.0,
            )

    # ---------------------------------------------------------------- persistence
    def __getstate__(self) -> dict:
        """Everything but the task (rebuilt from its registered name) and a pending ask
        (asked again after a restart: the same policy, from the same state)."""
        state = dict(self.__dict__)
        state.pop("task")
        state["_asked"] = None
        if self.J_L is not None:  # J_L without its task (a shallow copy: the same cache)
            state["J_L"] = copy.copy(self.J_L)
            state["J_L"].task = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.task = make_task(self.config.task)
        if self.J_L is not None:
            self.J_L.task = self.task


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


def _check_some_finite(task: Task, config: Config, costs: list[float]) -> None:
    """Raise before the initial policies are all told if every one of them diverged."""
    if not any(np.isfinite(costs)):
        raise RuntimeError(
            f"{task.name}: every one of the {config.n_init} initial policies diverged (see the "
            "warnings above): no cost to learn from; check the task's simulation and policy box"
        )


def _best_thetas(thetas: list[np.ndarray], costs: list[float], n: int) -> np.ndarray:
    """The ``n`` observed policies of lowest finite cost, best first: ``(<= n, d)``."""
    y = np.asarray(costs, dtype=float)
    order = [i for i in np.argsort(np.where(np.isfinite(y), y, np.inf), kind="stable")]
    keep = [i for i in order if np.isfinite(y[i])][:n]
    return np.stack([thetas[i] for i in keep]) if keep else np.empty((0, len(thetas[0])))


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
