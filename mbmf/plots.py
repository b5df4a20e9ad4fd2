"""The paper's figures and tables (Section 6 and the appendix), drawn from stored results.

The notebooks only call these functions; each returns a :class:`matplotlib.figure.Figure`
(or a :class:`pandas.DataFrame`) and never calls ``plt.show()``:

* :func:`learning_curves`: Figs. 1 and 3 (and the appendix sweeps, Figs. 5-8): the best
  cost so far against the iteration, mean and standard deviation over trials.
* :func:`trajectories_figure`: Fig. 2, point-mass trajectories of the learned controllers.
* :func:`filmstrip` / :func:`filmstrip_figure`: Fig. 4, MuJoCo frames of the arm.
* :func:`results_table`: Tables 1 and 2, ours beside the paper's (:data:`PAPER_TABLES`).
* :func:`claims`: the paper's claims, checked on our results.
* :func:`save`: ``figures/<name>.png`` and ``.pdf``.

Figures are built as :class:`~matplotlib.figure.Figure` objects without pyplot (no global
figure state; Jupyter displays a returned figure). When there is no display, matplotlib's
Agg back end is selected at import (unless ``MPLBACKEND`` is set or in a Jupyter kernel).

The *frame* arguments are frames of :func:`mbmf.results.results_frame` (or
:meth:`mbmf.results.ResultStore.to_frame`): one row per trial and execution, with at least
the columns ``key``, ``label``, ``task``, ``method``, ``F``, ``K``, ``seed``,
``iteration``, ``theta``, ``cost`` and ``best_cost`` (plus the other settings).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import matplotlib
import numpy as np
import pandas as pd


def _use_agg_when_headless() -> None:
    """Select the Agg back end on a machine without a display (not in a Jupyter kernel)."""
    if os.environ.get("MPLBACKEND") or "ipykernel" in sys.modules:
        return
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        matplotlib.use("Agg")


_use_agg_when_headless()

from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from mbmf.config import LABEL_PATTERN, METHODS  # noqa: E402
from mbmf.experiments import paired_curves, summary_table  # noqa: E402
from mbmf.loop import TrialResult  # noqa: E402
from mbmf.task import SimulationDivergedError, Task, make_task, rollout  # noqa: E402

__all__ = [
    "FIGURE_LABELS",
    "PAPER_TABLES",
    "Claim",
    "PaperTable",
    "best_policies",
    "claims",
    "curve_stats",
    "filmstrip",
    "filmstrip_figure",
    "final_costs_figure",
    "learning_curves",
    "paired_figure",
    "results_table",
    "save",
    "style",
    "setting_figure",
    "sweep_labels",
    "trajectories_figure",
]


# ------------------------------------------------------------------ the paper's numbers
@dataclass(frozen=True)
class PaperTable:
    """One results table of the paper's appendix."""

    number: int
    """Table number in the paper."""
    iterations: int
    """Iterations after which the costs are reported."""
    trials: int
    """Trials per configuration."""
    rows: dict[str, tuple[float, float]]
    """``label -> (mean, standard deviation)`` of the final best cost, in the paper's order."""


PAPER_TABLES: dict[str, PaperTable] = {
    "point-mass": PaperTable(
        number=1,
        iterations=25,
        trials=30,
        rows={
            "MF": (22.83, 10.81),
            "MB": (9.86, 4.10),
            "MB+MF (K=5)": (11.91, 4.02),
            "MB+MF (K=10)": (11.16, 3.87),
            "MB+MF (K=15)": (10.24, 3.31),
            "MB+MF (K=20)": (10.08, 4.02),
            "MBMF (F=1)": (9.80, 2.62),
            "MBMF (F=5)": (8.34, 3.38),
            "MBMF (F=10)": (7.50, 2.93),
        },
    ),
    "arm-push": PaperTable(
        number=2,
        iterations=20,
        trials=30,
        rows={
            "MF": (54.60, 9.85),
            "MB": (49.54, 12.13),
            "MB+MF (K=5)": (53.70, 9.58),
            "MB+MF (K=10)": (53.19, 10.68),
            "MB+MF (K=15)": (49.70, 10.64),
            "MBMF (F=1)": (46.38, 7.54),
            "MBMF (F=5)": (49.25, 10.50),
            "MBMF (F=10)": (51.36, 10.44),
        },
    ),
}
"""Tables 1 (point mass, 25 iterations) and 2 (arm, 20 iterations) of the paper, 30 trials."""


