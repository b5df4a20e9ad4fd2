"""What the paper says: its configurations, numbers, figures and reference policies.

* :data:`PAPER`, :func:`paper_configs`, :func:`reference_configs`: the 30-trial sets of
  Tables 1 and 2 (Section 6.1), and random search, their reference row.
* :data:`PAPER_TABLES`: the paper's Tables 1 and 2; :data:`FIGURE_LABELS`: the
  configurations of its learning-curve figures; :data:`FIGURES`: the settings of each
  figure's notebook and the result set it shows (:data:`SHOWN_VERSION`).
* :func:`optimal_policy`: the "optimal trajectory computed using the actual system dynamics"
  of Fig. 2, a large policy search on the true simulator, stored with the results.

The order of the methods (MF, MB, MB+MF by K, MBMF by F, then random search) is
:attr:`mbmf.config.Method.sort_key`: :class:`~mbmf.config.Config` names its method by it.
"""

from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass

import numpy as np

from mbmf.config import Config, ConfigError
from mbmf.results import CorruptResultError, ResultStore, canonical_json
from mbmf.sweep import check_computable

__all__ = [
    "FIGURES",
    "FIGURE_LABELS",
    "HEADLINE_F",
    "OPTIMAL_BUDGET",
    "PAPER",
    "PAPER_TABLES",
    "PAPER_TRIALS",
    "SHOWN_VERSION",
    "OptimalPolicy",
    "PaperSet",
    "PaperTable",
    "beyond_configs",
    "check_optimal_doc",
    "optimal_policy",
    "paper_configs",
    "reference_configs",
    "sweep_labels",
]

log = logging.getLogger(__name__)


# ------------------------------------------------------------------ configurations
@dataclass(frozen=True)
class PaperSet:
    """The configurations of one task in the paper (Section 6.1, Tables 1 and 2)."""

    iterations: int
    K: tuple[int, ...]
    """MB+MF switch points."""
    F: tuple[int, ...]
    """MBMF model-refit periods."""


PAPER: dict[str, PaperSet] = {
    "point-mass": PaperSet(iterations=25, K=(5, 10, 15, 20), F=(1, 5, 10)),
    "arm-push": PaperSet(iterations=20, K=(5, 10, 15), F=(1, 5, 10)),
}
"""The paper's configurations per task."""
PAPER_TRIALS = 30
"""Trials per configuration in the paper."""
OPTIMAL_BUDGET = 6000
"""Rollouts of the search on the true system behind :func:`optimal_policy`."""


def paper_configs(
    task: str, trials: int = PAPER_TRIALS, *, seed_start: int = 0, **settings
) -> list[Config]:
    """The paper's configurations of ``task``, ``trials`` seeds each.

    Point mass (25 iterations): MF, MB, MB+MF K=5/10/15/20, MBMF F=1/5/10. Arm
    (20 iterations): MF, MB, MB+MF K=5/10/15, MBMF F=1/5/10. Every other setting is
    :class:`Config`'s default (the paper-scale settings) unless given in ``settings``.

    Returns:
        Configurations grouped by method (in the order above), seeds
        ``seed_start .. seed_start + trials - 1`` within each.
    """
    if task not in PAPER:
        raise ConfigError(f"task must be one of {', '.join(PAPER)} for the paper set; got {task!r}")
    if trials < 1:
        raise ConfigError(f"trials must be at least 1; got {trials}")
    spec = PAPER[task]
    settings = {"iterations": spec.iterations, **settings}
    methods = [("mf", {}), ("mb", {})]
    methods += [("mb+mf", {"K": k}) for k in spec.K]
    methods += [("mbmf", {"F": f}) for f in spec.F]
    return [
        Config(task=task, method=m, seed=seed, **extra, **settings)
        for m, extra in methods
        for seed in range(seed_start, seed_start + trials)
    ]


def reference_configs(
    task: str, trials: int = PAPER_TRIALS, *, seed_start: int = 0, **settings
) -> list[Config]:
    """Random search on ``task`` with the paper's iteration count, ``trials`` seeds: the
    reference row of Tables 1-2 (the best of as many executions of ``theta ~ N(0, I)`` as
    the methods get; a trial shares its initial policies with the methods of its seed)."""
    if task not in PAPER:
        raise ConfigError(f"task must be one of {', '.join(PAPER)} for the paper set; got {task!r}")
    if trials < 1:
        raise ConfigError(f"trials must be at least 1; got {trials}")
    settings = {"iterations": PAPER[task].iterations, **settings}
    return [
        Config(task=task, method="random", seed=seed, **settings)
        for seed in range(seed_start, seed_start + trials)
    ]


