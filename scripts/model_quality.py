"""Model-quality benchmark of the dynamics models f_L (SPEC, "Reproduction protocol").

For design seeds (100-129 only; the paper's reporting seeds 0-29 are refused) it

* runs policies ``theta ~ N(0, I)`` on the real system and trains every model on the first
  ``n`` rollouts, ``n`` in ``--sizes``;
* measures the one-step error on held-out transitions (other random rollouts from another
  seed stream, plus rollouts of hand-made policies), split into free motion and contact,
  where contact is read from the MuJoCo simulation itself at every physics sub-step of the
  control step (:func:`contact_rollout`);
* compares the model-based cost ``J_L`` (20 particles, common random numbers) with the true
  cost ``J`` on a fixed policy set per task that includes policies that stick at an obstacle.

Models are spec strings (:func:`parse_spec`): ``no-change`` and ``linear`` (baselines, as
:class:`~mbmf.models.base.DynamicsModel` objects so that ``J_L`` is computed for them too),
and GP specs built through ``GPDynamics.from_config(Config(task=..., **fields))`` so that
every Config field works once merged, e.g. ``sparse100`` (gp_inducing=100), ``exact``
(gp_inducing=0, gp_max_points=1000), ``exact250`` (exact on a farthest-point subset of 250),
``sparse100-linear`` (gp_mean="linear"), ``sparse100-best`` (gp_refit="best"),
``sparse100-gpy`` (gp_fit="gpy"; the default here is "numpy"), ``-r0`` (gp_restarts=0),
``-p500`` (gp_max_points=500). A spec whose field the installed code does not honour is
skipped with a message.

Results merge into ``--json`` (keyed by task, model, size, seed), so the benchmark can be run
in pieces (one task or one model per command); ``--md`` is rendered from the whole JSON.

    python scripts/model_quality.py --tasks point-mass --models sparse100 linear no-change
    python scripts/model_quality.py --quick
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import logging
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy.stats import spearmanr
from threadpoolctl import threadpool_limits

from mbmf._progress import progress_bar
from mbmf.config import Config
from mbmf.model_cost import ModelCost, draw_common_noise
from mbmf.models.base import FitInfo
from mbmf.task import Task, make_task, rollout
from mbmf.types import Transitions

log = logging.getLogger("model_quality")

ROOT = Path(__file__).resolve().parents[1]
DESIGN_SEEDS = range(100, 130)
"""The only seeds this benchmark accepts (SPEC: 0-29 are for reporting, never choosing)."""
N_PARTICLES = 20
N_TEST_ROLLOUTS = 20
"""Held-out random rollouts per design seed (besides the hand-made policies)."""
N_RANDOM_POLICIES = 30
POLICY_SET_SEED = 2017
"""Seed of the fixed random policy set of the J_L comparison (the same for every design
seed; not a trial seed)."""
STICK_MIN_COST = 75.0
"""A point-mass policy counts as sticking at obstacle 0 if its true cost exceeds this and it
ends in contact with obstacle 0 (the straight controller stuck there costs 77.2)."""
# Streams derived from the design seed: training rollouts use default_rng(seed) itself.
_TEST_STREAM, _NOISE_STREAM, _FIT_STREAM = 1, 2, 3

# ----------------------------------------------------------------------------- models


class NoChange:
    """Baseline ``s_{k+1} = s_k``; variance the mean squared state change of the training
    data (its residual variance), per dimension."""

    name = "no-change"

    def __init__(self) -> None:
        self.var: np.ndarray | None = None

    def fit(self, data: Transitions, rng: np.random.Generator) -> FitInfo:
        dY = data.next_states - data.states
        self.var = np.maximum(np.mean(dY**2, axis=0), 1e-12)
        return FitInfo(n_points=len(data), log_likelihood=float("nan"))

    def predict(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        states = np.asarray(states, float)
        return states.copy(), np.broadcast_to(self.var, states.shape).copy()


class LinearLSQ:
    """Baseline: least squares of the state change on ``(s, a, 1)``; variance the residual
    variance per dimension."""

    name = "linear"

    def __init__(self) -> None:
        self.coef: np.ndarray | None = None
        self.var: np.ndarray | None = None

    @staticmethod
    def _design(states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        ones = np.ones((states.shape[0], 1))
        return np.concatenate([states, actions, ones], axis=1)

    def fit(self, data: Transitions, rng: np.random.Generator) -> FitInfo:
        X = self._design(data.states, data.actions)
        dY = data.next_states - data.states
        self.coef, *_ = np.linalg.lstsq(X, dY, rcond=None)
        resid = dY - X @ self.coef
        dof = max(len(data) - X.shape[1], 1)
        self.var = np.maximum((resid**2).sum(0) / dof, 1e-12)
        return FitInfo(n_points=len(data), log_likelihood=float("nan"))

    def predict(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        states = np.asarray(states, float)
        mean = states + self._design(states, np.asarray(actions, float)) @ self.coef
        return mean, np.broadcast_to(self.var, states.shape).copy()


BASELINES = {"no-change": NoChange, "linear": LinearLSQ}


@dataclass(frozen=True)
class ModelSpec:
    """A parsed model spec: a baseline, or GP Config fields."""

    name: str
    baseline: str | None = None
    fields: tuple[tuple[str, object], ...] = ()


class SpecError(ValueError):
    """A model spec cannot be parsed."""


def parse_spec(spec: str) -> ModelSpec:
    """``"no-change"``, ``"linear"`` or ``<gp>[-<modifier>...]`` with ``<gp>`` one of
    ``sparseM`` (gp_inducing=M), ``exact`` (gp_inducing=0, gp_max_points=1000), ``exactN``
    (gp_inducing=0, gp_max_points=N), ``gp`` (the Config defaults) and modifiers ``linear``
    (gp_mean), ``zero``, ``best`` / ``warm`` (gp_refit), ``gpy`` / ``numpy`` (gp_fit), ``rN``
    (gp_restarts), ``pN`` (gp_max_points). GP specs fit with gp_fit="numpy" unless told."""
    if spec in BASELINES:
        return ModelSpec(spec, baseline=spec)
    head, *mods = spec.split("-")
    f: dict[str, object] = {"gp_fit": "numpy"}
    if head.startswith("sparse") and head[6:].isdigit():
        f["gp_inducing"] = int(head[6:])
    elif head == "exact":
        f.update(gp_inducing=0, gp_max_points=1000)
    elif head.startswith("exact") and head[5:].isdigit():
        f.update(gp_inducing=0, gp_max_points=int(head[5:]))
    elif head != "gp":
        raise SpecError(f"unknown model spec {spec!r} (start: sparseM, exact, exactN, gp)")
    for m in mods:
        if m in ("linear", "zero"):
            f["gp_mean"] = m
        elif m in ("best", "warm"):
            f["gp_refit"] = m
        elif m in ("gpy", "numpy"):
            f["gp_fit"] = m
        elif m[:1] == "r" and m[1:].isdigit():
            f["gp_restarts"] = int(m[1:])
        elif m[:1] == "p" and m[1:].isdigit():
            f["gp_max_points"] = int(m[1:])
        else:
            raise SpecError(f"unknown modifier {m!r} in model spec {spec!r}")
    return ModelSpec(spec, fields=tuple(sorted(f.items())))


def _model_state(model) -> str:
    return repr(sorted((k, repr(v)) for k, v in vars(model).items()))


def unsupported_reason(spec: ModelSpec, task: str) -> str | None:
    """Why the installed code cannot build ``spec`` (None if it can): a field missing from
    :class:`Config` or rejected by it, or one that ``GPDynamics.from_config`` builds the same model
    for as with the field's default (not wired in yet)."""
    if spec.baseline:
        return None
    from mbmf.models import GPDynamics

    known = {f.name: f.default for f in dataclasses.fields(Config)}
    for name, _value in spec.fields:
        if name not in known:
            return f"Config has no field {name!r} (not merged in this checkout)"
    try:
        cfg = Config(task=task, **dict(spec.fields))
    except ValueError as err:
        return f"Config rejects it: {err}"
    for name, value in spec.fields:
        if value == known[name] or name == "gp_fit" and cfg.gp_inducing == 0:
            continue  # default, or a fit backend that exact GPs do not use
        base = cfg.replace(**{name: known[name]})
        if _model_state(GPDynamics.from_config(cfg)) == _model_state(GPDynamics.from_config(base)):
            return (
                f"Config has {name}={value!r} but GPDynamics.from_config builds the same "
                "model as with its default (the field is not wired in yet)"
            )
    return None


