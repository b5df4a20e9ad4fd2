"""Candidate settings against a baseline on the design seeds, paired by seed.

    python scripts/candidate_study.py --seeds 100 110 --jobs 2     # 0.2.0's defaults vs 0.3.0's
    python scripts/candidate_study.py --seeds 100 110 --candidate gp_stop=progress n_particles=4

Runs MB and MBMF (F=1), the trials with the most model work, on both tasks at the paper's
iterations, once with the baseline settings (default: version ``mbmf.bench.BASELINE_VERSION``'s
defaults) and once with the candidate settings (default: this version's defaults), seed by
seed (every trial of a seed before the next seed, so that a partial study stays paired), and
stores each trial as it finishes (``mbmf.results.ResultStore``: an interrupted study resumes).
Then prints, per task and method, the final best cost of both sides (mean +- standard error),
the paired difference candidate - baseline (mean +- SE, and the t statistic) and the compute
(sum of ``compute_seconds``) of both sides and its ratio. Design seeds only (100-129): the
paper seeds are for reporting. ``--report-only`` prints what is stored; ``--version`` reads
(or, for this version, computes) the trials of that package version. The study that chose
0.3.0's defaults ran with 0.2.0's code; its trials are read with

    python scripts/candidate_study.py --report-only --version 0.2.0 \\
        --candidate gp_stop=progress n_particles=4 gp_restart_growth=25
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import mbmf
from mbmf.bench import BASELINE_VERSION, CANDIDATE, parse_settings
from mbmf.config import Config, preset_settings
from mbmf.paper import PAPER
from mbmf.results import ResultStore
from mbmf.sweep import compute_seconds, run_sweep

TRIALS = (("mb", 1), ("mbmf", 1))
"""``(method, F)`` of the study: MB and MBMF with its refit every iteration."""


def configs(task: str, seed: int, settings: dict, methods=None) -> list[Config]:
    """The study's trials of one task and seed under ``settings`` (``methods``: a subset of
    the methods of ``TRIALS``, default all)."""
    its = PAPER[task].iterations
    return [
        Config(task=task, method=m, F=F, iterations=its, seed=seed, **settings)
        for m, F in TRIALS
        if methods is None or m in methods
    ]


def ms(x) -> str:
    """``"mean ± SE"`` of ``x``."""
    x = np.asarray(x)
    s = x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else float("nan")
    return f"{x.mean():.2f} ± {s:.2f}"


def _text(settings: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in settings.items()) or "the defaults"


class Pooled:
    """The trials of several package versions read as one store (the first that holds a
    trial wins): a study continued under a version whose code computes the same trials
    (0.3.0's code with 0.2.0's settings re-runs 0.2.0's trials bit for bit)."""

    def __init__(self, versions: list[str]) -> None:
        self.stores = [ResultStore(version=v) for v in versions]
        self.version = " and ".join(versions)

    def load(self, cfg: Config):
        for store in self.stores:
            result = store.load(cfg)
            if result is not None:
                return result
        return None

    def pair(self, baseline: Config, candidate: Config):
        """Both trials of a pair from one store (``(None, None)`` if no store has both)."""
        for store in self.stores:
            d, c = store.load(baseline), store.load(candidate)
            if d is not None and c is not None:
                return d, c
        return None, None


def report(store: Pooled, tasks, seeds: range, baseline: dict, candidate: dict) -> str:
    """The paired table of every stored pair."""
    lines = [
        f"mbmf {store.version} trials: baseline ({_text(baseline)}) against the candidate "
        f"({_text(candidate)}), design seeds {seeds.start}-{seeds.stop - 1}:",
        "",
        "| task | method | pairs | baseline | candidate | candidate - baseline | t "
        "| compute baseline / candidate (core-s per trial) | ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task in tasks:
        for i in range(len(TRIALS)):
            d_cost, c_cost, d_sec, c_sec = [], [], [], []
            for seed in seeds:
                d, c = store.pair(
                    configs(task, seed, baseline)[i], configs(task, seed, candidate)[i]
                )
                if d is None or c is None:
                    continue
                d_cost.append(d.final_cost)
                c_cost.append(c.final_cost)
                d_sec.append(compute_seconds(d))
                c_sec.append(compute_seconds(c))
            n = len(d_cost)
            if n == 0:
                continue
            label = configs(task, seeds.start, {})[i].label
            diff = np.array(c_cost) - np.array(d_cost)
            se = diff.std(ddof=1) / np.sqrt(n) if n > 1 else float("nan")
            t = diff.mean() / se if n > 1 and se > 0 else float("nan")

            lines.append(
                f"| {task} | {label} | {n} | {ms(d_cost)} | {ms(c_cost)} | "
                f"{diff.mean():+.2f} ± {se:.2f} | {t:+.2f} | "
                f"{np.mean(d_sec):.0f} / {np.mean(c_sec):.0f} | "
                f"{sum(d_sec) / sum(c_sec):.2f}x |"
            )
    return "\n".join(lines)


def mc_error_table(store: Pooled, tasks, seeds: range, baseline: dict, candidate: dict) -> str:
    """Median Monte-Carlo standard error of ``J_L`` and median model error ``|J_L - J|`` at
    the proposals of the stored trials (MB and MBMF together), per task and side."""
    lines = [
        "",
        "| task | side | proposals | median MC error of J_L | median abs(J_L - J) |",
        "|---|---|---|---|---|",
    ]
    for task in tasks:
        for side, settings in (("baseline", baseline), ("candidate", candidate)):
            se, err = [], []
            for seed in seeds:
                for cfg in configs(task, seed, settings):
                    result = store.load(cfg)
                    for r in result.records if result is not None else []:
                        if np.isfinite(r.model_cost):
                            se.append(r.model_cost_se)
                            err.append(abs(r.model_cost - r.cost))
            if se:
                lines.append(
                    f"| {task} | {side} | {len(se)} | {np.median(se):.2f} | {np.median(err):.2f} |"
                )
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", action="append", help="task (repeatable; default both)")
    p.add_argument(
        "--method",
        action="append",
        choices=[m for m, _ in TRIALS],
        help="method (repeatable; default MB and MBMF F=1)",
    )
    p.add_argument(
        "--seeds-per-sweep",
        type=int,
        default=1,
        metavar="N",
        help="seeds submitted to the pool at once (more keeps both cores busy; default 1)",
    )
    p.add_argument("--seeds", type=int, nargs=2, default=(100, 110), metavar=("FIRST", "STOP"))
    p.add_argument(
        "--candidate", nargs="+", metavar="FIELD=VALUE", help="default: this version's defaults"
    )
    p.add_argument(
        "--baseline",
        nargs="+",
        metavar="FIELD=VALUE",
        help=f"default: version {BASELINE_VERSION}'s defaults",
    )
    p.add_argument(
        "--version",
        nargs="+",
        default=None,
        help="package version(s) of the trials (default: this); several are pooled "
        "(--report-only), each pair from one version",
    )
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report-only", action="store_true", help="report what is stored")
    a = p.parse_args()
    if a.seeds[0] < 100:
        p.error("design seeds only (100-129): the paper seeds 0-29 are for reporting")
    candidate = parse_settings(a.candidate) if a.candidate else dict(CANDIDATE)
    if a.baseline:
        baseline = parse_settings(a.baseline)
    else:
        baseline = preset_settings("paper", BASELINE_VERSION)
    tasks = a.task or ["point-mass", "arm-push"]
    seeds = range(*a.seeds)
    versions = a.version or [mbmf.__version__]
    version = versions[0]
    store = ResultStore(version=version)
    if not a.report_only:
        if len(versions) > 1:
            p.error("several versions are pooled only with --report-only")
        if version != mbmf.__version__:
            p.error(
                f"mbmf {version} trials are read only (--report-only): this is {mbmf.__version__}"
            )
        store.check_writable()
        t0 = time.perf_counter()
        n = max(1, a.seeds_per_sweep)
        for first in range(seeds.start, seeds.stop, n):
            block = range(first, min(first + n, seeds.stop))
            todo = [
                c
                for seed in block
                for t in tasks
                for s in (baseline, candidate)
                for c in configs(t, seed, s, a.method)
            ]
            run_sweep(todo, store, jobs=a.jobs, progress=False)
            print(
                f"seeds {block.start}-{block.stop - 1} stored "
                f"({(time.perf_counter() - t0) / 60:.1f} min)",
                flush=True,
            )
    pooled = Pooled(versions)
    print(report(pooled, tasks, seeds, baseline, candidate))
    print(mc_error_table(pooled, tasks, seeds, baseline, candidate))


if __name__ == "__main__":
    main()
