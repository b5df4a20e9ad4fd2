"""Ask/tell: MF, MB, MB+MF, MBMF and random search on a system you execute yourself.

On a real robot each execution of a policy is an experiment run by hand or by the robot's
own stack; the package cannot step it. :class:`AskTell` hands out the next policy
parameters (:meth:`AskTell.ask`, Algorithm 1 line 8, or an initial policy) and takes the
execution back (:meth:`AskTell.tell`: the visited states and the actions, lines 9-14), as
Optuna's ``study.ask()`` / ``study.tell()`` do. It is the loop of :func:`mbmf.loop.run_trial`
(the same :class:`mbmf.loop.TrialState`), so a study told the simulator's rollouts is that
trial, record for record.

The study is saved to one file after every tell (written atomically: a crash of your script
or of the machine loses at most the execution being told) and resumed from it: after a
restart, ``ask()`` returns the same policy as before it (same seed, same data). The file is a
pickle of the trial's state (data, dynamics model, ``J_L`` and its cache) for this version
of the package: load only study files you trust, as with any pickle.

Example (ten lines; ``run_on_my_robot`` returns the states ``s_0 .. s_T`` and actions)::

    from mbmf.asktell import AskTell

    study = AskTell("my-study.pkl", task, method="mbmf", F=5, iterations=20, seed=0)
    while not study.done:
        theta = study.ask()
        states, actions = run_on_my_robot(lambda s: task.policy(theta, s))
        study.tell(theta, states, actions)
    print(study.result.final_cost)

``task`` is a :class:`mbmf.task.Task`; one without an environment
(:meth:`mbmf.task.Task.without_env`) describes what the learner needs: the running cost, the
policy features, the bounds, the horizon and the start state.
"""

from __future__ import annotations

import logging
import os
import pickle
import tempfile
from pathlib import Path

import numpy as np

from mbmf.config import KEYED_IF_CHANGED, Config
from mbmf.loop import IterationRecord, TrialResult, TrialState
from mbmf.task import Task, make_task, register_task, task_names
from mbmf.types import Transitions

__all__ = ["AskTell", "AskTellError"]

log = logging.getLogger(__name__)

_FORMAT = 1


class AskTellError(ValueError):
    """A bad call or a bad study file; the message says what and, for a file, names it."""


