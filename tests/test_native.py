"""The compiled kernels of ``Config.gp_kernels="native"`` (mbmf/_native.c, mbmf.models.kernels)
against the exact exp (extended precision), numpy's, the closed-form SE kernel, and the numpy
path of the bound, the posterior and the predictor."""

from __future__ import annotations

import shutil
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from mbmf.config import Config, ConfigError
from mbmf.models import GPDynamics
from mbmf.models import kernels as Kn
from mbmf.models.gp import _LOG_FLOOR, TINY_KERNEL, GPPredictor
from mbmf.models.vfe import vfe_bound, vfe_posterior
from mbmf.results import config_key
from mbmf.types import Transitions

_BUILDABLE = (
    bool(shutil.which("cc") or shutil.which("gcc"))
    and (Path(sysconfig.get_paths()["include"]) / "Python.h").is_file()
)
if Kn.native is None and not _BUILDABLE:
    pytest.skip(
        "mbmf._native is not built: no C compiler or Python headers", allow_module_level=True
    )
native = Kn.native  # where it can be built, setup builds it: a missing module fails here
assert native is not None, "mbmf._native is not built although a C compiler and headers are here"


def _ulps(got: np.ndarray, x: np.ndarray) -> np.ndarray:
    """|got - exp(x)| in units in the last place of exp(x), exp in extended precision."""
    exact = np.exp(x.astype(np.longdouble))
    ulp = np.spacing(exact.astype(float)).astype(np.longdouble)
    return (np.abs(got.astype(np.longdouble) - exact) / ulp).astype(float)