def build_model(spec: ModelSpec, task: str):
    if spec.baseline:
        return BASELINES[spec.baseline]()
    from mbmf.models import GPDynamics

    return GPDynamics.from_config(Config(task=task, **dict(spec.fields)))


# ------------------------------------------------------------------- contact labels


def contact_geoms(task_name: str, model: mujoco.MjModel) -> tuple[set[int], set[int] | None]:
    """The pairs that count as contact: ``(A, B)`` geom ids, a contact counting if one geom
    is in A and the other in B (B None: anything). Point mass: the mass against a cylinder or
    a wall. Arm push: the box against anything but the table (the arm included)."""
    names = [model.geom(i).name for i in range(model.ngeom)]
    ids = {n: i for i, n in enumerate(names)}
    if task_name == "point-mass":
        others = {i for n, i in ids.items() if n.startswith(("obstacle", "wall"))}
        return {ids["mass"]}, others
    if task_name == "arm-push":
        return {ids["box"]}, {i for n, i in ids.items() if n not in ("box", "table")}
    return set(range(model.ngeom)), None


@dataclass(frozen=True)
class LabelledRollout:
    """A rollout re-run step by step with the contacts of every control step."""

    states: np.ndarray
    actions: np.ndarray
    contact: np.ndarray
    """``(T,)`` bool: a counted contact at some physics sub-step of control step k."""
    geoms: list[frozenset[str]]
    """Names of the geoms touched by the tracked body in each control step."""
    cost: float

    def transitions(self) -> Transitions:
        return Transitions(self.states[:-1], self.actions, self.states[1:])


