"""Tables 1-2 of a result set on the seeds stored so far, beside another set on the same seeds.

    python scripts/results_tables.py --trials 4                  # 0.2.0 against 0.1.0, seeds 0-3
    python scripts/results_tables.py --version 0.1.0 --against 0.1.0 --trials 30
    python scripts/results_tables.py --trials 30 --markdown      # the README's table

For each configuration: the final best cost (mean ± std over the seeds) in ``--version``
and in ``--against``, and in ``--version`` the paired difference against MB and against
random search (mean ± SE over the seeds, :func:`mbmf.analysis.paired_differences`); then
the compute of the stored trials (sum of their ``compute_seconds``). Nothing is computed:
every trial must be stored (a partial set is read on the seeds it has complete, ``mbmf
status`` says which). ``--markdown`` prints one Markdown table per task instead, with the
paper's Table 1 or 2 beside (:data:`mbmf.paper.PAPER_TABLES`), as in the README.
"""

from __future__ import annotations

import argparse

import numpy as np

import mbmf
from mbmf import notebook
from mbmf.analysis import paired_differences
from mbmf.config import preset_settings
from mbmf.paper import PAPER, PAPER_TABLES
from mbmf.results import ResultStore


def _pm(mean: float, spread: float) -> str:
    return f"{mean:6.2f} ± {spread:5.2f}"


def _finals(frame):
    """Final best cost per label and seed (the last record of each trial)."""
    last = frame.sort_values("iteration").groupby(["label", "seed"]).tail(1)
    return last.set_index(["label", "seed"])["best_cost"]


def _version_diff(frame, other, lab: str) -> str:
    """``--version`` - ``--against``, paired by seed: mean ± SE."""
    d = (_finals(frame) - _finals(other)).loc[lab]
    return f"{d.mean():+6.2f} ± {d.std(ddof=1) / np.sqrt(len(d)):.2f}"


def _compute(frame) -> float:
    """Seconds of compute of a frame's trials, as :func:`mbmf.sweep.compute_seconds`
    (MB+MF's replayed MB iterations not counted)."""
    own = frame[(frame["method"] != "mb+mf") | (frame["iteration"] > frame["K"])]
    return float(own[["t_model", "t_surface", "t_acquisition", "t_rollout"]].sum().sum())


def _markdown(task, labels, a, mine, theirs, vs_mb, vs_random) -> None:
    paper = PAPER_TABLES[task]
    print(
        f"\n| {task}, {paper.iterations} it. | {a.version} | {a.against} | paper (Table "
        f"{paper.number}) | {a.version} vs MB, paired | {a.version} vs Random, paired |"
    )
    print("|---|---|---|---|---|---|")
    for lab in labels:
        cells = [f"{mine.loc[lab, 'mean']:.2f} ± {mine.loc[lab, 'std']:.2f}"]
        cells.append(f"{theirs.loc[lab, 'mean']:.2f} ± {theirs.loc[lab, 'std']:.2f}")
        ref = paper.rows.get(lab)
        cells.append(f"{ref[0]:.2f} ± {ref[1]:.2f}" if ref else "")
        for table in (vs_mb, vs_random):
            if lab in table.index:
                cells.append(f"{table.loc[lab, 'final']:+.2f} ± {table.loc[lab, 'final_se']:.2f}")
            else:
                cells.append("")
        print(f"| {lab.replace(' (', ' ').replace(')', '')} | " + " | ".join(cells) + " |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--version", default=mbmf.__version__, help="result set shown")
    p.add_argument("--against", default="0.1.0", help="result set beside it")
    p.add_argument("--trials", type=int, required=True, help="seeds 0 .. trials - 1")
    p.add_argument("--preset", default="paper")
    p.add_argument("--markdown", action="store_true", help="Markdown tables, the paper beside")
    a = p.parse_args()
    total = total_against = 0.0
    for task, spec in PAPER.items():
        labels = ["MF", "MB", *[f"MB+MF (K={k})" for k in spec.K]]
        labels += [*[f"MBMF (F={f})" for f in spec.F], "Random"]
        kw = dict(trials=a.trials, iterations=spec.iterations, preset=a.preset, progress=False)
        for version in (a.version, a.against):  # read only: refuse to compute
            settings = preset_settings(a.preset, version)
            configs = notebook.configs_of(
                task, labels, trials=a.trials, iterations=spec.iterations, **settings
            )
            missing = ResultStore(version=version).missing(configs)
            if missing:
                p.error(
                    f"{len(missing)} {task} trials of seeds 0-{a.trials - 1} are not stored "
                    f"under {version} (e.g. {missing[0].label} seed {missing[0].seed})"
                )
        frame = notebook.results(task, labels, version=a.version, **kw)
        other = notebook.results(task, labels, version=a.against, **kw)
        mine, theirs = notebook.final_costs(frame), notebook.final_costs(other)
        vs_mb = paired_differences(frame, reference="MB").set_index("label")
        vs_random = paired_differences(frame, reference="Random").set_index("label")
        total += _compute(frame)
        total_against += _compute(other)
        if a.markdown:
            _markdown(task, labels, a, mine, theirs, vs_mb, vs_random)
            continue
        print(
            f"\n{task}, seeds 0-{a.trials - 1}, final best cost: {a.version} mean ± std | "
            f"{a.against} | {a.version} vs MB, paired ± SE | vs Random | "
            f"{a.version} - {a.against}, paired ± SE"
        )
        for lab in labels:
            cells = [_pm(mine.loc[lab, "mean"], mine.loc[lab, "std"])]
            cells.append(_pm(theirs.loc[lab, "mean"], theirs.loc[lab, "std"]))
            for table in (vs_mb, vs_random):
                if lab in table.index:
                    cells.append(
                        f"{table.loc[lab, 'final']:+6.2f} ± {table.loc[lab, 'final_se']:.2f}"
                    )
                else:
                    cells.append(" " * 13)
            cells.append(_version_diff(frame, other, lab))
            print(f"  {lab:<13} " + " | ".join(cells))
    print(
        f"\ncompute of these trials: {total / 3600:.2f} core-hours ({a.version}), "
        f"{total_against / 3600:.2f} ({a.against}): {total_against / total:.2f}x"
    )


if __name__ == "__main__":
    main()
