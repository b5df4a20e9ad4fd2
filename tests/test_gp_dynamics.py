"""GP dynamics model: fast batched prediction against GPy's own predict; fitting."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from conftest import toy_transitions

from mbmf.models import DynamicsModel, GPDynamics
from mbmf.models.gp import farthest_point_subset
from mbmf.types import Transitions


@pytest.fixture(
    scope="module",
    params=[
        (None, "gpy", "zero", "warm"),
        (40, "gpy", "zero", "warm"),
        (40, "numpy", "zero", "warm"),
        (None, "gpy", "linear", "best"),
        (40, "gpy", "linear", "best"),
        (40, "numpy", "linear", "best"),
    ],
    ids=[
        "exact",
        "sparse",
        "sparse-numpy-fit",
        "exact-linear-best",
        "sparse-linear-best",
        "sparse-numpy-fit-linear-best",
    ],
)
def fitted(request) -> GPDynamics:
    """Fitted models; the numpy fit's predictor (computed without GPy) is compared with the
    GPy models built from its hyperparameters (``models``, ``predict_gpy``). The linear-mean
    models add the same linear part on both paths."""
    inducing, backend, mean, refit = request.param
    model = GPDynamics(
        max_points=150,
        restarts=1,
        inducing=inducing,
        fit_backend=backend,
        mean=mean,
        refit=refit,
    )
    data = toy_transitions(np.random.default_rng(0), 200)
    if backend == "numpy":
        # With noise-free data both fits end at the noise floor (1e-6), where the sparse
        # posterior is determined only up to round-off amplified by ~1e12 and GPy's and
        # numpy's evaluations differ at 1e-4; a little noise keeps the comparison well posed.
        data = _noisy(data, np.random.default_rng(9), 1e-3)
    model.fit(data, np.random.default_rng(1))
    return model


def test_predicts_held_out_transitions_better_than_no_change_and_a_linear_model(fitted):
    """A fitted model does its job: on new transitions of the same smooth system its mean is
    far closer than "no change" and than least squares on ``[s, a, 1]``, with a positive
    predictive variance of the right shape."""
    assert isinstance(fitted, DynamicsModel)
    train = toy_transitions(np.random.default_rng(0), 200)
    test = toy_transitions(np.random.default_rng(7), 300)
    mean, var = fitted.predict(test.states, test.actions)
    assert mean.shape == var.shape == test.states.shape
    assert np.all(np.isfinite(mean)) and np.all(var > 0)

    def rmse(pred):
        return float(np.sqrt(np.mean((pred - test.next_states) ** 2)))

    def design(data):
        return np.hstack([data.states, data.actions, np.ones((len(data.states), 1))])

    W = np.linalg.lstsq(design(train), train.next_states, rcond=None)[0]
    assert rmse(mean) < 0.1 * rmse(test.states)  # "no change"
    assert rmse(mean) < 0.5 * rmse(design(test) @ W)  # the linear model


def test_fast_prediction_equals_gpy(fitted):
    rng = np.random.default_rng(2)
    # Half near the data, half far from it (where the posterior variance is large).
    S = rng.normal(size=(500, 4)) * np.repeat([1.5, 8.0], 250)[:, None]
    A = rng.uniform(-1, 1, size=(500, 2))
    mean, var = fitted.predict(S, A)
    mean_ref, var_ref = fitted.predict_gpy(S, A)
    # The numpy fit's posterior is computed apart from GPy's (vfe_posterior): at the fitted
    # (small) noise the two agree to 1e-5 of the size of the state changes.
    atol = 1e-5 * float(fitted.y_std.min()) if fitted.fit_backend == "numpy" else 1e-12
    np.testing.assert_allclose(mean, mean_ref, rtol=1e-6, atol=atol)
    # The predictive variance is k(z,z) - k A k^T + noise: a difference of two numbers of
    # the size of the prior variance. GPy and the fast path evaluate it with different
    # summation orders (and, for the exact GP, the stable form |L^-1 k|^2), so near the data
    # they agree to round-off *relative to the prior variance* (1e-6 of it); where the
    # variance is large (above 0.1 of the prior) they agree to 1e-6 relative.
    prior_var = np.array([float(gp.kern.variance.values[0]) for gp in fitted.models])
    scale = prior_var * fitted.y_std**2
    err = np.abs(var - var_ref)
    assert np.all(err <= 1e-6 * var_ref + 1e-6 * scale), (err / scale).max()
    big = var_ref > 0.1 * scale
    assert big.sum() > 50
    np.testing.assert_allclose(var[big], var_ref[big], rtol=1e-6)


def test_prediction_is_accurate_on_held_out_data(fitted):
    test = toy_transitions(np.random.default_rng(3), 100)
    mean, var = fitted.predict(test.states, test.actions)
    err = np.abs(mean - test.next_states)
    assert np.median(err) < 0.01  # state changes are of size ~0.1


def _noisy(data: Transitions, rng: np.random.Generator, sd: float) -> Transitions:
    noise = sd * rng.standard_normal(data.next_states.shape)
    return Transitions(data.states, data.actions, data.next_states + noise)


@pytest.mark.parametrize("inducing", [None, 40], ids=["exact", "sparse"])
def test_predictive_variance_is_calibrated(inducing):
    """On data with Gaussian noise (sd 0.01), the standardised errors ``|mu - s'| / sd_pred``
    on held-out transitions behave like |N(0, 1)|: about 95% below 2, median about 0.67."""
    model = GPDynamics(max_points=150, restarts=1, inducing=inducing)
    train = _noisy(toy_transitions(np.random.default_rng(0), 200), np.random.default_rng(7), 0.01)
    model.fit(train, np.random.default_rng(1))
    test = _noisy(toy_transitions(np.random.default_rng(3), 400), np.random.default_rng(8), 0.01)
    mean, var = model.predict(test.states, test.actions)
    z = np.abs(mean - test.next_states) / np.sqrt(var)
    assert 0.9 <= np.mean(z < 2) <= 0.99
    assert 0.55 <= np.median(z) <= 0.85


def test_restarts_keep_best_snapshot():
    data = toy_transitions(np.random.default_rng(4), 80)
    one = GPDynamics(max_points=80, restarts=0)
    many = GPDynamics(max_points=80, restarts=3)
    ll_one = one.fit(data, np.random.default_rng(5)).log_likelihood
    info = many.fit(data, np.random.default_rng(5))
    # The kept parameters are the best ones found, and the model holds exactly them.
    assert info.log_likelihood >= ll_one - 1e-6
    assert np.isclose(
        sum(float(np.ravel(gp.log_likelihood())[0]) for gp in many.models), info.log_likelihood
    )


def test_subset_bounds_training_set_and_keeps_newest():
    rng = np.random.default_rng(6)
    Z = rng.normal(size=(500, 3))
    idx = farthest_point_subset(Z, 100, keep_last=25)
    assert idx.shape == (100,) and len(set(idx)) == 100
    assert set(range(475, 500)) <= set(idx.tolist())
    model = GPDynamics(max_points=60, restarts=0)
    info = model.fit(toy_transitions(rng, 300), rng)
    assert info.n_points == 60 and model.models[0].X.shape[0] == 60


def test_failed_refit_falls_back_to_previous_hyperparameters(monkeypatch, caplog):
    import mbmf.models.gp as gpmod

    model = GPDynamics(max_points=80, restarts=0)
    model.fit(toy_transitions(np.random.default_rng(7), 80), np.random.default_rng(8))
    before = [p.copy() for p in model._params]

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("not positive definite")

    monkeypatch.setattr(gpmod, "_optimise_with_restarts", broken)
    with caplog.at_level(logging.WARNING, logger="mbmf.models.gp"):
        info = model.fit(toy_transitions(np.random.default_rng(9), 80), np.random.default_rng(8))
    assert info.fell_back
    assert "previous hyperparameters" in caplog.text
    for p, q in zip(before, model._params, strict=True):
        np.testing.assert_array_equal(p, q)


def test_first_fit_failure_is_an_error(monkeypatch):
    import mbmf.models.gp as gpmod

    monkeypatch.setattr(gpmod, "_optimise_with_restarts", lambda *a, **k: None)
    with pytest.raises(RuntimeError, match="first fit"):
        GPDynamics().fit(toy_transitions(np.random.default_rng(0), 50), np.random.default_rng(0))


def test_nan_transitions_rejected():
    data = toy_transitions(np.random.default_rng(0), 50)
    data.next_states[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        GPDynamics().fit(data, np.random.default_rng(0))


def test_tiny_kernel_values_are_zeroed_without_changing_predictions(fitted):
    """Far from the data the kernel underflows towards subnormals, which slow the GEMM;
    zeroing values below TINY_KERNEL leaves every prediction bit-identical, and the cheap
    row test of GPPredictor.predict finds every row that holds such a value."""

    from mbmf.models.gp import PREDICT_STAGES, TINY_KERNEL

    p = fitted.predictor
    rng = np.random.default_rng(5)
    # Inputs at distances from the data where log k runs from about 0 to below -745.
    radius = np.geomspace(0.1, 80.0, 400)[:, None] * p.lengthscale.max(0)
    Z = rng.normal(size=(400, p.X.shape[2])) * radius
    for i in range(p.n_out):
        Zi = Z / p.lengthscale[i]
        logk = np.log(p.variance[i]) - 0.5 * ((Zi[:, None, :] - p.X[i][None]) ** 2).sum(-1)
        has_tiny = (logk < np.log(TINY_KERNEL)).any(1)
        flagged = -0.5 * (Zi**2).sum(1) < p.far[i]
        assert has_tiny.any() and not has_tiny.all()
        assert np.all(flagged[has_tiny])
        assert not flagged.all()  # rows near the data skip the flush
    from mbmf.bench import StagedPredictor

    stages: dict[str, float] = {}
    flushed = p.predict(Z)
    Zaug = p.inputs(Z)  # predict's test of all GPs at once is the per-GP test
    blocks = p.far_blocks(Zaug)
    assert blocks.tolist() == [p.may_underflow(Zaug, i) for i in range(p.n_out)]
    for half in (Z[:200], Z[200:]):  # near the data only (no block flushed), and far
        Zh = p.inputs(half)
        assert p.far_blocks(Zh).tolist() == [p.may_underflow(Zh, i) for i in range(p.n_out)]
    staged = StagedPredictor(p, stages).predict(Z)  # the stages run one by one, timed
    for a, b in zip(flushed, staged, strict=True):
        assert np.array_equal(a, b)
    plain = StagedPredictor(p, zeroing=False).predict(Z)
    # The GPs' own outputs differ only where they are themselves tiny ...
    for a, b in zip(flushed, plain, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-280)
    assert not np.array_equal(flushed[0], plain[0])  # far rows did hold tiny values
    # ... and the model's predictions (state units) are bit-identical.
    raw = Z * fitted.z_std + fitted.z_mean
    S, A = raw[:, : fitted.n_state], raw[:, fitted.n_state :]
    with_flush = fitted.predict(S, A)
    try:
        fitted.predictor = StagedPredictor(p, zeroing=False)
        without = fitted.predict(S, A)
    finally:
        fitted.predictor = p
    for a, b in zip(with_flush, without, strict=True):
        assert np.array_equal(a, b)
    assert set(stages) == set(PREDICT_STAGES)  # far rows: the flush stage too
    assert all(t >= 0 for t in stages.values())