HEADLINE_F: dict[str, int] = {"point-mass": 10, "arm-push": 1}
"""MBMF's period of the paper's headline figure per task (Fig. 1: F=10 on the point mass;
Fig. 3: F=1 on the arm)."""


def beyond_configs(
    task: str, trials: int = PAPER_TRIALS, *, seed_start: int = 0, **settings
) -> list[Config]:
    """The two options of MBMF beyond the paper (issue 15, ``notebooks/beyond.ipynb``) on
    ``task``, ``trials`` seeds each, the paper's iterations: MBMF with the automatic refit
    rule (``refit="auto"``, label ``MBMF (F=auto)``; its threshold is ``Config.refit_z``'s
    default unless given in ``settings``) and MBMF at the task's headline period
    (:data:`HEADLINE_F`) with the full cost distribution as the prior
    (``prior="distribution"``). Their paper-method references are :func:`paper_configs`'
    rows (MB, MBMF at F = 1, 5, 10).
    """
    if task not in PAPER:
        raise ConfigError(f"task must be one of {', '.join(PAPER)} for the paper set; got {task!r}")
    if trials < 1:
        raise ConfigError(f"trials must be at least 1; got {trials}")
    settings = {"iterations": PAPER[task].iterations, **settings}
    z = {"refit_z": settings.pop("refit_z")} if "refit_z" in settings else {}
    variants = [
        {"refit": "auto", **z},
        {"F": HEADLINE_F[task], "prior": "distribution"},
    ]
    return [
        Config(task=task, method="mbmf", seed=seed, **v, **settings)
        for v in variants
        for seed in range(seed_start, seed_start + trials)
    ]


# ------------------------------------------------------------------ tables and figures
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


SHOWN_VERSION = "0.3.1"
"""The result set the committed notebooks show: the newest complete paper set. A new
version's paper set is computed in blocks of seeds and committed as it goes (``mbmf status``
shows its progress) while the notebooks show the previous one; once all 30 trials of every
configuration are stored this becomes the new version and the notebooks are re-executed on
it. Until then no notebook computes a paper trial. 0.2.0's, 0.3.0's and 0.3.1's sets were
completed in this way (the 0.1.0, 0.2.0 and 0.3.0 sets stay stored and readable:
``-p version '0.2.0'``)."""

_V = {"version": SHOWN_VERSION, "preset": "paper"}

FIGURES: dict[str, dict] = {
    "fig1": {**_V, "task": "point-mass", "iterations": 25, "F": 10, "K": 5, "seed": 0},
    "fig2": {**_V, "iterations": 25, "F": 10, "seed": 0, "budget": 6000},
    "fig3": {**_V, "task": "arm-push", "iterations": 20, "F": 1, "K": 15, "seed": 0},
    "fig4": {**_V, "iterations": 20, "F": 1, "trial": 0, "n_frames": 6},
    "fig5": {**_V, "task": "point-mass", "iterations": 25, "Ks": (5, 10, 15, 20), "seed": 0},
    "fig6": {**_V, "task": "point-mass", "iterations": 25, "Fs": (1, 5, 10), "seed": 0},
    "fig7": {**_V, "task": "arm-push", "iterations": 20, "Ks": (5, 10, 15), "seed": 0},
    "fig8": {**_V, "task": "arm-push", "iterations": 20, "Fs": (1, 5, 10), "seed": 0},
    "table1": {**_V, "task": "point-mass", "iterations": 25, "seed": 0},
    "table2": {**_V, "task": "arm-push", "iterations": 20, "seed": 0},
    "presets": {"version": "0.1.0", "compare": "fast", "seed": 0},
    "beyond": {"version": "0.3.0", "preset": "paper", "seed": 0, "refit_z": 5},
    "bias": {
        "version": "0.3.0",
        "preset": "paper",
        "tasks": ("point-mass", "arm-push"),
        "seed": 100,
        "trials": 20,
    },
}
"""The paper's settings of each figure, and the result set (``version``) it shows. The
number of trials is the paper's 30 (:data:`PAPER_TRIALS`) unless named: a
study of ours that is not the paper's, such as ``bias`` on the design seeds, names its own,
which ``mbmf reproduce`` uses instead. ``presets`` shows version 0.1.0's set (the fast
preset against the paper's settings), not recomputed later. ``bias`` shows the model-bias
study at 0.3.0 on its twenty design seeds (100-119, :data:`mbmf.bias.BIAS_TRIALS`; the
README, "Result sets"); it names 0.3.0 so that a later version's shown set does not make it
a computation. ``beyond`` (MBMF with F=auto and with the distribution prior, against the
paper's MBMF and MB on the 30 paper seeds) likewise shows 0.3.0's trials, all stored; at
0.3.1 its 120 trials are computed anew, in blocks of seeds committed as they finish
(``scripts/sweep_by_seed.py --set beyond``; 0.3.0's took 2.26 core-hours by their
``compute_seconds``); once all are stored this can name :data:`SHOWN_VERSION` again."""