def _arguments(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate(
        [
            rng.uniform(-708.0, np.log(np.finfo(float).max), 200_000),
            rng.uniform(-40.0, 3.0, 200_000),  # the log-kernel values of J_L and the bound
            rng.uniform(-1e-6, 1e-6, 20_000),
            np.arange(-708, 710, dtype=float),  # integers: r = 0 after the reduction
        ]
    )


@pytest.fixture(params=["generic", "avx2"])
def path(request):
    """Each code path in turn (avx2 where the CPU has it), then the default again."""
    before = native.path()
    try:
        native.use_path(request.param)
    except ValueError:
        pytest.skip(f"no {request.param} code path on this CPU")
    yield request.param
    native.use_path(before)


def test_exp_is_within_two_ulp_of_the_exact_value(path):
    x = _arguments()
    y = x.copy()
    native.exp_inplace(y)
    err = _ulps(y, x)
    assert err.max() <= 2.0
    assert err.mean() < 0.5
    # numpy's exp on the same arguments, for scale: both are close to the exact value.
    assert _ulps(np.exp(x), x).max() <= 2.0


def test_every_code_path_gives_the_same_bits():
    x = _arguments(1)
    before = native.path()
    outs = {}
    for name in ("generic", "avx2"):
        try:
            native.use_path(name)
        except ValueError:
            continue
        y = x.copy()
        native.exp_inplace(y)
        A, B = x[:600].reshape(100, 6) / 300, x[600:1800].reshape(200, 6) / 300
        K = np.empty((100, 200))
        native.se_kernel(A, np.ascontiguousarray(B.T), K)
        outs[name] = (y.view(np.int64), K.view(np.int64))
    native.use_path(before)
    if len(outs) < 2:
        pytest.skip("only the generic code path on this CPU")
    for a, b in zip(outs["generic"], outs["avx2"], strict=True):
        np.testing.assert_array_equal(a, b)


def test_exp_at_the_edges_of_its_range():
    big = np.log(np.finfo(float).max)
    x = np.array([0.0, -0.0, np.nan, -np.inf, np.inf, -708.0, -708.0001, -1e300, big, big + 1e-9])
    y = x.copy()
    native.exp_inplace(y)
    assert y[0] == 1.0 and y[1] == 1.0
    assert np.isnan(y[2])
    assert y[3] == 0.0 and y[4] == np.inf
    assert y[5] == pytest.approx(np.exp(-708.0), rel=4e-16)  # a normal number, kept
    assert y[6] == 0.0 and y[7] == 0.0  # below exp(-708): flushed to zero
    assert np.isfinite(y[8]) and y[8] == pytest.approx(np.exp(big), rel=4e-16)
    assert y[9] == np.inf


def test_floor_and_flush_match_the_numpy_path():
    rng = np.random.default_rng(2)
    K = rng.uniform(-900.0, 2.0, (7, 333))
    want, got = K.copy(), K.copy()
    Kn.exp_inplace(want, "numpy", _LOG_FLOOR, TINY_KERNEL)
    Kn.exp_inplace(got, "native", _LOG_FLOOR, TINY_KERNEL)
    np.testing.assert_array_equal(got == 0.0, want == 0.0)
    assert (want == 0.0).sum() > 500  # the flush did something (a quarter are below it)
    np.testing.assert_allclose(got, want, rtol=4e-16, atol=0.0)
    # Without floor and flush: the plain exp.
    x = rng.uniform(-30.0, 1.0, 1000)
    y = x.copy()
    Kn.exp_inplace(y, "native")
    np.testing.assert_allclose(y, np.exp(x), rtol=4e-16, atol=0.0)


def test_se_kernel_equals_the_closed_form_from_the_differences():
    rng = np.random.default_rng(3)
    A, B = rng.normal(size=(37, 5)) * 1.7, rng.normal(size=(211, 5)) * 1.7
    got = Kn.se_correlation(A, B, "native")
    diff = A[:, None, :].astype(np.longdouble) - B[None, :, :]
    exact = np.exp(-0.5 * (diff * diff).sum(-1)).astype(float)
    # exp(-d2 / 2) carries the round-off of d2 (up to 1e2 here): a relative |d2| * 1e-16.
    np.testing.assert_allclose(got, exact, rtol=1e-13, atol=0.0)
    # The numpy path (|a|^2 + |b|^2 - 2 a.b) agrees to its own round-off.
    np.testing.assert_allclose(Kn.se_correlation(A, B, "numpy"), exact, rtol=1e-11, atol=1e-300)
    same = Kn.se_correlation(A, A, "native")
    np.testing.assert_array_equal(np.diag(same), 1.0)
    np.testing.assert_array_equal(same, same.T)


def test_bad_arrays_get_clear_errors():
    with pytest.raises(TypeError, match="float64"):
        native.exp_inplace(np.zeros(3, dtype=np.float32))
    with pytest.raises(TypeError, match="C-contiguous"):
        native.exp_inplace(np.zeros((4, 4))[:, ::2])
    with pytest.raises(TypeError, match="writable"):
        a = np.zeros(3)
        a.flags.writeable = False
        native.exp_inplace(a)
    with pytest.raises(ValueError, match="shapes do not match"):
        native.se_kernel(np.zeros((3, 2)), np.zeros((3, 4)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="not available"):
        native.use_path("sse9")


def _sparse_problem(seed: int, N: int = 400, D: int = 5, M: int = 40):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(N, D))
    y = np.sin(2 * X[:, 0]) + 0.5 * X[:, 1] ** 2 + 0.05 * rng.normal(size=N)
    h = np.array([1.3, *rng.uniform(0.5, 3.0, D), 0.02])
    return X, (y - y.mean()) / y.std(), X[:M].copy(), h


@pytest.mark.parametrize("seed", [0, 1])
def test_bound_gradient_and_posterior_agree_with_the_numpy_path(seed):
    X, y, Z, h = _sparse_problem(seed)
    F0, g0 = vfe_bound(np.log(h), X, y, Z, "numpy")
    F1, g1 = vfe_bound(np.log(h), X, y, Z, "native")
    assert F1 == pytest.approx(F0, rel=1e-9)
    np.testing.assert_allclose(g1, g0, rtol=1e-6, atol=1e-8 * np.abs(g0).max())
    eps = 1e-5
    numeric = [
        (
            vfe_bound(np.log(h) + eps * e, X, y, Z, "native")[0]
            - vfe_bound(np.log(h) - eps * e, X, y, Z, "native")[0]
        )
        / (2 * eps)
        for e in np.eye(len(h))
    ]
    np.testing.assert_allclose(g1, numeric, rtol=1e-5, atol=1e-6 * np.abs(g1).max())
    for a, b in zip(
        vfe_posterior(h, X, y, Z, "native"), vfe_posterior(h, X, y, Z, "numpy"), strict=True
    ):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-9 * np.abs(b).max())