def contact_rollout(task: Task, theta: np.ndarray, seed: int = 0) -> LabelledRollout:
    """Run ``theta`` on the real system as :func:`mbmf.task.rollout` does, one MuJoCo step at
    a time, recording the counted contacts (:func:`contact_geoms`) of each sub-step.

    ``mj_step`` detects the contacts of the state it starts from, so the ``frame_skip``
    sub-steps of control step k see the states from ``s_k`` up to the last one before
    ``s_{k+1}``. The visited states are checked against :func:`mbmf.task.rollout`.
    """
    theta = np.asarray(theta, float)
    env = task.make_env(**task.env_kwargs)
    try:
        raw = env.unwrapped
        model, data = raw.model, raw.data
        A, B = contact_geoms(task.name, model)
        obs, _ = env.reset(seed=seed)
        T = task.horizon
        states = np.empty((T + 1, task.state_dim))
        actions = np.empty((T, task.action_dim))
        contact = np.zeros(T, bool)
        geoms: list[frozenset[str]] = []
        states[0] = obs
        for k in range(T):
            a = task.policy(theta, states[k])
            actions[k] = a
            a32 = np.asarray(a.astype(env.action_space.dtype), np.float64)
            data.ctrl[:] = np.clip(a32, -1.0, 1.0)
            touched: set[str] = set()
            for _ in range(raw.frame_skip):
                mujoco.mj_step(model, data)
                for c in data.contact[: data.ncon]:
                    g1, g2 = int(c.geom1), int(c.geom2)
                    for x, y in ((g1, g2), (g2, g1)):
                        if x in A and (B is None or y in B):
                            touched.add(model.geom(y).name)
            contact[k] = bool(touched)
            geoms.append(frozenset(touched))
            states[k + 1] = raw._get_obs()
    finally:
        env.close()
    ref = rollout(task, theta, seed=seed)
    if not np.allclose(ref.states, states, rtol=0, atol=1e-12):
        raise RuntimeError(f"{task.name}: stepwise re-run disagrees with mbmf.task.rollout")
    return LabelledRollout(states, actions, contact, geoms, float(ref.cost))


