"""Refit strategies and prior means of the dynamics GPs, measured on design seeds only.

For each task and design seed (100-104; never the paper seeds 0-29) it draws 25 + 5
rollouts of policies ``theta ~ N(0, I)``: the first 25 are the training data, grown one
rollout at a time from 5 to 25, the last 5 the held-out transitions. It prints markdown
tables of

* ``lml``: the log marginal likelihood (sum over outputs) at the end of a ``"warm"`` refit
  chain and of a ``"best"`` chain (refit after each rollout, 5..25) against a fresh
  ``"best"`` fit on the same data, and whether each chain meets the 2% criterion
  (``tests/test_gp_refit.py``);
* ``nrmse``: one-step held-out error, RMSE per state dimension divided by the std of the
  true state change, averaged over dimensions, for zero-mean and linear-mean GPs (fresh
  ``"best"`` fits), a least-squares linear model and "no change", at 5, 15 and 25 rollouts;
* ``time``: seconds per refit (one refit after 24 rollouts), ``"warm"`` against ``"best"``,
  GPy against the numpy fit, at the paper's setting (1000 points, 100 inducing inputs, 2
  restarts, 200 iterations).

    python scripts/gp_refit_study.py lml nrmse time --seeds 100 101 102 103 104
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from mbmf.models import GPDynamics  # noqa: E402
from mbmf.models.gp import _least_squares  # noqa: E402
from mbmf.task import make_task, rollout  # noqa: E402
from mbmf.types import Transitions  # noqa: E402

TASKS = ("point-mass", "arm-push")
SMALL = {"max_points": 400, "inducing": 50, "max_iters": 100, "fit_backend": "numpy"}
PAPER = {"max_points": 1000, "inducing": 100, "max_iters": 200, "restarts": 2}


def rollouts(task_name: str, seed: int, n: int) -> list[Transitions]:
    task = make_task(task_name)
    rng = np.random.default_rng(seed)
    return [rollout(task, th, seed=seed).transitions() for th in task.sample_theta(rng, n)]


def lml(seeds, n0=5, n1=25) -> None:
    print(f"\n### Final LML after refits at {n0}..{n1} rollouts ({SMALL})\n")
    print(
        "| task | seed | warm chain | fresh (warm) | best chain | fresh (best) "
        "| warm ok | best ok "
        "| s/refit warm | s/refit best |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for task_name in TASKS:
        for seed in seeds:
            parts = rollouts(task_name, seed, n1)
            out, secs = {}, {}
            for refit in ("warm", "best"):
                model, t = GPDynamics(refit=refit, **SMALL), 0.0
                for k in range(n0, n1 + 1):
                    t0 = time.perf_counter()
                    info = model.fit(
                        Transitions.concatenate(parts[:k]), np.random.default_rng([seed, k])
                    )
                    t += time.perf_counter() - t0 if k > n0 else 0.0
                out[refit], secs[refit] = info.log_likelihood, t / (n1 - n0)
            # Each chain against a fresh fit with its own bounds and first-fit starts (the
            # 0.1 bounds admit a higher likelihood: a larger signal variance ceiling).
            fresh = {}
            for refit in ("warm", "best"):
                fresh[refit] = (
                    GPDynamics(refit=refit, **SMALL)
                    .fit(Transitions.concatenate(parts), np.random.default_rng([seed, 10_000]))
                    .log_likelihood
                )
            ok = {r: out[r] >= fresh[r] - 0.02 * abs(fresh[r]) for r in out}
            print(
                f"| {task_name} | {seed} | {out['warm']:.4g} | {fresh['warm']:.4g} "
                f"| {out['best']:.4g} | {fresh['best']:.4g} "
                f"| {ok['warm']} | {ok['best']} | {secs['warm']:.2f} | {secs['best']:.2f} |",
                flush=True,
            )


def nrmse(seeds, sizes=(5, 15, 25)) -> None:
    print(f"\n### One-step held-out nRMSE (5 held-out rollouts; GPs: fresh 'best' fits, {SMALL})\n")
    print("| task | rollouts | GP zero mean | GP linear mean | linear LS | no change |")
    print("|---|---|---|---|---|---|")
    for task_name in TASKS:
        rows = {n: [] for n in sizes}
        for seed in seeds:
            parts = rollouts(task_name, seed, max(sizes) + 5)
            test = Transitions.concatenate(parts[-5:])
            dy = test.next_states - test.states
            scale = np.where(dy.std(0) > 1e-12, dy.std(0), 1.0)

            def score(pred, dy=dy, scale=scale, test=test):
                return float((np.sqrt(((pred - test.next_states) ** 2).mean(0)) / scale).mean())

            for n in sizes:
                train = Transitions.concatenate(parts[:n])
                r = []
                for mean in ("zero", "linear"):
                    m = GPDynamics(refit="best", mean=mean, **SMALL)
                    m.fit(train, np.random.default_rng([seed, n]))
                    r.append(score(m.predict(test.states, test.actions)[0]))
                Z = np.concatenate([train.states, train.actions], 1)
                W = _least_squares(Z, train.next_states - train.states)
                Zt = np.concatenate([test.states, test.actions], 1)
                r.append(score(test.states + Zt @ W[:-1] + W[-1]))
                r.append(score(test.states))
                rows[n].append(r)
        for n in sizes:
            mu = np.mean(rows[n], axis=0)
            se = (
                np.std(rows[n], axis=0, ddof=1) / np.sqrt(len(rows[n]))
                if len(seeds) > 1
                else 0 * mu
            )
            cells = " | ".join(f"{m:.3f} ± {s:.3f}" for m, s in zip(mu, se, strict=True))
            print(f"| {task_name} | {n} | {cells} |", flush=True)


def timing(seeds, n=24) -> None:
    print(f"\n### Seconds per refit ({n} -> {n + 1} rollouts; {PAPER})\n")
    print("| task | seed | backend | warm | best | LML warm | LML best |")
    print("|---|---|---|---|---|---|---|")
    for task_name in TASKS:
        for seed in seeds:
            parts = rollouts(task_name, seed, n + 1)
            for backend in ("numpy", "gpy"):
                t, ll = {}, {}
                for refit in ("warm", "best"):
                    model = GPDynamics(refit=refit, fit_backend=backend, **PAPER)
                    model.fit(Transitions.concatenate(parts[:n]), np.random.default_rng(0))
                    t0 = time.perf_counter()
                    info = model.fit(Transitions.concatenate(parts), np.random.default_rng(1))
                    t[refit], ll[refit] = time.perf_counter() - t0, info.log_likelihood
                print(
                    f"| {task_name} | {seed} | {backend} | {t['warm']:.1f} | {t['best']:.1f} "
                    f"| {ll['warm']:.4g} | {ll['best']:.4g} |",
                    flush=True,
                )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("parts", nargs="+", choices=("lml", "nrmse", "time"))
    p.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103, 104])
    p.add_argument("--tasks", nargs="+", default=list(TASKS))
    p.add_argument("--sizes", type=int, nargs="+", default=[5, 15, 25], help="nrmse: rollouts")
    args = p.parse_args()
    if any(s < 100 for s in args.seeds):
        raise SystemExit("design seeds only (100-129); the paper seeds 0-29 are for reporting")
    globals()["TASKS"] = tuple(args.tasks)
    for part in args.parts:
        if part == "nrmse":
            nrmse(args.seeds, tuple(args.sizes))
        else:
            {"lml": lml, "time": timing}[part](args.seeds)


if __name__ == "__main__":
    main()
