"""The benchmark's parts run and compare like with like (no timing asserted)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mbmf.bench import (
    ExtendedPrecisionPosterior,
    bench_jl,
    bench_refit,
    collect,
    jl_particle_runs,
    main,
)
from mbmf.config import Config
from mbmf.models import GPDynamics
from mbmf.models.gp import PREDICT_STAGES
from mbmf.task import make_task


@pytest.fixture(scope="module")
def small_sparse():
    task = make_task("point-mass")
    model = GPDynamics(max_points=150, restarts=0, max_iters=20, inducing=20)
    model.fit(collect(task, 150), np.random.default_rng(0))
    return task, model


def test_extended_precision_posterior_is_gpys_predictive(small_sparse):
    task, model = small_sparse
    rng = np.random.default_rng(1)
    S = rng.normal(size=(50, task.state_dim)) * 2.0
    A = rng.uniform(-1, 1, size=(50, task.action_dim))
    mean, var = ExtendedPrecisionPosterior(model).predict_gpy(S, A)
    mean_gpy, var_gpy = model.predict_gpy(S, A)
    assert mean.dtype == var.dtype == np.float64
    np.testing.assert_allclose(mean, mean_gpy, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(var, var_gpy, rtol=1e-6)


def test_bench_jl_reports_stages_round_off_and_the_zeroing(small_sparse):
    task, model = small_sparse
    r = bench_jl(task, model, n_particles=4, batch=3, n_ref=2, gemm=50.0)
    assert list(r["stages_ms"]) == [*PREDICT_STAGES, "outside the GPs"]
    assert min(r["stages_ms"].values()) >= 0.0
    # This small model's particles leave the data: the zeroing runs, and changes nothing.
    assert r["stages_ms"]["flush"] > 0.0
    assert r["flush_identical"] and r["box_flush_identical"]
    keys = ("gpy_vs_extended_precision", "fast_vs_extended_precision")
    if np.finfo(np.longdouble).eps < np.finfo(float).eps:
        for key in keys:
            assert 0.0 <= r[key] < 1e-4
    else:  # longdouble is float64 here: the comparison would mean nothing
        assert not set(keys) & set(r)
    assert 0.0 <= r["max_rel_diff"] < 1e-4


def test_jl_runs_follow_each_versions_presets():
    # Version 0.1.0's presets differed in their particles; 0.3.0's fast preset does not set
    # them (it used to raise KeyError here, so `python -m mbmf.bench` failed at 0.3.0).
    assert jl_particle_runs("sparse", sparse=True, version="0.1.0") == [
        ("sparse", 20),
        ("sparse, fast preset", 8),
    ]
    assert jl_particle_runs("exact", sparse=False, version="0.1.0") == [("exact", 20)]
    assert jl_particle_runs("sparse", sparse=True, version="0.3.0") == [("sparse", 4)]
    assert jl_particle_runs("sparse", sparse=True)[0] == ("sparse", Config().n_particles)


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


def test_bench_iterations_without_zeroing_gives_the_same_trial(monkeypatch):
    from mbmf.bench import bench_iterations
    from mbmf.models.gp import GPPredictor

    # Count the predictions in which the zeroing had rows to act on.
    flushed = []
    far_blocks = GPPredictor.far_blocks

    def counting(self, Zaug):
        out = far_blocks(self, Zaug)
        flushed.append(bool(out.any()))
        return out

    monkeypatch.setattr(GPPredictor, "far_blocks", counting)
    t = bench_iterations("point-mass", 1, preset="fast", unzeroed=True)
    assert any(flushed)
    assert list(t) == ["mbmf", "mbmf, no zeroing", "mb"]
    assert t["mbmf, no zeroing"]["identical"] is True
    for parts in t.values():
        assert parts["n_jl"] > 0


def test_bench_trials_compares_whole_trials_and_their_breakdown():
    from conftest import TINY

    from mbmf.bench import bench_trials, trials_markdown
    from mbmf.config import Config
    from mbmf.loop import run_trial

    small = {k: v for k, v in TINY.items() if k != "iterations"}
    small.update(gp_max_points=60, gp_inducing=10)
    lines = []
    r = bench_trials(
        ("point-mass",),
        ("mb",),
        seed=101,
        candidate={"gp_stop": "progress", "gp_screen": 5},
        iterations={"point-mass": 2},
        base=small,
        log=lines.append,
    )
    row = r["trials"]["point-mass MB"]
    assert r["baseline"] == {
        "gp_kernels": "numpy",
        "n_particles": 8,
        "gp_stop": "budget",
        "gp_restart_growth": 0,
    }
    for side in ("baseline", "candidate"):
        parts = row[side]
        assert 0 < parts["refits"] and 0 < parts["search"]
        assert parts["surface"] == 0.0  # MB fits no response surface
        # The candidate side is the trial of its settings: its final cost re-runs.
        cfg = Config(**parts["config"])
        rerun = run_trial(cfg)
        assert rerun.final_cost == parts["final_cost"]
    assert row["candidate"]["config"]["gp_screen"] == 5
    assert row["baseline"]["config"]["gp_stop"] == "budget"  # 0.2.0's defaults
    assert row["baseline"]["config"]["n_particles"] == 8  # the baseline's, over TINY's 4
    assert len(lines) == 1 and lines[0].startswith("point-mass MB: total")
    table = trials_markdown(r)
    assert "| point-mass MB |" in table and "`gp_screen=5`" in table
    assert "`n_particles=8`, `gp_stop=budget`" in table
    # A record of before the baseline was named (docs/bench_trials.json) still renders.
    old = json.loads((Path(__file__).parents[1] / "docs" / "bench_trials.json").read_text())
    assert "(the default settings -> `gp_stop=progress`, `n_particles=4`)" in trials_markdown(old)


def test_bench_candidate_settings_are_checked():
    from mbmf.bench import parse_settings
    from mbmf.config import ConfigError

    assert parse_settings(["gp_stop=progress", "n_particles=4"]) == {
        "gp_stop": "progress",
        "n_particles": 4,
    }
    with pytest.raises(ConfigError, match="expected FIELD=VALUE"):
        parse_settings(["n_particles"])
    with pytest.raises(ConfigError, match="no setting 'particles'"):
        parse_settings(["particles=4"])
    with pytest.raises(ConfigError, match="n_particles must be an integer; got 'four'"):
        parse_settings(["n_particles=four"])
    with pytest.raises(ConfigError, match="gp_stop must be one of"):
        parse_settings(["gp_stop=never"])


def test_release_trials_runs_each_side_and_compares_them(tmp_path):
    """scripts/release_trials.py: its worker runs every trial under each side's settings
    with the package at a root (here this one, at tiny sizes), and the table and the
    bit-identity check read what it wrote."""
    import importlib.util
    import json
    import sys
    from pathlib import Path

    from conftest import TINY

    path = Path(__file__).resolve().parents[1] / "scripts" / "release_trials.py"
    spec = importlib.util.spec_from_file_location("release_trials", path)
    rt = importlib.util.module_from_spec(spec)
    sys.modules["release_trials"] = rt
    spec.loader.exec_module(rt)

    sides = [
        {"name": "a", "settings": dict(TINY)},
        {"name": "b", "settings": dict(TINY)},
        {"name": "c", "settings": dict(TINY, n_particles=2)},
    ]
    out = tmp_path / "rows.json"
    rt.worker(str(rt.ROOT), sides, 100, str(out))
    rows = json.loads(out.read_text())
    assert len(rows) == len(rt.TRIALS) * len(sides)
    assert all(r["total"] > 0 and r["refits"] > 0 and r["search"] > 0 for r in rows)
    assert rt.same_costs(rows, "a", "b").endswith(
        f"{len(rt.TRIALS)} of {len(rt.TRIALS)} final costs bit-identical"
    )
    lines = rt.table(rows, ["a", "b", "c"]).splitlines()
    assert len(lines) == 2 + len(rt.TRIALS) + 1  # header, rule, a row per trial, the sum
    for line in lines[2:-1]:
        base, *others = line.strip("|").split("|")[1:]
        assert "x)" not in base and all("x)" in cell for cell in others)  # ratios to a
    assert lines[-1].startswith("| all four |")
