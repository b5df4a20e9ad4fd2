"""The paper's figures (Section 6 and the appendix), drawn from stored results.

The notebooks only call these functions; each returns a :class:`matplotlib.figure.Figure`
and never calls ``plt.show()`` (the tables and the claims are :mod:`mbmf.analysis`'s):

* :func:`learning_curves`: Figs. 1 and 3 (and the appendix sweeps, Figs. 5-8): the best
  cost so far against the iteration, mean and standard deviation over trials.
* :func:`trajectories_figure`: Fig. 2, point-mass trajectories of the learned controllers.
* :func:`filmstrip` / :func:`filmstrip_figure`: Fig. 4, MuJoCo frames of the arm.
* :func:`final_costs_figure`: Tables 1 and 2 as a picture; :func:`paired_figure`: every
  method against MB on the same seeds; :func:`setting_figure`: two settings compared.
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
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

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

from mbmf.analysis import (  # noqa: E402
    curve_stats,
    final_stats,
    label_order,
    one_task,
    paired_curves,
)
from mbmf.config import Method  # noqa: E402
from mbmf.loop import TrialResult  # noqa: E402
from mbmf.task import SimulationDivergedError, Task, make_task, rollout  # noqa: E402

__all__ = [
    "best_policies",
    "beyond_figure",
    "filmstrip",
    "filmstrip_figure",
    "final_costs_figure",
    "learning_curves",
    "paired_figure",
    "round_plotted",
    "save",
    "setting_figure",
    "style",
    "trajectories_figure",
]


# ------------------------------------------------------------------ styles
_FAMILY_STYLE = {
    "mf": ("tab:blue", "-.", "Blues"),
    "mb": ("tab:green", "-", "Greens"),
    "mb+mf": ("tab:orange", ":", "Oranges"),
    "mbmf": ("tab:red", "-", "Reds"),
    "random": ("0.45", "--", "Greys"),
}
_MARKERS = ("o", "s", "^", "D", "v", "P")


def _method(label: str) -> Method | None:
    """The method a label names (:meth:`Method.parse`); ``None`` for another label."""
    try:
        return Method.parse(label)
    except ValueError:
        return None


def _family(label: str) -> str | None:
    """``"mb+mf"`` for ``"MB+MF (K=5)"``, ...; ``None`` for a label that names no method."""
    method = _method(label)
    return None if method is None else method.name


def style(labels: Sequence[str]) -> dict[str, dict]:
    """Line styles of the paper (Fig. 1): MF dot-dashed blue, MB solid green, MB+MF dotted
    orange, MBMF solid red. Several members of one family (a sweep over K or F, Figs. 5-8)
    get shades of the family's colour and distinct markers.

    Returns:
        ``label -> keyword arguments of Axes.plot`` (``color``, ``linestyle``, ...).
    """
    families: dict[str | None, list[str]] = {}
    for label in labels:
        families.setdefault(_family(label), []).append(label)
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
        members = sorted(members, key=lambda lab: _method(lab).sort_key)
        shades = matplotlib.colormaps[cmap](np.linspace(0.45, 0.95, len(members)))
        for i, label in enumerate(members):
            out[label] = {
                "color": tuple(shades[i]),
                "linestyle": linestyle,
                "marker": _MARKERS[i % len(_MARKERS)],
                "markersize": 4,
            }
    return out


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

    Fig. 1 (point mass: ``mbmf.paper.FIGURE_LABELS["fig1"]``) and Fig. 3 (arm: ``"fig3"``)
    show the mean over trials (line) and the standard deviation (shaded band, mean +- std).
    The appendix Figs. 5-8 ("the mean cost obtained for different switching points K" /
    "prior update frequencies F", with MB and MF for reference:
    :func:`mbmf.paper.sweep_labels`) show the mean only: pass ``band=False``. Iteration 0 is
    the best of the initial policies.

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
    frame = one_task(frame)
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
    (dotted red; :func:`mbmf.paper.optimal_policy`) and, per method, the trajectory of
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


def final_costs_figure(frame: pd.DataFrame, task: str, *, seed: int = 0) -> Figure:
    """Tables 1 and 2 as a picture: the final best cost of every trial (dots, spread
    sideways by a seeded jitter), and the mean +- standard deviation (bar) per
    configuration, in the paper's order.

    Args:
        frame: results (:func:`mbmf.results.results_frame`); the rows of ``task`` are drawn.
        task: the task.
        seed: seed of the sideways jitter of the dots (the figure is deterministic).
    """
    rows = one_task(frame, task)
    stats = final_stats(rows, task)
    labels = label_order(rows)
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
    (:func:`mbmf.analysis.paired_curves`): mean over the seeds (line) +- its standard
    error (band), one panel per family (MF, MB+MF, MBMF). Below zero is better than the
    reference; the band shows whether a difference is more than seed-to-seed noise.

    Args:
        frame: results (:func:`mbmf.results.results_frame`); the rows of ``task`` are drawn.
        task: the task.
        reference: the label subtracted (drawn as the zero line).
    """
    rows = one_task(frame, task)
    final_stats(rows, task)  # one configuration per label
    curves = paired_curves(rows, reference)
    if curves.empty:
        raise ValueError(f"no trial of {task!r} shares a seed with a {reference!r} trial")
    labels = list(dict.fromkeys(curves["label"]))
    styles = style(labels)
    families = list(dict.fromkeys(_family(lab) or lab for lab in labels))
    fig = Figure(figsize=(3.3 * len(families) + 0.6, 3.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(families), sharey=True))
    n = curves["n"].astype(int)
    for ax, family in zip(axes, families, strict=True):
        ax.axhline(0.0, color="k", lw=1, alpha=0.6)
        for label in labels:
            if (_family(label) or label) != family:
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


def beyond_figure(frames: Mapping[str, pd.DataFrame]) -> Figure:
    """MBMF's options beyond the paper (``notebooks/beyond.ipynb``): per task, the mean
    learning curves (:func:`learning_curves` without bands) of every configuration of the
    task's frame, one panel per task.

    Args:
        frames: ``task -> results frame`` (:func:`mbmf.results.results_frame`), each label
            naming one configuration.
    """
    fig = Figure(figsize=(6.0 * len(frames), 4.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(frames)))
    for ax, (task, frame) in zip(axes, frames.items(), strict=True):
        learning_curves(one_task(frame, task), ax=ax, title=task, band=False)
    return fig


def setting_figure(diffs: pd.DataFrame, *, base: str, other: str) -> Figure:
    """:func:`mbmf.analysis.setting_differences` as a picture: per task (one panel
    each) and configuration, the mean per-seed difference ``other - base`` of the final
    best cost (dot) +- its standard error (bar), and of the curve average (open dot).

    Args:
        diffs: the frame of :func:`~mbmf.analysis.setting_differences`.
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
