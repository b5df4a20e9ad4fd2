"""How much of a dynamics refit's budget buys likelihood: stop rules and screened starts,
measured on design seeds only (version 0.3 candidates, issue "a model-based trial at a
third of its compute"; docs/performance.md).

A refit at the defaults (``gp_refit="best"``) runs L-BFGS-B for 200 iterations from each of
four starts (GPy's default, the previous hyperparameters, two random) for every output GP
and keeps the best. This study refits the same data with the same previous hyperparameters
and the same random starts under each variant of :data:`VARIANTS` and reports, against the
default (``budget``):

* the shortfall of the log marginal likelihood (the VFE bound summed over the outputs), in
  percent of the default's (the refit criterion is 2% of a fresh fit,
  ``tests/test_gp_refit.py``), mean and worst over the refits;
* the one-step error on the next rollout's transitions (held out: RMSE per state dimension
  over the standard deviation of the true change, averaged), the default's and the variant's;
* the bound evaluations and the seconds of the refits, summed, and their ratio to the
  default's (one core; measured side by side in one run).

The data are the real trials' data: the rollouts of the policies that the stored MB trials of
design seeds 100-102 (version 0.1.0, preset ``revised``, the same model settings as 0.2.0's
defaults) executed, in order; the model is refitted after rollout ``k`` for the ``k`` of
:data:`SNAPSHOTS`, its previous hyperparameters those of the default refit after rollout
``k - 1``. Seeds without a stored trial use rollouts of random policies ``theta ~ N(0, I)``.

    python scripts/refit_budget_study.py --seeds 100 103 > study.md

``--chain`` measures whole refit chains instead (a schedule such as ``gp_restart_growth``
acts across refits): the model is refitted after every rollout from the third on, as in a
trial, under each of :data:`CHAIN_VARIANTS`, and each refit's log marginal likelihood is
compared with the default chain's on the same data:

    python scripts/refit_budget_study.py --chain --seeds 100 103
"""

from __future__ import annotations

import argparse
import copy
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import mbmf.models.gp as G  # noqa: E402
import mbmf.models.vfe as V  # noqa: E402
from mbmf.config import Config, preset_settings  # noqa: E402
from mbmf.models import GPDynamics  # noqa: E402
from mbmf.results import ResultStore  # noqa: E402
from mbmf.task import make_task, rollout  # noqa: E402
from mbmf.types import Transitions  # noqa: E402

ITERATIONS = {"point-mass": 25, "arm-push": 20}
SNAPSHOTS = {"point-mass": (8, 13, 18, 23, 28), "arm-push": (8, 13, 18, 23)}
"""After which rollout (3 initial ones included) the model is refitted."""

STUDY_RULES = {"progress 1e-3": (10, 1e-3), "progress 1e-5": (10, 1e-5)}
"""Stop rules measured besides :data:`mbmf.models.gp.STOP_RULES` (``"progress"``: 10
iterations, 1e-4 per training point): a looser and a stricter gain."""

VARIANTS: dict[str, dict] = {
    "budget": {},
    "progress": {"stop": "progress"},
    "progress 1e-3": {"stop": "progress 1e-3"},
    "progress 1e-5": {"stop": "progress 1e-5"},
    "screen 25": {"screen": 25},
    "screen 50": {"screen": 50},
    "screen 25 + progress": {"screen": 25, "stop": "progress"},
    "2 starts": {"restarts": 0},
    "2 starts + progress": {"restarts": 0, "stop": "progress"},
}
"""Attributes of :class:`mbmf.models.GPDynamics` changed from 0.2.0's refits (``restarts`` 0:
only GPy's default start and the previous hyperparameters)."""


CHAIN_VARIANTS: dict[str, dict] = {
    "budget": {"gp_stop": "budget", "gp_restart_growth": 0},
    "progress": {"gp_stop": "progress", "gp_restart_growth": 0},
    "growth 25% + progress": {"gp_stop": "progress", "gp_restart_growth": 25},
    "growth 50% + progress": {"gp_stop": "progress", "gp_restart_growth": 50},
}
"""Config settings of the chains of ``--chain`` (``budget``: 0.2.0's refits; 0.3.0's defaults
are ``growth 25% + progress``)."""


def trial_thetas(task: str, seed: int) -> tuple[list[np.ndarray], str]:
    """The policies the stored MB design trial of ``seed`` executed, in order (or random)."""
    cfg = Config(
        task=task,
        method="mb",
        seed=seed,
        iterations=ITERATIONS[task],
        **preset_settings("revised", "0.1.0"),
    )
    stored = ResultStore(version="0.1.0").load(cfg)
    if stored is not None:
        return [np.asarray(r.theta, float) for r in stored.records], "MB trial"
    t = make_task(task)
    n = max(SNAPSHOTS[task]) + 1
    return list(t.sample_theta(np.random.default_rng(seed), n)), "random policies"


class Counter:
    """Counts the calls of :func:`mbmf.models.vfe.vfe_bound` (one per L-BFGS evaluation)."""

    def __init__(self) -> None:
        self.n, self.real = 0, V.vfe_bound

    def __call__(self, *a, **kw):
        self.n += 1
        return self.real(*a, **kw)


