"""Sweeps: resume, MB+MF reusing MB, joblib and dask equal to serial, concurrent sweeps,
re-running stored trials, the paper's configuration set, summary tables, optimal policy.

Every comparison of two runs is exact except for timings: every random stream of a trial
is seeded from its configuration and BLAS runs on one thread, so a trial gives the same
records bit for bit, whichever process (or machine of the same kind) runs it.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from conftest import TINY

import mbmf.sweep as sweep
from mbmf.analysis import (
    model_bias,
    paired_curves,
    paired_differences,
    setting_differences,
    summary_table,
)
from mbmf.config import Config, ConfigError
from mbmf.loop import run_trial
from mbmf.paper import PAPER, optimal_policy, paper_configs
from mbmf.results import ResultStore, comparable
from mbmf.sweep import SchedulerError, SweepError, run_sweep


def tiny(method: str, seed: int = 0, **kw) -> Config:
    return Config(task="point-mass", method=method, seed=seed, **TINY, **kw)


# MB+MF (K=1) first: its MB prefix (listed later) must be run before it all the same.
CONFIGS = [
    tiny("mb+mf", 0, K=1),
    tiny("mf", 0),
    tiny("mf", 1),
    tiny("mb", 0),
    tiny("mbmf", 0, F=1),
]


def same(a, b, **kw) -> bool:
    return [comparable(r, **kw) for r in a] == [comparable(r, **kw) for r in b]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The serial sweep of CONFIGS (and its store)."""
    store = ResultStore(tmp_path_factory.mktemp("reference"))
    return run_sweep(CONFIGS, store, progress=False), store


_EXECUTE = sweep._execute


class Counter:
    """Wraps sweep._execute: counts calls, optionally interrupts after ``stop``."""

    def __init__(self, monkeypatch, stop: int | None = None) -> None:
        self.calls: list[Config] = []
        self.stop = stop
        monkeypatch.setattr(sweep, "_execute", self)

    def __call__(self, config, prefix, progress=False):
        if self.stop is not None and len(self.calls) == self.stop:
            raise KeyboardInterrupt  # the user pressed Ctrl-C during the next trial
        self.calls.append(config)
        return _EXECUTE(config, prefix, progress)


def test_paper_configs():
    pm, arm = paper_configs("point-mass"), paper_configs("arm-push")
    assert len(pm) == 9 * 30 and len(arm) == 8 * 30
    labels = list(dict.fromkeys(c.label for c in pm))
    assert labels == [
        "MF",
        "MB",
        "MB+MF (K=5)",
        "MB+MF (K=10)",
        "MB+MF (K=15)",
        "MB+MF (K=20)",
        "MBMF (F=1)",
        "MBMF (F=5)",
        "MBMF (F=10)",
    ]
    assert [c.label for c in arm[::30]] == [
        "MF",
        "MB",
        "MB+MF (K=5)",
        "MB+MF (K=10)",
        "MB+MF (K=15)",
        "MBMF (F=1)",
        "MBMF (F=5)",
        "MBMF (F=10)",
    ]
    assert {c.iterations for c in pm} == {25} and {c.iterations for c in arm} == {20}
    assert [c.seed for c in pm[:30]] == list(range(30))
    own = {"task", "method", "F", "K", "seed", "iterations"}
    for c in pm + arm:  # every other setting is Config's default (for this method)
        default = Config(**{k: getattr(c, k) for k in own}).to_dict()
        assert c.to_dict() == default
        if c.uses_model:
            assert (c.gp_refit, c.acquisition, c.polish, c.n_particles) == ("best", "logei", 600, 4)
    assert len(paper_configs("arm-push", trials=3)) == 8 * 3
    assert set(PAPER) == {"point-mass", "arm-push"}
    with pytest.raises(ConfigError, match="trials"):
        paper_configs("point-mass", trials=0)
    with pytest.raises(ConfigError, match="task"):
        paper_configs("cart")


