"""What the notebooks of ``notebooks/`` share: parameter checks and "stored or computed" results.

A notebook of a figure or table is a cell of parameters (tagged ``parameters``, so papermill
can override them: ``papermill notebooks/fig3.ipynb out.ipynb -p F 10``), one call of
:func:`check` on them, one call of :func:`results` for the trials the figure needs, and the
plot from :mod:`mbmf.plots`. A bad parameter stops the notebook at :func:`check` with a
:class:`ParameterError` that names it; trials that are not stored are computed (with a
progress bar) and stored, so ``-p F 3`` works like ``-p F 10``.

Example::

    p = check(task="arm-push", trials=5, iterations=20, F=10, K=15, seed=0, jobs=1)
    frame = results(p["task"], ["MF", "MB", "MBMF (F=10)"], trials=p["trials"], ...)
"""

from __future__ import annotations

import ast
import numbers
from collections.abc import Sequence

import pandas as pd

from mbmf.analysis import summary_table
from mbmf.config import (
    PRESETS,
    PRESETS_BY_VERSION,
    Config,
    ConfigError,
    Method,
    preset_settings,
    schedule_error,
)
from mbmf.paper import FIGURES, PAPER, PAPER_TRIALS
from mbmf.results import ResultStore, results_frame
from mbmf.sweep import run_sweep

__all__ = [
    "ParameterError",
    "check",
    "config_of",
    "configs_of",
    "describe",
    "figure_name",
    "final_costs",
    "result_store",
    "results",
    "shown_set",
    "unknown_injected",
]


class ParameterError(ValueError):
    """A notebook parameter has the wrong type or value."""


# name -> (smallest value, what it is); each is an integer parameter.
_INTEGERS: dict[str, tuple[int, str]] = {
    "trials": (1, "trials per configuration"),
    "iterations": (1, "iterations per trial"),
    "seed": (0, "seed of the first trial"),
    "F": (1, "MBMF's model-refit period"),
    "K": (1, "MB+MF's switch point"),
    "n_frames": (1, "frames per filmstrip"),
    "budget": (10, "rollouts of the true-system policy search"),
    "n_particles": (1, "particles of J_L"),
    "direct_maxfun": (1, "DIRECT evaluations per policy search"),
    "trial": (0, "seed of the trial shown"),
    "panels": (1, "trials shown"),
    "refit_z": (1, "MBMF (F=auto)'s refit threshold"),
}
_LISTS = {"Fs": "F", "Ks": "K", "seeds": "seed"}


