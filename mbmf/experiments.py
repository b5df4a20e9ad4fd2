"""The paper's experiments: configurations, sweeps over them, and their summary tables.

* :func:`paper_configs`: the 30-trial sets of Tables 1 and 2 (Section 6.1).
* :func:`run_sweep`: run every configuration not yet in a :class:`~mbmf.results.ResultStore`
  (serially, with joblib's loky processes, or on a dask.distributed cluster), storing each
  trial as soon as it finishes; MB+MF(K) reuses the MB trial of the same seed.
* :func:`optimal_policy`: the "optimal trajectory computed using the actual system dynamics"
  of Fig. 2, a large policy search on the true simulator, stored with the results.
* :func:`summary_table`: mean and standard deviation of the final best cost per method.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import logging
import math
import os
import sys
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
import pandas as pd

from mbmf.config import METHODS, Config, ConfigError
from mbmf.loop import TrialResult, run_trial
from mbmf.results import (
    CorruptResultError,
    ResultStore,
    ResultStoreError,
    canonical_json,
    results_frame,
)

__all__ = [
    "LONG_SWEEP_SECONDS",
    "OPTIMAL_BUDGET",
    "PAPER",
    "PAPER_TRIALS",
    "OptimalPolicy",
    "OtherVersionError",
    "PaperSet",
    "SchedulerError",
    "SweepCancelled",
    "SweepError",
    "check_computable",
    "compute_projection",
    "compute_seconds",
    "connect",
    "describe_estimate",
    "model_bias",
    "optimal_policy",
    "paired_curves",
    "paired_differences",
    "paper_configs",
    "reference_configs",
    "prefix_config",
    "run_sweep",
    "setting_differences",
    "summary_table",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PaperSet:
    """The configurations of one task in the paper (Section 6.1, Tables 1 and 2)."""

    iterations: int
    K: tuple[int, ...]
    """MB+MF switch points."""
    F: tuple[int, ...]
    """MBMF model-refit periods."""


PAPER: dict[str, PaperSet] = {
    "point-mass": PaperSet(iterations=25, K=(5, 10, 15, 20), F=(1, 5, 10)),
    "arm-push": PaperSet(iterations=20, K=(5, 10, 15), F=(1, 5, 10)),
}
"""The paper's configurations per task."""
PAPER_TRIALS = 30
"""Trials per configuration in the paper."""
OPTIMAL_BUDGET = 6000
"""Rollouts of the search on the true system behind :func:`optimal_policy`."""


class SchedulerError(RuntimeError):
    """The dask scheduler cannot be reached (or dask.distributed is not installed)."""


class SweepCancelled(RuntimeError):
    """A long sweep was not confirmed (``confirm`` of :func:`run_sweep`); nothing was run."""


class SweepError(RuntimeError):
    """Some trials of a sweep failed; every other trial was stored.

    ``failures`` holds ``(config, exception)`` pairs.
    """

    def __init__(self, failures: list[tuple[Config, BaseException]]) -> None:
        self.failures = failures
        first_cfg, first_err = failures[0]
        super().__init__(
            f"{len(failures)} trial(s) failed, e.g. {first_cfg.task} {first_cfg.label} "
            f"seed {first_cfg.seed}: {type(first_err).__name__}: {first_err}"
        )


# ------------------------------------------------------------------ configurations
def paper_configs(
    task: str, trials: int = PAPER_TRIALS, *, seed_start: int = 0, **settings
) -> list[Config]:
    """The paper's configurations of ``task``, ``trials`` seeds each.

    Point mass (25 iterations): MF, MB, MB+MF K=5/10/15/20, MBMF F=1/5/10. Arm
    (20 iterations): MF, MB, MB+MF K=5/10/15, MBMF F=1/5/10. Every other setting is
    :class:`Config`'s default (the paper-scale settings) unless given in ``settings``.

    Returns:
        Configurations grouped by method (in the order above), seeds
        ``seed_start .. seed_start + trials - 1`` within each.
    """
    if task not in PAPER:
        raise ConfigError(f"task must be one of {', '.join(PAPER)} for the paper set; got {task!r}")
    if trials < 1:
        raise ConfigError(f"trials must be at least 1; got {trials}")
    spec = PAPER[task]
    settings = {"iterations": spec.iterations, **settings}
    methods = [("mf", {}), ("mb", {})]
    methods += [("mb+mf", {"K": k}) for k in spec.K]
    methods += [("mbmf", {"F": f}) for f in spec.F]
    return [
        Config(task=task, method=m, seed=seed, **extra, **settings)
        for m, extra in methods
        for seed in range(seed_start, seed_start + trials)
    ]