def test_sweep_stores_everything_and_reruns_nothing(reference, monkeypatch):
    results, store = reference
    assert [r.config for r in results] == CONFIGS
    assert sorted(store.configs(), key=store.key) == sorted(CONFIGS, key=store.key)
    counter = Counter(monkeypatch)
    again = run_sweep(CONFIGS + CONFIGS[:2], store, progress=False)
    assert counter.calls == []
    assert same(again, results + results[:2], timings=True)


def test_interrupted_sweep_resumes(reference, tmp_path, monkeypatch):
    store = ResultStore(tmp_path)
    interrupted = Counter(monkeypatch, stop=2)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(CONFIGS, store, progress=False)
    finished = interrupted.calls
    assert len(finished) == 2 and len(store.configs()) == 2  # finished trials were kept
    assert not [p for p in tmp_path.rglob(".tmp-*")]
    resumed = Counter(monkeypatch)
    results = run_sweep(CONFIGS, store, progress=False)
    assert len(resumed.calls) == len(CONFIGS) - 2
    assert not set(map(store.key, finished)) & set(map(store.key, resumed.calls))
    assert same(results, reference[0])


def test_mb_runs_before_mb_plus_mf_and_is_reused(reference, monkeypatch, tmp_path):
    counter = Counter(monkeypatch)
    store = ResultStore(tmp_path)
    run_sweep(CONFIGS, store, progress=False)
    order = [c.method for c in counter.calls]
    assert order.index("mb") < order.index("mb+mf")


def test_mb_plus_mf_with_reused_prefix_equals_computed_alone(reference, tmp_path):
    results, _ = reference
    mbmf_k1 = results[0]
    alone = run_trial(CONFIGS[0])
    # Every field agrees exactly (timings aside), including the replayed J_L counts.
    assert same([mbmf_k1], [alone])
    # Asked alone, the sweep runs (and stores) the MB trial it needs first.
    cfg = tiny("mb+mf", 1, K=1)
    store = ResultStore(tmp_path)
    (swept,) = run_sweep([cfg], store, progress=False)
    assert store.has(cfg.replace(method="mb", K=0))
    assert same([swept], [run_trial(cfg)])


def test_stored_trial_rerun_from_scratch_agrees(reference):
    _, store = reference
    for cfg in (CONFIGS[3], CONFIGS[4]):  # MB and MBMF: the dynamics model is in the loop
        stored = store.load(cfg)
        assert stored is not None
        # Exact equality of every field but the timings: seeded, BLAS single-threaded.
        assert comparable(run_trial(cfg)) == comparable(stored)


def test_joblib_equals_serial(reference, tmp_path):
    results = run_sweep(CONFIGS, ResultStore(tmp_path), jobs=2, progress=False)
    assert same(results, reference[0])


