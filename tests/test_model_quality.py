"""scripts/model_quality.py: contact labels, the baselines and the metrics."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from mbmf.envs.point_mass import (
    POINT_MASS_DAMPING,
    POINT_MASS_DT,
    POINT_MASS_FRAME_SKIP,
    POINT_MASS_MAX_FORCE,
    POINT_MASS_OBSTACLES,
    POINT_MASS_RADIUS,
    POINT_MASS_TIMESTEP,
)
from mbmf.task import make_task, rollout
from mbmf.types import Transitions

ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location(
        "model_quality", ROOT / "scripts" / "model_quality.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules["model_quality"] = mod
    spec.loader.exec_module(mod)
    return mod


mq = _load()
STRAIGHT = np.array([2.0, 0, -0.5, 0, 0, 2.0, 0, -0.5])
"""Diagonal PD controller: drives straight at the goal, into obstacle 0."""


@pytest.fixture(scope="module")
def pm():
    return make_task("point-mass")


def _dist_to_obstacle0(states: np.ndarray) -> np.ndarray:
    return np.linalg.norm(states[:, :2] - POINT_MASS_OBSTACLES[0, :2], axis=1)


# ----------------------------------------------------------------- contact labels


def test_straight_policy_is_labelled_contact_at_the_hit_and_free_before(pm):
    r = mq.contact_rollout(pm, STRAIGHT)
    np.testing.assert_array_equal(r.states, rollout(pm, STRAIGHT).states)
    touch = POINT_MASS_OBSTACLES[0, 2] + POINT_MASS_RADIUS
    d = _dist_to_obstacle0(r.states)
    hit = int(np.argmax(r.contact))
    assert r.contact[hit] and hit >= 1
    assert not r.contact[:hit].any()
    # Physically: free steps start and end clear of the cylinder; the hit step ends at
    # (soft contact: slightly inside) its surface, and the mass stays there, stuck.
    assert np.all(d[: hit + 1] > touch)
    assert d[hit + 1] <= touch + 1e-3
    assert r.geoms[hit] == {"obstacle_0"}
    assert r.contact[hit:].all()
    assert r.cost == pytest.approx(77.2, abs=0.1)


def test_policy_that_touches_nothing_is_all_free(pm):
    # A slow controller that only damps: the mass stays at the start, 0.06 m clear.
    theta = np.array([0, 0, -1.0, 0, 0, 0, 0, -1.0])
    r = mq.contact_rollout(pm, theta)
    assert not r.contact.any()
    assert all(not g for g in r.geoms)
    assert np.all(_dist_to_obstacle0(r.states) > POINT_MASS_OBSTACLES[0, 2] + POINT_MASS_RADIUS)


def test_labels_agree_with_geometry_on_random_policies(pm):
    """A step that ends inside a cylinder or wall is followed by one labelled contact (the
    contact force acts from that state on: the step into it moved freely)."""
    lim = 1.0 - POINT_MASS_RADIUS
    for th in pm.sample_theta(np.random.default_rng(110), 4):
        r = mq.contact_rollout(pm, th)
        s1 = r.states[1:, :2]
        inside = np.zeros(len(s1), bool)
        for x, y, rad in POINT_MASS_OBSTACLES:
            inside |= np.linalg.norm(s1 - [x, y], axis=1) < rad + POINT_MASS_RADIUS - 1e-4
        inside |= np.any(np.abs(s1) > lim + 1e-4, axis=1)
        assert not np.any(inside[:-1] & ~r.contact[1:])


# --------------------------------------------------------------------- baselines


def _free_transitions(task, seed: int, n: int) -> Transitions:
    parts = []
    for th in task.sample_theta(np.random.default_rng(seed), n):
        r = mq.contact_rollout(task, th)
        free = ~r.contact
        t = r.transitions()
        parts.append(Transitions(t.states[free], t.actions[free], t.next_states[free]))
    return Transitions.concatenate(parts)


def _analytic_step() -> tuple[np.ndarray, np.ndarray]:
    """The control-step map of the damped double integrator per axis, ``(x, v) ->``:
    ``frame_skip`` semi-implicit Euler sub-steps of MuJoCo (damping implicit),
    ``v' = (v + h F u / m) / (1 + h c / m)``, ``x' = x + h v'`` with m = 1 kg."""
    h, c, F = POINT_MASS_TIMESTEP, POINT_MASS_DAMPING, POINT_MASS_MAX_FORCE
    A1 = np.array([[1.0, h / (1 + h * c)], [0.0, 1 / (1 + h * c)]])
    B1 = np.array([h * h * F / (1 + h * c), h * F / (1 + h * c)])
    A, B = np.eye(2), np.zeros(2)
    for _ in range(POINT_MASS_FRAME_SKIP):
        A, B = A1 @ A, A1 @ B + B1
    return A, B