def reference_configs(
    task: str, trials: int = PAPER_TRIALS, *, seed_start: int = 0, **settings
) -> list[Config]:
    """Random search on ``task`` with the paper's iteration count, ``trials`` seeds: the
    reference row of Tables 1-2 (the best of as many executions of ``theta ~ N(0, I)`` as
    the methods get; a trial shares its initial policies with the methods of its seed)."""
    if task not in PAPER:
        raise ConfigError(f"task must be one of {', '.join(PAPER)} for the paper set; got {task!r}")
    if trials < 1:
        raise ConfigError(f"trials must be at least 1; got {trials}")
    settings = {"iterations": PAPER[task].iterations, **settings}
    return [
        Config(task=task, method="random", seed=seed, **settings)
        for seed in range(seed_start, seed_start + trials)
    ]


def prefix_config(config: Config) -> Config | None:
    """The MB trial whose first ``K`` iterations an MB+MF(K) trial replays (None if none)."""
    if config.method != "mb+mf" or config.K == 0:
        return None
    return config.replace(method="mb", K=0)


# ------------------------------------------------------------------ sweeps
def _execute(config: Config, prefix: TrialResult | None, progress: bool = False) -> TrialResult:
    """One trial (runs in a worker process; BLAS pinned to one thread by run_trial)."""
    return run_trial(config, prefix=prefix, progress=progress, blas_threads=1)


class _Serial:
    """Runs each trial in this process when it is submitted (progress bars per trial)."""

    capacity = 1

    def __init__(self, progress: bool) -> None:
        self.progress = progress

    def submit(self, config: Config, prefix: TrialResult | None) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(_execute(config, prefix, self.progress))
        except Exception as err:  # noqa: BLE001  (reported by the sweep, like a worker's)
            future.set_exception(err)
        return future

    def wait(self, futures: Iterable[cf.Future]) -> set:
        return set(futures)

    def close(self, cancel: bool) -> None:
        pass


class _Loky:
    """joblib's loky process pool (``jobs`` worker processes, reused between sweeps)."""

    def __init__(self, jobs: int) -> None:
        from joblib.externals.loky import get_reusable_executor

        self.executor = get_reusable_executor(max_workers=jobs)
        self.capacity = jobs

    def submit(self, config: Config, prefix: TrialResult | None) -> cf.Future:
        return self.executor.submit(_execute, config, prefix)

    def wait(self, futures: Iterable[cf.Future]) -> set:
        return cf.wait(list(futures), return_when=cf.FIRST_COMPLETED).done

    def close(self, cancel: bool) -> None:
        if cancel:
            self.executor.shutdown(wait=False, kill_workers=True)


class _Dask:
    """A dask.distributed cluster; every worker must be able to import the same mbmf."""

    def __init__(self, client, owned: bool) -> None:
        self.client = client
        self.owned = owned
        try:
            _check_workers(client)
        except BaseException:
            self.close(cancel=True)
            raise

    @property
    def capacity(self) -> int:
        return max(2, 2 * sum(self.client.nthreads().values()))

    def submit(self, config: Config, prefix: TrialResult | None):
        return self.client.submit(_execute, config, prefix, pure=False)

    def wait(self, futures: Iterable) -> set:
        from distributed import wait

        with self.client.as_current():  # the client is not made the global default
            return set(wait(list(futures), return_when="FIRST_COMPLETED").done)

    def close(self, cancel: bool) -> None:
        if self.owned:
            self.client.close()


def _worker_version() -> str:
    import mbmf

    return mbmf.__version__


def _check_workers(client) -> None:
    """Every worker present must import the same mbmf version as this process."""
    import mbmf

    try:
        versions = client.run(_worker_version)
    except Exception as err:  # noqa: BLE001  (e.g. ModuleNotFoundError on a worker)
        raise SchedulerError(
            f"the dask workers cannot run mbmf ({type(err).__name__}: {err}); "
            "install the same mbmf on every worker"
        ) from err
    wrong = {w: v for w, v in versions.items() if v != mbmf.__version__}
    if wrong:
        raise SchedulerError(
            f"dask workers run another mbmf version than {mbmf.__version__}: {wrong}"
        )


def check_scheduler_address(scheduler: str) -> str:
    """Check the form of a dask scheduler address before connecting; return it.

    What dask accepts (:func:`distributed.comm.parse_address`): ``[SCHEME://]HOST:PORT``
    with a registered scheme (``tcp`` if none; ``tls``, ``ws``, ``wss``, ``ucx``), a host and
    a port in 1..65535; or ``inproc://...``.

    Raises:
        SchedulerError: the address is malformed (or dask.distributed is missing).
    """
    try:
        from distributed.comm import parse_address
        from distributed.comm.addressing import parse_host_port
        from distributed.comm.registry import backends
    except ImportError as err:
        raise SchedulerError(
            "dask.distributed is not installed (pip install 'mbmf[dask]')"
        ) from err
    expected = "expected SCHEME://HOST:PORT, e.g. tcp://127.0.0.1:8786"
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise SchedulerError(f"empty dask scheduler address ({expected})")
    try:
        scheme, location = parse_address(scheduler)
        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r}; dask knows {', '.join(backends)}")
        if scheme != "inproc":
            host, port = parse_host_port(location)
            if not host:
                raise ValueError("no host")
            if not 1 <= int(port) <= 65535:
                raise ValueError(f"port {port} is not in 1..65535")
    except (ValueError, TypeError) as err:
        raise SchedulerError(
            f"{scheduler!r} is not a dask scheduler address ({err}; {expected})"
        ) from None
    return scheduler


