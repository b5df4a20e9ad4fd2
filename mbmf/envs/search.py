"""Find a good linear policy of a task by search on the real simulator.

Used to show that a task is solvable by its policy class and to obtain the reference
policies stored next to the environments (e.g. ``REFERENCE_THETA`` in
:mod:`mbmf.envs.point_mass`). This is *not* one of the paper's learners: it uses the true
system freely (thousands of rollouts), like the paper's "optimal trajectory ... computed
using the actual system dynamics" of Fig. 2.

Usage::

    python -m mbmf.envs.search point-mass [--budget 6000] [--seed 0]

Three stages share the budget of rollouts: seeded random search (``theta ~ N(0, I)`` and
uniform in the box), DIRECT (:func:`scipy.optimize.direct`) over the policy box, and
bounded Nelder-Mead polishing from the best point found, restarted while budget remains.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
from scipy.optimize import direct, minimize

from mbmf.task import Task, make_task, rollout

__all__ = ["search", "main"]


class _BudgetExhausted(Exception):
    pass


class _Objective:
    """``J(theta)`` on the real system, with a rollout budget and a record of the best."""

    def __init__(self, task: Task, budget: int, seed: int) -> None:
        self.task = task
        self.budget = int(budget)
        self.seed = seed
        self.env = task.make_env(**task.env_kwargs)
        self.n_evals = 0
        self.best_theta = np.clip(np.zeros(task.n_params), task.theta_low, task.theta_high)
        self.best_cost = np.inf
        self.history: list[tuple[float, np.ndarray]] = []

    def __call__(self, theta: np.ndarray) -> float:
        if self.n_evals >= self.budget:
            raise _BudgetExhausted
        theta = self.task.clip_theta(np.asarray(theta, dtype=float))
        self.n_evals += 1
        cost = rollout(self.task, theta, seed=self.seed, env=self.env).cost
        self.history.append((cost, theta.copy()))
        if cost < self.best_cost:
            self.best_cost, self.best_theta = cost, theta.copy()
        return cost

    @property
    def remaining(self) -> int:
        return self.budget - self.n_evals

    def close(self) -> None:
        self.env.close()


def _run(stage: Callable[[], object]) -> None:
    try:
        stage()
    except _BudgetExhausted:
        pass


def search(
    task_name: str | Task,
    budget: int = 6000,
    seed: int = 0,
    *,
    n_starts: int = 8,
    verbose: bool = False,
) -> tuple[np.ndarray, float]:
    """Minimise ``J(theta)`` of a task's linear policy on the real system.

    Args:
        task_name: a registered task name (see :func:`mbmf.task.task_names`) or a Task.
        budget: total number of rollouts on the simulator.
        seed: seeds the random-search stage and every rollout's ``env.reset(seed=...)``.
        n_starts: number of distinct good points that Nelder-Mead starts from.
        verbose: print the best cost after each stage.

    Returns:
        ``(theta, cost)``: the best parameters found, shape ``(d,)``, inside the task's
        box, and their cost ``J(theta)`` (a rollout with ``seed``).
    """
    task = make_task(task_name)
    if budget < 10:
        raise ValueError(f"budget must be at least 10 rollouts, got {budget}")
    rng = np.random.default_rng(seed)
    lo, hi = task.theta_low, task.theta_high
    f = _Objective(task, budget, seed)

    def log(stage: str) -> None:
        if verbose:
            print(f"{stage:>12}: {f.n_evals:5d} rollouts, best J = {f.best_cost:.4f}", flush=True)

    try:
        # 1. Random search: the initial-policy distribution of Algorithm 1 and the box.
        n_random = budget // 6

        def random_stage() -> None:
            for k in range(n_random):
                if k % 2 == 0:
                    f(task.sample_theta(rng, 1)[0])
                else:
                    f(rng.uniform(lo, hi))

        _run(random_stage)
        log("random")

        # 2. DIRECT over the whole box (deterministic).
        n_direct = min(f.remaining, (2 * budget) // 5)
        # Not locally biased, and no size-based stop: explore the box globally.
        _run(
            lambda: direct(
                f,
                list(zip(lo, hi, strict=True)),
                maxfun=max(n_direct - 2 * task.n_params, 1),
                locally_biased=False,
                len_tol=1e-12,
                vol_tol=0.0,
            )
        )
        log("DIRECT")

        # 3. Nelder-Mead from the best few distinct points found so far (the landscape is
        #    discontinuous, so one local search easily stalls), then polish the incumbent
        #    with restarts of a shrinking simplex.
        bounds = list(zip(lo, hi, strict=True))
        width = hi - lo

        def nelder_mead(x0: np.ndarray, step: np.ndarray, maxfev: int) -> None:
            signs = rng.choice([-1.0, 1.0], x0.size)
            simplex = np.clip(np.vstack([x0, x0 + np.diag(step * signs)]), lo, hi)
            for i in range(1, simplex.shape[0]):  # a step clipped to zero: go the other way
                if np.allclose(simplex[i], x0):
                    simplex[i, i - 1] = np.clip(
                        x0[i - 1] - step[i - 1] * signs[i - 1], lo[i - 1], hi[i - 1]
                    )
            options = {
                "maxfev": maxfev,
                "initial_simplex": simplex,
                "xatol": 1e-4,
                "fatol": 1e-6,
                "adaptive": True,
            }
            _run(lambda: minimize(f, x0, method="Nelder-Mead", bounds=bounds, options=options))

        starts: list[np.ndarray] = []
        for _, theta in sorted(f.history, key=lambda ct: ct[0]):
            if all(np.max(np.abs(theta - s) / width) > 0.1 for s in starts):
                starts.append(theta)
            if len(starts) == n_starts:
                break
        per_start = f.remaining // (len(starts) + 1)
        for x0 in starts:
            nelder_mead(x0, 0.1 * width, per_start)
        log("multi-start")
        step = 0.05 * width
        while f.remaining > 2 * task.n_params + 2:
            before = f.best_cost
            nelder_mead(f.best_theta.copy(), step, f.remaining)
            if before - f.best_cost < 1e-6:
                step = step / 2
                if np.max(step) < 1e-3:
                    break
        log("polish")
    finally:
        f.close()
    theta = f.best_theta
    cost = rollout(task, theta, seed=seed).cost
    return theta, float(cost)


def main(argv: list[str] | None = None) -> None:
    """Command line: ``python -m mbmf.envs.search TASK [--budget N] [--seed S]``."""
    import mbmf  # noqa: F401  (registers the tasks)
    from mbmf.task import task_names

    parser = argparse.ArgumentParser(
        prog="python -m mbmf.envs.search",
        description="Search a task's linear policy on the real simulator; print theta and J.",
    )
    parser.add_argument("task", help=f"task name, one of: {', '.join(task_names())}")
    parser.add_argument("--budget", type=int, default=6000, help="number of rollouts")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--quiet", action="store_true", help="only print the result")
    args = parser.parse_args(argv)
    if args.task not in task_names():
        parser.error(f"unknown task {args.task!r}; one of: {', '.join(task_names())}")
    if args.budget < 10:
        parser.error(f"--budget must be at least 10 rollouts; got {args.budget}")
    theta, cost = search(args.task, args.budget, args.seed, verbose=not args.quiet)
    print(f"task: {args.task}  budget: {args.budget}  seed: {args.seed}")
    print(f"cost J(theta) = {cost!r}")
    print("theta = np.array([" + ", ".join(repr(float(x)) for x in theta) + "])")


if __name__ == "__main__":
    main()