def test_linear_baseline_is_exact_in_free_motion(pm):
    assert POINT_MASS_DT == pytest.approx(POINT_MASS_TIMESTEP * POINT_MASS_FRAME_SKIP)
    train, test = _free_transitions(pm, 120, 6), _free_transitions(pm, 121, 4)
    assert len(train) > 40 and len(test) > 20
    lin = mq.LinearLSQ()
    lin.fit(train, np.random.default_rng(0))
    scale = np.std(test.next_states - test.states, axis=0)
    contact = np.zeros(len(test), bool)
    m = mq.one_step_metrics(lin, test, contact, scale)
    assert m["nrmse_free"] < 1e-5  # float32 actions: not exactly zero
    assert m["n_contact"] == 0 and np.isnan(m["nrmse_contact"])
    # The learned map is the physical one: x and y decouple, each the integrator above.
    A, B = _analytic_step()
    coef = lin.coef  # rows (x, y, vx, vy, ax, ay, 1) -> columns of the state change
    for ax, (p, v) in enumerate(((0, 2), (1, 3))):
        got_A = coef[[p, v]][:, [p, v]].T + np.eye(2)
        np.testing.assert_allclose(got_A, A, atol=1e-5)
        np.testing.assert_allclose(coef[4 + ax, [p, v]], B, atol=1e-5)
        np.testing.assert_allclose(coef[5 - ax, [p, v]], 0, atol=1e-5)
    np.testing.assert_allclose(coef[6], 0, atol=1e-5)
    # The analytic map also reproduces the simulator directly.
    Sx = np.stack([test.states[:, 0], test.states[:, 2]])
    pred = A @ Sx + np.outer(B, test.actions[:, 0])
    np.testing.assert_allclose(pred.T, test.next_states[:, [0, 2]], atol=1e-6)


def test_baselines_are_dynamics_models(pm):
    from mbmf.models.base import DynamicsModel

    rng = np.random.default_rng(0)
    S, A = rng.normal(size=(30, 3)), rng.normal(size=(30, 2))
    S1 = S + S @ np.diag([0.1, -0.2, 0.3]) + A @ np.ones((2, 3)) + 0.5
    data = Transitions(S, A, S1)
    for cls in (mq.NoChange, mq.LinearLSQ):
        model = cls()
        assert isinstance(model, DynamicsModel)
        model.fit(data, rng)
        mean, var = model.predict(S[:4], A[:4])
        assert mean.shape == var.shape == (4, 3) and np.all(var > 0)
    nc = mq.NoChange()
    nc.fit(data, rng)
    np.testing.assert_array_equal(nc.predict(S, A)[0], S)
    np.testing.assert_allclose(nc.var, np.mean((S1 - S) ** 2, axis=0))
    lin = mq.LinearLSQ()
    lin.fit(data, rng)
    np.testing.assert_allclose(lin.predict(S, A)[0], S1, atol=1e-10)


# ----------------------------------------------------------------------- metrics


def test_nrmse_by_hand():
    pred = np.array([[1.0, 0.0], [3.0, 0.0]])
    true = np.array([[0.0, 0.0], [0.0, 2.0]])
    # dim 0: errors 1, 3 -> sqrt(5); dim 1: errors 0, -2 -> sqrt(2)
    got = mq.nrmse(pred, true, np.array([2.0, 1.0]))
    np.testing.assert_allclose(got, [np.sqrt(5) / 2, np.sqrt(2)])
    assert np.all(np.isnan(mq.nrmse(np.zeros((0, 2)), np.zeros((0, 2)), np.ones(2))))