def check_timeout(timeout: float, what: str = "timeout") -> float:
    """``timeout`` as a float if it is a positive finite number of seconds.

    Raises:
        SchedulerError: otherwise (``nan``, ``inf``, zero, negative, not a number).
    """
    try:
        value = float(timeout)
    except (TypeError, ValueError):
        value = float("nan")
    if isinstance(timeout, bool) or not np.isfinite(value) or value <= 0:
        raise SchedulerError(f"{what} must be a positive finite number of seconds; got {timeout!r}")
    return value


def connect(scheduler: str, timeout: float = 10.0):
    """A ``distributed.Client`` of the scheduler at ``scheduler`` (e.g. ``tcp://host:8786``).

    Raises:
        SchedulerError: dask.distributed is missing, the address is malformed
            (:func:`check_scheduler_address`) or ``timeout`` is not a positive finite number,
            or the scheduler was not reached within ``timeout`` seconds.
    """
    check_scheduler_address(scheduler)
    timeout = check_timeout(timeout, "the scheduler connection timeout")
    from distributed import Client

    try:
        return Client(scheduler, timeout=timeout, set_as_default=False)
    except Exception as err:  # noqa: BLE001  (OSError, TimeoutError, ValueError, ...)
        raise SchedulerError(
            f"cannot reach the dask scheduler at {scheduler!r} "
            f"(gave up after {timeout:g} s; {type(err).__name__}: {err})"
        ) from err


def run_sweep(
    configs: Iterable[Config],
    store: ResultStore,
    *,
    jobs: int = 1,
    scheduler=None,
    progress: bool = True,
    connect_timeout: float = 10.0,
    confirm: Callable[[str], bool] | None = None,
) -> list[TrialResult]:
    """Run every configuration not yet stored; return all results in the order of ``configs``.

    Each trial is stored as soon as it finishes (by this process, atomically), so an
    interrupted sweep loses no finished trial and a rerun resumes where it stopped. An
    MB+MF(K) trial replays the first ``K`` iterations of the MB trial of the same seed
    and settings (:func:`prefix_config`): taken from the store, or run first (and stored)
    if missing. The results are the same whichever way they are computed: every random
    stream is seeded from the configuration and BLAS is pinned to one thread.

    Args:
        configs: the trials wanted (duplicates are run once).
        store: where results are looked up and stored.
        jobs: worker processes on this machine (joblib's loky backend); 1 runs in this
            process (with a progress bar per trial), -1 uses every CPU.
        scheduler: a dask.distributed scheduler address (``"tcp://host:8786"``) or a
            ``distributed.Client``; if given, the trials run on that cluster.
        progress: show a progress bar of the trials (tqdm, notebook-aware).
        connect_timeout: seconds to wait for the scheduler.
        confirm: asked, with the estimate, before a sweep estimated at more than
            :data:`LONG_SWEEP_SECONDS` of compute starts (estimated from every stored trial
            of the same configurations, of any seed, :func:`describe_estimate`); returning
            false cancels it. Without it the estimate is printed on stderr and the sweep goes
            on (never waiting for an answer, e.g. in a notebook run by papermill).

    Raises:
        ResultStoreError: the store cannot be written (checked before anything runs).
        SchedulerError: the scheduler cannot be reached (before anything runs).
        SweepCancelled: ``confirm`` returned false (nothing was computed).
        SweepError: some trials failed (after every other trial has been stored); a trial
            that is not well formed (:func:`mbmf.results.check_trial_dict`) is one of them,
            and is not stored.
        OtherVersionError: trials are missing from a store of another package version
            (e.g. the released 0.1.0 set): this version cannot compute them.
    """
    configs = list(configs)
    jobs = _check_jobs(jobs)
    store.check_writable()
    unique: dict[str, Config] = {}
    for c in configs:
        unique.setdefault(store.key(c), c)
    done: dict[str, TrialResult] = {}
    for k, c in unique.items():
        stored = _load_or_set_aside(store, c)
        if stored is not None:
            done[k] = stored
    todo = [c for k, c in unique.items() if k not in done]
    ready, waiting, n_work = _plan(todo, store, done)
    if n_work == 0:
        return [done[store.key(c)] for c in configs]
    work = [c for c, _ in ready] + [c for group in waiting.values() for c in group]
    check_computable(store, len(work), work[0])
    client = None
    if isinstance(scheduler, str):  # an unreachable scheduler fails before the store is touched
        client = connect(scheduler, connect_timeout)
    try:
        store.check_writable(work)  # every target folder, before anything is computed
        _announce(work, store.load_seeds(work), confirm)
    except BaseException:
        if client is not None:
            client.close()
        raise

    if client is not None:
        backend = _Dask(client, owned=True)
    elif scheduler is not None:
        backend = _Dask(scheduler, owned=False)
    elif jobs > 1:
        backend = _Loky(min(jobs, n_work))  # no more workers than trials
    else:
        backend = _Serial(progress)

    from mbmf._progress import progress_bar

    bar = progress_bar(total=n_work, desc="trials", unit="trial", disable=not progress)
    inflight: dict = {}
    failures: list[tuple[Config, BaseException]] = []
    finished = False
    try:
        while ready or inflight:
            while ready and len(inflight) < backend.capacity:
                config, prefix_key = ready.popleft()
                prefix = done[prefix_key] if prefix_key is not None else None
                inflight[backend.submit(config, prefix)] = config
            for future in backend.wait(inflight):
                config = inflight.pop(future)
                key = store.key(config)
                dependents = waiting.pop(key, [])
                try:
                    result = future.result()
                    store.save(result)  # checked first: a malformed trial is not stored
                except ResultStoreError:  # the store cannot be written: stop
                    raise
                except Exception as err:  # noqa: BLE001  (one failed or malformed trial)
                    failures.append((config, err))
                    failures.extend((d, err) for d in dependents)
                    bar.update(1 + len(dependents))
                    continue
                done[key] = result
                ready.extendleft((d, key) for d in reversed(dependents))
                bar.update()
        finished = True
    finally:
        bar.close()
        if not finished:
            for future in inflight:
                future.cancel()
        backend.close(cancel=not finished)
    if failures:
        raise SweepError(failures)
    return [done[store.key(c)] for c in configs]


