"""The easy case at another policy-search budget: MB with the true simulator as its model
(``model="oracle"``), the paper's iterations, design seeds only, the 0.2.0 search against a
smaller one; prints each trial's final best cost over the best known policy's (the search on
the true system, ``REFERENCE_THETA``). The criterion of ``tests/test_easy_case.py`` is 1.05.

    python scripts/easy_case_budget.py --task point-mass --seeds 100 103 --search 200:600 100:300
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from mbmf.config import Config  # noqa: E402
from mbmf.envs.arm_push import REFERENCE_THETA as ARM_REFERENCE  # noqa: E402
from mbmf.envs.point_mass import REFERENCE_THETA  # noqa: E402
from mbmf.loop import run_trial  # noqa: E402
from mbmf.paper import PAPER  # noqa: E402
from mbmf.task import make_task, rollout  # noqa: E402

REFERENCE = {"point-mass": REFERENCE_THETA, "arm-push": ARM_REFERENCE}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", default="point-mass", choices=list(REFERENCE))
    p.add_argument("--seeds", type=int, nargs=2, default=(100, 103), metavar=("FIRST", "STOP"))
    p.add_argument(
        "--search",
        nargs="+",
        default=["200:600", "100:300"],
        metavar="DIRECT:POLISH",
        help="search budgets (default: 0.2.0's 200:600 and 100:300)",
    )
    a = p.parse_args()
    try:
        budgets = [tuple(int(v) for v in b.split(":")) for b in a.search]
        if any(len(b) != 2 or b[0] < 1 or b[1] < 0 for b in budgets):
            raise ValueError
    except ValueError:
        p.error(f"--search takes DIRECT:POLISH pairs of evaluations, got {a.search}")
    if a.seeds[0] < 100:
        p.error("design seeds only (100-129): the paper seeds 0-29 are for reporting")
    best = rollout(make_task(a.task), REFERENCE[a.task], seed=0).cost
    searches = {f"DIRECT {d} + polish {q}": {"direct_maxfun": d, "polish": q} for d, q in budgets}
    for name, search in searches.items():
        for seed in range(*a.seeds):
            cfg = Config(
                task=a.task,
                method="mb",
                model="oracle",
                iterations=PAPER[a.task].iterations,
                seed=seed,
                **search,
            )
            cost = run_trial(cfg).final_cost
            print(f"{a.task} {name} seed {seed}: {cost:.3f} ({cost / best:.3f} of {best:.2f})")


if __name__ == "__main__":
    main()