class AskTell:
    """One trial of a method on a system executed outside the package.

    Args:
        path: the study file: created at the first tell, resumed from if it exists (it
            must be a study of the same configuration).
        task: the task (its ``name`` is registered, as :func:`mbmf.sweep.run_task` does),
            or the name of a registered one.
        method: ``"mf"``, ``"mb"``, ``"mb+mf"``, ``"mbmf"`` or ``"random"``.
        preset: start from the settings of :data:`mbmf.config.PRESETS` (``fields`` win).
        **fields: any other :class:`~mbmf.config.Config` field (``F``, ``K``,
            ``iterations``, ``seed``, ...).

    Raises:
        AskTellError: the file is not a study, or is one of another configuration (task,
            method, seed, ...: the fields that differ are named).
        mbmf.config.ConfigError: a bad field.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        task: Task | str,
        method: str = "mbmf",
        *,
        preset: str | None = None,
        **fields,
    ) -> None:
        from mbmf.config import preset_settings

        if isinstance(task, Task):
            if task.name in task_names() and make_task(task.name) is not task:
                log.warning("AskTell: task name %r replaces a registered task", task.name)
            register_task(task.name, lambda: task)
            name = task.name
        else:
            name = str(task)
        settings = {**(preset_settings(preset) if preset is not None else {}), **fields}
        self.config = Config(task=name, method=method, **settings)
        self.path = Path(path)
        if self.path.exists():
            self._state = self._load()
        else:
            self._state = TrialState(self.config)

    # ---------------------------------------------------------------- progress
    @property
    def done(self) -> bool:
        """Whether every execution (initial policies and iterations) has been told."""
        return self._state.done

    @property
    def iteration(self) -> int:
        """The iteration of the next execution (0: an initial policy)."""
        return self._state.iteration

    @property
    def result(self) -> TrialResult:
        """The records told so far (a :class:`~mbmf.loop.TrialResult`)."""
        return self._state.result

    @property
    def task(self) -> Task:
        return self._state.task

    # ---------------------------------------------------------------- ask / tell
    def ask(self) -> np.ndarray:
        """The next policy parameters to execute, ``(d,)``; the action at state ``s`` is
        ``task.policy(theta, s)``. Asking again before a tell returns the same policy.

        Raises:
            AskTellError: the study is complete.
        """
        try:
            return self._state.ask()
        except RuntimeError as err:
            raise AskTellError(f"{self.path}: {err}") from None

    def tell(
        self,
        theta: np.ndarray,
        states: np.ndarray | None = None,
        actions: np.ndarray | None = None,
        *,
        cost: float | None = None,
        n_steps: int | None = None,
    ) -> IterationRecord:
        """Record the execution of the policy asked, then save the study.

        Args:
            theta: the policy :meth:`ask` returned.
            states: ``(T + 1, n)`` the states ``s_0 .. s_T`` the system visited (``T`` the
                task's horizon); the cost is ``sum_k l(s_{k+1})`` (Eq. 2). A non-finite
                state (the execution failed) records a failed execution, as the loop does
                for a diverged simulation: NaN cost, the worst cost so far in ``D2``, the
                transitions before it kept.
            actions: ``(T, m)`` the actions applied.
            cost: the measured cost, for the methods that learn no model (MF, random
                search) when no states are given; with states, it must agree with them.
            n_steps: the steps the system really took when the episode ended early (the
                last state is then held for the rest of the horizon).

        Returns:
            The execution's record.

        Raises:
            AskTellError: nothing was asked, ``theta`` is not the policy asked, or the
                states, actions or cost do not fit the task or the method (nothing is
                recorded then).
        """
        state = self._state
        if state.asked is None:  # checked before the states (TrialState.tell checks theta)
            raise AskTellError(
                "tell() without a pending ask(): ask for a policy first; every execution "
                "is told once"
            )
        task = state.task
        T, n, m = task.horizon, task.state_dim, task.action_dim
        diverged, transitions = False, None
        if states is None:
            if cost is None:
                raise AskTellError("tell() needs the states and actions, or the cost")
            if self.config.uses_model:
                raise AskTellError(
                    f"{self.config.label} learns a dynamics model from the states: tell() "
                    "needs the states and actions of the execution, not only its cost"
                )
            measured = float(cost)
            diverged = not np.isfinite(measured)
        else:
            S = np.asarray(states, dtype=float)
            A = np.asarray(actions, dtype=float) if actions is not None else None
            if S.shape != (T + 1, n):
                raise AskTellError(
                    f"states must have shape (T + 1, n) = ({T + 1}, {n}) for task {task.name}: "
                    f"s_0 .. s_T; got {S.shape}"
                )
            if A is None or A.shape != (T, m):
                got = None if A is None else A.shape
                raise AskTellError(
                    f"actions must have shape (T, m) = ({T}, {m}) for task {task.name}; got {got}"
                )
            k = T if n_steps is None else int(n_steps)
            if not 1 <= k <= T:
                raise AskTellError(f"n_steps must be in 1 .. {T}; got {n_steps}")
            bad = ~np.all(np.isfinite(S), axis=1) | np.r_[False, ~np.all(np.isfinite(A), axis=1)]
            if bad.any():  # a failed execution: the transitions before it are kept
                first = int(np.argmax(bad))
                k = min(k, max(first - 1, 0))
                diverged, measured = True, float("nan")
                log.warning(
                    "%s: non-finite state or action at step %d: recorded as a failed "
                    "execution (NaN cost, penalised in D2 with the worst cost)",
                    task.name,
                    first,
                )
            else:
                measured = float(np.asarray(task.running_cost(S[1:]), dtype=float).sum())
                diverged = not np.isfinite(measured)
                if cost is not None and not np.isclose(float(cost), measured, rtol=1e-9):
                    raise AskTellError(
                        f"cost {cost} disagrees with the states' cost {measured} (the sum of "
                        "the task's running cost over s_1 .. s_T)"
                    )
            if k > 0:
                transitions = Transitions(S[:k], A[:k], S[1 : k + 1])
        if diverged:
            measured = float("nan")
        try:
            record = state.tell(theta, cost=measured, transitions=transitions, diverged=diverged)
        except ValueError as err:  # a policy that was not asked: nothing recorded
            raise AskTellError(str(err)) from None
        self._save()
        return record

    # ---------------------------------------------------------------- the file
    def _save(self) -> None:
        doc = {"format": _FORMAT, "config": self.config.to_dict(), "state": self._state}
        data = pickle.dumps(doc, protocol=pickle.HIGHEST_PROTOCOL)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # as an ordinary file (mkstemp makes it private)
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def _load(self) -> TrialState:
        try:
            with open(self.path, "rb") as f:
                doc = pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as err:
            raise AskTellError(f"{self.path} is not an mbmf ask/tell study: {err}") from None
        if not isinstance(doc, dict) or doc.get("format") != _FORMAT:
            raise AskTellError(f"{self.path} is not an mbmf ask/tell study (format {_FORMAT})")
        # A field the file lacks was added after it was written: the study ran with the
        # value every trial had before the field existed (as the results store reads it).
        want, have = self.config.to_dict(), {**KEYED_IF_CHANGED, **doc["config"]}
        differ = [k for k in want if want[k] != have.get(k)]
        if differ:
            shown = ", ".join(f"{k}={have.get(k)!r} (asked {want[k]!r})" for k in differ)
            raise AskTellError(f"{self.path} is a study of another configuration: {shown}")
        state = doc["state"]
        if not isinstance(state, TrialState):
            raise AskTellError(f"{self.path} holds no trial state")
        return state