LONG_SWEEP_SECONDS = 3600.0
"""Estimated core-seconds above which :func:`run_sweep` announces (or asks about) a sweep."""


def _estimate(work: Sequence[Config], stored: Iterable[TrialResult]) -> tuple[float, int]:
    """``(core-seconds, timed)``: the estimated compute of the trials of ``work`` whose
    configuration (the seed aside) has a trial in ``stored``, and how many those are."""
    seconds: dict[Config, list[float]] = {}
    for r in stored:
        seconds.setdefault(replace(r.config, seed=0), []).append(compute_seconds(r))
    total, timed = 0.0, 0
    for c in work:
        per = seconds.get(replace(c, seed=0))
        if per:
            total += float(np.mean(per))
            timed += 1
    return total, timed


def describe_estimate(seconds: float, timed: int, unknown: int) -> str:
    """The compute of missing trials in words: ``seconds`` (core-seconds) for the ``timed``
    trials estimated from stored trials of their configuration, and ``unknown`` trials of
    configurations with none stored (their compute is not known; never counted as zero).

    Example: ``"about 2.5 core-hours (1.2 h on 2 cores) for 30 trial(s), from the stored
    trials of the same configurations"``; with no trial timed, ``"unknown (...)"``.
    """
    cores = os.cpu_count() or 1
    if not timed:
        return "unknown (no trial of their configurations is stored to estimate it from)"
    if seconds >= 3600:
        amount = f"{seconds / 3600:.1f} core-hours ({seconds / 3600 / cores:.1f} h"
    else:
        amount = f"{seconds / 60:.1f} core-minutes ({seconds / 60 / cores:.1f} min"
    text = (
        f"about {amount} on {cores} cores) for {timed} trial(s), from the stored trials of "
        "the same configurations"
    )
    if unknown:
        text += (
            f"; the other {unknown} trial(s) are of configurations with none stored: their "
            "compute is unknown and not included"
        )
    return text


def _announce(
    work: Sequence[Config], stored: Iterable[TrialResult], confirm: Callable[[str], bool] | None
) -> None:
    """Print (or ask ``confirm`` about) the estimate of a long sweep; see :func:`run_sweep`."""
    seconds, timed = _estimate(work, stored)
    if seconds < LONG_SWEEP_SECONDS:
        return
    text = f"{len(work)} trials to compute: " + describe_estimate(seconds, timed, len(work) - timed)
    if confirm is None:
        print(f"mbmf: {text}", file=sys.stderr, flush=True)
    elif not confirm(text):
        raise SweepCancelled(f"not started: {text}")


def _load_or_set_aside(store: ResultStore, config: Config) -> TrialResult | None:
    """The stored trial of ``config``; ``None`` if missing. An unreadable file is renamed
    ``*.corrupt`` (kept, not deleted) with a logged warning naming it: the trial is then
    missing, and recomputed."""
    try:
        return store.load(config, strict=True)
    except CorruptResultError as err:
        aside = store.set_aside(err.path)
        log.warning("%s; it is recomputed (the file is kept as %s)", err, aside.name)
        return None


def _check_jobs(jobs: int) -> int:
    if isinstance(jobs, bool) or not isinstance(jobs, int) or (jobs < 1 and jobs != -1):
        raise ConfigError(f"jobs must be a positive integer or -1 (every CPU); got {jobs!r}")
    return (os.cpu_count() or 1) if jobs == -1 else jobs