def test_dask_equals_serial(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        results = run_sweep(
            CONFIGS, ResultStore(tmp_path), scheduler=cluster.scheduler_address, progress=False
        )
    assert same(results, reference[0])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_fails_fast(tmp_path):
    store = ResultStore(tmp_path / "results")
    t0 = time.perf_counter()
    with pytest.raises(SchedulerError, match="cannot reach the dask scheduler"):
        run_sweep(
            CONFIGS[:1],
            store,
            scheduler=f"tcp://127.0.0.1:{free_port()}",
            connect_timeout=2,
            progress=False,
        )
    assert time.perf_counter() - t0 < 10
    assert store.configs() == [] and list((tmp_path / "results").iterdir()) == []


SWEEP_SCRIPT = textwrap.dedent(
    """
    import sys
    from mbmf.config import Config
    from mbmf.sweep import run_sweep
    from mbmf.results import ResultStore, comparable
    tiny = dict(iterations=2, n_init=2, n_particles=4, direct_maxfun=40, gp_max_points=50,
                gp_restarts=0, surface_restarts=0)
    configs = [Config(task="point-mass", method="mf", seed=s, **tiny) for s in range(6)]
    results = run_sweep(configs, ResultStore(sys.argv[1]), progress=False)
    print(repr([comparable(r) for r in results]))
    """
)


def test_two_concurrent_sweeps_share_one_store(tmp_path):
    root = tmp_path / "results"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", SWEEP_SCRIPT, str(root)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _, err in outs]
    assert outs[0][0] == outs[1][0]  # both saw the same results
    store = ResultStore(root)
    files = sorted(root.rglob("*"))
    assert [f.name for f in files if f.is_file() and f.name.startswith(".tmp-")] == []
    assert len([f for f in files if f.is_file()]) == 6  # each trial once
    assert sorted(c.seed for c in store.configs()) == list(range(6))
    assert store.stale() == []
    for cfg in store.configs():
        assert comparable(store.load(cfg)) == comparable(run_trial(cfg))


def test_failed_trial_is_reported_after_the_others_are_stored(tmp_path, monkeypatch):
    def flaky(config, prefix, progress=False):
        if config.method == "mb":
            raise RuntimeError("every rollout diverged")
        return _EXECUTE(config, prefix, progress)

    monkeypatch.setattr(sweep, "_execute", flaky)
    store = ResultStore(tmp_path)
    with pytest.raises(SweepError, match="every rollout diverged") as info:
        run_sweep(CONFIGS, store, progress=False)
    failed = {(c.method, c.seed) for c, _ in info.value.failures}
    assert failed == {("mb", 0), ("mb+mf", 0)}  # MB+MF(K) needs the MB trial
    assert len(store.configs()) == 3


def test_summary_table(reference):
    results, store = reference
    table = summary_table(results)
    assert list(table["label"]) == ["MF", "MB", "MB+MF (K=1)", "MBMF (F=1)"]
    mf = table[table["label"] == "MF"].iloc[0]
    finals = [r.final_cost for r in results if r.config.method == "mf"]
    assert mf["n"] == 2
    assert mf["mean"] == pytest.approx(np.mean(finals))
    assert mf["std"] == pytest.approx(np.std(finals, ddof=1))
    assert np.isnan(table[table["label"] == "MB"].iloc[0]["std"])  # one trial
    from_frame = summary_table(store.to_frame())
    assert from_frame[["label", "mean", "n"]].equals(table[["label", "mean", "n"]])
    at0 = summary_table(results, iteration=0)
    init = [r.best_costs[0] for r in results if r.config.method == "mf"]
    assert at0[at0["label"] == "MF"].iloc[0]["mean"] == pytest.approx(np.mean(init))
    with pytest.raises(ValueError, match="iteration 7"):
        summary_table(results, iteration=7)


def test_model_bias(reference):
    """J_L - J over the proposals made with a model, recomputed from the records."""
    results, store = reference
    table = model_bias(store.to_frame())
    assert list(table["label"]) == ["MB", "MB+MF (K=1)", "MBMF (F=1)"]  # MF has no model
    for label, row in table.set_index("label").iterrows():
        errors = np.array(
            [
                rec.model_cost - rec.cost
                for r in results
                if r.config.label == label
                for rec in r.records
                if rec.phase != "init" and np.isfinite(rec.model_cost)
            ]
        )
        assert row["n"] == errors.size > 0
        assert row["median"] == pytest.approx(np.median(errors))
        assert row["mean"] == pytest.approx(np.mean(errors))
        assert row["median_abs"] == pytest.approx(np.median(np.abs(errors)))
        assert row["optimistic"] == pytest.approx(np.mean(errors < 0))
    assert model_bias(store.to_frame().iloc[:0]).empty


def test_paired_differences(reference):
    """Differences to MB on the seeds both have, recomputed from the trials' best costs."""
    results, store = reference
    table = paired_differences(store.to_frame())
    assert list(table["label"]) == ["MF", "MB+MF (K=1)", "MBMF (F=1)"]
    (mb,) = [r for r in results if r.config.method == "mb"]
    for label, row in table.set_index("label").iterrows():
        (r,) = [r for r in results if r.config.label == label and r.config.seed == 0]
        diff = r.best_costs - mb.best_costs  # only seed 0 has an MB trial
        assert row["n"] == 1 and np.isnan(row["final_se"]) and np.isnan(row["curve_se"])
        assert row["final"] == pytest.approx(diff[-1])
        assert row["curve"] == pytest.approx(diff.mean())
    assert (table["final"] != 0).any()  # the methods did differ
    # Against MF (two seeds), with a standard error over them.
    vs_mf = paired_differences(store.to_frame(), reference="MF").set_index("label")
    assert vs_mf.loc["MB", "final"] == pytest.approx(-table.set_index("label").loc["MF", "final"])
    assert paired_differences(store.to_frame(), reference="nobody").empty
    assert paired_differences(store.to_frame().iloc[:0]).empty
    two = store.to_frame()
    two = two[two["method"] == "mf"]
    table = paired_differences(two.assign(label=np.where(two["seed"] == 0, "MF", "other")), "MF")
    assert table.empty  # no seed in common


def test_paired_curves_are_the_per_iteration_differences(reference):
    results, store = reference
    curves = paired_curves(store.to_frame())
    assert list(dict.fromkeys(curves["label"])) == ["MF", "MB+MF (K=1)", "MBMF (F=1)"]
    (mb,) = [r for r in results if r.config.method == "mb"]
    for label, c in curves.groupby("label", sort=False):
        (r,) = [r for r in results if r.config.label == label and r.config.seed == 0]
        assert list(c["iteration"]) == list(range(len(mb.best_costs)))
        np.testing.assert_allclose(c["mean"], r.best_costs - mb.best_costs)
        assert (c["n"] == 1).all() and c["se"].isna().all()
    # The curve's average over the iterations is paired_differences' "curve" column.
    table = paired_differences(store.to_frame()).set_index("label")
    means = curves.groupby("label")["mean"].mean()
    np.testing.assert_allclose(means[table.index], table["curve"])
    assert paired_curves(store.to_frame(), reference="nobody").empty


def test_paired_differences_standard_error():
    """Two seeds: the mean and sample standard error of the per-seed differences."""
    import pandas as pd

    rows = []
    for seed, (a, b) in enumerate([(3.0, 1.0), (5.0, 4.0)]):
        for label, method, cost in (("MB", "mb", a), ("MF", "mf", b)):
            c = tiny(method, seed)
            for it in range(3):
                rows.append(
                    {
                        "key": f"{label}{seed}",
                        "label": label,
                        "iteration": it,
                        "best_cost": cost + 2 - it,
                        **c.to_dict(),
                    }
                )
    table = paired_differences(pd.DataFrame(rows))
    (row,) = table.itertuples()
    d = np.array([1.0 - 3.0, 4.0 - 5.0])
    assert (
        row.n == 2 and row.final == pytest.approx(d.mean()) and row.curve == pytest.approx(d.mean())
    )
    assert row.final_se == pytest.approx(d.std(ddof=1) / np.sqrt(2))


def test_setting_differences_pair_each_method_with_itself_by_seed():
    """Two settings of the same methods: per-seed differences, mean and standard error."""
    import pandas as pd

    def frame(costs: dict, particles: int) -> pd.DataFrame:
        rows = []
        for (label, method, seed), cost in costs.items():
            c = tiny(method, seed).replace(n_particles=particles)
            for it in range(3):
                rows.append(
                    {"key": f"{label}{seed}{particles}", "label": label, "iteration": it,
                     "best_cost": cost + 2 - it, **c.to_dict()}
                )  # fmt: skip
        return pd.DataFrame(rows)

    base = frame({("MB", "mb", 0): 3.0, ("MB", "mb", 1): 5.0, ("MF", "mf", 0): 7.0}, 4)
    other = frame({("MB", "mb", 0): 1.0, ("MB", "mb", 1): 4.0, ("MB", "mb", 2): 9.0}, 2)
    table = setting_differences(base, other)
    (row,) = table.itertuples()  # MF is not in other; seed 2 is not in base
    d = np.array([1.0 - 3.0, 4.0 - 5.0])
    assert (row.label, row.n, row.base, row.other) == ("MB", 2, 4.0, 2.5)
    assert row.final == pytest.approx(d.mean()) and row.curve == pytest.approx(d.mean())
    assert row.final_se == pytest.approx(d.std(ddof=1) / np.sqrt(2))
    assert setting_differences(base, other.iloc[:0]).empty
    with pytest.raises(ValueError, match="more than one configuration"):
        setting_differences(pd.concat([base, frame({("MB", "mb", 0): 1.0}, 9)]), other)
    from mbmf.plots import setting_figure

    fig = setting_figure(table, base="four", other="two")
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["MB"]
    with pytest.raises(ValueError, match="no configuration"):
        setting_figure(table.iloc[:0], base="a", other="b")


def test_optimal_policy_is_stored_and_reloaded(tmp_path, monkeypatch):
    store = ResultStore(tmp_path)
    opt = optimal_policy("point-mass", budget=24, seed=0, store=store)
    (path,) = (tmp_path / "optimal").iterdir()
    assert path.name.startswith("point-mass-") and path.suffix == ".json"
    assert opt.theta.shape == (mbmf_task_params("point-mass"),)
    # The stored cost is the true system's cost of the stored policy (a rollout with the
    # search's seed), and the search beat the zero policy it could have returned.
    from mbmf.task import make_task, rollout

    task = make_task("point-mass")
    assert opt.cost == rollout(task, opt.theta, seed=0).cost
    assert opt.cost < rollout(task, np.zeros(task.n_params), seed=0).cost

    def no_search(*args, **kwargs):
        raise AssertionError("searched again instead of loading")

    monkeypatch.setattr("mbmf.envs.search.search", no_search)
    again = optimal_policy("point-mass", budget=24, seed=0, store=store)
    assert np.array_equal(again.theta, opt.theta) and again.cost == opt.cost
    assert store.configs() == []  # not mistaken for a trial


def mbmf_task_params(name: str) -> int:
    from mbmf.task import make_task

    return make_task(name).n_params


def test_compute_seconds_and_projection(reference, tmp_path):
    results, store = reference
    by_label = {r.config.label: r for r in results}
    mbmf_trial = by_label["MBMF (F=1)"]
    total = sum(r.t_model + r.t_surface + r.t_acquisition + r.t_rollout for r in mbmf_trial.records)
    assert sweep.compute_seconds(mbmf_trial) == pytest.approx(total)
    assert total > 0
    # MB+MF(K) counts only what it computed after the replayed MB prefix.
    mixed = by_label["MB+MF (K=1)"]
    own = sum(
        r.t_model + r.t_surface + r.t_acquisition + r.t_rollout
        for r in mixed.records
        if r.iteration > 1
    )
    assert sweep.compute_seconds(mixed) == pytest.approx(own)
    wanted = [*CONFIGS, tiny("mf", 2), tiny("mf", 3)]
    table = sweep.compute_projection(store, wanted).set_index("label")
    assert table.loc["MF", "stored"] == 2 and table.loc["MF", "missing"] == 2
    per_mf = np.mean([sweep.compute_seconds(r) for r in results if r.config.method == "mf"])
    assert table.loc["MF", "seconds_per_trial"] == pytest.approx(per_mf)
    assert table.loc["MF", "projected_seconds"] == pytest.approx(2 * per_mf)
    assert table.loc["MB", "projected_seconds"] == 0.0
    empty = sweep.compute_projection(ResultStore(tmp_path), [tiny("mf", 0)])
    assert empty["missing"].tolist() == [1] and np.isnan(empty["seconds_per_trial"][0])
