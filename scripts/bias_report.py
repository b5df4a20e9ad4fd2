"""The model-bias study's numbers (issue 14) on the design seeds stored so far.

    python scripts/bias_report.py                 # every seed of 100-119 complete on both tasks
    python scripts/bias_report.py --trials 8      # seeds 100-107
    python scripts/bias_report.py --version 0.1.0 --preset revised --trials 3

Reads the stored trials of :func:`mbmf.bias.bias_configs` (nothing is computed; ``mbmf
status`` shows which seeds are complete) and prints, per task, Markdown tables for
docs/method.md and the issue's note:

* the final best cost per method and model (mean ± SE), the model's bias (median
  ``|J_L - J|`` where the methods went), MBMF - MB paired on the same seeds, and how many
  trials end within 5% of the task's optimum (the stored :func:`mbmf.paper.optimal_policy`
  of the shown set: 21.30 on the point mass, 18.46 on the arm);
* on the point mass, where each trial's best policy and its last iteration's policy take
  the mass (:func:`mbmf.bias.point_mass_outcomes`: held at obstacle 0, at the goal,
  elsewhere).

and last the compute of those trials (the sum of their ``compute_seconds``).
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from mbmf import bias
from mbmf.config import preset_settings
from mbmf.paper import PAPER, SHOWN_VERSION, optimal_policy
from mbmf.results import ResultStore, results_frame
from mbmf.sweep import compute_seconds


def complete_seeds(store: ResultStore, settings: dict, first: int, stop: int) -> list[int]:
    """The seeds of ``first .. stop - 1`` whose every trial of the study is stored."""
    seeds = []
    for seed in range(first, stop):
        configs = [c for t in PAPER for c in bias.bias_configs(t, trials=1, seed=seed, **settings)]
        if not store.missing(configs):
            seeds.append(seed)
    return seeds


def task_table(frame: pd.DataFrame, optimum: float) -> str:
    """The Markdown table of one task."""
    table = bias.bias_table(frame)
    finals = frame.sort_values("iteration").groupby("key").tail(1).copy()
    finals.loc[finals["method"].isin(["mf", "random"]), "model"] = "-"  # as bias_table
    near = {}
    for (label, model), g in finals.groupby(["label", "model"]):
        near[(label, model)] = int((g["best_cost"] <= 1.05 * optimum).sum())
    lines = [
        "| method | model | bias | final cost | MBMF - MB | within 5% of the optimum |",
        "|---|---|---|---|---|---|",
    ]
    for row in table.itertuples():
        diff = (
            f"{row.mbmf_minus_mb:+.2f} ± {row.paired_se:.2f}"
            if np.isfinite(row.mbmf_minus_mb)
            else ""
        )
        b = f"{row.bias:.2f}" if np.isfinite(row.bias) else "-"
        lines.append(
            f"| {row.label} | {row.model} | {b} | {row.mean:.2f} ± {row.se:.2f} | {diff} | "
            f"{near[(row.label, row.model)]}/{row.n} |"
        )
    return "\n".join(lines)


def outcome_table(frame: pd.DataFrame, policy: str) -> str:
    """The point mass's outcomes per method and model, as Markdown."""
    outcomes = bias.point_mass_outcomes(frame, policy)
    counts = bias.outcome_counts(outcomes)
    steps = outcomes.groupby(["label", "model"])["steps_at_0"].mean()
    cols = list(counts.columns)
    lines = [
        "| method | model | " + " | ".join(cols) + " | mean states at obstacle 0 |",
        "|---|---|" + "---|" * len(cols) + "---|",
    ]
    for (label, model), row in counts.iterrows():
        cells = " | ".join(str(int(v)) for v in row)
        lines.append(f"| {label} | {model} | {cells} | {steps[(label, model)]:.1f} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--trials", type=int, help="seeds 100 .. 100 + TRIALS - 1 (default: every "
                   f"seed of the study's {bias.BIAS_TRIALS} complete on both tasks)")  # fmt: skip
    p.add_argument("--version", help="the result set (default this version's)")
    p.add_argument("--preset", default="paper")
    a = p.parse_args()
    store = ResultStore(version=a.version)
    settings = preset_settings(a.preset, store.version)
    first = bias.BIAS_SEEDS
    if a.trials is None:
        seeds = complete_seeds(store, settings, first, first + bias.BIAS_TRIALS)
    else:
        seeds = list(range(first, first + a.trials))
    if not seeds:
        raise SystemExit("no seed of the study is complete (mbmf status shows what is stored)")
    print(f"result set {store.version}, {a.preset} preset, design seeds {seeds[0]}-{seeds[-1]} "
          f"({len(seeds)} seeds)\n")  # fmt: skip
    seconds = 0.0
    for task in PAPER:
        configs = [c for s in seeds for c in bias.bias_configs(task, trials=1, seed=s, **settings)]
        missing = store.missing(configs)
        if missing:
            raise SystemExit(f"{len(missing)} trial(s) of {task} are not stored, e.g. {missing[0]}")
        trials = [store.load(c) for c in configs]
        seconds += sum(compute_seconds(t) for t in trials)
        frame = results_frame(trials)
        optimum = optimal_policy(task, store=ResultStore(version=SHOWN_VERSION)).cost
        print(f"### {task} ({configs[0].iterations} iterations, optimum {optimum:.2f})\n")
        print(task_table(frame, optimum) + "\n")
        if task == "point-mass":
            for policy in ("best", "last"):
                print(f"Outcomes of the {policy} policy of each trial:\n")
                print(outcome_table(frame, policy) + "\n")
    print(f"Compute of these trials: {seconds / 3600:.2f} core-hours (the sum of their "
          f"compute_seconds), {seconds / len(seeds):.0f} core-seconds a seed")  # fmt: skip


if __name__ == "__main__":
    main()