def _plan(todo: list[Config], store: ResultStore, done: dict[str, TrialResult]):
    """Order the work: trials without a dependency first (MB before the others), MB+MF(K)
    once its MB prefix is available. Missing prefixes not asked for are added (and stored).

    Returns ``(ready, waiting, n_work)``: a deque of ``(config, prefix_key)`` runnable now,
    a dict ``prefix_key -> [configs]`` waiting for a trial in flight, and the trial count.
    """
    todo_keys = {store.key(c) for c in todo}
    extra: dict[str, Config] = {}
    ready: deque = deque()
    waiting: dict[str, list[Config]] = {}
    for c in todo:
        p = prefix_config(c)
        if p is None:
            continue
        pk = store.key(p)
        if pk in done:
            ready.append((c, pk))
            continue
        if pk not in todo_keys and pk not in extra:
            stored = _load_or_set_aside(store, p)
            if stored is not None:
                done[pk] = stored
                ready.append((c, pk))
                continue
            extra[pk] = p
        waiting.setdefault(pk, []).append(c)
    independent = [c for c in [*todo, *extra.values()] if prefix_config(c) is None]
    independent.sort(key=lambda c: c.method != "mb")  # stable: MB first
    ready.extendleft((c, None) for c in reversed(independent))
    return ready, waiting, len(todo) + len(extra)


# ------------------------------------------------------------------ the optimal policy
@dataclass(frozen=True)
class OptimalPolicy:
    """The best policy found by a large search on the true system (Fig. 2's reference)."""

    task: str
    budget: int
    seed: int
    theta: np.ndarray
    """``(d,)`` policy parameters."""
    cost: float
    """``J(theta)`` on the true system (a rollout with ``seed``)."""
    version: str


def check_optimal_doc(doc, task: str, path) -> None:
    """Check a stored optimal policy (``results/optimal/*.json``, :func:`optimal_policy`):
    an object with ``kind``, ``task``, integer ``budget`` and ``seed``, string ``version``
    and ``key``, ``theta`` a list of the task's number of finite parameters and a finite
    ``cost``. Raises :class:`mbmf.results.CorruptResultError` naming the file and the
    first problem, as for a trial file."""
    from mbmf.task import make_task

    def bad(reason: str):
        raise CorruptResultError(path, reason)

    if not isinstance(doc, dict):
        bad(f"the document is a {type(doc).__name__}, not an object")
    for name in ("kind", "task", "budget", "seed", "version", "key", "theta", "cost"):
        if name not in doc:
            bad(f"the document has no {name!r}")
    if doc["kind"] != "optimal-policy" or doc["task"] != task:
        bad(f"it is not the optimal policy of {task} (kind {doc['kind']!r}, task {doc['task']!r})")
    for name in ("budget", "seed"):
        if isinstance(doc[name], bool) or not isinstance(doc[name], int):
            bad(f"{name} must be an integer, got {doc[name]!r}")
    for name in ("version", "key"):
        if not isinstance(doc[name], str):
            bad(f"{name} must be a string, got {doc[name]!r}")
    n = make_task(task).n_params
    theta, cost = doc["theta"], doc["cost"]
    if not isinstance(theta, list) or len(theta) != n:
        bad(f"theta must be a list of {n} numbers, got {theta!r}")
    for i, x in enumerate(theta):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            bad(f"theta[{i}] must be a finite number, got {x!r}")
    if isinstance(cost, bool) or not isinstance(cost, (int, float)) or not math.isfinite(cost):
        bad(f"cost must be a finite number, got {cost!r}")


class OtherVersionError(ResultStoreError):
    """Trials (or an optimal policy) are missing from a store of another package version:
    they were computed by that version's code, which this version does not have."""


def check_computable(store: ResultStore, n_missing: int, example: Config | None = None) -> None:
    """Raise :class:`OtherVersionError` if ``n_missing`` trials would have to be computed into
    ``store`` and it holds another version's results (a released set is read, never written:
    computing into it would label this version's numbers with another version)."""
    import mbmf

    if n_missing == 0 or store.version == mbmf.__version__:
        return
    what = "" if example is None else f" (e.g. {example.task} {example.label} seed {example.seed})"
    raise OtherVersionError(
        f"{n_missing} trial(s) are not stored under version {store.version}{what}; this is "
        f"mbmf {mbmf.__version__}, which cannot compute them (that version's code differs). "
        f"Use the current version's set (notebooks: -p version {mbmf.__version__!r}; it is "
        f"computed where missing), or install mbmf {store.version}."
    )


