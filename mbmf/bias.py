"""The model-bias study: MB and MBMF with dynamics models of known bias (issue 14).

The paper argues that MBMF "can overcome the model bias and yet retain the fast
convergence of model-based approaches". Our tasks are simulators whose physics we control,
so the model ``f_L`` can be chosen with a known bias (Remark 2: the approach is agnostic to
the model): the true simulator (``"oracle"``, no bias), the point mass without its
cylinders (``"obstacle-blind"``: exact in free space, blind to contact, the paper's own
story), the arm with the box's mass or friction off by a factor (``"box-mass-x2"``, ...),
and the learned GPs (``"gp"``) for reference. :func:`bias_configs` is the study,
:func:`bias_table` the numbers behind :func:`bias_figure`.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from mbmf.config import Config, Method
from mbmf.paper import HEADLINE_F, PAPER

__all__ = [
    "BIAS_F",
    "BIAS_MODELS",
    "BIAS_SEEDS",
    "BIAS_TRIALS",
    "bias_configs",
    "bias_figure",
    "bias_table",
    "check",
    "figure_name",
    "outcome_counts",
    "point_mass_outcomes",
    "results",
]

BIAS_MODELS: dict[str, tuple[str, ...]] = {
    "point-mass": ("oracle", "obstacle-blind", "gp"),
    "arm-push": (
        "oracle",
        "box-mass-x0.5",
        "box-mass-x2",
        "box-friction-x0.5",
        "box-friction-x2",
        "gp",
    ),
}
"""The models of the study per task (``Config.model``): the true simulator, simulators with
a known bias (the point mass without its cylinders; the arm with the box's mass or friction
off by a factor of 2) and the learned GP model."""
BIAS_F = HEADLINE_F
"""MBMF's period per task: the paper's headline F (Tables 1-2)."""
BIAS_SEEDS = 100
"""The study runs on the design seeds (100-129), not the paper's seeds."""
BIAS_TRIALS = 20
"""The study's size: design seeds 100-119. Issue 14 asks for 20-30 seeds within about 3 hours
on 2 cores, and 20 if 30 cost more: at the paper preset a seed of both tasks costs about
2250 core-s on an AVX2 machine (docs/method.md), so 30 seeds would take 9 hours there."""


def bias_configs(
    task: str,
    models: Sequence[str] | None = None,
    *,
    F: int | None = None,
    trials: int = 30,
    seed: int = BIAS_SEEDS,
    **settings,
) -> list[Config]:
    """MB and MBMF(F) with each model, and MF and random search once (they use no model).

    Args:
        task: ``"point-mass"`` or ``"arm-push"``.
        models: ``Config.model`` names (default :data:`BIAS_MODELS` of the task).
        F: MBMF's period (default :data:`BIAS_F`).
        trials: seeds ``seed .. seed + trials - 1``.
        settings: other :class:`Config` fields (the iterations default to the paper's).
    """
    models = list(BIAS_MODELS[task] if models is None else models)
    F = BIAS_F[task] if F is None else F
    settings = {"iterations": PAPER[task].iterations, **settings}
    seeds = range(seed, seed + trials)
    out = [Config(task=task, method=m, seed=s, **settings) for m in ("mf", "random") for s in seeds]
    for model in models:
        for method, extra in (("mb", {}), ("mbmf", {"F": F})):
            out += [
                Config(task=task, method=method, model=model, seed=s, **extra, **settings)
                for s in seeds
            ]
    return out


def _finals(frame: pd.DataFrame) -> pd.DataFrame:
    last = frame.sort_values("iteration").groupby("key").tail(1)
    return last[["key", "label", "method", "model", "seed", "best_cost"]]