# ------------------------------------------------------------------------- metrics


def nrmse(pred: np.ndarray, true: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Per-dimension RMSE of ``pred - true`` (``(N, n)``) divided by ``scale`` (``(n,)``)."""
    pred, true = np.asarray(pred, float), np.asarray(true, float)
    if pred.shape[0] == 0:
        return np.full(pred.shape[1], np.nan)
    return np.sqrt(np.mean((pred - true) ** 2, axis=0)) / np.asarray(scale, float)


def gaussian_loglik(mean: np.ndarray, var: np.ndarray, y: np.ndarray) -> float:
    """Average over rows of the log density of ``y`` under independent Gaussians (summed
    over dimensions)."""
    mean, var, y = (np.asarray(v, float) for v in (mean, var, y))
    if mean.shape[0] == 0:
        return float("nan")
    lp = -0.5 * (np.log(2 * np.pi * var) + (y - mean) ** 2 / var)
    return float(lp.sum(1).mean())


def one_step_metrics(
    model, test: Transitions, contact: np.ndarray, scale: np.ndarray
) -> dict[str, object]:
    """nRMSE per dimension (and averaged) on all, free and contact transitions, and the
    average predictive log-likelihood; ``scale`` the std of the true state change over the
    whole test set (one denominator for both splits, so they are comparable)."""
    mean, var = model.predict(test.states, test.actions)
    out: dict[str, object] = {}
    for part, mask in (
        ("all", np.ones(len(test), bool)),
        ("free", ~contact),
        ("contact", contact),
    ):
        per_dim = nrmse(mean[mask], test.next_states[mask], scale)
        out[f"nrmse_{part}"] = float(np.mean(per_dim))
        out[f"nrmse_{part}_per_dim"] = per_dim.tolist()
        out[f"loglik_{part}"] = gaussian_loglik(mean[mask], var[mask], test.next_states[mask])
        out[f"n_{part}"] = int(mask.sum())
    return out


def cost_metrics(JL: np.ndarray, J: np.ndarray, groups: dict[str, np.ndarray]) -> dict[str, object]:
    """``J_L`` against ``J``: median absolute and relative error, Spearman rank correlation
    over all policies, and per group (boolean masks) the median signed error and the range of
    ``J_L``."""
    JL, J = np.asarray(JL, float), np.asarray(J, float)
    err = JL - J
    if len(J) > 2 and np.ptp(JL) > 0 and np.ptp(J) > 0:
        rho = spearmanr(JL, J).statistic
    else:
        rho = float("nan")  # undefined for a constant J_L (no-change ignores the policy)
    out: dict[str, object] = {
        "median_abs_err": float(np.median(np.abs(err))),
        "median_rel_err": float(np.median(np.abs(err) / np.abs(J))),
        "spearman": float(rho),
    }
    for g, mask in groups.items():
        mask = np.asarray(mask, bool)
        if mask.any():
            out[f"{g}_median_err"] = float(np.median(err[mask]))
            out[f"{g}_JL_min"] = float(JL[mask].min())
            out[f"{g}_JL_max"] = float(JL[mask].max())
    return out


# ---------------------------------------------------------------------------- data


def hand_policies(task: Task) -> dict[str, np.ndarray]:
    """Hand-made policies: on the point mass diagonal PD controllers that drive straight at
    the goal (and so into obstacle 0) and REFERENCE_THETA; on the arm its reference policy
    and the zero policy (which never touches the box)."""
    if task.name == "point-mass":
        from mbmf.envs.point_mass import REFERENCE_THETA

        out = {}
        for k, c in ((1.0, 0.2), (2.0, 0.5), (3.0, 1.0)):
            out[f"straight-k{k:g}-c{c:g}"] = np.array([k, 0, -c, 0, 0, k, 0, -c], float)
        for k, x in ((2.0, 0.1), (2.0, -0.1)):  # slightly off-centre: friction still holds
            out[f"straight-k{k:g}-x{x:g}"] = np.array([k, x, -0.5, 0, -x, k, 0, -0.5], float)
        out["reference"] = np.asarray(REFERENCE_THETA, float)
        return out
    if task.name == "arm-push":
        from mbmf.envs.arm_push import REFERENCE_THETA

        return {"reference": np.asarray(REFERENCE_THETA, float), "zero": np.zeros(task.n_params)}
    return {}


@dataclass
class PolicySet:
    names: list[str]
    thetas: np.ndarray
    J: np.ndarray
    groups: dict[str, np.ndarray]


def policy_set(task: Task) -> PolicySet:
    """The fixed policy set of the ``J_L`` comparison with its true costs: 30 random
    ``theta ~ N(0, I)`` (seed :data:`POLICY_SET_SEED`) and the hand-made policies; groups
    ``stick`` (verified: high cost, ends against obstacle 0) and ``reference``."""
    rand = task.sample_theta(np.random.default_rng(POLICY_SET_SEED), N_RANDOM_POLICIES)
    hand = hand_policies(task)
    names = [f"random-{i}" for i in range(len(rand))] + list(hand)
    thetas = np.concatenate([rand, np.array(list(hand.values())).reshape(-1, task.n_params)])
    J = np.empty(len(names))
    stick = np.zeros(len(names), bool)
    for i, th in enumerate(thetas):
        r = contact_rollout(task, th)
        J[i] = r.cost
        if task.name == "point-mass" and names[i].startswith("straight"):
            stuck = r.cost > STICK_MIN_COST and "obstacle_0" in r.geoms[-1]
            if not stuck:
                log.warning("%s does not stick at obstacle 0 (J=%.2f)", names[i], r.cost)
            stick[i] = stuck
    groups = {"reference": np.array([n == "reference" for n in names])}
    if stick.any():
        groups["stick"] = stick
    return PolicySet(names, thetas, J, groups)


@dataclass
class SeedData:
    train: list[Transitions]
    test: Transitions
    contact: np.ndarray
    scale: np.ndarray
    test_sources: dict[str, int]


def seed_data(task: Task, seed: int, n_train: int) -> SeedData:
    """Training rollouts ``theta ~ N(0, I)`` from ``default_rng(seed)``; held-out
    transitions of :data:`N_TEST_ROLLOUTS` random rollouts from another stream of the seed
    and of the hand-made policies, each labelled free or contact."""
    if seed not in DESIGN_SEEDS:
        raise ValueError(f"seed {seed}: only design seeds 100-129 may be used")
    thetas = task.sample_theta(np.random.default_rng(seed), n_train)
    train = [rollout(task, th, seed=seed).transitions() for th in thetas]
    ss = np.random.SeedSequence(seed, spawn_key=(_TEST_STREAM,))
    test_thetas = task.sample_theta(np.random.default_rng(ss), N_TEST_ROLLOUTS)
    parts, labels, sources = [], [], {}
    for name, th in [("random", t) for t in test_thetas] + list(hand_policies(task).items()):
        r = contact_rollout(task, th, seed=seed)
        parts.append(r.transitions())
        labels.append(r.contact)
        sources[name] = sources.get(name, 0) + len(r.actions)
    test = Transitions.concatenate(parts)
    contact = np.concatenate(labels)
    scale = np.std(test.next_states - test.states, axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    return SeedData(train, test, contact, scale, sources)


# ---------------------------------------------------------------------------- runner


def evaluate(
    task: Task,
    spec: ModelSpec,
    data: SeedData,
    n: int,
    seed: int,
    pols: PolicySet,
    noise: np.ndarray,
) -> dict[str, object]:
    train = Transitions.concatenate(data.train[:n])
    model = build_model(spec, task.name)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_FIT_STREAM, n)))
    t0 = time.perf_counter()
    info = model.fit(train, rng)
    t_fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    rec = one_step_metrics(model, data.test, data.contact, data.scale)
    t_pred = time.perf_counter() - t0
    t0 = time.perf_counter()
    JL, JL_se = ModelCost(task, model, noise, cache=False).evaluate(pols.thetas)
    t_jl = time.perf_counter() - t0
    rec.update(cost_metrics(JL, pols.J, pols.groups))
    rec.update(
        task=task.name,
        model=spec.name,
        fields=dict(spec.fields),
        size=n,
        seed=seed,
        n_train=len(train),
        n_fit_points=info.n_points,
        fit_log_likelihood=info.log_likelihood,
        JL=JL.tolist(),
        JL_se=JL_se.tolist(),
        t_fit=t_fit,
        t_one_step=t_pred,
        t_JL=t_jl,
    )
    return rec


def run(
    tasks: list[str], sizes: list[int], seeds: list[int], specs: list[ModelSpec]
) -> tuple[list[dict], dict[str, dict], list[str]]:
    records, task_info, skipped = [], {}, []
    usable: dict[str, list[ModelSpec]] = {}
    for name in tasks:
        usable[name] = []
        for s in specs:
            why = unsupported_reason(s, name)
            if why:
                msg = f"skipping {s.name} on {name}: {why}"
                print(msg, file=sys.stderr)
                skipped.append(msg)
            else:
                usable[name].append(s)
    total = sum(len(usable[t]) for t in tasks) * len(sizes) * len(seeds)
    bar = progress_bar(total=total, desc="model quality", unit="fit")
    try:
        for name in tasks:
            task = make_task(name)
            t0 = time.perf_counter()
            pols = policy_set(task)
            task_info[name] = {
                "policies": pols.names,
                "J": pols.J.tolist(),
                "groups": {g: np.flatnonzero(m).tolist() for g, m in pols.groups.items()},
                "t_policy_set": time.perf_counter() - t0,
                "seeds": {},
            }
            for seed in seeds:
                t0 = time.perf_counter()
                data = seed_data(task, seed, max(sizes))
                ss = np.random.SeedSequence(seed, spawn_key=(_NOISE_STREAM,))
                noise = draw_common_noise(
                    np.random.default_rng(ss), task.horizon, N_PARTICLES, task.state_dim
                )
                task_info[name]["seeds"][str(seed)] = {
                    "n_test": len(data.test),
                    "n_contact": int(data.contact.sum()),
                    "test_sources": data.test_sources,
                    "contact_by_source": _contact_by_source(task, data),
                    "scale": data.scale.tolist(),
                    "t_data": time.perf_counter() - t0,
                }
                for n in sizes:
                    for spec in usable[name]:
                        bar.set_postfix_str(f"{name} s={seed} n={n} {spec.name}")
                        records.append(evaluate(task, spec, data, n, seed, pols, noise))
                        bar.update()
    finally:
        bar.close()
    return records, task_info, skipped


def _contact_by_source(task: Task, data: SeedData) -> dict[str, int]:
    out, i = {}, 0
    for name, count in data.test_sources.items():
        out[name] = int(data.contact[i : i + count].sum())
        i += count
    return out


# ---------------------------------------------------------------------------- output


def merge(path: Path, new: dict) -> dict:
    """Merge a run into the JSON at ``path``: records replace those with the same (task,
    model, size, seed); task info is updated per task and seed; the run is appended."""
    old = json.loads(path.read_text()) if path.exists() else {}
    key = lambda r: (r["task"], r["model"], r["size"], r["seed"])  # noqa: E731
    recs = {key(r): r for r in old.get("records", [])}
    recs.update({key(r): r for r in new["records"]})
    tasks = old.get("tasks", {})
    for name, info in new["tasks"].items():
        seeds = {**tasks.get(name, {}).get("seeds", {}), **info["seeds"]}
        tasks[name] = {**info, "seeds": seeds}
    return {
        "description": new["description"],
        "settings": new["settings"],
        "runs": old.get("runs", []) + new["runs"],
        "tasks": tasks,
        "records": sorted(recs.values(), key=key),
    }


def _fmt(vals: list[float], digits: int = 2) -> str:
    vals = [v for v in vals if v is not None and np.isfinite(v)]
    if not vals:
        return "–"
    m = float(np.mean(vals))
    if len(vals) == 1:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {np.std(vals, ddof=1):.{digits}f}"


def render_markdown(doc: dict) -> str:
    lines = ["# Model quality of the dynamics models f_L", ""]
    lines += ["Produced by (each command merges its results into the JSON):", "", "```"]
    lines += [r["command"] for r in doc["runs"]]
    lines += ["```", ""]
    lines += [
        "Cells are mean ± sd over the design seeds listed per row (`seeds`). One-step nRMSE:",
        "RMSE of the predicted next state over held-out transitions, divided by the std of the",
        "true state change over all held-out transitions of that seed, averaged over state",
        "dimensions; free / contact by the MuJoCo contacts during the control step. log-lik:",
        "mean predictive log density per held-out transition (all of them). J_L (20 particles,",
        "common random numbers) against the true J on the fixed policy set: median |J_L - J|,",
        "Spearman rank correlation; stick: median J_L - J (signed) over the policies that stick",
        "at obstacle 0 (true J 77.2; point mass only); ref: J_L - J at the reference policy.",
        "fit: seconds per fit (one BLAS thread, shared 2-core machine under load).",
        "",
    ]
    models = []
    for r in doc["records"]:
        if r["model"] not in models:
            models.append(r["model"])
    for name, info in doc["tasks"].items():
        J = np.asarray(info["J"])
        lines += [f"## {name}", ""]
        sd = info["seeds"]
        nt = [v["n_test"] for v in sd.values()]
        nc = [v["n_contact"] for v in sd.values()]
        lines += [
            f"Held-out transitions per seed: {min(nt)}-{max(nt)}, of them in contact "
            f"{min(nc)}-{max(nc)}. Policy set: {len(J)} policies, true J from "
            f"{J.min():.1f} to {J.max():.1f}"
            + "".join(
                f"; {g}: {', '.join(f'{J[i]:.2f}' for i in idx)}"
                for g, idx in info["groups"].items()
            )
            + ".",
            "",
            "| model | rollouts | seeds | nRMSE free | nRMSE contact | log-lik | "
            "J_L med abs err | Spearman | stick J_L−J | ref J_L−J | fit (s) |",
            "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        recs = [r for r in doc["records"] if r["task"] == name]
        sizes = sorted({r["size"] for r in recs})
        for m in models:
            for n in sizes:
                rs = [r for r in recs if r["model"] == m and r["size"] == n]
                if not rs:
                    continue
                seeds = sorted(r["seed"] for r in rs)
                seed_txt = (
                    f"{seeds[0]}-{seeds[-1]}"
                    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1
                    else ",".join(map(str, seeds))
                )
                g = lambda k, rs=rs: [r.get(k) for r in rs]  # noqa: E731
                lines.append(
                    f"| {m} | {n} | {seed_txt} | {_fmt(g('nrmse_free'), 3)} | "
                    f"{_fmt(g('nrmse_contact'), 3)} | {_fmt(g('loglik_all'), 1)} | "
                    f"{_fmt(g('median_abs_err'), 1)} | {_fmt(g('spearman'), 2)} | "
                    f"{_fmt(g('stick_median_err'), 1)} | {_fmt(g('reference_median_err'), 1)} | "
                    f"{_fmt(g('t_fit'), 1)} |"
                )
        lines.append("")
    if any(r.get("skipped") for r in doc["runs"]):
        lines += ["Skipped model specs:", ""]
        for r in doc["runs"]:
            lines += [f"- {m}" for m in r.get("skipped", [])]
        lines.append("")
    lines += ["Timings per run (s):", ""]
    for r in doc["runs"]:
        lines.append(f"- `{r['command']}`: {r['wall_seconds']:.0f} s wall ({r['date']})")
    lines.append("")
    return "\n".join(lines)


def _git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=["point-mass", "arm-push"])
    p.add_argument("--sizes", nargs="+", type=int, default=[5, 10, 15, 25])
    p.add_argument("--seeds", nargs="+", type=int, default=[100, 101, 102])
    p.add_argument("--models", nargs="+", default=["sparse100", "exact", "linear", "no-change"])
    p.add_argument("--json", type=Path, default=ROOT / "docs" / "model_quality.json")
    p.add_argument("--md", type=Path, default=ROOT / "docs" / "model_quality.md")
    p.add_argument("--quick", action="store_true", help="seed 100, sizes 5 15, point mass only")
    p.add_argument("--fresh", action="store_true", help="overwrite the JSON instead of merging")
    p.add_argument("--blas-threads", type=int, default=1)
    p.add_argument(
        "--merge",
        nargs="+",
        type=Path,
        metavar="PART",
        help="run nothing: merge these JSON files (runs of pieces) into --json and --md",
    )
    a = p.parse_args(argv)
    if a.merge:
        doc = None if a.fresh or not a.json.exists() else json.loads(a.json.read_text())
        for part in a.merge:
            new = json.loads(part.read_text())
            if doc is None:
                doc = new
            else:
                tmp = a.json.with_suffix(".merge.tmp")
                tmp.write_text(json.dumps(doc))
                doc = merge(tmp, new)
                tmp.unlink()
        a.json.write_text(json.dumps(doc, indent=1) + "\n")
        a.md.write_text(render_markdown(doc))
        print(f"merged {len(a.merge)} files into {a.json} and {a.md}")
        return 0
    if a.quick:
        a.tasks, a.sizes, a.seeds = ["point-mass"], [5, 15], [100]
        if a.models == p.get_default("models"):
            a.models = [m for m in a.models if m != "exact"]
    bad = [s for s in a.seeds if s not in DESIGN_SEEDS]
    if bad:
        p.error(f"seeds {bad}: only design seeds 100-129 are allowed (0-29 are for reporting)")
    try:
        specs = [parse_spec(s) for s in a.models]
    except SpecError as err:
        p.error(str(err))
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    args = sys.argv[1:] if argv is None else argv
    command = "python scripts/model_quality.py " + shlex.join(args)
    t0 = time.perf_counter()
    with threadpool_limits(limits=a.blas_threads, user_api="blas"):
        records, tasks, skipped = run(a.tasks, a.sizes, a.seeds, specs)
    wall = time.perf_counter() - t0
    new = {
        "description": "scripts/model_quality.py: one-step error and J_L vs J of dynamics models",
        "settings": {
            "n_particles": N_PARTICLES,
            "n_test_rollouts": N_TEST_ROLLOUTS,
            "n_random_policies": N_RANDOM_POLICIES,
            "policy_set_seed": POLICY_SET_SEED,
            "stick_min_cost": STICK_MIN_COST,
        },
        "runs": [
            {
                "command": command,
                "wall_seconds": wall,
                "date": datetime.datetime.now().isoformat(timespec="seconds"),
                "commit": _git_commit(),
                "python": platform.python_version(),
                "blas_threads": a.blas_threads,
                "skipped": skipped,
                "spec_fields": {s.name: dict(s.fields) for s in specs},
            }
        ],
        "tasks": tasks,
        "records": records,
    }
    doc = new if a.fresh else merge(a.json, new)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(doc, indent=1) + "\n")
    a.md.write_text(render_markdown(doc))
    print(f"wrote {a.json} and {a.md} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
