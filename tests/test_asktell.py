"""Ask/tell (mbmf.asktell, issue 31): the loop driven from outside gives run_trial's trial,
survives restarts, and refuses bad input without losing what was told."""

from __future__ import annotations

import dataclasses
import hashlib
import pickle

import numpy as np
import pytest

from mbmf.asktell import AskTell, AskTellError
from mbmf.config import Config
from mbmf.loop import run_trial
from mbmf.results import comparable
from mbmf.task import make_task, rollout
from tests.conftest import TINY

METHODS = [("mf", {}), ("mb", {}), ("mb+mf", {"K": 1}), ("mbmf", {"F": 2}), ("random", {})]
SETTINGS = dict(TINY, iterations=3, polish=20)


def _execute(task, theta):
    """The 'real system': the simulator, run by hand (states s_0 .. s_T, actions)."""
    ro = rollout(task, theta, seed=0)
    return ro.states, ro.actions


def _drive(study, task, stop=None):
    """Ask, execute, tell until done (or until ``stop`` executions are told)."""
    told = 0
    while not study.done and (stop is None or told < stop):
        theta = study.ask()
        study.tell(theta, *_execute(task, theta))
        told += 1
    return study


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize(("method", "extra"), METHODS, ids=[m for m, _ in METHODS])
def test_ask_tell_is_run_trial(tmp_path, method, extra):
    task = make_task("point-mass")
    cfg = Config(task="point-mass", method=method, seed=0, **SETTINGS, **extra)
    study = _drive(AskTell(tmp_path / "s.pkl", "point-mass", method, **SETTINGS, **extra), task)
    assert study.config == cfg
    assert comparable(study.result) == comparable(run_trial(cfg))
    with pytest.raises(AskTellError, match="the trial is complete"):
        study.ask()


def test_a_task_without_environment_and_restarts_between_ask_and_tell(tmp_path):
    """The study over a restart after a tell and after an ask (the script or the machine
    crashed): the same trial; ask() after the restart returns the policy asked before."""
    task = make_task("arm-push")
    spec = dataclasses.replace(task.without_env(), name="arm-by-hand")  # a new task name
    with pytest.raises(ValueError, match="has no environment"):
        rollout(spec, task.sample_theta(np.random.default_rng(0), 1)[0])
    kw = dict(SETTINGS, F=1, seed=4)
    path = tmp_path / "arm.pkl"
    study = _drive(AskTell(path, spec, "mbmf", **kw), task, stop=3)  # the initial policies
    asked = study.ask()
    del study  # a crash between ask and tell
    study = AskTell(path, spec, "mbmf", **kw)
    assert np.array_equal(study.ask(), asked)
    study.tell(asked, *_execute(task, asked))
    del study  # a crash between tell and the next ask
    study = _drive(AskTell(path, spec, "mbmf", **kw), task)
    cfg = Config(task="arm-by-hand", method="mbmf", **kw)
    assert comparable(study.result) == comparable(run_trial(cfg, task=task))
    assert comparable(AskTell(path, spec, "mbmf", **kw).result) == comparable(study.result)


def test_bad_input_is_refused_and_nothing_told_is_lost(tmp_path):
    task = make_task("point-mass")
    path = tmp_path / "s.pkl"
    study = AskTell(path, "point-mass", "mbmf", **SETTINGS, F=2)
    with pytest.raises(AskTellError, match="without a pending ask"):
        study.tell(np.zeros(task.n_params), *_execute(task, np.zeros(task.n_params)))
    theta = study.ask()
    states, actions = _execute(task, theta)
    study.tell(theta, states, actions)
    before = _sha(path)
    with pytest.raises(AskTellError, match="without a pending ask"):  # told twice
        study.tell(theta, states, actions)
    theta = study.ask()
    assert np.array_equal(study.ask(), theta)  # asked twice: the same policy
    cases = [
        ((theta + 1e-3, states, actions), {}, "a policy that was not asked"),
        ((theta, states[:-1], actions), {}, r"states must have shape \(T \+ 1, n\) = \(51, 4\)"),
        ((theta, states, actions[:, :1]), {}, r"actions must have shape \(T, m\) = \(50, 2\)"),
        ((theta, states, None), {}, "actions must have shape"),
        ((theta,), {"cost": 3.0}, "learns a dynamics model from the states"),
        ((theta,), {}, "needs the states and actions, or the cost"),
        ((theta, states, actions), {"cost": 1.0}, "disagrees with the states' cost"),
        ((theta, states, actions), {"n_steps": 0}, r"n_steps must be in 1 \.\. 50"),
    ]
    for args, kw, message in cases:
        with pytest.raises(AskTellError, match=message):
            study.tell(*args, **kw)
        assert _sha(path) == before and len(study.result.records) == 1
    # A non-finite measurement is a failed execution: recorded, penalised, the loop goes on.
    bad = states.copy()
    bad[7:] = np.nan
    record = study.tell(theta, bad, actions)
    assert record.diverged and np.isnan(record.cost) and record.n_transitions == 50 + 6
    assert _sha(path) != before
    _drive(study, task)
    assert study.done and np.isfinite(study.result.final_cost)


def test_a_study_file_of_another_configuration_or_not_a_study_is_named(tmp_path, caplog):
    task = make_task("point-mass")
    path = tmp_path / "s.pkl"
    _drive(AskTell(path, "point-mass", "mf", **SETTINGS), task, stop=2)
    data = path.read_bytes()
    for other, message in [
        (dict(method="mbmf"), "another configuration: method='mf' \\(asked 'mbmf'\\)"),
        (dict(method="mf", seed=3), "seed=0 \\(asked 3\\)"),
    ]:
        with pytest.raises(AskTellError, match=message):
            AskTell(path, "point-mass", **SETTINGS, **other)
    with pytest.raises(AskTellError, match="another configuration: task='point-mass'"):
        AskTell(path, "arm-push", "mf", **SETTINGS)
    assert path.read_bytes() == data
    junk = tmp_path / "junk.pkl"
    junk.write_bytes(b"not a pickle")
    with pytest.raises(AskTellError, match="junk.pkl is not an mbmf ask/tell study"):
        AskTell(junk, "point-mass", "mf")
    junk.write_bytes(pickle.dumps({"format": 99}))
    with pytest.raises(AskTellError, match="is not an mbmf ask/tell study"):
        AskTell(junk, "point-mass", "mf")


def test_methods_without_a_model_take_the_measured_cost(tmp_path):
    """MF and random search need only the cost; an infinite cost is a failed execution."""
    task = make_task("point-mass")
    study = AskTell(tmp_path / "mf.pkl", "point-mass", "mf", **SETTINGS)
    theta = study.ask()
    record = study.tell(theta, cost=float("inf"))
    assert record.diverged and np.isnan(record.cost)
    while not study.done:
        theta = study.ask()
        study.tell(theta, cost=rollout(task, theta, seed=0).cost)
    assert np.isfinite(study.result.final_cost)
