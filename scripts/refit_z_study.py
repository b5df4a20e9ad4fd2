"""Choose ``refit_z``, the one parameter of MBMF (F=auto), on the design seeds (issue 15).

    python scripts/refit_z_study.py --seeds 100 120 --jobs 2      # run and report
    python scripts/refit_z_study.py --seeds 100 120 --report-only
    python scripts/refit_z_study.py --seeds 100 104 --growth 0 --report-only   # the first rule

Runs MBMF with the automatic refit rule (``refit="auto"``, :meth:`ResponseSurface.prior_error`)
at each candidate threshold (``--z``, default 2, 3 and 5) on both tasks at the paper's
iterations and this version's defaults, seed by seed (every trial of a seed before the next,
so that a partial study stays paired), and stores each trial as it finishes (an interrupted
study resumes). Design seeds only (100-129): the paper seeds are for reporting.

The rule that chooses, fixed before any trial ran: the threshold with the lowest **mean
relative final cost** over the two tasks, each trial's final best cost divided by the task's
best known cost (the rollout of the task's ``REFERENCE_THETA``, the best policy found by the
search on the true system: 21.30 point mass, 18.46 arm), averaged
over the seeds and then over the tasks. A tie within one paired standard error of the best
goes to the larger threshold (fewer refits, less compute).

The report: per task and threshold the final cost (mean ± SE), the paired difference against
the chosen threshold, the refits per trial after an iteration (mean and range; the first fit
after the initial policies not counted), and the compute per trial (mean ``compute_seconds``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import mbmf
from mbmf.config import Config
from mbmf.envs.arm_push import REFERENCE_THETA as ARM_REFERENCE
from mbmf.envs.point_mass import REFERENCE_THETA as POINT_MASS_REFERENCE
from mbmf.paper import PAPER
from mbmf.results import ResultStore
from mbmf.sweep import compute_seconds, run_sweep

TASKS = ("point-mass", "arm-push")
Z_CANDIDATES = (2, 3, 5)


def best_known_cost(task: str) -> float:
    """The cost of the task's reference policy on the true system (21.30, 18.46)."""
    from mbmf.task import make_task, rollout

    ref = {"point-mass": POINT_MASS_REFERENCE, "arm-push": ARM_REFERENCE}[task]
    return float(rollout(make_task(task), ref, seed=0).cost)


GROWTH_FREE: dict[str, int] = {}
"""The references' settings: this version's defaults."""
GROWTH: dict[str, int] = {}
"""``{"refit_growth": G}`` when ``--growth`` is given (default: ``Config``'s)."""


def config(task: str, seed: int, z: int) -> Config:
    """MBMF (F=auto) at threshold ``z``, the paper's iterations, this version's defaults."""
    return Config(
        task=task,
        method="mbmf",
        refit="auto",
        refit_z=z,
        iterations=PAPER[task].iterations,
        seed=seed,
        **GROWTH,
    )


def ms(x) -> str:
    """``"mean ± SE"`` of ``x``."""
    x = np.asarray(x, dtype=float)
    s = x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else float("nan")
    return f"{x.mean():.2f} ± {s:.2f}"


def paired_seeds(store: ResultStore, seeds: range, zs) -> list[int]:
    """The seeds whose trials are stored for every task and threshold."""
    return [s for s in seeds if all(store.has(config(t, s, z)) for t in TASKS for z in zs)]


def choose(store: ResultStore, seeds: list[int], zs) -> tuple[int, dict[int, np.ndarray]]:
    """The threshold chosen by the rule of the module docstring, and per threshold the
    ``(n_seeds,)`` relative final costs averaged over the tasks."""
    optimum = {t: best_known_cost(t) for t in TASKS}
    rel = {
        z: np.mean(
            [[store.load(config(t, s, z)).final_cost / optimum[t] for s in seeds] for t in TASKS],
            axis=0,
        )
        for z in zs
    }
    best = min(zs, key=lambda z: rel[z].mean())
    chosen = best
    for z in sorted(zs, reverse=True):
        if z <= best:
            break
        d = rel[z] - rel[best]
        se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else np.inf
        if d.mean() <= se:
            chosen = z
            break
    return chosen, rel