# ------------------------------------------------------------------ the optimal policy
@dataclass(frozen=True)
class OptimalPolicy:
    """The best policy found by a large search on the true system (Fig. 2's reference)."""

    task: str
    budget: int
    seed: int
    theta: np.ndarray
    """``(d,)`` policy parameters."""
    cost: float
    """``J(theta)`` on the true system (a rollout with ``seed``)."""
    version: str


def check_optimal_doc(doc, task: str, path) -> None:
    """Check a stored optimal policy (``results/optimal/*.json``, :func:`optimal_policy`):
    an object with ``kind``, ``task``, integer ``budget`` and ``seed``, string ``version``
    and ``key``, ``theta`` a list of the task's number of finite parameters and a finite
    ``cost``. Raises :class:`mbmf.results.CorruptResultError` naming the file and the
    first problem, as for a trial file."""
    from mbmf.task import make_task

    def bad(reason: str):
        raise CorruptResultError(path, reason)

    if not isinstance(doc, dict):
        bad(f"the document is a {type(doc).__name__}, not an object")
    for name in ("kind", "task", "budget", "seed", "version", "key", "theta", "cost"):
        if name not in doc:
            bad(f"the document has no {name!r}")
    if doc["kind"] != "optimal-policy" or doc["task"] != task:
        bad(f"it is not the optimal policy of {task} (kind {doc['kind']!r}, task {doc['task']!r})")
    for name in ("budget", "seed"):
        if isinstance(doc[name], bool) or not isinstance(doc[name], int):
            bad(f"{name} must be an integer, got {doc[name]!r}")
    for name in ("version", "key"):
        if not isinstance(doc[name], str):
            bad(f"{name} must be a string, got {doc[name]!r}")
    n = make_task(task).n_params
    theta, cost = doc["theta"], doc["cost"]
    if not isinstance(theta, list) or len(theta) != n:
        bad(f"theta must be a list of {n} numbers, got {theta!r}")
    for i, x in enumerate(theta):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            bad(f"theta[{i}] must be a finite number, got {x!r}")
    if isinstance(cost, bool) or not isinstance(cost, (int, float)) or not math.isfinite(cost):
        bad(f"cost must be a finite number, got {cost!r}")


def optimal_policy(
    task: str,
    budget: int = OPTIMAL_BUDGET,
    seed: int = 0,
    store: ResultStore | None = None,
    *,
    verbose: bool = False,
) -> OptimalPolicy:
    """Search the policy of ``task`` on the true simulator (:func:`mbmf.envs.search.search`)
    with ``budget`` rollouts, or load it from the store if it was computed before.

    Stored as ``optimal/<task>-<key[:12]>.json`` in the results folder, keyed by task,
    budget, seed and package version.
    """
    from mbmf.envs.search import search

    store = ResultStore() if store is None else store
    ident = {"task": task, "budget": int(budget), "seed": int(seed), "version": store.version}
    key = hashlib.sha256(canonical_json(ident).encode()).hexdigest()
    relpath = f"optimal/{task}-{key[:12]}.json"
    try:
        doc = store.read_json(relpath, strict=True)
        if doc is not None:
            check_optimal_doc(doc, task, store.root / relpath)
            if doc["key"] != key:
                raise CorruptResultError(
                    store.root / relpath, "its key is not the one its file name stands for"
                )
    except CorruptResultError as err:
        import mbmf

        if store.version != mbmf.__version__:
            raise  # another version's: read only, never recomputed
        aside = store.set_aside(err.path)
        log.warning("%s; it is recomputed (the file is kept as %s)", err, aside.name)
        doc = None
    if doc is None:
        check_computable(store, 1)
        store.check_writable()
        theta, cost = search(task, budget, seed, verbose=verbose)
        doc = {
            "kind": "optimal-policy",
            **ident,
            "key": key,
            "theta": [float(x) for x in theta],
            "cost": float(cost),
        }
        store.write_json(relpath, doc)
    return OptimalPolicy(
        task=task,
        budget=int(budget),
        seed=int(seed),
        theta=np.asarray(doc["theta"], dtype=float),
        cost=float(doc["cost"]),
        version=doc["version"],
    )
