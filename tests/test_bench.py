"""The refit part of the benchmark runs and compares like with like (no timing asserted)."""

from __future__ import annotations

import numpy as np
import pytest

from mbmf.bench import bench_refit, main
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
    # The summary is what the per-refit records say.
    g, n = r["gpy"], r["numpy"]
    assert r["refit_speedup"] == pytest.approx(g["refit_s_mean"] / n["refit_s_mean"])
    diff = np.subtract(n["refit_log_likelihoods"], g["refit_log_likelihoods"])
    assert r["log_likelihood_diff_min"] == pytest.approx(diff.min())
    assert r["log_likelihood_diff_max"] == pytest.approx(diff.max())
    tol = 1e-6 * np.abs(g["refit_log_likelihoods"])
    assert r["numpy_better_refits"] == int((diff > tol).sum())
    assert r["gpy_better_refits"] == int((-diff > tol).sum())


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--from-json", "missing.json"], "--from-json: no such file: missing.json"),
        (["--refit-only", "--markdown", "x.md"], "--refit-only takes --quick and --json only"),
    ],
)
def test_bad_arguments_are_refused(args, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_committed_tables_are_rendered_from_the_committed_json():
    """docs/bench_tables.md is what to_markdown makes of docs/bench.json (no hand edits)."""
    import json
    from pathlib import Path

    from mbmf.bench import to_markdown

    docs = Path(__file__).resolve().parent.parent / "docs"
    record = json.loads((docs / "bench.json").read_text())
    assert to_markdown(record) == (docs / "bench_tables.md").read_text()
    assert {"jl_speedup_vs_gpy", "hot_path_gflops", "gemm_gflops"} <= set(record)
    assert (
        set(record["mbmf_iteration_s"])
        == set(record["mb_iteration_s"])
        == {
            "point-mass",
            "arm-push",
        }
    )
