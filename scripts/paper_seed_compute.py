"""The paper set's compute at this version's defaults against an older version's, side by side.

    python scripts/paper_seed_compute.py --seeds 12 13 --jobs 2 --json docs/paper_seed_compute.json
    python scripts/paper_seed_compute.py --seeds 21 22 --candidate gp_kernels=native   # 3 sides

A stored result set's ``compute_seconds`` carry the load of the machine that computed them
(other work beside a sweep doubles them), so the compute of two versions' sets is compared
here on the same machine under the same load: every trial of the paper set (Tables 1-2 and
random search) of the given seeds, once with version ``mbmf.bench.BASELINE_VERSION``'s
defaults and once with this version's, all submitted to one pool together (the two sides
interleaved), into a scratch results folder. Prints the compute of each side per seed and
the ratio, and whether each trial equals the stored one of its set (the same numerics:
bit-identical records; the trials this computes are not kept in ``results/``).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import mbmf
from mbmf.bench import BASELINE_VERSION, parse_settings
from mbmf.config import preset_settings
from mbmf.paper import paper_configs, reference_configs
from mbmf.results import ResultStore, comparable
from mbmf.sweep import compute_seconds, run_sweep


def side(settings: dict, seed: int) -> list:
    """The paper set's configurations of one seed under ``settings``."""
    out = []
    for task in ("point-mass", "arm-push"):
        kw = dict(trials=1, seed_start=seed, **settings)
        out += paper_configs(task, **kw) + reference_configs(task, **kw)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs=2, required=True, metavar=("FIRST", "STOP"))
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", type=Path, default=None, help="write the per-trial compute here")
    p.add_argument(
        "--candidate",
        nargs="+",
        metavar="FIELD=VALUE",
        help="a third side: this version's defaults with these settings",
    )
    a = p.parse_args()
    sides = {
        BASELINE_VERSION: preset_settings("paper", BASELINE_VERSION),
        mbmf.__version__: preset_settings("paper"),
    }
    if a.candidate:
        sides[" ".join(a.candidate)] = {**preset_settings("paper"), **parse_settings(a.candidate)}
    seeds = range(*a.seeds)
    record: dict = {"seeds": list(seeds), "trials": []}
    with tempfile.TemporaryDirectory() as tmp:
        scratch = ResultStore(tmp)
        todo, side_of = [], []
        for seed in seeds:
            for pair in zip(*(side(s, seed) for s in sides.values()), strict=True):
                todo += pair  # interleaved: both sides under the same load
                side_of += list(sides)
        results = run_sweep(todo, scratch, jobs=a.jobs, progress=True)
    totals = {v: {s: 0.0 for s in seeds} for v in sides}
    identical = {v: [0, 0] for v in sides}
    for cfg, res, version in zip(todo, results, side_of, strict=True):
        totals[version][cfg.seed] += compute_seconds(res)
        store_version = version if version == BASELINE_VERSION else mbmf.__version__
        stored = ResultStore(version=store_version).load(cfg)
        if stored is not None:
            identical[version][1] += 1
            identical[version][0] += comparable(stored) == comparable(res)
        record["trials"].append(
            {
                "side": version,
                "task": cfg.task,
                "label": cfg.label,
                "seed": cfg.seed,
                "compute_seconds": compute_seconds(res),
                "final_cost": res.final_cost,
            }
        )
    print(f"\ncompute of the paper set per seed (core-s), {a.jobs} trials at a time:")
    names = [f"{BASELINE_VERSION}'s defaults", f"{mbmf.__version__}'s", *list(sides)[2:]]
    print("| seed | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    old = totals[BASELINE_VERSION]
    for s in [*seeds, "all"]:
        o = old[s] if s != "all" else sum(old.values())
        cells = [f"{o:.0f}"]
        for v in list(sides)[1:]:
            n = totals[v][s] if s != "all" else sum(totals[v].values())
            cells.append(f"{n:.0f} ({o / n:.2f}x)")
        print(f"| {s} | " + " | ".join(cells) + " |")
    for v, (same, n) in identical.items():
        print(f"{v}: {same} of {n} trials stored in its set re-ran bit-identically")
    if a.json is not None:
        record["identical"] = identical
        a.json.write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