def _integer(name: str, value, low: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterError(
            f"parameter {name} ({what}) must be an integer; got {value!r} ({type(value).__name__})"
        )
    if value < low:
        raise ParameterError(f"parameter {name} ({what}) must be at least {low}; got {value}")
    return int(value)


_INJECTED = "# Parameters\n"  # how papermill's injected-parameters cell begins


def _assigned(source: str) -> list[str]:
    """The names a cell's source assigns at top level (``[]`` if it does not parse)."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return []
    names = []
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        if isinstance(node, (ast.AnnAssign, ast.AugAssign)):
            targets = [node.target]
        names += [t.id for t in targets if isinstance(t, ast.Name)]
    return names


def _injected(history: Sequence[str]) -> tuple[list[str], list[str]]:
    """(names papermill injected, names the parameters cell declares) from a kernel's input
    history; two empty lists when no parameters were injected."""
    for i in range(len(history) - 1, 0, -1):
        if history[i].startswith(_INJECTED):
            return _assigned(history[i]), _assigned(history[i - 1])
    return [], []


def unknown_injected(history: Sequence[str]) -> list[str]:
    """Names papermill injected (``-p NAME VALUE``) that the notebook's parameters cell does not
    define, from a kernel's input history (IPython's ``In``: the sources of the cells run so
    far, in order; papermill's injected cell follows the parameters cell). papermill itself
    only warns on them, so a typo (``-p f 10``) would run the paper's setting. ``[]`` when no
    parameters were injected (e.g. an interactive run).
    """
    injected, declared = _injected(history)
    return [n for n in injected if n not in set(declared)]


def _kernel_history() -> list[str]:
    """The input history of the IPython kernel this runs in (``[]`` outside IPython)."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython comes with the notebook dependencies
        return []
    shell = get_ipython()
    return list(shell.user_ns.get("In", [])) if shell is not None else []


def check(**params) -> dict:
    """Check a notebook's parameters; return them (integers as ``int``, lists as tuples).

    Run in a notebook executed by papermill, it first rejects a parameter papermill injected
    that the notebook's parameters cell does not define (:func:`unknown_injected`).

    Known names: ``task`` (one of the paper's tasks), ``preset`` and ``compare`` (names of
    :data:`mbmf.config.PRESETS`), ``version`` (a result set's package version, a key of
    :data:`mbmf.config.PRESETS_BY_VERSION`), ``jobs`` (a positive integer or -1),
    the integers of ``_INTEGERS`` (``trials``, ``iterations``, ``seed``, ``F``, ``K``,
    ``n_frames``, ``budget``, ...) and the lists ``Fs``, ``Ks`` and ``seeds`` of them;
    ``models``, a list of registered dynamics-model names (``mbmf.models.model_names()``).
    When ``iterations`` is given, ``F`` and every entry of ``Fs`` must be at most it and
    ``K`` and every entry of ``Ks`` below it: the rule of :class:`Config` and the command
    line (:func:`mbmf.config.schedule_error`).

    Raises:
        ParameterError: naming the first bad parameter, its value and what is allowed.
    """
    injected, declared = _injected(_kernel_history())
    unknown = [n for n in injected if n not in declared]
    if unknown:
        raise ParameterError(
            f"unknown parameter {unknown[0]!r} passed to the notebook; its parameters are "
            f"{', '.join(declared)}"
        )
    out: dict = {}
    for name, value in params.items():
        if name == "version":
            if not isinstance(value, str) or value not in PRESETS_BY_VERSION:
                raise ParameterError(
                    "parameter version (the package version of the result set shown) must be "
                    f"one of {', '.join(map(repr, PRESETS_BY_VERSION))}; got {value!r}"
                )
            out[name] = value
        elif name in ("preset", "compare"):
            if not isinstance(value, str) or value not in PRESETS:
                raise ParameterError(
                    f"parameter {name} must be one of {', '.join(map(repr, PRESETS))}; "
                    f"got {value!r}"
                )
            out[name] = value
        elif name == "task":
            if not isinstance(value, str) or value not in PAPER:
                raise ParameterError(
                    f"parameter task must be one of {', '.join(map(repr, PAPER))}; got {value!r}"
                )
            out[name] = value
        elif name == "models":
            from mbmf.models import model_names

            if isinstance(value, str) or not isinstance(value, Sequence) or len(value) == 0:
                raise ParameterError(
                    f"parameter models must be a non-empty list of model names; got {value!r} "
                    "(papermill takes a list as YAML: -y 'models: [oracle, gp]')"
                )
            for i, v in enumerate(value):
                if v not in model_names():
                    raise ParameterError(
                        f"parameter models[{i}] must be one of {', '.join(model_names())}; "
                        f"got {v!r}"
                    )
            out[name] = tuple(value)
        elif name == "jobs":
            if value == -1 and not isinstance(value, bool):
                out[name] = -1
            else:
                out[name] = _integer(name, value, 1, "worker processes, or -1 for every CPU")
        elif name in _INTEGERS:
            out[name] = _integer(name, value, *_INTEGERS[name])
        elif name in _LISTS:
            single = _LISTS[name]
            if isinstance(value, str) or not isinstance(value, Sequence) or len(value) == 0:
                raise ParameterError(
                    f"parameter {name} must be a non-empty list of integers; got {value!r} "
                    f"(papermill takes a list as YAML: -y '{name}: [1, 5]')"
                )
            low, what = _INTEGERS[single]
            out[name] = tuple(_integer(f"{name}[{i}]", v, low, what) for i, v in enumerate(value))
        else:
            raise ParameterError(f"unknown parameter {name!r}")
    if "iterations" in out:  # the rule of Config and the command line (schedule_error)
        named = [(n, {n[0]: v}) for n in ("F", "K") if (v := out.get(n)) is not None]
        named += [
            (f"{n}[{i}]", {n[0]: v}) for n in ("Fs", "Ks") for i, v in enumerate(out.get(n, ()))
        ]
        for name, value in named:
            error = schedule_error(out["iterations"], name=f"parameter {name}", **value)
            if error:
                raise ParameterError(error)
    return out


def config_of(task: str, label: str, **settings) -> Config:
    """The configuration of a method label (``"MF"``, ``"MB"``, ``"MB+MF (K=5)"``,
    ``"MBMF (F=10)"``, :meth:`mbmf.config.Method.parse`) on ``task``; ``settings`` are the
    other :class:`Config` fields."""
    try:
        method = Method.parse(label)
    except ValueError as err:
        raise ParameterError(str(err)) from None
    try:
        return Config(task=task, **method.settings, **settings)
    except ConfigError as err:
        raise ParameterError(str(err)) from err


def configs_of(
    task: str, labels: Sequence[str], *, trials: int, seed: int = 0, **settings
) -> list[Config]:
    """Configurations of ``labels`` on ``task`` for the seeds ``seed .. seed + trials - 1``."""
    return [
        config_of(task, label, seed=s, **settings)
        for label in labels
        for s in range(seed, seed + trials)
    ]


def results(
    task: str,
    labels: Sequence[str],
    *,
    trials: int,
    iterations: int,
    seed: int = 0,
    jobs: int = 1,
    store: ResultStore | None = None,
    progress: bool = True,
    preset: str = "paper",
    version: str | None = None,
    **settings,
) -> pd.DataFrame:
    """The stored results of ``labels`` (``trials`` seeds from ``seed``), computing and storing
    the missing trials first (:func:`mbmf.sweep.run_sweep`, with a progress bar).

    The trials are those of the result set ``version`` (default: this package's version)
    at ``preset`` (the settings that version gave it, :func:`mbmf.config.preset_settings`),
    with ``settings`` (other :class:`~mbmf.config.Config` fields) on top. Only the current
    version's trials are computed; those of another version (a released set, e.g. 0.1.0)
    are read, and a missing one raises :class:`mbmf.sweep.OtherVersionError`.

    Returns:
        A frame of :func:`mbmf.results.results_frame`: one row per trial and execution.
    """
    store = result_store(version, store)
    try:
        settings = {**preset_settings(preset, store.version), **settings}
    except ConfigError as err:
        raise ParameterError(str(err)) from err
    configs = configs_of(task, labels, trials=trials, seed=seed, iterations=iterations, **settings)
    return results_frame(run_sweep(configs, store, jobs=jobs, progress=progress))


def result_store(version: str | None = None, store: ResultStore | None = None) -> ResultStore:
    """The store of result set ``version`` (default: this package's version) in the folder of
    ``store`` (default: :func:`mbmf.paths.results_dir`)."""
    import mbmf

    version = mbmf.__version__ if version is None else version
    if store is None:
        return ResultStore(version=version)
    return store if store.version == version else ResultStore(store.root, version=version)


def shown_set(version: str, preset: str = "paper") -> str:
    """One line naming the result set a notebook shows, e.g. ``"result set: mbmf 0.1.0,
    paper preset (the newest complete paper set; this is mbmf 0.2.0)"``."""
    import mbmf

    if version == mbmf.__version__:
        return f"result set: mbmf {version}, {preset} preset (this version)"
    return (
        f"result set: mbmf {version}, {preset} preset (stored, read only; "
        f"this is mbmf {mbmf.__version__}: `mbmf status` shows its paper set's progress)"
    )


def describe(frame: pd.DataFrame) -> str:
    """One deterministic line on what a results frame holds, e.g.
    ``"point-mass, 25 iterations: 4 configurations x 5 trials (seeds 0-4)"``."""
    if frame.empty:
        return "no results"
    tasks = ", ".join(sorted(frame["task"].unique()))
    its = sorted(frame["iterations"].unique())
    per = frame.groupby("label")["seed"].nunique()
    seeds = sorted(frame["seed"].unique())
    span = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"
    n = f"{per.iloc[0]}" if per.nunique() == 1 else f"{per.min()} to {per.max()}"
    trials = "trial" if n == "1" else "trials"
    its_text = ", ".join(str(i) for i in its)
    return f"{tasks}, {its_text} iterations: {len(per)} configurations x {n} {trials} ({span})"


def final_costs(frame: pd.DataFrame) -> pd.DataFrame:
    """Mean and standard deviation (``ddof=1``) over trials of the final best cost, and the
    number of trials, per configuration (rounded to 2 decimals; index: the label)."""
    table = summary_table(frame)[["label", "mean", "std", "n"]].set_index("label")
    return table.round(2)


def figure_name(figure: str, params: dict) -> str:
    """``figure`` (e.g. ``"fig3"``) when ``params`` hold the paper's settings of it
    (:data:`mbmf.paper.FIGURES`, with the paper's number of trials unless it names its own), else
    ``figure`` followed by the settings that differ (``"fig3-F10"``, ``"fig1-trials1"``), so
    a run with other settings keeps the paper's figure."""
    paper = {"trials": PAPER_TRIALS, **FIGURES[figure]}
    parts = []
    for name, value in params.items():
        if name in paper and value != paper[name]:
            text = "_".join(map(str, value)) if isinstance(value, tuple) else str(value)
            parts.append(f"{name}{text}")
    return "-".join([figure, *parts])
