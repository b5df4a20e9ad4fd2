"""Beyond the paper (issue 15): MBMF's automatic refit rule (``Config.refit="auto"``,
``MBMF (F=auto)``) and the full cost distribution as the prior (``Config.prior=
"distribution"``), checked against constructed cases, closed forms and direct computations.
"""

from __future__ import annotations

import numpy as np
import pytest

from mbmf import notebook, plots
from mbmf.analysis import beyond_table
from mbmf.cli import main
from mbmf.config import Config, ConfigError
from mbmf.loop import TrialResult, run_trial
from mbmf.model_cost import ModelCost, draw_common_noise
from mbmf.models import make_model
from mbmf.results import ResultStore, comparable, config_key, method_slug, results_frame
from mbmf.surface import ParticleCovariance, ResponseSurface
from mbmf.task import make_task, rollout
from mbmf.types import Transitions
from tests.conftest import TINY, record

LO, HI = -np.ones(3), np.ones(3)


def _truth(T: np.ndarray) -> np.ndarray:
    T = np.atleast_2d(T)
    return 10.0 * (T**2).sum(1) + 3.0 * np.sin(3.0 * T[:, 0])


def _data(n: int = 12, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    X = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 3))
    return X, _truth(X)


# ------------------------------------------------------------------ configuration
def test_auto_and_distribution_are_mbmf_options_with_their_own_keys():
    auto = Config(method="mbmf", F=10, refit="auto")
    assert auto.label == "MBMF (F=auto)" and auto.F == 1  # F is unused
    assert method_slug(auto) == "mbmf-Fauto"
    assert notebook.config_of("point-mass", "MBMF (F=auto)") == auto
    assert Config(method="mbmf", refit="auto", refit_z=5).refit_z == 5
    # The paper's MBMF keeps its key: the new fields are keyed only when changed.
    paper = Config(method="mbmf", F=10)
    assert config_key(paper) == config_key(Config(method="mbmf", F=10, refit_z=7))
    keys = {config_key(c) for c in (paper, auto, Config(method="mbmf", F=10, prior="distribution"))}
    assert len(keys) == 3
    # Other methods do not use them: normalised away, the same trial.
    assert Config(method="mf", refit="auto", refit_z=5, prior="distribution") == Config(method="mf")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"refit": "sometimes"}, "refit must be one of period, auto; got 'sometimes'"),
        ({"refit": "auto", "refit_z": 0}, "refit_z must be at least 1; got 0"),
        ({"prior": "full"}, "prior must be one of mean, distribution; got 'full'"),
        (
            {"prior": "distribution", "surface_warp": "log"},
            "prior='distribution' needs surface_warp='none'",
        ),
    ],
)
def test_bad_options_are_named(changes, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Config(method="mbmf", **changes)


def test_command_line_takes_F_auto(tmp_path, capsys):
    results = tmp_path / "results"
    common = ["--iterations", "2", "--n-init", "2", "--particles", "4", "--direct-maxfun", "40"]
    common += ["--polish", "20", "--gp-max-points", "50", "--gp-restarts", "0"]
    args = ["run", *common, "--surface-restarts", "0", "--trials", "1", "--no-progress"]
    assert main([*args, "--F", "auto", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    assert "point-mass MBMF (F=auto): best cost after 2 iterations" in out
    assert out.rstrip().endswith("(one trial)") and "nan" not in out
    (cfg,) = ResultStore(results).configs()
    assert cfg.refit == "auto" and (results / "point-mass" / "mbmf-Fauto").is_dir()
    assert main([*args, "--F", "soon", "--results", str(results)]) == 2
    assert "invalid value 'soon': an integer refit period or 'auto'" in capsys.readouterr().err
    assert main([*args, "--method", "mf", "--F", "auto", "--results", str(results)]) == 2


# ------------------------------------------------------------------ the automatic rule
def test_prior_error_is_small_where_the_prior_is_right_or_known_and_large_where_newly_wrong():
    X, y = _data()
    x_new = np.array([0.3, -0.5, 0.2])
    # The true cost as the prior: no error at a new policy.
    right = ResponseSurface(LO, HI, prior=_truth, bounds="standard", restarts=1)
    right.fit(X, y, np.random.default_rng(1))
    assert right.prior_error(x_new, float(_truth(x_new)[0])) < 1e-6
    # A prior off by a constant the surface has learnt from the data: about 1, no refit.
    offset = ResponseSurface(LO, HI, prior=lambda T: _truth(T) + 8.0, bounds="standard")
    offset.fit(X, y, np.random.default_rng(1))
    assert offset.prior_error(x_new, float(_truth(x_new)[0])) < 3.0
    # Newly wrong at the new policy: by 3 cost standard deviations where it was right,
    # by ten times its offset where it was off by that.
    truth = float(_truth(x_new)[0])
    assert right.prior_error(x_new, truth + 3.0 * y.std()) > 3.0
    assert offset.prior_error(x_new, truth + 8.0 - 10 * 8.0) > 3.0
    assert right.prior_error(x_new, float("nan")) == np.inf  # a diverged run
    with pytest.raises(RuntimeError, match="needs a fitted surface with a prior"):
        ResponseSurface(LO, HI).prior_error(x_new, 1.0)


def test_prior_error_in_closed_form():
    X, y = _data()
    s = ResponseSurface(LO, HI, prior=lambda T: _truth(T) + 2.0, bounds="standard")
    s.fit(X, y, np.random.default_rng(2))
    x_new = np.array([-0.1, 0.4, 0.9])
    cost = 5.0
    m = (float(_truth(x_new)[0]) + 2.0 - s.offset) / s.scale
    expected = float(s.gp.kern.variance[0]) + float(s.gp.likelihood.variance[0])
    want = abs((cost - s.offset) / s.scale - m) / np.sqrt(expected)
    assert s.prior_error(x_new, cost) == pytest.approx(want, rel=1e-12)


def test_auto_refits_exactly_when_the_prior_error_exceeds_refit_z(monkeypatch):
    errors = iter([10.0, 0.5, 2.9, 3.1, 0.0, 50.0])
    monkeypatch.setattr(ResponseSurface, "prior_error", lambda self, theta, cost: next(errors))
    cfg = Config(
        method="mbmf", refit="auto", refit_z=3, refit_growth=0, seed=5, **dict(TINY, iterations=6)
    )
    records = run_trial(cfg).records
    assert records[cfg.n_init - 1].model_refit  # the first model (Algorithm 1, line 4)
    # After iterations 1 .. 6: refit where the error exceeds 3, never after the last.
    assert [r.model_refit for r in records[cfg.n_init :]] == [
        True,
        False,
        False,
        True,
        False,
        False,
    ]


def test_auto_also_refits_once_the_data_grew_by_refit_growth(monkeypatch):
    """A prior that is never wrong (error 0) is refitted only for the data: after the
    iterations where the transitions have grown by ``refit_growth`` percent since the
    model's last fit (50 per point-mass rollout: fits at 100, 150, 250 transitions)."""
    monkeypatch.setattr(ResponseSurface, "prior_error", lambda self, theta, cost: 0.0)
    cfg = Config(method="mbmf", refit="auto", refit_growth=50, seed=5, **dict(TINY, iterations=6))
    records = run_trial(cfg).records
    told = records[cfg.n_init :]
    assert [r.model_refit for r in told] == [True, False, True, False, False, False]
    # The same from the records: refit where the data reached 1.5x the last fit's.
    fitted = records[cfg.n_init - 1].n_transitions
    for r in told[:-1]:
        assert r.model_refit == (r.n_transitions >= 1.5 * fitted)
        fitted = r.n_transitions if r.model_refit else fitted
    # Without it (refit_growth=0), the same trial never refits after the first model.
    cfg0 = cfg.replace(refit_growth=0)
    assert not any(r.model_refit for r in run_trial(cfg0).records[cfg.n_init :])


def test_auto_never_refits_with_the_true_simulator_as_the_model():
    cfg = Config(method="mbmf", refit="auto", model="oracle", seed=100, **dict(TINY, iterations=4))
    records = run_trial(cfg).records
    assert not any(r.model_refit for r in records[cfg.n_init :])
    for r in records[cfg.n_init :]:  # the prior is the true cost: no error to refit for
        assert r.model_cost == pytest.approx(r.cost, rel=1e-9)


# ------------------------------------------------------------------ the distribution prior
@pytest.fixture(scope="module")
def model_cost():
    """``J_L`` of a GP model fitted on three point-mass rollouts (6 particles)."""
    task = make_task("point-mass")
    rng = np.random.default_rng(0)
    D1 = [rollout(task, t, seed=0).transitions() for t in task.sample_theta(rng, 3)]
    model = make_model(Config(**dict(TINY, gp_max_points=150)))
    model.fit(Transitions.concatenate(D1), np.random.default_rng(1))
    noise = draw_common_noise(np.random.default_rng(2), task.horizon, 6, task.state_dim)
    return ModelCost(task, model, noise)


def test_particle_costs_are_the_costs_of_the_predicted_trajectories(model_cost):
    task = model_cost.task
    thetas = task.sample_theta(np.random.default_rng(3), 4)
    C = model_cost.particles(thetas)
    assert C.shape == (4, 6)
    np.testing.assert_array_equal(C.mean(1), model_cost(thetas))  # J_L is their mean
    for theta, row in zip(thetas, C, strict=True):  # directly: the trajectories' costs
        traj = model_cost.trajectories(theta)  # (P, T + 1, n)
        direct = task.running_cost(traj[:, 1:]).sum(1)
        np.testing.assert_allclose(row, direct, rtol=1e-12)
    n = model_cost.n_evaluations
    model_cost.particles(thetas)  # cached with J_L
    assert model_cost.n_evaluations == n


def test_particle_kernel_is_the_particle_covariance(model_cost):
    thetas = model_cost.task.sample_theta(np.random.default_rng(4), 5)
    C = model_cost.particles(thetas)
    kern = ParticleCovariance(lambda U: model_cost.particles(U), thetas.shape[1])
    direct = np.cov(C)  # over particles, ddof=1
    np.testing.assert_allclose(kern.K(thetas), direct, rtol=1e-10, atol=1e-12 * direct.max())
    np.testing.assert_allclose(kern.K(thetas[:2], thetas[2:]), direct[:2, 2:], rtol=1e-10)
    np.testing.assert_allclose(kern.Kdiag(thetas), np.diag(direct), rtol=1e-10)
    # One particle, or particles that all agree (a deterministic model): no covariance.
    assert not ParticleCovariance(lambda U: C[:, :1], 8).K(thetas).any()
    same = np.repeat(C[:, :1], 6, axis=1)
    assert not ParticleCovariance(lambda U: same, 8).K(thetas).any()


def test_distribution_surface_equals_a_direct_gp_posterior():
    X, y = _data(10)
    W = np.random.default_rng(5).normal(size=(3, 7))

    def particles(T):
        T = np.atleast_2d(T)
        return _truth(T)[:, None] + 2.0 * np.sin(T @ W) + 0.5

    def prior(T):
        return particles(T).mean(1)

    s = ResponseSurface(LO, HI, prior=prior, prior_particles=particles, bounds="standard")
    s.fit(X, y, np.random.default_rng(6))
    Xs = np.random.default_rng(7).uniform(-1, 1, size=(4, 3))
    # Directly, in standardised units on the unit cube: RBF + particle covariance.
    U, Us = s.to_unit(X), s.to_unit(Xs)
    var, ell = float(s.gp.kern.parts[0].variance[0]), float(s.gp.kern.parts[0].lengthscale[0])
    noise = float(s.gp.likelihood.variance[0])

    def rbf(A, B):
        return var * np.exp(-0.5 * ((A[:, None] - B[None]) ** 2).sum(-1) / ell**2)

    def pcov(A, B):
        Ca, Cb = particles(s.from_unit(A)) / s.scale, particles(s.from_unit(B)) / s.scale
        Da, Db = Ca - Ca.mean(1, keepdims=True), Cb - Cb.mean(1, keepdims=True)
        return Da @ Db.T / (Ca.shape[1] - 1)

    def m(A):
        return (prior(s.from_unit(A)) - s.offset) / s.scale

    K = rbf(U, U) + pcov(U, U) + (noise + 1e-8) * np.eye(len(U))  # GPy's jitter, 1e-8
    Ks = rbf(Us, U) + pcov(Us, U)
    Y = (y - s.offset) / s.scale
    mu = m(Us) + Ks @ np.linalg.solve(K, Y - m(U))
    sd = np.sqrt(np.diag(rbf(Us, Us) + pcov(Us, Us) - Ks @ np.linalg.solve(K, Ks.T)))
    got_mu, got_sd = s.predict_unit(Us)
    np.testing.assert_allclose(got_mu, mu, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(got_sd, sd, rtol=1e-6, atol=1e-9)


def test_distribution_surface_with_one_particle_is_the_mean_surface():
    X, y = _data(10)
    W = np.random.default_rng(8).normal(size=(3, 1))

    def one(T):
        return _truth(T)[:, None] + np.sin(np.atleast_2d(T) @ W)

    fits = []
    for pp in (None, one):
        s = ResponseSurface(LO, HI, prior=lambda T: one(T)[:, 0], prior_particles=pp)
        s.fit(X, y, np.random.default_rng(9))
        fits.append((s.gp.param_array.copy(), *s.predict(X[:3] * 0.5)))
    for a, b in zip(*fits, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "settings",
    [{"n_particles": 1}, {"model": "oracle"}],
    ids=["one-particle", "deterministic-model"],
)
def test_distribution_prior_reduces_to_the_paper_mbmf(settings):
    """With one particle, or a model whose particles all agree, the distribution prior is
    the mean prior: the same trial, record for record."""
    base = dict(TINY, iterations=3, **settings)
    cfg = Config(task="point-mass", method="mbmf", F=2, seed=11, **base)
    mean = run_trial(cfg)
    dist = run_trial(cfg.replace(prior="distribution"))
    assert comparable(dist) == comparable(mean)


def test_distribution_prior_changes_the_trial_where_the_particles_spread():
    cfg = Config(task="point-mass", method="mbmf", F=2, seed=11, **dict(TINY, iterations=3))
    mean = run_trial(cfg)
    dist = run_trial(cfg.replace(prior="distribution"))
    assert comparable(dist)[: cfg.n_init] == comparable(mean)[: cfg.n_init]  # same start
    assert comparable(dist) != comparable(mean)  # the kernel is used


# ------------------------------------------------------------------ the table and figure
def _fabricated(cfg: Config, final: float, refits: list[bool]) -> TrialResult:
    """A trial of ``cfg`` whose best cost falls linearly from ``final + 10`` to ``final``
    over its iterations, refitted after the iterations where ``refits`` says so."""
    records = [record(0, final + 10, final + 10, theta=(0.0,), model_refit=cfg.uses_model)]
    for it in range(1, cfg.iterations + 1):
        best = final + 10 * (1 - it / cfg.iterations)
        records.append(
            record(it, best, best, phase=cfg.method, theta=(float(it),), model_refit=refits[it - 1])
        )
    return TrialResult(config=cfg, records=records)


def test_beyond_table_against_direct_computation():
    """Means, paired differences against MB and against the best fixed F, and refits per
    trial, on fabricated trials whose values are known."""
    its = 4
    base = dict(task="point-mass", iterations=its)
    finals = {  # label -> final best cost per seed 0, 1, 2
        "MB": [20.0, 22.0, 24.0],
        "MBMF (F=1)": [21.0, 22.0, 26.0],  # mean 23.0: the best fixed F
        "MBMF (F=2)": [25.0, 24.0, 26.0],
        "MBMF (F=auto)": [20.0, 23.0, 23.0],
    }
    configs = {
        "MB": Config(method="mb", **base),
        "MBMF (F=1)": Config(method="mbmf", F=1, **base),
        "MBMF (F=2)": Config(method="mbmf", F=2, **base),
        "MBMF (F=auto)": Config(method="mbmf", refit="auto", **base),
    }
    refits = {
        "MB": [True, True, True, False],
        "MBMF (F=1)": [True, True, True, False],
        "MBMF (F=2)": [False, True, False, False],
        "MBMF (F=auto)": [True, False, False, False],
    }
    trials = [
        _fabricated(cfg.replace(seed=s), finals[label][s], refits[label])
        for label, cfg in configs.items()
        for s in range(3)
    ]
    table = beyond_table(results_frame(trials)).set_index("label")
    assert list(table.index) == ["MBMF (F=1)", "MBMF (F=2)", "MBMF (F=auto)"]
    for label in table.index:
        x, mb, best = (np.array(finals[k]) for k in (label, "MB", "MBMF (F=1)"))
        assert table.loc[label, "mean"] == pytest.approx(x.mean())
        assert table.loc[label, "se"] == pytest.approx(x.std(ddof=1) / np.sqrt(3))
        assert table.loc[label, "vs_MB"] == pytest.approx((x - mb).mean())
        assert table.loc[label, "vs_MB_se"] == pytest.approx((x - mb).std(ddof=1) / np.sqrt(3))
        if label == "MBMF (F=1)":
            assert np.isnan(table.loc[label, "vs_best_F"])
        else:
            assert table.loc[label, "vs_best_F"] == pytest.approx((x - best).mean())
        assert table.loc[label, "refits"] == sum(refits[label])
    # The figure draws one panel per task, one line per configuration.
    fig = plots.beyond_figure({"point-mass": results_frame(trials)})
    (ax,) = fig.axes
    assert len(ax.get_lines()) == 4