def nrmse(model, data: Transitions, train: Transitions) -> float:
    """One-step error on ``data``: RMSE of the predicted next state per dimension over the
    std of the state change in the training data ``train`` (a held-out rollout may leave a
    dimension unchanged, e.g. the arm's box untouched), averaged over dimensions."""
    mean, _ = model.predict(data.states, data.actions)
    err = np.sqrt(((mean - data.next_states) ** 2).mean(0))
    scale = np.maximum((train.next_states - train.states).std(0), 1e-12)
    return float((err / scale).mean())


def timed_fit(model, data: Transitions, held: Transitions, rng, counter: Counter) -> dict:
    """Fit ``model`` on ``data``: its bound, evaluations, CPU seconds and the one-step error
    on the held-out rollout ``held``."""
    counter.n = 0
    t0 = time.process_time()
    info = model.fit(data, rng)
    seconds = time.process_time() - t0
    return {
        "lml": info.log_likelihood,
        "evals": counter.n,
        "seconds": seconds,
        "nrmse": nrmse(model, held, data),
    }


def study(task_name: str, seeds: range, counter: Counter) -> list[dict]:
    task = make_task(task_name)
    rows = []
    base_cfg = Config(  # 0.2.0's refits; VARIANTS change them
        task=task_name, method="mb", iterations=ITERATIONS[task_name], **CHAIN_VARIANTS["budget"]
    )
    for seed in seeds:
        thetas, source = trial_thetas(task_name, seed)
        parts = [rollout(task, th, seed=seed).transitions() for th in thetas]
        for k in SNAPSHOTS[task_name]:
            if k >= len(parts):
                continue
            prev = GPDynamics.from_config(base_cfg)
            prev.fit(Transitions.concatenate(parts[: k - 1]), np.random.default_rng([seed, k, 0]))
            data, held = Transitions.concatenate(parts[:k]), parts[k]
            for name, change in VARIANTS.items():
                model = copy.deepcopy(prev)
                for attr, value in change.items():
                    setattr(model, attr, value)
                row = timed_fit(model, data, held, np.random.default_rng([seed, k, 1]), counter)
                rows.append(
                    dict(task=task_name, seed=seed, source=source, k=k, variant=name, **row)
                )
    return rows


def chain_study(task_name: str, seeds: range, counter: Counter) -> list[dict]:
    """Every variant's chain of refits over a trial's rollouts (``--chain``)."""
    task = make_task(task_name)
    rows = []
    for seed in seeds:
        thetas, source = trial_thetas(task_name, seed)
        parts = [rollout(task, th, seed=seed).transitions() for th in thetas]
        for name, change in CHAIN_VARIANTS.items():
            cfg = Config(task=task_name, method="mb", iterations=ITERATIONS[task_name], **change)
            model = GPDynamics.from_config(cfg)
            for k in range(3, len(parts)):
                data = Transitions.concatenate(parts[:k])
                row = timed_fit(model, data, parts[k], np.random.default_rng([seed, k]), counter)
                rows.append(
                    dict(task=task_name, seed=seed, source=source, k=k, variant=name, **row)
                )
    return rows


def report(rows: list[dict], variants=VARIANTS) -> str:
    import pandas as pd

    df = pd.DataFrame(rows)
    base = df[df.variant == "budget"].set_index(["task", "seed", "k"])
    out = []
    for task, part in df.groupby("task", sort=False):
        n = len(part[part.variant == "budget"])
        srcs = ", ".join(sorted(set(part.source)))
        out += [
            f"\n{task}: {n} refits ({srcs}), against the default (`budget`)\n",
            "| variant | LML shortfall, mean | worst | held-out nRMSE | evaluations | seconds |",
            "|---|---|---|---|---|---|",
        ]
        for name in variants:
            v = part[part.variant == name].set_index(["task", "seed", "k"])
            b = base.loc[v.index]
            short = 100.0 * (b.lml - v.lml) / b.lml.abs()
            out.append(
                f"| {name} | {short.mean():.3f}% | {short.max():.3f}% | "
                f"{v.nrmse.mean():.4f} (default {b.nrmse.mean():.4f}) | "
                f"{v.evals.sum() / b.evals.sum():.2f}x | "
                f"{v.seconds.sum():.1f} ({v.seconds.sum() / b.seconds.sum():.2f}x) |"
            )
    return "\n".join(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", action="append", help="task (repeatable; default both)")
    p.add_argument("--seeds", type=int, nargs=2, default=(100, 103), metavar=("FIRST", "STOP"))
    p.add_argument("--chain", action="store_true", help="whole refit chains (CHAIN_VARIANTS)")
    a = p.parse_args()
    if a.seeds[0] < 100:
        p.error("design seeds only (100-129): the paper seeds 0-29 are for reporting")
    counter = Counter()
    V.vfe_bound = counter
    G.STOP_RULES.update(STUDY_RULES)
    rows = []
    run = chain_study if a.chain else study
    for task in a.task or ["point-mass", "arm-push"]:
        rows += run(task, range(*a.seeds), counter)
    print(report(rows, CHAIN_VARIANTS if a.chain else VARIANTS))


if __name__ == "__main__":
    main()
