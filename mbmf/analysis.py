"""The analysis of results frames: summary and paired tables, and the paper's claims.

* :func:`summary_table`: mean and standard deviation of the final best cost per
  configuration; :func:`results_table`: Tables 1 and 2, ours beside the paper's
  (:data:`mbmf.paper.PAPER_TABLES`); :func:`curve_stats`: the learning curves' statistics.
* :func:`paired_differences`, :func:`paired_curves`: every method against a reference on
  the same seeds; :func:`setting_differences`: the same method under two settings.
* :func:`model_bias`: how far the model-based cost was from the true one.
* :func:`beyond_table`: MBMF's options beyond the paper (F=auto, the distribution prior)
  against MB and the best fixed F.
* :func:`claims`: the paper's claims, checked on our results.

The *frame* arguments are frames of :func:`mbmf.results.results_frame` (or
:meth:`mbmf.results.ResultStore.to_frame`): one row per trial and execution. Every table is
in the paper's order (:attr:`mbmf.config.Method.sort_key`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import fields
from typing import NamedTuple

import numpy as np
import pandas as pd

from mbmf.config import Config, Method
from mbmf.loop import TrialResult
from mbmf.paper import PAPER_TABLES, PaperTable
from mbmf.results import results_frame

__all__ = [
    "Claim",
    "beyond_table",
    "claims",
    "curve_stats",
    "final_stats",
    "label_order",
    "model_bias",
    "one_task",
    "paired_curves",
    "paired_differences",
    "results_table",
    "setting_differences",
    "summary_table",
]


# ------------------------------------------------------------------ tables
_GROUP = [f.name for f in fields(Config) if f.name != "seed"]


def summary_table(
    frame_or_results: pd.DataFrame | Sequence[TrialResult], iteration: int | None = None
) -> pd.DataFrame:
    """Mean and standard deviation over trials of the best cost, per configuration.

    Args:
        frame_or_results: a frame of :func:`mbmf.results.results_frame` (or
            :meth:`ResultStore.to_frame`), or a list of :class:`TrialResult`.
        iteration: report the best cost after this iteration (0: the initial policies);
            default: after each trial's last iteration (what Tables 1 and 2 report).

    Returns:
        One row per configuration (all settings but the seed), in the paper's order (MF,
        MB, MB+MF by K, MBMF by F): ``task``, ``label``, ``mean``, ``std`` (sample
        standard deviation, ``ddof=1``; NaN for one trial), ``n`` (trials), then the
        settings (``method``, ``F``, ``K``, ``iterations``, ...).
    """
    frame = frame_or_results
    if not isinstance(frame, pd.DataFrame):
        frame = results_frame(list(frame))
    columns = ["task", "label", "mean", "std", "n", *[c for c in _GROUP if c != "task"]]
    if frame.empty:
        return pd.DataFrame(columns=columns)
    if iteration is not None:
        keys = set(frame["key"])
        frame = frame[frame["iteration"] == iteration]
        if set(frame["key"]) != keys:
            raise ValueError(f"some trials have no iteration {iteration}")
    final = frame.groupby("key", sort=False).tail(1)  # records are in execution order
    table = (
        final.groupby(_GROUP, sort=False)["best_cost"]
        .agg(mean="mean", std="std", n="count")
        .reset_index()
    )
    table["label"] = final.groupby(_GROUP, sort=False)["label"].first().to_numpy()
    return _paper_order(table)[columns].reset_index(drop=True)


def _paper_order(table: pd.DataFrame) -> pd.DataFrame:
    """Rows of per-configuration ``table`` by task (in order of appearance), then MF, MB,
    MB+MF by K, MBMF by F (``F=auto`` after the fixed ones)."""
    tasks = list(dict.fromkeys(table["task"]))
    keys = _sort_keys(table)
    rank = {key: i for i, key in enumerate(sorted(set(keys)))}
    table = table.assign(
        _task=pd.Categorical(table["task"], categories=tasks, ordered=True),
        _method=[rank[key] for key in keys],
    )
    return table.sort_values(["_task", "_method"], kind="stable")


def _sort_keys(table: pd.DataFrame) -> list[tuple]:
    """The paper's order of each row of a frame or table: the :attr:`Method.sort_key` of its
    ``method``, ``F``, ``K`` and ``refit``."""
    refit = table["refit"] if "refit" in table else ["period"] * len(table)
    return [
        Method(m, F=f, K=k, auto=r == "auto").sort_key
        for m, f, k, r in zip(table["method"], table["F"], table["K"], refit, strict=True)
    ]


def model_bias(frame: pd.DataFrame) -> pd.DataFrame:
    """How far the model-based cost was from the true one where the methods went: over
    every proposal ``theta'`` made with a dynamics model (MB's argmin of ``J_L``, MBMF's
    maximum of EI, MB+MF's first ``K`` iterations), the error ``J_L(theta') - J(theta')``.

    A negative error means the model promised a lower cost than the real system gave
    (optimism, which draws MB and MBMF to policies that disappoint); MF has no model and
    no row.

    Args:
        frame: a frame of :func:`mbmf.results.results_frame`.

    Returns:
        One row per configuration in the paper's order: ``task``, ``label``, ``n``
        (proposals), ``median`` and ``mean`` of ``J_L - J``, ``median_abs`` (median of
        ``|J_L - J|``), ``optimistic`` (share of proposals with ``J_L < J``).
    """
    columns = ["task", "label", "n", "median", "mean", "median_abs", "optimistic"]
    proposed = frame["phase"] != "init"
    rows = frame[proposed & np.isfinite(frame["model_cost"]) & np.isfinite(frame["cost"])]
    if rows.empty:
        return pd.DataFrame(columns=columns)
    error = rows["model_cost"] - rows["cost"]
    rows = rows.assign(error=error, abs_error=error.abs(), optimistic=error < 0)
    grouped = rows.groupby(_GROUP, sort=False)
    table = grouped["error"].agg(n="count", median="median", mean="mean").reset_index()
    table["median_abs"] = grouped["abs_error"].median().to_numpy()
    table["optimistic"] = grouped["optimistic"].mean().to_numpy()
    table["label"] = grouped["label"].first().to_numpy()
    return _paper_order(table)[columns].reset_index(drop=True)


def paired_differences(frame: pd.DataFrame, reference: str = "MB") -> pd.DataFrame:
    """Every configuration against ``reference``, trial by trial on the same seeds.

    Trials with the same seed share their initial policies and their random streams, so
    the difference of two methods on one seed is free of the seed-to-seed spread that
    dominates the standard deviations of Tables 1 and 2. This gives that difference, and
    its standard error over the seeds both configurations have.

    Args:
        frame: a frame of :func:`mbmf.results.results_frame`.
        reference: the label to compare with (one configuration of it per task).

    Returns:
        One row per configuration other than the reference, in the paper's order:
        ``task``, ``label``, ``n`` (seeds stored for both), ``final`` (mean over those
        seeds of the difference of the best cost after the last iteration the two share)
        and ``final_se`` (its standard error; NaN for one seed), ``curve`` and
        ``curve_se`` (the same for the best cost averaged over iterations ``0 .. T``,
        i.e. the area between the two learning curves divided by ``T + 1``). Negative
        means better than the reference.
    """
    columns = ["task", "label", "n", "final", "final_se", "curve", "curve_se"]
    rows = []
    for head, diff in _paired_diffs(frame, reference):
        rows.append({**head, **_diff_summary(diff)})
    if not rows:
        return pd.DataFrame(columns=columns)
    return _paper_order(pd.DataFrame(rows))[columns].reset_index(drop=True)


def beyond_table(frame: pd.DataFrame, task: str | None = None) -> pd.DataFrame:
    """MBMF's options beyond the paper (``refit="auto"``, ``prior="distribution"``; issue 15)
    against MB and against the best MBMF with a fixed period, on one task.

    The best fixed ``F`` is the MBMF configuration of the paper's rule (``refit="period"``,
    ``prior="mean"``) with the lowest mean final best cost in ``frame``. Every label must
    name one configuration (relabel one that shares its label with another, such as the
    distribution prior's ``MBMF (F=10)``, before the call).

    Returns:
        One row per configuration but MB, in the paper's order (MBMF by F, ``F=auto``
        after them): ``label``, ``n``, ``mean`` (final best cost) and ``se`` (its standard
        error), ``vs_MB`` and ``vs_MB_se`` (:func:`paired_differences` against MB: the mean
        over the shared seeds of the difference of the final best cost, and its standard
        error), ``vs_best_F`` and ``vs_best_F_se`` (the same against the best fixed F; NaN
        on that row itself), ``refits`` (mean number of iterations after which the
        dynamics model was refitted, per trial).
    """
    frame = one_task(frame, task)
    table = summary_table(frame)
    mb = table[table["label"] == "MB"]
    if len(mb) != 1:
        raise ValueError("the frame needs exactly one MB configuration")
    fixed = table[
        (table["method"] == "mbmf") & (table["refit"] == "period") & (table["prior"] == "mean")
    ]
    if fixed.empty:
        raise ValueError("the frame has no MBMF configuration with a fixed period")
    best_f = fixed.loc[fixed["mean"].idxmin(), "label"]
    rows = table[table["label"] != "MB"]
    vs = {}
    for ref in ("MB", best_f):
        d = paired_differences(frame[frame["label"].isin([ref, *rows["label"]])], reference=ref)
        vs[ref] = dict(zip(d["label"], zip(d["final"], d["final_se"], strict=True), strict=True))
    last = frame[frame["iteration"] > 0]
    refits = last.groupby("label", sort=False)["model_refit"].sum()
    trials = last.groupby("label", sort=False)["key"].nunique()
    nan = (math.nan, math.nan)
    out = pd.DataFrame(
        {
            "label": rows["label"].to_numpy(),
            "n": rows["n"].to_numpy(),
            "mean": rows["mean"].to_numpy(),
            "se": (rows["std"] / np.sqrt(rows["n"])).to_numpy(),
            "vs_MB": [vs["MB"].get(lab, nan)[0] for lab in rows["label"]],
            "vs_MB_se": [vs["MB"].get(lab, nan)[1] for lab in rows["label"]],
            "vs_best_F": [vs[best_f].get(lab, nan)[0] for lab in rows["label"]],
            "vs_best_F_se": [vs[best_f].get(lab, nan)[1] for lab in rows["label"]],
            "refits": [refits[lab] / trials[lab] for lab in rows["label"]],
        }
    )
    return out.reset_index(drop=True)


def paired_curves(frame: pd.DataFrame, reference: str = "MB") -> pd.DataFrame:
    """:func:`paired_differences` iteration by iteration: the learning curve of every
    configuration minus that of ``reference``, on the seeds both have.

    Returns:
        One row per configuration (other than the reference, paper's order) and iteration:
        ``task``, ``label``, ``iteration``, ``mean`` (over the seeds of the difference of
        the best cost so far), ``se`` (its standard error; NaN for one seed), ``n`` (seeds).
    """
    columns = ["task", "label", "iteration", "mean", "se", "n"]
    parts = []
    for head, diff in _paired_diffs(frame, reference):
        per_it = diff.groupby(level="iteration")
        part = pd.DataFrame(
            {
                "mean": per_it.mean(),
                "se": per_it.agg(_standard_error),
                "n": per_it.count(),
            }
        ).reset_index()
        parts.append(part.assign(**head))
    if not parts:
        return pd.DataFrame(columns=columns)
    order = _paper_order(pd.concat(parts, ignore_index=True))
    return order.sort_values(["_task", "_method", "iteration"], kind="stable")[columns].reset_index(
        drop=True
    )


def _paired_diffs(frame: pd.DataFrame, reference: str):
    """``(head, diff)`` per configuration of ``frame`` other than ``reference``: ``head``
    holds its ``task``, ``label`` and settings, ``diff`` its best cost so far minus the
    reference's, indexed by ``(seed, iteration)`` (sorted) over the pairs both have."""
    if frame.empty:
        return
    settings = [g for g in _GROUP if g != "task"]
    best = frame.groupby(["key", "iteration"], sort=False).tail(1)  # best so far per iteration
    for task, of_task in best.groupby("task", sort=False):
        ref = of_task[of_task["label"] == reference]
        if ref.empty:
            continue
        if ref["key"].nunique() != ref["seed"].nunique():
            raise ValueError(f"{reference!r} has more than one configuration on {task}")
        ref = ref.set_index(["seed", "iteration"])["best_cost"]
        others = of_task[of_task["label"] != reference]
        for values, group in others.groupby(settings, sort=False):
            mine = group.set_index(["seed", "iteration"])["best_cost"]
            both = pd.concat([mine, ref], axis=1, keys=["mine", "ref"], join="inner")
            if both.empty:
                continue
            head = {"task": task, "label": group["label"].iloc[0]}
            head.update(zip(settings, values, strict=True))
            yield head, (both["mine"] - both["ref"]).sort_index()


def setting_differences(base: pd.DataFrame, other: pd.DataFrame) -> pd.DataFrame:
    """Every configuration of ``other`` against the same method (task and label) run with
    the settings of ``base``, seed by seed: what changing the settings (e.g. a preset of
    :data:`mbmf.config.PRESETS`) does to the results.

    Trials of one method with the same seed share their initial policies, so the per-seed
    difference is free of the seed-to-seed spread, as in :func:`paired_differences`.

    Args:
        base, other: frames of :func:`mbmf.results.results_frame`, one configuration per
            task and label in each.

    Returns:
        One row per task and label of ``other`` that ``base`` has too (paper's order):
        ``task``, ``label``, ``n`` (seeds in both), ``base`` and ``other`` (mean final
        best cost over those seeds), ``final`` and ``final_se`` (mean and standard error
        of ``other - base`` per seed), ``curve`` and ``curve_se`` (the same for the best
        cost averaged over the iterations both have).
    """
    columns = ["task", "label", "n", "base", "other", "final", "final_se", "curve", "curve_se"]
    settings = [g for g in _GROUP if g != "task"]
    per = {}
    for name, frame in (("base", base), ("other", other)):
        if frame.empty:
            return pd.DataFrame(columns=columns)
        best = frame.groupby(["key", "iteration"], sort=False).tail(1)
        for (task, label), group in best.groupby(["task", "label"], sort=False):
            if group["key"].nunique() != group["seed"].nunique():
                raise ValueError(f"{label!r} has more than one configuration on {task} ({name})")
            per.setdefault((task, label), {})[name] = group
    rows = []
    for (task, label), both in per.items():
        if len(both) < 2:
            continue
        a, b = (both[k].set_index(["seed", "iteration"])["best_cost"] for k in ("base", "other"))
        pair = pd.concat([a, b], axis=1, keys=["base", "other"], join="inner").sort_index()
        if pair.empty:
            continue
        last = pair.groupby(level="seed").last()  # sorted: last = latest shared iteration
        head = both["other"].iloc[0]
        rows.append(
            {
                "task": task,
                "label": label,
                **{k: head[k] for k in settings},
                "base": last["base"].mean(),
                "other": last["other"].mean(),
                **_diff_summary(pair["other"] - pair["base"]),
            }
        )
    if not rows:
        return pd.DataFrame(columns=columns)
    return _paper_order(pd.DataFrame(rows))[columns].reset_index(drop=True)


def _diff_summary(diff: pd.Series) -> dict:
    """``n``, ``final``, ``final_se``, ``curve``, ``curve_se`` of a per-seed difference of
    learning curves indexed by ``(seed, iteration)`` (sorted): over the seeds, the mean and
    standard error of its value at the last iteration and of its average over iterations."""
    per_seed = diff.groupby(level="seed")
    final, curve = per_seed.last(), per_seed.mean()  # sorted: last = latest iteration
    return {
        "n": len(final),
        "final": final.mean(),
        "final_se": _standard_error(final),
        "curve": curve.mean(),
        "curve_se": _standard_error(curve),
    }


def _standard_error(x: pd.Series) -> float:
    """Standard error of the mean of ``x`` (NaN for fewer than two values)."""
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


# ------------------------------------------------------------------ frames
def one_task(frame: pd.DataFrame, task: str | None = None) -> pd.DataFrame:
    """The rows of ``task`` (or the frame's only task); an error if the frame mixes tasks."""
    if task is not None:
        frame = frame[frame["task"] == task]
        if frame.empty:
            raise ValueError(f"the frame has no results of task {task!r}")
        return frame
    tasks = list(dict.fromkeys(frame["task"]))
    if len(tasks) > 1:
        raise ValueError(f"the frame mixes tasks {tasks}; select one (frame[frame.task == ...])")
    return frame


def label_order(frame: pd.DataFrame) -> list[str]:
    """The frame's labels in the paper's order (MF, MB, MB+MF by K, MBMF by F)."""
    heads = frame.drop_duplicates("label")
    return [label for _, label in sorted(zip(_sort_keys(heads), heads["label"], strict=True))]


def final_stats(frame: pd.DataFrame, task: str) -> pd.DataFrame:
    """Mean, std (ddof=1), n of the final best cost per label (indexed by label)."""
    table = summary_table(one_task(frame, task))
    dup = table["label"][table["label"].duplicated()]
    if len(dup):
        raise ValueError(
            f"several configurations share the label(s) {sorted(set(dup))} (e.g. different "
            "budgets); select one configuration per label"
        )
    return table.set_index("label")


def curve_stats(frame: pd.DataFrame, labels: Sequence[str] | None = None) -> pd.DataFrame:
    """Mean and standard deviation over trials of the best cost so far, per iteration.

    The best cost after iteration ``i`` of a trial is the ``best_cost`` of its last record
    with ``iteration == i`` (iteration 0: after the initial policies).

    Returns:
        Columns ``label``, ``iteration``, ``mean``, ``std`` (sample, ``ddof=1``; NaN for one
        trial), ``n`` (trials), in the order of ``labels`` (default: the paper's order).
    """
    frame = one_task(frame)
    labels = label_order(frame) if labels is None else list(labels)
    missing = [lab for lab in labels if lab not in set(frame["label"])]
    if missing:
        raise ValueError(f"no results for {missing}; the frame has {label_order(frame)}")
    rows = frame[frame["label"].isin(labels)]
    final_stats(rows, str(rows["task"].iloc[0]))  # one configuration per label
    per_trial = rows.groupby(["label", "key", "iteration"], sort=False)["best_cost"].last()
    stats = (
        per_trial.groupby(level=["label", "iteration"])
        .agg(mean="mean", std="std", n="count")
        .reset_index()
    )
    stats["label"] = pd.Categorical(stats["label"], categories=labels, ordered=True)
    stats = stats.sort_values(["label", "iteration"]).reset_index(drop=True)
    stats["label"] = stats["label"].astype(str)
    return stats


# ------------------------------------------------------------------ Tables 1 and 2
def _pm(mean: float, std: float) -> str:
    if not np.isfinite(mean):
        return ""
    return f"{mean:.2f} ± {std:.2f}" if np.isfinite(std) else f"{mean:.2f}"


def results_table(
    frame: pd.DataFrame,
    task: str,
    paper: Mapping[str, PaperTable] = PAPER_TABLES,
    *,
    decimals: int | None = 2,
) -> pd.DataFrame:
    """Tables 1 (point mass) and 2 (arm): ours beside the paper's.

    Ours is the mean and standard deviation (``ddof=1``) over trials of the best cost after
    each trial's final iteration (:func:`summary_table`).

    Args:
        frame: results (other tasks are ignored).
        task: ``"point-mass"`` (Table 1) or ``"arm-push"`` (Table 2).
        paper: the paper's tables (default :data:`PAPER_TABLES`).
        decimals: round the numeric columns (``None``: keep full precision).

    Returns:
        One row per configuration, the paper's first (in its order; ours NaN with ``n = 0``
        where we have no results), then any others of ours. Columns ``label``, ``mean``,
        ``std``, ``n``, ``iterations`` (ours), ``paper_mean``, ``paper_std``, ``paper_n``,
        ``paper_iterations``, and the texts ``ours`` and ``paper`` (``"9.86 ± 4.10"``).
    """
    ours = final_stats(frame, task) if (frame["task"] == task).any() else None
    ref = paper.get(task)
    labels = list(ref.rows) if ref else []
    if ours is not None:
        labels += [lab for lab in label_order(frame[frame["task"] == task]) if lab not in labels]
    rows = []
    for label in labels:
        have = ours is not None and label in ours.index
        mean, std = ref.rows[label] if ref and label in ref.rows else (math.nan, math.nan)
        rows.append(
            {
                "label": label,
                "mean": float(ours.at[label, "mean"]) if have else math.nan,
                "std": float(ours.at[label, "std"]) if have else math.nan,
                "n": int(ours.at[label, "n"]) if have else 0,
                "iterations": int(ours.at[label, "iterations"]) if have else pd.NA,
                "paper_mean": mean,
                "paper_std": std,
                "paper_n": ref.trials if ref and label in ref.rows else 0,
                "paper_iterations": ref.iterations if ref and label in ref.rows else pd.NA,
            }
        )
    table = pd.DataFrame(rows)
    for col in ("iterations", "paper_iterations"):
        table[col] = table[col].astype("Int64")
    if decimals is not None:
        table = table.round({c: decimals for c in ("mean", "std", "paper_mean", "paper_std")})
    table["ours"] = [_pm(m, s) for m, s in zip(table["mean"], table["std"], strict=True)]
    table["paper"] = [
        _pm(m, s) for m, s in zip(table["paper_mean"], table["paper_std"], strict=True)
    ]
    return table


# ------------------------------------------------------------------ the claims
class Claim(NamedTuple):
    """One of the paper's claims, checked on our results."""

    claim: str
    holds: bool
    evidence: str
    """The numbers behind the verdict (rounded to 2 decimals)."""


def _f(x: float) -> str:
    return f"{x:.2f}"


def _se_diff(stats: pd.DataFrame, a: str, b: str) -> float:
    """Standard error of ``mean_a - mean_b`` (a std of one trial counts as 0)."""
    var = [np.nan_to_num(stats.at[lab, "std"]) ** 2 / stats.at[lab, "n"] for lab in (a, b)]
    return float(math.sqrt(sum(var)))


def _labels_of(stats: pd.DataFrame, method: str) -> list[str]:
    return [lab for lab in stats.index if stats.at[lab, "method"] == method]


def _missing(claim: str, what: str) -> Claim:
    return Claim(claim, False, f"no results for {what}")


def _mf_is_worst(stats: pd.DataFrame) -> Claim:
    claim = "MF is worst"
    others = [lab for lab in stats.index if lab != "MF"]
    if "MF" not in stats.index or not others:
        return _missing(claim, "MF and at least one other method")
    nxt = max(others, key=lambda lab: stats.at[lab, "mean"])
    mf, worst = stats.at["MF", "mean"], stats.at[nxt, "mean"]
    return Claim(claim, bool(mf > worst), f"MF {_f(mf)} vs the next worst, {nxt} {_f(worst)}")


def _mbmf_k_does_not_beat_mb(stats: pd.DataFrame) -> Claim:
    claim = "MB+MF does not beat MB (for every K)"
    ks = _labels_of(stats, "mb+mf")
    if "MB" not in stats.index or not ks:
        return _missing(claim, "MB and MB+MF")
    mb = stats.at["MB", "mean"]
    beaten = [lab for lab in ks if stats.at[lab, "mean"] < mb]
    parts = ", ".join(f"{lab} {_f(stats.at[lab, 'mean'])}" for lab in ks)
    tail = f"; lower than MB: {', '.join(beaten)}" if beaten else ""
    return Claim(claim, not beaten, f"MB {_f(mb)}; {parts}{tail}")


def _baselines(stats: pd.DataFrame) -> list[str]:
    return [lab for lab in stats.index if stats.at[lab, "method"] != "mbmf"]


def _best(stats: pd.DataFrame, labels: Sequence[str]) -> str:
    return min(labels, key=lambda lab: stats.at[lab, "mean"])


def _best_mbmf_beats_baselines(stats: pd.DataFrame) -> Claim:
    claim = "the best MBMF beats every baseline"
    mbmf, base = _labels_of(stats, "mbmf"), _baselines(stats)
    if not mbmf or not base:
        return _missing(claim, "MBMF and at least one baseline")
    best, rival = _best(stats, mbmf), _best(stats, base)
    a, b = stats.at[best, "mean"], stats.at[rival, "mean"]
    se = _se_diff(stats, best, rival)
    ev = f"{best} {_f(a)} vs the best baseline, {rival} {_f(b)} (standard error {_f(se)})"
    return Claim(claim, bool(a < b), ev)


def _best_mbmf_smaller_spread(stats: pd.DataFrame) -> Claim:
    claim = "the best MBMF has a smaller spread than every baseline"
    mbmf, base = _labels_of(stats, "mbmf"), _baselines(stats)
    if not mbmf or not base:
        return _missing(claim, "MBMF and at least one baseline")
    best = _best(stats, mbmf)
    rival = min(base, key=lambda lab: stats.at[lab, "std"])
    a, b = stats.at[best, "std"], stats.at[rival, "std"]
    ev = f"std of {best} {_f(a)} vs the smallest baseline std, {rival} {_f(b)}"
    return Claim(claim, bool(a < b), ev)


def _every_f_as_good_as_best_baseline(stats: pd.DataFrame) -> Claim:
    claim = "every F is at least as good as the best baseline"
    mbmf, base = _labels_of(stats, "mbmf"), _baselines(stats)
    if not mbmf or not base:
        return _missing(claim, "MBMF and at least one baseline")
    rival = _best(stats, base)
    b = stats.at[rival, "mean"]
    parts, bad = [], []
    for lab in mbmf:
        a, se = stats.at[lab, "mean"], _se_diff(stats, lab, rival)
        parts.append(f"{lab} {_f(a)} (limit {_f(b + se)})")
        if not a <= b + se:
            bad.append(lab)
    tail = f"; worse: {', '.join(bad)}" if bad else ""
    return Claim(claim, not bad, f"best baseline {rival} {_f(b)}; {', '.join(parts)}{tail}")


def _large_f_lags_mb(stats: pd.DataFrame) -> Claim:
    fs = _labels_of(stats, "mbmf")
    if "MB" not in stats.index or not fs:
        return _missing("a large F lags MB", "MB and MBMF")
    lab = max(fs, key=lambda x: stats.at[x, "F"])
    claim = f"a large F (F={int(stats.at[lab, 'F'])}) lags MB"
    a, b = stats.at[lab, "mean"], stats.at["MB", "mean"]
    return Claim(claim, bool(a > b), f"{lab} {_f(a)} vs MB {_f(b)}")


def claims(frame: pd.DataFrame, task: str) -> list[Claim]:
    """The paper's claims (Section 6.2, 6.3 and the appendix), checked on our results.

    All comparisons use the final best cost (Tables 1 and 2): its mean, standard deviation
    (``ddof=1``) and number ``n`` of trials per configuration. "Baselines" are MF, MB and
    every MB+MF(K); "the best MBMF" is the F with the lowest mean.

    * "A beats B" / "A lags B": the mean of A is lower / higher than that of B (as the
      paper compares its tables); "does not beat" is its negation.
    * "smaller spread": a smaller standard deviation.
    * "A is at least as good as B" (point mass, every F against the best baseline, i.e.
      the one with the lowest mean): ``mean_A <= mean_B + se``, with
      ``se = sqrt(std_A^2 / n_A + std_B^2 / n_B)`` the standard error of the difference of
      the two means (a configuration with one trial counts with ``std = 0``).

    Claims: for every task "MF is worst", "MB+MF does not beat MB (for every K)", "the best
    MBMF beats every baseline", "the best MBMF has a smaller spread than every baseline";
    random search (the tables' reference row) takes part in none of them;
    point mass also "every F is at least as good as the best baseline"; arm also "a large F
    (F=<largest F>) lags MB". A claim whose configurations have no results does not hold.

    Returns:
        :class:`Claim` tuples ``(claim, holds, evidence)``; evidence numbers are rounded to
        2 decimals, so the text is deterministic.
    """
    stats = final_stats(frame[frame["method"] != "random"], task)  # the paper's methods
    out = [
        _mf_is_worst(stats),
        _mbmf_k_does_not_beat_mb(stats),
        _best_mbmf_beats_baselines(stats),
        _best_mbmf_smaller_spread(stats),
    ]
    if task == "point-mass":
        out.append(_every_f_as_good_as_best_baseline(stats))
    if task == "arm-push":
        out.append(_large_f_lags_mb(stats))
    return out