def test_predictions_agree_with_the_numpy_path_near_and_far_from_the_data():
    X, y, Z, h = _sparse_problem(4)
    Y = np.stack([y, -y], axis=1)
    hyps = [h, h * np.r_[0.7, np.ones(len(h) - 2), 2.0]]
    ours = GPPredictor.from_vfe(hyps, X, Y, Z, "native")
    ref = GPPredictor.from_vfe(hyps, X, Y, Z, "numpy")
    rng = np.random.default_rng(5)
    for scale in (1.0, 40.0):  # far rows take the floor-and-flush branch
        Q = rng.normal(size=(300, X.shape[1])) * scale
        for got, want in zip(ours.predict(Q), ref.predict(Q), strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-10)


def test_a_native_model_fits_predicts_and_is_deterministic():
    rng = np.random.default_rng(6)
    S = rng.normal(size=(160, 3))
    A = rng.normal(size=(160, 1))
    data = Transitions(S, A, S + 0.1 * np.tanh(S + A))
    preds = []
    for _ in range(2):
        m = GPDynamics(inducing=30, fit_backend="numpy", refit="best", kernels="native")
        info = m.fit(data, np.random.default_rng(7))
        assert np.isfinite(info.log_likelihood)
        preds.append(m.predict(S[:20], A[:20]))
    for a, b in zip(*preds, strict=True):
        np.testing.assert_array_equal(a, b)
    ref = GPDynamics(inducing=30, fit_backend="numpy", refit="best")
    ref.fit(data, np.random.default_rng(7))
    mean, _ = ref.predict(S[:20], A[:20])
    np.testing.assert_allclose(preds[0][0], mean, rtol=1e-3, atol=1e-4)


def test_config_names_the_kernels_native_by_default_and_keys_them(monkeypatch):
    from mbmf.config import GP_KERNELS

    assert GP_KERNELS == Kn.KERNELS
    base = Config(task="point-mass", method="mb", seed=100, gp_kernels="numpy")
    fast = Config(task="point-mass", method="mb", seed=100)
    assert fast.gp_kernels == "native"  # the default since 0.3.1
    assert config_key(fast) != config_key(base)
    assert config_key(fast) == config_key(fast.replace(gp_kernels="native"))
    # Where no GP is learned the field is normalised away: MF's key does not carry it.
    mf = Config(task="point-mass", method="mf", seed=100)
    assert mf.gp_kernels == "numpy"
    assert config_key(mf) == config_key(mf.replace(gp_kernels="native"))
    with pytest.raises(ConfigError, match="gp_kernels"):
        Config(task="point-mass", method="mb", gp_kernels="fortran")
    monkeypatch.setattr(Kn, "native", None)  # as if the package had not been built
    with pytest.raises(ConfigError, match="not built"):
        Config(task="point-mass", method="mb", gp_kernels="native")
    with pytest.raises(ConfigError, match="not built"):
        Config(task="point-mass", method="mb")  # the default asks for it
    assert Config(task="point-mass", method="mf").gp_kernels == "numpy"  # no GP: no module
    assert Config(task="point-mass", method="mb", gp_kernels="numpy").gp_kernels == "numpy"
    with pytest.raises(RuntimeError, match="not built"):
        GPDynamics(kernels="native")
