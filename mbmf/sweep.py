"""Sweeps: run every configuration not yet in a :class:`~mbmf.results.ResultStore`.

* :func:`run_sweep`: serially, with joblib's loky processes, or on a dask.distributed cluster
  (:func:`connect`), storing each trial as soon as it finishes; MB+MF(K) reuses the MB trial
  of the same seed (:func:`prefix_config`).
* The estimate of a sweep's compute from the stored trials (:func:`describe_estimate`,
  :func:`compute_seconds`, :func:`compute_projection`), announced (or asked about) before a
  long sweep starts.
* :func:`check_computable`: another version's result set is read, never computed into.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import os
import sys
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace

import numpy as np
import pandas as pd

from mbmf.config import Config, ConfigError
from mbmf.loop import TrialResult, run_trial
from mbmf.models.base import DynamicsModel
from mbmf.results import CorruptResultError, ResultStore, ResultStoreError
from mbmf.task import Task, make_task, register_task, task_names

__all__ = [
    "run_task",
    "LONG_SWEEP_SECONDS",
    "OtherVersionError",
    "SchedulerError",
    "SweepCancelled",
    "SweepError",
    "check_computable",
    "check_scheduler_address",
    "check_timeout",
    "compute_projection",
    "compute_seconds",
    "connect",
    "describe_estimate",
    "prefix_config",
    "run_sweep",
]

log = logging.getLogger(__name__)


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
    store = store if isinstance(store, ResultStore) else ResultStore(store)
    try:  # the sweep's store logic: load, MB prefix first (stored), store at once
        (result,) = run_sweep([config], store, jobs=1, progress=progress)
    except SweepError as err:
        raise err.failures[0][1] from None  # the trial's own error, not the sweep's summary
    return result