def optimal_policy(
    task: str,
    budget: int = OPTIMAL_BUDGET,
    seed: int = 0,
    store: ResultStore | None = None,
    *,
    verbose: bool = False,
) -> OptimalPolicy:
    """Search the policy of ``task`` on the true simulator (:func:`mbmf.envs.search.search`)
    with ``budget`` rollouts, or load it from the store if it was computed before.

    Stored as ``optimal/<task>-<key[:12]>.json`` in the results folder, keyed by task,
    budget, seed and package version.
    """
    from mbmf.envs.search import search

    store = ResultStore() if store is None else store
    ident = {"task": task, "budget": int(budget), "seed": int(seed), "version": store.version}
    key = hashlib.sha256(canonical_json(ident).encode()).hexdigest()
    relpath = f"optimal/{task}-{key[:12]}.json"
    try:
        doc = store.read_json(relpath, strict=True)
        if doc is not None:
            check_optimal_doc(doc, task, store.root / relpath)
            if doc["key"] != key:
                raise CorruptResultError(
                    store.root / relpath, "its key is not the one its file name stands for"
                )
    except CorruptResultError as err:
        import mbmf

        if store.version != mbmf.__version__:
            raise  # another version's: read only, never recomputed
        aside = store.set_aside(err.path)
        log.warning("%s; it is recomputed (the file is kept as %s)", err, aside.name)
        doc = None
    if doc is None:
        check_computable(store, 1)
        store.check_writable()
        theta, cost = search(task, budget, seed, verbose=verbose)
        doc = {
            "kind": "optimal-policy",
            **ident,
            "key": key,
            "theta": [float(x) for x in theta],
            "cost": float(cost),
        }
        store.write_json(relpath, doc)
    return OptimalPolicy(
        task=task,
        budget=int(budget),
        seed=int(seed),
        theta=np.asarray(doc["theta"], dtype=float),
        cost=float(doc["cost"]),
        version=doc["version"],
    )


# ------------------------------------------------------------------ tables
_GROUP = [f.name for f in fields(Config) if f.name != "seed"]
_METHOD_ORDER = {m: i for i, m in enumerate(METHODS)}


def summary_table(
    frame_or_results: pd.DataFrame | Sequence[TrialResult], iteration: int | None = None
) -> pd.DataFrame:
    """Mean and standard deviation over trials of the best cost, per configuration.

    Args:
        frame_or_results: a frame of :func:`mbmf.results.results_frame` (or
            :meth:`ResultStore.to_frame`), or a list of :class:`TrialResult`.
        iteration: report the best cost after this iteration (0: the initial policies);
            default: after each trial's last iteration (what Tables 1 and 2 report).

    Returns:
        One row per configuration (all settings but the seed), in the paper's order (MF,
        MB, MB+MF by K, MBMF by F): ``task``, ``label``, ``mean``, ``std`` (sample
        standard deviation, ``ddof=1``; NaN for one trial), ``n`` (trials), then the
        settings (``method``, ``F``, ``K``, ``iterations``, ...).
    """
    frame = frame_or_results
    if not isinstance(frame, pd.DataFrame):
        frame = results_frame(list(frame))
    columns = ["task", "label", "mean", "std", "n", *[c for c in _GROUP if c != "task"]]
    if frame.empty:
        return pd.DataFrame(columns=columns)
    if iteration is not None:
        keys = set(frame["key"])
        frame = frame[frame["iteration"] == iteration]
        if set(frame["key"]) != keys:
            raise ValueError(f"some trials have no iteration {iteration}")
    final = frame.groupby("key", sort=False).tail(1)  # records are in execution order
    table = (
        final.groupby(_GROUP, sort=False)["best_cost"]
        .agg(mean="mean", std="std", n="count")
        .reset_index()
    )
    table["label"] = final.groupby(_GROUP, sort=False)["label"].first().to_numpy()
    return _paper_order(table)[columns].reset_index(drop=True)


def _paper_order(table: pd.DataFrame) -> pd.DataFrame:
    """Rows of per-configuration ``table`` by task (in order of appearance), then MF, MB,
    MB+MF by K, MBMF by F (``F=auto`` after the fixed ones)."""
    tasks = list(dict.fromkeys(table["task"]))
    auto = table["refit"] == "auto" if "refit" in table else False
    table = table.assign(
        _task=pd.Categorical(table["task"], categories=tasks, ordered=True),
        _method=table["method"].map(_METHOD_ORDER),
        _F=np.where(auto, np.iinfo(np.int64).max, table["F"]),
    )
    return table.sort_values(["_task", "_method", "K", "_F"], kind="stable")


