"""Run the paper's trials seed by seed: every configuration of seed 0 (Tables 1-2 and random
search, their reference row), then of seed 1, ...

    python scripts/sweep_by_seed.py --seeds 2 4 --jobs 2      # a block: seeds 2 and 3
    python scripts/sweep_by_seed.py --task point-mass --seeds 0 30 --jobs 2
    python scripts/sweep_by_seed.py --preset fast --seeds 0 30 --jobs 2   # mbmf.config.PRESETS
    python scripts/sweep_by_seed.py --set beyond --seeds 0 30 --jobs 2    # issue 15's rows
    python scripts/sweep_by_seed.py --set bias --seeds 100 120 --jobs 2   # the bias study

This is how this version's paper set is computed while the notebooks show the released one
(README, "Result sets"): run a block of seeds that finishes, commit ``results/``, go on.

Each finished trial is stored at once (``mbmf.results.ResultStore``), so the sweep can be
stopped at any time and resumed; going seed by seed keeps the partial results balanced
(every configuration has the same number of trials), which makes a partial table meaningful.
``mbmf reproduce`` computes the same trials in another order.
"""

from __future__ import annotations

import argparse
import time

from mbmf.bias import bias_configs
from mbmf.config import preset_settings
from mbmf.paper import beyond_configs, paper_configs, reference_configs
from mbmf.results import ResultStore
from mbmf.sweep import run_sweep


def _expected_cost_rank(config) -> int:
    """0 for a trial with a learned model (dynamics refits and searches: the longest), 1 with
    a simulator model (searches only), 2 without a model (MF, random search: seconds)."""
    if not config.uses_model:
        return 2
    return 0 if config.model == "gp" else 1


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", action="append", help="task (repeatable; default both)")
    p.add_argument("--seeds", type=int, nargs=2, default=(0, 30), metavar=("FIRST", "STOP"))
    p.add_argument(
        "--stride",
        type=int,
        default=1,
        help="every STRIDE-th seed of the range: two runs of --jobs 1 on --seeds 100 120 "
        "--stride 2 and --seeds 101 120 --stride 2 share the seeds with no idle worker",
    )
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--preset", default="paper", help="settings preset (mbmf.config.PRESETS)")
    p.add_argument(
        "--set",
        choices=("paper", "beyond", "bias"),
        default="paper",
        help="paper: Tables 1-2 and random search; beyond: MBMF (F=auto) and the distribution "
        "prior (mbmf.paper.beyond_configs, issue 15); bias: the model-bias study "
        "(mbmf.bias.bias_configs, issue 14: its seeds are the design seeds, 100 on)",
    )
    p.add_argument("--refit-z", type=int, help="F=auto's threshold (--set beyond)")
    a = p.parse_args()
    settings = preset_settings(a.preset)
    if a.refit_z is not None:
        if a.set != "beyond":
            p.error("--refit-z is for --set beyond")
        settings["refit_z"] = a.refit_z
    t0 = time.perf_counter()
    tasks = a.task or ["point-mass", "arm-push"]
    store = ResultStore()
    store.check_writable()
    # The beyond and bias sets have few configurations per task and seed, or few long ones:
    # a block is every task of a seed, so that both workers stay busy.
    blocks = [[t] for t in tasks] if a.set == "paper" else [tasks]
    if a.stride < 1:
        p.error("--stride must be >= 1")
    for seed in range(*a.seeds, a.stride):
        for block in blocks:
            configs = []
            for task in block:
                if a.set == "beyond":
                    configs += beyond_configs(task, trials=1, seed_start=seed, **settings)
                elif a.set == "bias":
                    configs += bias_configs(task, trials=1, seed=seed, **settings)
                else:
                    configs += paper_configs(task, trials=1, seed_start=seed, **settings)
                    configs += reference_configs(task, trials=1, seed_start=seed, **settings)
            if a.set == "bias":  # longest first (learned models, then simulators), so
                configs.sort(key=_expected_cost_rank)  # that no worker idles at the end
            run_sweep(configs, store, jobs=a.jobs, progress=False)
            wall = time.perf_counter() - t0
            print(
                f"{' and '.join(block)} seed {seed}: {len(configs)} configurations stored "
                f"({wall / 60:.1f} min of wall time so far)",
                flush=True,
            )


if __name__ == "__main__":
    main()