def test_gaussian_loglik_by_hand():
    mean = np.array([[0.0, 1.0]])
    var = np.array([[1.0, 4.0]])
    y = np.array([[1.0, 1.0]])
    want = -0.5 * (np.log(2 * np.pi) + 1) - 0.5 * np.log(2 * np.pi * 4)
    assert mq.gaussian_loglik(mean, var, y) == pytest.approx(want)


def test_one_step_metrics_split():
    class Shift:
        def predict(self, s, a):
            return s + np.array([1.0, 0.0]), np.ones_like(s)

    S = np.zeros((4, 2))
    S1 = np.array([[1.0, 0], [1.0, 0], [0, 0], [3.0, 0]])
    data = Transitions(S, np.zeros((4, 1)), S1)
    contact = np.array([False, False, True, True])
    m = mq.one_step_metrics(Shift(), data, contact, np.array([1.0, 1.0]))
    assert m["nrmse_free"] == pytest.approx(0.0)
    # contact, dim 0: errors 1 and -2 -> sqrt(2.5); dim 1: 0; mean over dims
    assert m["nrmse_contact"] == pytest.approx(np.sqrt(2.5) / 2)
    assert (m["n_free"], m["n_contact"], m["n_all"]) == (2, 2, 4)


def test_cost_metrics_by_hand():
    J = np.array([10.0, 20.0, 30.0, 40.0])
    JL = np.array([12.0, 18.0, 45.0, 41.0])  # errors 2, -2, 15, 1
    groups = {"stick": np.array([False, False, True, True])}
    m = mq.cost_metrics(JL, J, groups)
    assert m["median_abs_err"] == pytest.approx(2.0)
    assert m["median_rel_err"] == pytest.approx(np.median([0.2, 0.1, 0.5, 0.025]))
    # ranks of JL: 1, 2, 4, 3 against 1, 2, 3, 4: rho = 1 - 6 * 2 / (4 * 15)
    assert m["spearman"] == pytest.approx(0.8)
    assert m["stick_median_err"] == pytest.approx(8.0)
    assert (m["stick_JL_min"], m["stick_JL_max"]) == (41.0, 45.0)
    assert np.isnan(mq.cost_metrics(np.ones(4), J, {})["spearman"])


# ------------------------------------------------------------------ specs, seeds


def test_parse_spec():
    assert mq.parse_spec("linear").baseline == "linear"
    assert mq.parse_spec("no-change").baseline == "no-change"
    f = dict(mq.parse_spec("sparse100").fields)
    assert f == {"gp_inducing": 100, "gp_fit": "numpy"}
    f = dict(mq.parse_spec("exact").fields)
    assert f["gp_inducing"] == 0 and f["gp_max_points"] == 1000
    f = dict(mq.parse_spec("exact250-r0").fields)
    assert (f["gp_max_points"], f["gp_restarts"]) == (250, 0)
    f = dict(mq.parse_spec("sparse50-linear-best-gpy").fields)
    assert (f["gp_mean"], f["gp_refit"], f["gp_fit"]) == ("linear", "best", "gpy")
    with pytest.raises(mq.SpecError):
        mq.parse_spec("forest")
    with pytest.raises(mq.SpecError):
        mq.parse_spec("sparse100-fancy")


def test_spec_support_check():
    assert mq.unsupported_reason(mq.parse_spec("sparse100"), "point-mass") is None
    bogus = mq.ModelSpec("x", fields=(("gp_no_such_field", 1),))
    assert "no field" in mq.unsupported_reason(bogus, "point-mass")


def test_reporting_seeds_are_refused(pm):
    with pytest.raises(ValueError, match="design seeds"):
        mq.seed_data(pm, 0, 1)
    with pytest.raises(SystemExit):
        mq.main(["--seeds", "3", "--json", "/dev/null", "--md", "/dev/null"])