def bias_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Final best cost per method and model, with the model's measured bias.

    ``bias`` is the median of ``|J_L(theta') - J(theta')|`` over every proposal that MB and
    MBMF made with the model (where the methods went); ``mbmf_minus_mb`` is the paired
    difference of the final best cost, MBMF minus MB on the same seeds, with its standard
    error. MF and random search use no model (their ``model`` is ``"-"``).

    Returns:
        One row per (method label, model): ``label``, ``model``, ``n``, ``mean``, ``se``,
        ``bias`` and, on the MBMF rows, ``mbmf_minus_mb`` and ``paired_se``; models in
        order of increasing bias.
    """
    finals = _finals(frame).copy()
    finals.loc[finals["method"].isin(["mf", "random"]), "model"] = "-"
    proposed = frame[
        (frame["phase"] != "init") & np.isfinite(frame["model_cost"]) & np.isfinite(frame["cost"])
    ]
    bias = (proposed["model_cost"] - proposed["cost"]).abs().groupby(proposed["model"]).median()
    rows = []
    for (label, model), g in finals.groupby(["label", "model"], sort=False):
        c = g["best_cost"].to_numpy()
        row = {
            "label": label,
            "model": model,
            "n": len(c),
            "mean": c.mean(),
            "se": c.std(ddof=1) / np.sqrt(len(c)) if len(c) > 1 else np.nan,
            "bias": float(bias.get(model, np.nan)),
        }
        if g["method"].iloc[0] == "mbmf":
            mb = finals[(finals["method"] == "mb") & (finals["model"] == model)]
            d = g.set_index("seed")["best_cost"] - mb.set_index("seed")["best_cost"]
            d = d.dropna()
            row["mbmf_minus_mb"] = d.mean() if len(d) else np.nan
            row["paired_se"] = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else np.nan
        rows.append(row)
    table = pd.DataFrame(rows)
    for col in ("mbmf_minus_mb", "paired_se"):
        if col not in table:
            table[col] = np.nan
    order = {m: i for i, m in enumerate(sorted(bias.index, key=lambda m: bias[m]))}
    table["_order"] = table["model"].map(lambda m: order.get(m, -1))
    return table.sort_values(["_order", "label"]).drop(columns="_order").reset_index(drop=True)


CONTACT_GAP = 0.01
"""The mass is at an obstacle when its surface is within this many metres of the cylinder's."""
HELD_STEPS = 10
"""A policy is held at an obstacle when the mass is at it for this many of the 50 states
(0.5 s) or more: the best policies graze obstacle 0 for 3-5 states on their way round it."""
GOAL_RADIUS = 0.2
"""A final position within this many metres of the goal has reached it (the start is 1.3 m
from the goal; policies within 5% of the optimum end 0.04-0.13 m from it)."""


def point_mass_outcomes(frame: pd.DataFrame, policy: str = "best") -> pd.DataFrame:
    """What the best (or the last) policy of each point-mass trial does on the true system.

    The best policy (lowest real cost of the trial; ``policy="last"``: the policy of its last
    iteration, where the method's search ended) is run in the true simulator from the start.
    Its ``outcome`` is ``"held at obstacle 0"`` (1, 2) if the mass is at that cylinder
    (within :data:`CONTACT_GAP`) for :data:`HELD_STEPS` states or more, else ``"goal"`` if it
    ends within :data:`GOAL_RADIUS` of the goal, else ``"elsewhere"``. Held at obstacle 0,
    the cylinder right in front of the start, is the failure of a model blind to the
    obstacles (Section 6.1: the agent has no information about them): pushing straight at
    the goal into it.

    Returns:
        One row per trial: ``label``, ``model`` (``"-"`` for MF and random search), ``seed``,
        ``cost`` (the real cost of the policy run), ``steps_at_0``, ``steps_at_1``,
        ``steps_at_2`` (states of the 51 at each obstacle), ``final_x``, ``final_y``,
        ``goal_distance`` (m, at the end) and ``outcome``.
    """
    from mbmf.envs.point_mass import POINT_MASS_GOAL, POINT_MASS_OBSTACLES, POINT_MASS_RADIUS
    from mbmf.models.simulator import SimulatorDynamics
    from mbmf.task import make_task

    frame = frame[frame["task"] == "point-mass"]
    steps = [f"steps_at_{i}" for i in range(len(POINT_MASS_OBSTACLES))]
    columns = ["label", "model", "seed", "cost", *steps, "final_x", "final_y"]
    columns += ["goal_distance", "outcome"]
    if frame.empty:
        return pd.DataFrame(columns=columns)
    if policy not in ("best", "last"):
        raise ValueError(f"policy must be 'best' or 'last'; got {policy!r}")
    rows = (
        frame.groupby("key")["cost"].idxmin()
        if policy == "best"
        else frame.groupby("key")["iteration"].idxmax()
    )
    best = frame.loc[rows].sort_values(["label", "model", "seed"])
    task, oracle = make_task("point-mass"), SimulatorDynamics("point-mass", name="oracle")
    thetas = np.array(best["theta"].tolist(), float)
    noise = np.zeros((task.horizon, 1, oracle.state_dim))
    _, states = oracle.rollout_costs(task, thetas, noise, return_states=True)
    xy = states[:, 0, :, :2]  # (B, T + 1, 2): the path of the mass
    centres, radii = POINT_MASS_OBSTACLES[:, :2], POINT_MASS_OBSTACLES[:, 2]
    gaps = np.linalg.norm(xy[:, :, None] - centres, axis=3) - radii - POINT_MASS_RADIUS
    at = (gaps < CONTACT_GAP).sum(axis=1)  # (B, obstacles): states at each
    to_goal = np.linalg.norm(xy[:, -1] - POINT_MASS_GOAL, axis=1)
    outcome = np.where(to_goal < GOAL_RADIUS, "goal", "elsewhere").astype(object)
    held = at.max(axis=1) >= HELD_STEPS
    outcome[held] = [f"held at obstacle {i}" for i in at.argmax(axis=1)[held]]
    out = pd.DataFrame(
        {
            "label": best["label"].to_numpy(),
            "model": np.where(best["method"].isin(["mf", "random"]), "-", best["model"]),
            "seed": best["seed"].to_numpy(),
            "cost": best["cost"].to_numpy(),
            **{name: at[:, i] for i, name in enumerate(steps)},
            "final_x": xy[:, -1, 0],
            "final_y": xy[:, -1, 1],
            "goal_distance": to_goal,
            "outcome": outcome,
        }
    )
    return out[columns].reset_index(drop=True)


