"""A short comparison of the four methods: mean best cost and wall time per iteration.

    python scripts/short_run.py --task point-mass --trials 5 --iterations 10 --jobs 2

Runs MF, MB, MB+MF(K) and MBMF(F) for seeds 0 .. trials-1 (joblib processes, one BLAS thread
each) and prints a table. Not the paper-scale sweep (see mbmf.sweep and mbmf.paper for that).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from joblib import Parallel, delayed

from mbmf.config import Config
from mbmf.loop import run_trial


def one(cfg: Config) -> tuple[Config, list[float], float, list[float]]:
    t0 = time.perf_counter()
    res = run_trial(cfg)
    wall = time.perf_counter() - t0
    its = [r for r in res.records if r.iteration > 0]
    per_it = [r.t_model + r.t_surface + r.t_acquisition + r.t_rollout for r in its]
    return cfg, list(res.best_costs), wall, per_it


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", default="point-mass")
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--K", type=int, default=5)
    p.add_argument("--F", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args()
    common = dict(task=a.task, iterations=a.iterations)  # every other setting: Config defaults
    methods = [("mf", {}), ("mb", {}), ("mb+mf", {"K": a.K}), ("mbmf", {"F": a.F})]
    cfgs = [Config(method=m, seed=s, **common, **x) for m, x in methods for s in range(a.trials)]
    t0 = time.perf_counter()
    out = Parallel(n_jobs=a.jobs)(delayed(one)(c) for c in cfgs)
    print(
        f"{a.task}: {a.trials} trials x {a.iterations} iterations, "
        f"total wall {time.perf_counter() - t0:.0f} s on {a.jobs} processes"
    )
    print(f"{'method':14s} {'best cost (mean +- std)':>24s} {'s / iteration':>14s}")
    for m, _ in methods:
        rows = [o for o in out if o[0].method == m]
        final = np.array([o[1][-1] for o in rows])
        per_it = np.concatenate([o[3] for o in rows])
        print(
            f"{rows[0][0].label:14s} {final.mean():12.2f} +- {final.std():6.2f} "
            f"{per_it.mean():14.2f}"
        )


if __name__ == "__main__":
    main()