def sweep_labels(task: str, over: str) -> list[str]:
    """Labels of an appendix sweep figure: MF and MB for reference, then every ``K``
    (``over="K"``: Figs. 5 and 7) or every ``F`` (``over="F"``: Figs. 6 and 8) of ``task``."""
    from mbmf.experiments import PAPER

    if over not in ("K", "F"):
        raise ValueError(f"over must be 'K' or 'F'; got {over!r}")
    spec = PAPER[task]
    if over == "K":
        return ["MF", "MB", *[f"MB+MF (K={k})" for k in spec.K]]
    return ["MF", "MB", *[f"MBMF (F={f})" for f in spec.F]]


FIGURE_LABELS: dict[str, list[str]] = {
    "fig1": ["MF", "MB", "MB+MF (K=5)", "MBMF (F=10)", "Random"],
    "fig3": ["MBMF (F=1)", "MB+MF (K=15)", "MB", "MF", "Random"],
    "fig5": sweep_labels("point-mass", "K"),
    "fig6": sweep_labels("point-mass", "F"),
    "fig7": sweep_labels("arm-push", "K"),
    "fig8": sweep_labels("arm-push", "F"),
}
"""The configurations shown in each learning-curve figure of the paper."""


# ------------------------------------------------------------------ styles
_FAMILY_STYLE = {
    "mf": ("tab:blue", "-.", "Blues"),
    "mb": ("tab:green", "-", "Greens"),
    "mb+mf": ("tab:orange", ":", "Oranges"),
    "mbmf": ("tab:red", "-", "Reds"),
    "random": ("0.45", "--", "Greys"),
}
_MARKERS = ("o", "s", "^", "D", "v", "P")


_AUTO_ORDER = 10**6
"""Where ``F=auto`` sorts among the fixed ``F`` (after them)."""


def _parse_label(label: str) -> tuple[str | None, int]:
    """``"MB+MF (K=5)"`` -> ``("mb+mf", 5)``; ``"MF"`` -> ``("mf", 0)``; ``"MBMF (F=auto)"``
    -> ``("mbmf", _AUTO_ORDER)``; unknown: ``None``."""
    m = LABEL_PATTERN.match(label)
    if m is None:
        return None, 0
    value = m.group(3) or "0"
    return m.group(1).lower(), _AUTO_ORDER if value == "auto" else int(value)


def style(labels: Sequence[str]) -> dict[str, dict]:
    """Line styles of the paper (Fig. 1): MF dot-dashed blue, MB solid green, MB+MF dotted
    orange, MBMF solid red. Several members of one family (a sweep over K or F, Figs. 5-8)
    get shades of the family's colour and distinct markers.

    Returns:
        ``label -> keyword arguments of Axes.plot`` (``color``, ``linestyle``, ...).
    """
    families: dict[str | None, list[str]] = {}
    for label in labels:
        families.setdefault(_parse_label(label)[0], []).append(label)
    out: dict[str, dict] = {}
    others = iter(matplotlib.rcParams["axes.prop_cycle"].by_key()["color"][4:] or ["k"])
    for family, members in families.items():
        if family is None:
            for label in members:
                out[label] = {"color": next(others, "k"), "linestyle": "--"}
            continue
        color, linestyle, cmap = _FAMILY_STYLE[family]
        if len(members) == 1:
            out[members[0]] = {"color": color, "linestyle": linestyle}
            continue
        members = sorted(members, key=lambda lab: _parse_label(lab)[1])
        shades = matplotlib.colormaps[cmap](np.linspace(0.45, 0.95, len(members)))
        for i, label in enumerate(members):
            out[label] = {
                "color": tuple(shades[i]),
                "linestyle": linestyle,
                "marker": _MARKERS[i % len(_MARKERS)],
                "markersize": 4,
            }
    return out


# ------------------------------------------------------------------ frames
_METHOD_ORDER = {m: i for i, m in enumerate(METHODS)}
_SETTINGS_EXCLUDE = {"key", "label", "seed", "iteration", "phase", "theta"}


def _one_task(frame: pd.DataFrame, task: str | None = None) -> pd.DataFrame:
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