def model_bias(frame: pd.DataFrame) -> pd.DataFrame:
    """How far the model-based cost was from the true one where the methods went: over
    every proposal ``theta'`` made with a dynamics model (MB's argmin of ``J_L``, MBMF's
    maximum of EI, MB+MF's first ``K`` iterations), the error ``J_L(theta') - J(theta')``.

    A negative error means the model promised a lower cost than the real system gave
    (optimism, which draws MB and MBMF to policies that disappoint); MF has no model and
    no row.

    Args:
        frame: a frame of :func:`mbmf.results.results_frame`.

    Returns:
        One row per configuration in the paper's order: ``task``, ``label``, ``n``
        (proposals), ``median`` and ``mean`` of ``J_L - J``, ``median_abs`` (median of
        ``|J_L - J|``), ``optimistic`` (share of proposals with ``J_L < J``).
    """
    columns = ["task", "label", "n", "median", "mean", "median_abs", "optimistic"]
    proposed = frame["phase"] != "init"
    rows = frame[proposed & np.isfinite(frame["model_cost"]) & np.isfinite(frame["cost"])]
    if rows.empty:
        return pd.DataFrame(columns=columns)
    error = rows["model_cost"] - rows["cost"]
    rows = rows.assign(error=error, abs_error=error.abs(), optimistic=error < 0)
    grouped = rows.groupby(_GROUP, sort=False)
    table = grouped["error"].agg(n="count", median="median", mean="mean").reset_index()
    table["median_abs"] = grouped["abs_error"].median().to_numpy()
    table["optimistic"] = grouped["optimistic"].mean().to_numpy()
    table["label"] = grouped["label"].first().to_numpy()
    return _paper_order(table)[columns].reset_index(drop=True)


def paired_differences(frame: pd.DataFrame, reference: str = "MB") -> pd.DataFrame:
    """Every configuration against ``reference``, trial by trial on the same seeds.

    Trials with the same seed share their initial policies and their random streams, so
    the difference of two methods on one seed is free of the seed-to-seed spread that
    dominates the standard deviations of Tables 1 and 2. This gives that difference, and
    its standard error over the seeds both configurations have.

    Args:
        frame: a frame of :func:`mbmf.results.results_frame`.
        reference: the label to compare with (one configuration of it per task).

    Returns:
        One row per configuration other than the reference, in the paper's order:
        ``task``, ``label``, ``n`` (seeds stored for both), ``final`` (mean over those
        seeds of the difference of the best cost after the last iteration the two share)
        and ``final_se`` (its standard error; NaN for one seed), ``curve`` and
        ``curve_se`` (the same for the best cost averaged over iterations ``0 .. T``,
        i.e. the area between the two learning curves divided by ``T + 1``). Negative
        means better than the reference.
    """
    columns = ["task", "label", "n", "final", "final_se", "curve", "curve_se"]
    rows = []
    for head, diff in _paired_diffs(frame, reference):
        rows.append({**head, **_diff_summary(diff)})
    if not rows:
        return pd.DataFrame(columns=columns)
    return _paper_order(pd.DataFrame(rows))[columns].reset_index(drop=True)


def paired_curves(frame: pd.DataFrame, reference: str = "MB") -> pd.DataFrame:
    """:func:`paired_differences` iteration by iteration: the learning curve of every
    configuration minus that of ``reference``, on the seeds both have.

    Returns:
        One row per configuration (other than the reference, paper's order) and iteration:
        ``task``, ``label``, ``iteration``, ``mean`` (over the seeds of the difference of
        the best cost so far), ``se`` (its standard error; NaN for one seed), ``n`` (seeds).
    """
    columns = ["task", "label", "iteration", "mean", "se", "n"]
    parts = []
    for head, diff in _paired_diffs(frame, reference):
        per_it = diff.groupby(level="iteration")
        part = pd.DataFrame(
            {
                "mean": per_it.mean(),
                "se": per_it.agg(_standard_error),
                "n": per_it.count(),
            }
        ).reset_index()
        parts.append(part.assign(**head))
    if not parts:
        return pd.DataFrame(columns=columns)
    order = _paper_order(pd.concat(parts, ignore_index=True))
    return order.sort_values(["_task", "_method", "K", "F", "iteration"], kind="stable")[
        columns
    ].reset_index(drop=True)


def _paired_diffs(frame: pd.DataFrame, reference: str):
    """``(head, diff)`` per configuration of ``frame`` other than ``reference``: ``head``
    holds its ``task``, ``label`` and settings, ``diff`` its best cost so far minus the
    reference's, indexed by ``(seed, iteration)`` (sorted) over the pairs both have."""
    if frame.empty:
        return
    settings = [g for g in _GROUP if g != "task"]
    best = frame.groupby(["key", "iteration"], sort=False).tail(1)  # best so far per iteration
    for task, of_task in best.groupby("task", sort=False):
        ref = of_task[of_task["label"] == reference]
        if ref.empty:
            continue
        if ref["key"].nunique() != ref["seed"].nunique():
            raise ValueError(f"{reference!r} has more than one configuration on {task}")
        ref = ref.set_index(["seed", "iteration"])["best_cost"]
        others = of_task[of_task["label"] != reference]
        for values, group in others.groupby(settings, sort=False):
            mine = group.set_index(["seed", "iteration"])["best_cost"]
            both = pd.concat([mine, ref], axis=1, keys=["mine", "ref"], join="inner")
            if both.empty:
                continue
            head = {"task": task, "label": group["label"].iloc[0]}
            head.update(zip(settings, values, strict=True))
            yield head, (both["mine"] - both["ref"]).sort_index()


