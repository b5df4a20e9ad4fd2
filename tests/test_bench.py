"""The refit part of the benchmark runs and compares like with like (no timing asserted)."""

from __future__ import annotations

import numpy as np

from mbmf.bench import bench_refit
from mbmf.task import make_task


def test_bench_refit_compares_both_fits_on_the_same_data():
    r = bench_refit(make_task("point-mass"), n_rollouts=5, inducing=20, max_points=120)
    for backend in ("gpy", "numpy"):
        assert len(r[backend]["refit_log_likelihoods"]) == 2  # rollouts 4 and 5
        assert np.isfinite(r[backend]["refit_log_likelihoods"]).all()
    # Same data, same starts, same bound: the first fits reach the same optimum.
    assert np.isclose(
        r["gpy"]["first_fit_log_likelihood"], r["numpy"]["first_fit_log_likelihood"], rtol=1e-3
    )
    assert r["refit_speedup"] > 0
    assert r["log_likelihood_diff_min"] <= r["log_likelihood_diff_max"]
    assert r["numpy_better_refits"] + r["gpy_better_refits"] <= 2