def _label_order(frame: pd.DataFrame) -> list[str]:
    """The frame's labels in the paper's order (MF, MB, MB+MF by K, MBMF by F)."""
    heads = frame.drop_duplicates("label")
    keys = [
        (_METHOD_ORDER.get(r.method, len(METHODS)), int(r.K), _parse_label(r.label)[1], r.label)
        for r in heads.itertuples()
    ]
    return [k[-1] for k in sorted(keys)]


def _final_stats(frame: pd.DataFrame, task: str) -> pd.DataFrame:
    """Mean, std (ddof=1), n of the final best cost per label (indexed by label)."""
    table = summary_table(_one_task(frame, task))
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
    frame = _one_task(frame)
    labels = _label_order(frame) if labels is None else list(labels)
    missing = [lab for lab in labels if lab not in set(frame["label"])]
    if missing:
        raise ValueError(f"no results for {missing}; the frame has {_label_order(frame)}")
    rows = frame[frame["label"].isin(labels)]
    _final_stats(rows, str(rows["task"].iloc[0]))  # one configuration per label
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


# ------------------------------------------------------------------ Figs. 1, 3, 5-8
def learning_curves(
    frame: pd.DataFrame,
    labels: Sequence[str] | None = None,
    ax: Axes | None = None,
    title: str | None = None,
    *,
    band: bool = True,
) -> Figure:
    """Learning curves: the cost of the best policy run so far against the iteration.

    Fig. 1 (point mass: ``FIGURE_LABELS["fig1"]``) and Fig. 3 (arm: ``"fig3"``) show the
    mean over trials (line) and the standard deviation (shaded band, mean +- std). The
    appendix Figs. 5-8 ("the mean cost obtained for different switching points K" /
    "prior update frequencies F", with MB and MF for reference: :func:`sweep_labels`) show
    the mean only: pass ``band=False``. Iteration 0 is the best of the initial policies.

    Args:
        frame: results of one task (:func:`mbmf.results.results_frame`).
        labels: configurations to draw, in legend order (default: all, paper's order).
        ax: axes to draw into (default: a new figure).
        title: axes title.
        band: draw the standard-deviation band.

    Returns:
        The figure: one line (and one band) per label, in the order of ``labels``.
    """
    stats = curve_stats(frame, labels)
    order = list(dict.fromkeys(stats["label"]))
    styles = style(order)
    if ax is None:
        fig = Figure(figsize=(6.4, 4.2), layout="constrained")
        ax = fig.add_subplot()
    for label in order:
        s = stats[stats["label"] == label]
        it, mean, std = s["iteration"].to_numpy(), s["mean"].to_numpy(), s["std"].to_numpy()
        kw = styles[label]
        ax.plot(it, mean, label=label, linewidth=2, markevery=max(1, len(it) // 8), **kw)
        if band:
            ax.fill_between(it, mean - std, mean + std, color=kw["color"], alpha=0.15, lw=0)
    ax.set_xlabel("Iteration")
    ax.set_ylabel("Cost of the best policy so far")
    ax.set_xlim(0, int(stats["iteration"].max()))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # iterations are whole numbers
    ax.grid(alpha=0.3)
    ax.legend(frameon=False)
    if title:
        ax.set_title(title)
    return ax.figure


# ------------------------------------------------------------------ Fig. 2
_SITE_RADIUS = 0.06
"""Radius (m) of the start and goal sites of ``point_mass.xml``."""


def best_policies(
    frame: pd.DataFrame, labels: Sequence[str], seeds: Sequence[int]
) -> dict[str, list[np.ndarray]]:
    """The best policy run by each trial (lowest finite cost over all its executions, i.e.
    the policy behind the final best cost), per label and seed, for Figs. 2 and 4.

    Returns:
        ``label -> [theta of seed s for s in seeds]``.
    """
    frame = _one_task(frame)
    out: dict[str, list[np.ndarray]] = {}
    for label in labels:
        thetas = []
        for seed in seeds:
            rows = frame[(frame["label"] == label) & (frame["seed"] == seed)]
            finite = rows[np.isfinite(rows["cost"])]
            if finite.empty:
                raise ValueError(f"no finite cost for {label} seed {seed}")
            if finite["key"].nunique() > 1:
                raise ValueError(f"several trials of {label} seed {seed}; select one")
            thetas.append(np.asarray(finite.loc[finite["cost"].idxmin(), "theta"], dtype=float))
        out[label] = thetas
    return out


def _theta_of(item: TrialResult | np.ndarray | Sequence[float]) -> np.ndarray:
    if isinstance(item, TrialResult):
        return item.best_theta
    return np.asarray(item, dtype=float)


def _states(task: Task, theta: np.ndarray, seed: int | None) -> np.ndarray:
    """States of one rollout on the real system (the finite part if it diverged)."""
    try:
        return rollout(task, theta, seed=seed).states
    except SimulationDivergedError as err:
        if err.partial is None or not len(err.partial):
            return np.empty((0, task.state_dim))
        return np.vstack([err.partial.states, err.partial.next_states[-1:]])


def _draw_point_mass_arena(ax: Axes) -> None:
    """Walls, grey obstacles, start (red) and goal (green) at their true positions."""
    from mbmf.envs import point_mass as pm

    h = pm.POINT_MASS_ARENA_HALF_WIDTH
    wall = Rectangle((-h, -h), 2 * h, 2 * h, fill=False, ec="0.2", lw=1.5, gid="arena")
    ax.add_patch(wall)
    for x, y, r in pm.POINT_MASS_OBSTACLES:
        ax.add_patch(Circle((x, y), r, fc="0.6", ec="0.35", zorder=1, gid="obstacle"))
    ax.add_patch(Circle(tuple(pm.POINT_MASS_START), _SITE_RADIUS, color="red", gid="start"))
    ax.add_patch(Circle(tuple(pm.POINT_MASS_GOAL), _SITE_RADIUS, color="green", gid="goal"))
    margin = 0.05
    ax.set_xlim(-h - margin, h + margin)
    ax.set_ylim(-h - margin, h + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")


def trajectories_figure(
    task: Task | str,
    trials: Mapping[str, Sequence[TrialResult | np.ndarray | Sequence[float]]],
    optimal_theta: np.ndarray | Sequence[float],
    *,
    titles: Sequence[str] | None = None,
    seed: int | None = 0,
) -> Figure:
    """Fig. 2: point-mass trajectories ``(x, y)`` of the learned controllers, one panel per
    trial, run on the real system.

    Each panel shows the arena walls, the obstacles as grey circles at their true positions
    and radii, the start (red circle) and the goal (green circle), the optimal trajectory
    (dotted red; :func:`mbmf.experiments.optimal_policy`) and, per method, the trajectory of
    its best policy after the last iteration.

    Args:
        task: the point-mass task (or ``"point-mass"``).
        trials: ``method label -> one entry per trial`` (the paper: 4 trials of MB, MF,
            MBMF); an entry is a :class:`TrialResult` (its ``best_theta`` is run) or the
            policy parameters (e.g. from :func:`best_policies`).
        optimal_theta: parameters of the optimal policy.
        titles: panel titles (default ``"Trial 1"``, ...).
        seed: reset seed of the rollouts.

    Returns:
        The figure, one axes per trial.
    """
    task = make_task(task)
    if task.name != "point-mass":
        raise ValueError(f"Fig. 2 is drawn for the point-mass task, not {task.name!r}")
    counts = {label: len(items) for label, items in trials.items()}
    n = next(iter(counts.values()), 0)
    if n == 0 or any(c != n for c in counts.values()):
        raise ValueError(f"every method needs the same, positive number of trials; got {counts}")
    titles = [f"Trial {i + 1}" for i in range(n)] if titles is None else list(titles)
    styles = style(list(trials))
    optimal = _states(task, np.asarray(optimal_theta, dtype=float), seed)
    fig = Figure(figsize=(3.2 * n, 4.1), layout="constrained")
    axes = fig.subplots(1, n, sharey=True, squeeze=False)[0]
    for i, ax in enumerate(axes):
        _draw_point_mass_arena(ax)
        ax.plot(optimal[:, 0], optimal[:, 1], ":", color="red", lw=2, label="Optimal")
        for label, items in trials.items():
            states = _states(task, _theta_of(items[i]), seed)
            kw = {k: v for k, v in styles[label].items() if k not in ("marker", "markersize")}
            ax.plot(states[:, 0], states[:, 1], lw=1.8, label=label, **kw)
        ax.set_title(titles[i])
    axes[0].set_ylabel("y (m)")
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncols=len(names), frameon=False)
    return fig


# ------------------------------------------------------------------ Fig. 4
def filmstrip(
    task: Task | str,
    theta: np.ndarray | Sequence[float],
    n_frames: int = 6,
    width: int = 240,
    height: int = 180,
    *,
    seed: int | None = 0,
) -> np.ndarray:
    """Fig. 4: ``n_frames`` MuJoCo frames evenly spaced over one episode of ``theta``
    (first frame: the start state, last: the final state), rendered off-screen.

    Returns:
        ``(n_frames, height, width, 3)`` uint8 frames.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be at least 1; got {n_frames}")
    task = make_task(task)
    sized = dataclasses.replace(
        task, env_kwargs={**task.env_kwargs, "width": int(width), "height": int(height)}
    )
    frames = rollout(sized, np.asarray(theta, dtype=float), seed=seed, render=True).frames
    return frames[_frame_steps(len(frames), n_frames)]


def _frame_steps(n_available: int, n_frames: int) -> np.ndarray:
    """Indices of ``n_frames`` frames evenly spaced over ``n_available`` (ends included)."""
    return np.linspace(0, n_available - 1, n_frames).round().astype(int)


def filmstrip_figure(
    rows: Mapping[str, TrialResult | np.ndarray | Sequence[float]],
    task: Task | str = "arm-push",
    n_frames: int = 6,
    width: int = 240,
    height: int = 180,
    *,
    seed: int | None = 0,
) -> Figure:
    """Fig. 4: one row of :func:`filmstrip` frames per method (the paper: MBMF, then MB).

    Args:
        rows: ``label -> policy``: a :class:`TrialResult` (its ``best_theta``), policy
            parameters, or frames already rendered (an array ``(n, H, W, 3)``).
        task: the task (default the arm).
        n_frames, width, height, seed: as in :func:`filmstrip`.

    Returns:
        The figure: ``len(rows) x n_frames`` framed images, a row label on the left and
        the control step of each column on top.
    """
    if not rows:
        raise ValueError("rows is empty")
    strips = {}
    for label, item in rows.items():
        arr = item if isinstance(item, np.ndarray) and item.ndim == 4 else None
        if arr is None:
            arr = filmstrip(task, _theta_of(item), n_frames, width, height, seed=seed)
        strips[label] = arr
    ncols = max(len(a) for a in strips.values())
    steps = _frame_steps(make_task(task).horizon + 1, ncols)
    h, w = next(iter(strips.values())).shape[1:3]
    fig = Figure(figsize=(1.8 * ncols, 1.8 * len(strips) * h / w + 0.3), layout="constrained")
    axes = fig.subplots(len(strips), ncols, squeeze=False)
    for r, (label, frames) in enumerate(strips.items()):
        for c, ax in enumerate(axes[r]):
            if c < len(frames):
                ax.imshow(frames[c])
            ax.set_xticks([])
            ax.set_yticks([])
        axes[r][0].set_ylabel(label)
    for c, ax in enumerate(axes[0]):
        ax.set_title(f"step {steps[c]}", fontsize="small")
    return fig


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
    each trial's final iteration (:func:`mbmf.experiments.summary_table`).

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
    ours = _final_stats(frame, task) if (frame["task"] == task).any() else None
    ref = paper.get(task)
    labels = list(ref.rows) if ref else []
    if ours is not None:
        labels += [lab for lab in _label_order(frame[frame["task"] == task]) if lab not in labels]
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
    stats = _final_stats(frame[frame["method"] != "random"], task)  # the paper's methods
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


def final_costs_figure(frame: pd.DataFrame, task: str, *, seed: int = 0) -> Figure:
    """Tables 1 and 2 as a picture: the final best cost of every trial (dots, spread
    sideways by a seeded jitter), and the mean +- standard deviation (bar) per
    configuration, in the paper's order.

    Args:
        frame: results (:func:`mbmf.results.results_frame`); the rows of ``task`` are drawn.
        task: the task.
        seed: seed of the sideways jitter of the dots (the figure is deterministic).
    """
    rows = _one_task(frame, task)
    stats = _final_stats(rows, task)
    labels = _label_order(rows)
    final = rows.groupby("key", sort=False).tail(1)
    styles = style(labels)
    rng = np.random.default_rng(seed)
    fig = Figure(figsize=(0.9 * len(labels) + 1.6, 4.0), layout="constrained")
    ax = fig.subplots()
    for i, label in enumerate(labels):
        costs = final.loc[final["label"] == label, "best_cost"].to_numpy(dtype=float)
        color = styles[label]["color"]
        ax.scatter(i + rng.uniform(-0.18, 0.18, len(costs)), costs, s=14, color=color, alpha=0.6)
        mean, std = stats.loc[label, "mean"], stats.loc[label, "std"]
        yerr = std if np.isfinite(std) else 0.0
        ax.errorbar(i + 0.3, mean, yerr=yerr, fmt="_", ms=14, color=color, capsize=4, lw=1.6)
    ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right")
    ax.set_ylabel("final best cost")
    n = stats["n"].astype(int)
    counts = f"{n.min()} to {n.max()}" if n.nunique() > 1 else f"{n.iloc[0]}"
    ax.set_title(f"{task}: final best cost per trial ({counts} trials)")
    ax.grid(axis="y", alpha=0.3)
    return fig


def paired_figure(frame: pd.DataFrame, task: str, *, reference: str = "MB") -> Figure:
    """Every method's learning curve minus ``reference``'s on the same seeds
    (:func:`mbmf.experiments.paired_curves`): mean over the seeds (line) +- its standard
    error (band), one panel per family (MF, MB+MF, MBMF). Below zero is better than the
    reference; the band shows whether a difference is more than seed-to-seed noise.

    Args:
        frame: results (:func:`mbmf.results.results_frame`); the rows of ``task`` are drawn.
        task: the task.
        reference: the label subtracted (drawn as the zero line).
    """
    rows = _one_task(frame, task)
    _final_stats(rows, task)  # one configuration per label
    curves = paired_curves(rows, reference)
    if curves.empty:
        raise ValueError(f"no trial of {task!r} shares a seed with a {reference!r} trial")
    labels = list(dict.fromkeys(curves["label"]))
    styles = style(labels)
    families = list(dict.fromkeys(_parse_label(lab)[0] or lab for lab in labels))
    fig = Figure(figsize=(3.3 * len(families) + 0.6, 3.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(families), sharey=True))
    n = curves["n"].astype(int)
    for ax, family in zip(axes, families, strict=True):
        ax.axhline(0.0, color="k", lw=1, alpha=0.6)
        for label in labels:
            if (_parse_label(label)[0] or label) != family:
                continue
            c = curves[curves["label"] == label]
            it, mean = c["iteration"].to_numpy(), c["mean"].to_numpy(dtype=float)
            se = np.nan_to_num(c["se"].to_numpy(dtype=float))
            kw = styles[label]
            ax.plot(it, mean, label=label, lw=2, markevery=max(1, len(it) // 8), **kw)
            ax.fill_between(it, mean - se, mean + se, color=kw["color"], alpha=0.18, lw=0)
        ax.set_xlabel("Iteration")
        ax.set_xlim(0, int(curves["iteration"].max()))
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        ax.legend(frameon=False, fontsize="small")
    axes[0].set_ylabel(f"best cost so far minus {reference}'s")
    counts = f"{n.min()} to {n.max()}" if n.nunique() > 1 else f"{n.iloc[0]}"
    fig.suptitle(f"{task}: against {reference} on the same seeds ({counts} seeds; mean ± SE)")
    return fig


def setting_figure(diffs: pd.DataFrame, *, base: str, other: str) -> Figure:
    """:func:`mbmf.experiments.setting_differences` as a picture: per task (one panel
    each) and configuration, the mean per-seed difference ``other - base`` of the final
    best cost (dot) +- its standard error (bar), and of the curve average (open dot).

    Args:
        diffs: the frame of :func:`~mbmf.experiments.setting_differences`.
        base, other: names of the two settings, for the labels (e.g. ``"paper"``, ``"fast"``).
    """
    if diffs.empty:
        raise ValueError("no configuration has trials with both settings")
    tasks = list(dict.fromkeys(diffs["task"]))
    fig = Figure(figsize=(4.4 * len(tasks) + 0.4, 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(tasks), sharex=True))
    for ax, task in zip(axes, tasks, strict=True):
        d = diffs[diffs["task"] == task].reset_index(drop=True)
        y = np.arange(len(d))[::-1]
        colors = [style(list(d["label"]))[lab]["color"] for lab in d["label"]]
        ax.axvline(0.0, color="k", lw=1, alpha=0.6)
        for yi, row, color in zip(y, d.itertuples(), colors, strict=True):
            ax.errorbar(row.final, yi + 0.12, xerr=np.nan_to_num(row.final_se), fmt="o",
                        color=color, capsize=3, ms=5)  # fmt: skip
            ax.errorbar(row.curve, yi - 0.12, xerr=np.nan_to_num(row.curve_se), fmt="o",
                        mfc="white", color=color, capsize=3, ms=5)  # fmt: skip
        ax.set_yticks(y, d["label"])
        n = d["n"].astype(int)
        counts = f"{n.min()} to {n.max()}" if n.nunique() > 1 else f"{n.iloc[0]}"
        ax.set_title(f"{task} ({counts} seeds)")
        ax.set_xlabel(f"{other} minus {base} (mean ± SE over seeds)")
        ax.grid(axis="x", alpha=0.3)
    axes[0].plot([], [], "o", color="0.3", label="final best cost")
    axes[0].plot([], [], "o", color="0.3", mfc="white", label="best cost averaged over iterations")
    fig.legend(frameon=False, fontsize="small", loc="outside lower center", ncols=2)
    fig.suptitle(f"The same trials with the {other} settings against the {base} settings")
    return fig


# ------------------------------------------------------------------ files
PLOTTED_DIGITS = 9
"""Significant digits of every plotted coordinate (:func:`round_plotted`)."""


def _rounded(values, digits: int = PLOTTED_DIGITS) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    finite = np.isfinite(a) & (a != 0)
    out = a.copy()
    if finite.any():
        mag = np.floor(np.log10(np.abs(a[finite])))
        scale = 10.0 ** (digits - 1 - mag)
        out[finite] = np.round(a[finite] * scale) / scale
    return out


def round_plotted(fig: Figure, digits: int = PLOTTED_DIGITS) -> None:
    """Round the data of every line, marker collection, bar and band of ``fig`` to
    ``digits`` significant digits, and the axes' view limits with them.

    The statistics behind a figure (means, standard errors) differ in their last bits
    between CPUs (numpy's SIMD reductions), and a PDF writes coordinates to enough digits to
    show it: rounded, the files are byte-identical on any machine (as the notebooks' text
    outputs are rounded), unless a value falls within 1e-15 of a rounding boundary."""
    from matplotlib.collections import PathCollection, PolyCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    for ax in fig.axes:
        for artist in ax.get_children():
            if isinstance(artist, Line2D):
                x, y = artist.get_xdata(), artist.get_ydata()
                artist.set_data(_rounded(x, digits), _rounded(y, digits))
            elif isinstance(artist, PathCollection):
                artist.set_offsets(_rounded(artist.get_offsets(), digits))
            elif isinstance(artist, PolyCollection):
                for path in artist.get_paths():
                    path.vertices = _rounded(path.vertices, digits)
            elif isinstance(artist, Rectangle) and artist is not ax.patch:
                x, y = artist.get_xy()
                artist.set_xy((float(_rounded(x, digits)), float(_rounded(y, digits))))
                artist.set_width(float(_rounded(artist.get_width(), digits)))
                artist.set_height(float(_rounded(artist.get_height(), digits)))
        # The view limits were computed from the unrounded data: rounded too (the figure
        # is final here, so fixing them changes nothing else).
        ax.set_xlim(*_rounded(ax.get_xlim(), digits))
        ax.set_ylim(*_rounded(ax.get_ylim(), digits))


def save(
    fig: Figure, name: str, *, dpi: int = 150, folder: Path | None = None
) -> tuple[Path, Path]:
    """Write ``<folder>/<name>.png`` (at ``dpi``) and ``<folder>/<name>.pdf``, without
    timestamps and with the plotted data rounded (:func:`round_plotted`), so reruns give
    the same files on any machine.

    Args:
        fig: the figure.
        name: a plain file name without suffix.
        dpi: resolution of the PNG.
        folder: where to write (default :func:`mbmf.paths.figures_dir`).

    Returns:
        The two paths (PNG, PDF).
    """
    from mbmf.paths import figures_dir

    if not name or Path(name).name != name:
        raise ValueError(f"name must be a plain file name without folders; got {name!r}")
    folder = figures_dir() if folder is None else Path(folder)
    png, pdf = folder / f"{name}.png", folder / f"{name}.pdf"
    round_plotted(fig)
    fig.savefig(png, dpi=dpi, metadata={"Software": None})
    fig.savefig(pdf, metadata={"CreationDate": None, "ModDate": None})
    return png, pdf