def setting_differences(base: pd.DataFrame, other: pd.DataFrame) -> pd.DataFrame:
    """Every configuration of ``other`` against the same method (task and label) run with
    the settings of ``base``, seed by seed: what changing the settings (e.g. a preset of
    :data:`mbmf.config.PRESETS`) does to the results.

    Trials of one method with the same seed share their initial policies, so the per-seed
    difference is free of the seed-to-seed spread, as in :func:`paired_differences`.

    Args:
        base, other: frames of :func:`mbmf.results.results_frame`, one configuration per
            task and label in each.

    Returns:
        One row per task and label of ``other`` that ``base`` has too (paper's order):
        ``task``, ``label``, ``n`` (seeds in both), ``base`` and ``other`` (mean final
        best cost over those seeds), ``final`` and ``final_se`` (mean and standard error
        of ``other - base`` per seed), ``curve`` and ``curve_se`` (the same for the best
        cost averaged over the iterations both have).
    """
    columns = ["task", "label", "n", "base", "other", "final", "final_se", "curve", "curve_se"]
    settings = [g for g in _GROUP if g != "task"]
    per = {}
    for name, frame in (("base", base), ("other", other)):
        if frame.empty:
            return pd.DataFrame(columns=columns)
        best = frame.groupby(["key", "iteration"], sort=False).tail(1)
        for (task, label), group in best.groupby(["task", "label"], sort=False):
            if group["key"].nunique() != group["seed"].nunique():
                raise ValueError(f"{label!r} has more than one configuration on {task} ({name})")
            per.setdefault((task, label), {})[name] = group
    rows = []
    for (task, label), both in per.items():
        if len(both) < 2:
            continue
        a, b = (both[k].set_index(["seed", "iteration"])["best_cost"] for k in ("base", "other"))
        pair = pd.concat([a, b], axis=1, keys=["base", "other"], join="inner").sort_index()
        if pair.empty:
            continue
        last = pair.groupby(level="seed").last()  # sorted: last = latest shared iteration
        head = both["other"].iloc[0]
        rows.append(
            {
                "task": task,
                "label": label,
                **{k: head[k] for k in settings},
                "base": last["base"].mean(),
                "other": last["other"].mean(),
                **_diff_summary(pair["other"] - pair["base"]),
            }
        )
    if not rows:
        return pd.DataFrame(columns=columns)
    return _paper_order(pd.DataFrame(rows))[columns].reset_index(drop=True)


def _diff_summary(diff: pd.Series) -> dict:
    """``n``, ``final``, ``final_se``, ``curve``, ``curve_se`` of a per-seed difference of
    learning curves indexed by ``(seed, iteration)`` (sorted): over the seeds, the mean and
    standard error of its value at the last iteration and of its average over iterations."""
    per_seed = diff.groupby(level="seed")
    final, curve = per_seed.last(), per_seed.mean()  # sorted: last = latest iteration
    return {
        "n": len(final),
        "final": final.mean(),
        "final_se": _standard_error(final),
        "curve": curve.mean(),
        "curve_se": _standard_error(curve),
    }


def _standard_error(x: pd.Series) -> float:
    """Standard error of the mean of ``x`` (NaN for fewer than two values)."""
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


# ------------------------------------------------------------------ compute
def compute_seconds(result: TrialResult) -> float:
    """Seconds of computation of one trial: model fits, surface fits, acquisition and
    rollouts (the ``t_*`` fields of its records). For MB+MF(K) only what it computed itself
    counts, not the first ``K`` iterations replayed from the MB trial of its seed."""
    K = result.config.K if result.config.method == "mb+mf" else -1
    return float(
        sum(
            r.t_model + r.t_surface + r.t_acquisition + r.t_rollout
            for r in result.records
            if r.iteration > K
        )
    )


def compute_projection(store: ResultStore, configs: Iterable[Config]) -> pd.DataFrame:
    """What the trials ``configs`` cost and will cost, from the stored ones.

    Returns:
        One row per task and label: ``stored``, ``missing`` (trials), ``seconds_per_trial``
        (mean :func:`compute_seconds` of the stored trials, NaN if none) and
        ``projected_seconds`` (``missing * seconds_per_trial``): core-seconds, as trials run
        on one BLAS thread each.
    """
    rows: dict[tuple[str, str], dict] = {}
    for c in configs:
        row = rows.setdefault((c.task, c.label), {"stored": 0, "missing": 0, "seconds": []})
        result = store.load(c)
        if result is None:
            row["missing"] += 1
        else:
            row["stored"] += 1
            row["seconds"].append(compute_seconds(result))
    out = []
    for (task, label), row in rows.items():
        per = float(np.mean(row["seconds"])) if row["seconds"] else float("nan")
        out.append(
            {
                "task": task,
                "label": label,
                "stored": row["stored"],
                "missing": row["missing"],
                "seconds_per_trial": per,
                "projected_seconds": row["missing"] * per if row["missing"] else 0.0,
            }
        )
    return pd.DataFrame(out)