def outcome_counts(outcomes: pd.DataFrame) -> pd.DataFrame:
    """Trials per outcome (:func:`point_mass_outcomes`): one row per (label, model), one column
    per outcome (``goal``, ``held at obstacle 0-2``, ``elsewhere``)."""
    order = ["goal", *(f"held at obstacle {i}" for i in range(3)), "elsewhere"]
    counts = outcomes.groupby(["label", "model"])["outcome"].value_counts().unstack(fill_value=0)
    return counts.reindex(columns=order, fill_value=0).astype(int)


def bias_figure(frame: pd.DataFrame, tasks: Sequence[str] | str) -> Figure:
    """One row per task. Left: final best cost (mean +- standard error) of MB and MBMF
    against the model, models ordered by their measured bias, with MF and random search as
    horizontal bands. Right: the learning curves (mean best cost so far) of MB and MBMF per
    model, MF and random search."""
    tasks = [tasks] if isinstance(tasks, str) else list(tasks)
    fig = Figure(figsize=(11.5, 4.2 * len(tasks)), layout="constrained")
    axes = fig.subplots(len(tasks), 2, gridspec_kw={"width_ratios": [1, 1.3]}, squeeze=False)
    for task, (ax, ax2) in zip(tasks, axes, strict=True):
        _task_panels(frame[frame["task"] == task], task, ax, ax2)
    return fig


def _task_panels(frame: pd.DataFrame, task: str, ax, ax2) -> None:
    from mbmf.plots import style

    table = bias_table(frame)
    models = [m for m in dict.fromkeys(table["model"]) if m != "-"]
    x = np.arange(len(models))
    styles = style(list(dict.fromkeys(table["label"])))
    for label, dx in (("MB", -0.08), (f"MBMF (F={_F(table)})", 0.08)):
        rows = table[table["label"] == label].set_index("model").reindex(models)
        kw = styles.get(label, {})
        ax.errorbar(
            x + dx, rows["mean"], yerr=rows["se"], fmt="o", capsize=3, label=label,
            color=kw.get("color"),
        )  # fmt: skip
    for label in ("MF", "Random"):
        row = table[table["label"] == label]
        if len(row):
            m, se = float(row["mean"].iloc[0]), float(row["se"].iloc[0])
            kw = styles.get(label, {})
            ax.axhline(m, color=kw.get("color"), ls=kw.get("linestyle", "--"), label=label)
            ax.axhspan(m - se, m + se, color=kw.get("color"), alpha=0.12, lw=0)
    bias = table.drop_duplicates("model").set_index("model")["bias"]
    names = {m: m.replace("-x", "\nx") for m in models}  # box-mass-x2 on two lines
    ax.set_xticks(x, [f"{names[m]}\n(bias {bias[m]:.1f})" for m in models], fontsize=8)
    ax.set_ylabel("Final best cost (mean ± SE)")
    ax.set_title(f"{task}: final cost against the model's bias")
    ax.grid(alpha=0.3)
    ax.legend(frameon=False, fontsize=8)
    curves = (
        frame[frame["task"] == task]
        .groupby(["label", "model", "iteration"])["best_cost"]
        .mean()
        .reset_index()
    )
    # One colour per model (in the order of their bias, as on the left), one line style per
    # method: MB solid, MBMF dashed; MF and random search in their own colours, dot-dashed.
    colours = dict(
        zip(
            models,
            matplotlib.colormaps["viridis"](np.linspace(0.0, 0.85, len(models))),
            strict=True,
        )
    )
    method_ls = {"MB": "-", f"MBMF (F={_F(table)})": "--"}
    for (label, model), g in curves.groupby(["label", "model"], sort=False):
        if label in ("MF", "Random"):
            kw = styles.get(label, {})
            ax2.plot(g["iteration"], g["best_cost"], color=kw.get("color"), ls="-.", label=label)
            continue
        ax2.plot(
            g["iteration"],
            g["best_cost"],
            color=colours.get(model, "k"),
            ls=method_ls.get(label, ":"),
            lw=1.6,
            label=f"_{label} | {model}",  # a label starting with "_" stays out of the legend
        )
    handles, _ = ax2.get_legend_handles_labels()
    handles += [Line2D([], [], color="0.3", ls=ls, label=lab) for lab, ls in method_ls.items()]
    handles += [Line2D([], [], color=colours[m], lw=3, label=m) for m in models]
    ax2.set_xlim(0, int(curves["iteration"].max()))
    ax2.xaxis.set_major_locator(MaxNLocator(integer=True))  # iterations are whole numbers
    ax2.set_xlabel("Iteration")
    ax2.set_ylabel("Cost of the best policy so far (mean)")
    ax2.grid(alpha=0.3)
    ax2.legend(handles=handles, frameon=False, fontsize=7, ncol=2)
    ax2.set_title(f"{task}: learning curves per model (colour) and method (line style)")


