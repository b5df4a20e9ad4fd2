"""Ablation: the response surface fitted by plain ML-II instead of MAP (docs/method.md).

Every stored paper trial fits the response surface's hyperparameters by MAP with a
log-normal prior on the lengthscales (``Config.surface_lengthscale_prior = 1``); the paper
says ML-II. This script runs the methods that use the surface (MF, MBMF F=1/5/10) with
``surface_lengthscale_prior = 0`` on the same seeds, and compares them with the stored
paper trials seed by seed::

    python scripts/ablation_surface_prior.py --seeds 0 10 --jobs 2   # run (resumes)
    python scripts/ablation_surface_prior.py --report                # compare what is stored

The comparison uses only seeds stored under both settings. MB does not use the surface
and MB+MF(K) uses it only after K iterations, so they are left out.
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from mbmf.analysis import summary_table
from mbmf.paper import PAPER, paper_configs
from mbmf.results import ResultStore
from mbmf.sweep import run_sweep

TASKS = ("point-mass", "arm-push")


def ablation_configs(task: str, seeds: range, prior: int):
    """The configurations of ``task`` that use the surface, with the given prior flag."""
    configs = []
    for seed in seeds:
        configs += [
            c
            for c in paper_configs(task, trials=1, seed_start=seed, surface_lengthscale_prior=prior)
            if c.method in ("mf", "mbmf")
        ]
    return configs


def report(store: ResultStore, seeds: range) -> pd.DataFrame:
    """Final best cost under both settings on the seeds stored for both; one row per config."""
    rows = []
    for task in TASKS:
        pairs = [
            (a, b)
            for a, b in zip(
                ablation_configs(task, seeds, 1), ablation_configs(task, seeds, 0), strict=True
            )
            if store.has(a) and store.has(b)
        ]
        if not pairs:
            continue
        for prior in (1, 0):
            table = summary_table(store.to_frame(p[1 - prior] for p in pairs))
            for _, r in table.iterrows():
                rows.append(
                    {
                        "task": task,
                        "label": r["label"],
                        "surface fit": "MAP (default)" if prior else "ML-II",
                        "mean": r["mean"],
                        "std / SE": r["std"],
                        "n": int(r["n"]),
                    }
                )

        # Paired differences per configuration (same seed, same initial policies): ML-II
        # against MAP, and each of them against MB (which has no surface).
        def final(config) -> float:
            return store.load(config).records[-1].best_cost

        def mb(config):
            return config.replace(method="mb", F=1, surface_lengthscale_prior=1)

        comparisons = {
            "ML-II - MAP (paired)": lambda a, b: final(b) - final(a),
            "MAP - MB (paired)": lambda a, b: final(a) - final(mb(a)),
            "ML-II - MB (paired)": lambda a, b: final(b) - final(mb(a)),
        }
        for label in dict.fromkeys(a.label for a, _ in pairs):
            mine = [(a, b) for a, b in pairs if a.label == label and store.has(mb(a))]
            for name, diff in comparisons.items():
                d = np.array([diff(a, b) for a, b in mine])
                se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
                rows.append(
                    {
                        "task": task,
                        "label": label,
                        "surface fit": name,
                        "mean": d.mean() if len(d) else float("nan"),
                        "std / SE": se,
                        "n": len(d),
                    }
                )
    out = pd.DataFrame(rows)
    if not out.empty:  # paper order (tasks as in TASKS, then MF, MBMF by F); stable within
        rank = {
            (t, c.label): i
            for i, (t, c) in enumerate(
                (t, c) for t in TASKS for c in ablation_configs(t, range(1), 0)
            )
        }
        out["_rank"] = [rank[k] for k in zip(out["task"], out["label"], strict=True)]
        out = out.sort_values("_rank", kind="stable").drop(columns="_rank")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", action="append", choices=TASKS, help="task (repeatable; default both)")
    p.add_argument("--seeds", type=int, nargs=2, default=(0, 30), metavar=("FIRST", "STOP"))
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report", action="store_true", help="only compare what is stored")
    a = p.parse_args()
    if a.seeds[0] < 0 or a.seeds[1] <= a.seeds[0]:
        p.error(f"--seeds needs 0 <= FIRST < STOP; got {a.seeds[0]} {a.seeds[1]}")
    seeds = range(*a.seeds)
    store = ResultStore()
    if not a.report:
        store.check_writable()
        # One sweep over every seed (in seed order), so that no core waits for the slowest
        # trial of a seed; each trial is stored as it finishes.
        configs = [
            c
            for seed in seeds
            for task in a.task or TASKS
            for c in ablation_configs(task, range(seed, seed + 1), 0)
        ]
        run_sweep(configs, store, jobs=a.jobs)
    table = report(store, seeds)
    if table.empty:
        print("no seed is stored under both settings")
        return
    iters = {t: PAPER[t].iterations for t in TASKS}
    print(
        f"best cost after the last iteration ({iters}); paired rows: mean difference over "
        "the seeds and its standard error"
    )
    print(table.to_string(index=False, float_format=lambda x: f"{x:.2f}"))


if __name__ == "__main__":
    main()