def references(seeds: list[int], chosen: int) -> str:
    """MBMF (F=auto) at the chosen threshold against MB and MBMF (F=1) on the same seeds,
    where those are stored: this version's store, else 0.2.0's (whose trials at this
    version's defaults, the study that chose them, this version's code re-runs bit for
    bit)."""
    stores = [ResultStore(version=mbmf.__version__), ResultStore(version="0.2.0")]

    def load(cfg):
        return next((r for st in stores if (r := st.load(cfg)) is not None), None)

    lines = [
        f"| task | reference | seeds | reference final cost | F=auto (z={chosen}) - reference |",
        "|---|---|---|---|---|",
    ]
    for t in TASKS:
        its = PAPER[t].iterations
        for m, F, label in (("mb", 1, "MB"), ("mbmf", 1, "MBMF (F=1)")):
            ref, auto = [], []
            for s in seeds:
                r = load(Config(task=t, method=m, F=F, iterations=its, seed=s, **GROWTH_FREE))
                if r is not None:
                    ref.append(r.final_cost)
                    auto.append(load(config(t, s, chosen)).final_cost)
            if not ref:
                continue
            d = np.array(auto) - np.array(ref)
            se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
            lines.append(f"| {t} | {label} | {len(d)} | {ms(ref)} | {d.mean():+.2f} ± {se:.2f} |")
    return "\n".join(lines)


def report(store: ResultStore, seeds: range, zs) -> str:
    """The table of the study (Markdown) and the choice."""
    done = paired_seeds(store, seeds, zs)
    if not done:
        return "no seed has all its trials stored"
    chosen, rel = choose(store, done, zs)
    lines = [
        f"mbmf {store.version}, MBMF (F=auto, refit_growth={config(TASKS[0], 0, 3).refit_growth}), "
        f"design seeds {done[0]}-{done[-1]} "
        f"({len(done)} seeds with every trial stored):",
        "",
        "| task | refit_z | final cost | - chosen (paired) | refits per trial | "
        "compute (core-s per trial) |",
        "|---|---|---|---|---|---|",
    ]
    for t in TASKS:
        res = {z: [store.load(config(t, s, z)) for s in done] for z in zs}
        ref = np.array([r.final_cost for r in res[chosen]])
        for z in zs:
            cost = np.array([r.final_cost for r in res[z]])
            refits = [
                sum(rec.model_refit for rec in r.records if rec.iteration > 0) for r in res[z]
            ]
            d = cost - ref
            diff = (
                "-"
                if z == chosen
                else f"{d.mean():+.2f} ± {d.std(ddof=1) / np.sqrt(len(d)):.2f}"
                if len(d) > 1
                else f"{d.mean():+.2f}"
            )
            secs = np.mean([compute_seconds(r) for r in res[z]])
            lines.append(
                f"| {t} | {z} | {ms(cost)} | {diff} | {np.mean(refits):.1f} "
                f"(range {min(refits)}-{max(refits)}) | {secs:.0f} |"
            )
    lines += ["", references(done, chosen)]
    lines += [
        "",
        "mean relative final cost over both tasks (final cost / best known cost): "
        + ", ".join(f"z={z}: {rel[z].mean():.4f} ± {ms(rel[z]).split(' ± ')[1]}" for z in zs),
        f"chosen: refit_z = {chosen}",
    ]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs=2, default=(100, 120), metavar=("FIRST", "STOP"))
    p.add_argument("--z", type=int, nargs="+", default=list(Z_CANDIDATES))
    p.add_argument(
        "--growth",
        type=int,
        help="refit_growth of the trials (default: Config's; 0: the rule on the prior's error "
        "alone, as first built)",
    )
    p.add_argument("--seeds-per-sweep", type=int, default=2, metavar="N")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report-only", action="store_true", help="report what is stored")
    a = p.parse_args()
    if a.seeds[0] < 100:
        p.error("design seeds only (100-129): the paper seeds 0-29 are for reporting")
    if min(a.z) < 1:
        p.error("refit_z must be at least 1")
    if a.growth is not None:
        GROWTH["refit_growth"] = a.growth
    seeds = range(*a.seeds)
    store = ResultStore(version=mbmf.__version__)
    if not a.report_only:
        store.check_writable()
        t0 = time.perf_counter()
        n = max(1, a.seeds_per_sweep)
        for first in range(seeds.start, seeds.stop, n):
            block = range(first, min(first + n, seeds.stop))
            todo = [config(t, s, z) for s in block for t in TASKS for z in a.z]
            run_sweep(todo, store, jobs=a.jobs, progress=False)
            print(
                f"seeds {block.start}-{block.stop - 1} stored "
                f"({(time.perf_counter() - t0) / 60:.1f} min)",
                flush=True,
            )
    print(report(store, seeds, a.z))


if __name__ == "__main__":
    main()