def check(*, tasks, models, F, trials, seed, preset, jobs, version=None) -> dict:
    """The bias notebook's parameters, checked (:class:`mbmf.notebook.ParameterError`
    names the first bad one): ``tasks`` a non-empty list of the paper's tasks, ``models``
    a list of registered models (empty: each task's :data:`BIAS_MODELS`), ``F`` 0 (each
    task's :data:`BIAS_F`) or a period, and the usual ``trials``, ``seed``, ``preset``,
    ``jobs`` and ``version`` (the result set; default this version's,
    :func:`mbmf.notebook.check`)."""
    import mbmf
    from mbmf.notebook import ParameterError
    from mbmf.notebook import check as check_common

    if isinstance(tasks, str) or not isinstance(tasks, Sequence) or not tasks:
        raise ParameterError(f"parameter tasks must be a non-empty list of tasks; got {tasks!r}")
    for i, task in enumerate(tasks):
        if task not in PAPER:
            raise ParameterError(
                f"parameter tasks[{i}] must be one of {', '.join(map(repr, PAPER))}; got {task!r}"
            )
    if isinstance(F, bool) or not isinstance(F, int) or F < 0:
        raise ParameterError(f"parameter F must be 0 (the paper's per task) or a period; got {F!r}")
    version = mbmf.__version__ if version is None else version
    out = check_common(trials=trials, seed=seed, preset=preset, jobs=jobs, version=version)
    if models:
        out |= check_common(models=models)
    out |= {"tasks": tuple(tasks), "models": tuple(models), "F": int(F)}
    return out


def results(task: str, params: dict, *, store=None, progress: bool = True) -> pd.DataFrame:
    """The study's trials of ``task`` for checked notebook ``params`` (:func:`check`),
    computed and stored where missing."""
    from mbmf.config import preset_settings
    from mbmf.models import make_model
    from mbmf.notebook import ParameterError, result_store
    from mbmf.results import results_frame
    from mbmf.sweep import run_sweep

    models = list(params["models"]) or list(BIAS_MODELS[task])
    usable = []
    for model in models:  # models of another task (obstacle-blind on the arm) are skipped
        try:
            make_model(Config(task=task, method="mb", model=model))
        except ValueError:
            continue
        usable.append(model)
    store = result_store(params.get("version"), store)
    try:
        settings = preset_settings(params["preset"], store.version)
    except ValueError as err:
        raise ParameterError(str(err)) from err
    configs = bias_configs(
        task,
        usable,
        F=params["F"] or None,
        trials=params["trials"],
        seed=params["seed"],
        **settings,
    )
    done = run_sweep(configs, store, jobs=params["jobs"], progress=progress)
    return results_frame(done)


def figure_name(params: dict) -> str:
    """``"bias"`` for the committed settings, else ``"bias-"`` followed by what differs."""
    from mbmf.notebook import figure_name as name_of
    from mbmf.paper import FIGURES

    paper = FIGURES["bias"]
    differs = {k: v for k, v in params.items() if k in ("models", "F") and v not in ((), 0)}
    return name_of("bias", {k: params[k] for k in paper if k in params}) + "".join(
        f"-{k}{'_'.join(map(str, v)) if isinstance(v, tuple) else v}" for k, v in differs.items()
    )


def _F(table: pd.DataFrame) -> int:
    periods = [m.F for m in map(Method.parse, table["label"]) if m.name == "mbmf"]
    return periods[0] if periods else 0
