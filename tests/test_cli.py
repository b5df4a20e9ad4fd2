"""The ``mbmf`` command line: bad input is refused before anything runs or is written."""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import numpy as np
import pytest

import mbmf
import mbmf.paper as paper
import mbmf.sweep as sweep
from mbmf.cli import main
from mbmf.config import Config
from mbmf.loop import TrialResult, run_trial
from mbmf.paper import PaperSet
from mbmf.results import ResultStore
from mbmf.task import make_task

TINY_ARGS = [
    "--iterations",
    "2",
    "--n-init",
    "2",
    "--particles",
    "4",
    "--direct-maxfun",
    "40",
    "--gp-max-points",
    "50",
    "--gp-restarts",
    "0",
    "--surface-restarts",
    "0",
    "--no-progress",
]


def run(args, results) -> list[str]:
    return ["run", *TINY_ARGS, *args, "--results", str(results)]


def as_trial_of(trial: TrialResult, config: Config) -> TrialResult:
    """``trial``'s records stretched into a well-formed trial of ``config`` (n_init +
    iterations records, the task's number of parameters), for tests of the bookkeeping
    (the numbers do not matter)."""
    from dataclasses import replace

    init = [r for r in trial.records if r.iteration == 0]
    rest = [r for r in trial.records if r.iteration > 0]
    theta = (0.0,) * make_task(config.task).n_params
    records = [replace(init[i % len(init)], theta=theta) for i in range(config.n_init)]
    records += [
        replace(rest[i % len(rest)], iteration=i + 1, theta=theta) for i in range(config.iterations)
    ]
    best = np.fmin.accumulate([r.cost for r in records])  # as the loop keeps it
    records = [replace(r, best_cost=float(b)) for r, b in zip(records, best, strict=True)]
    return TrialResult(config=config, records=records)


def files_under(path) -> list:
    return [p for p in path.rglob("*") if p.is_file()] if path.exists() else []


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--F", "0"], "F must be at least 1"),
        (["--K", "-1"], "K must be at least 0"),
        (["--method", "mb+mf", "--K", "2"], "K must be smaller than iterations"),
        (["--method", "mb+mf"], "K must be at least 1 for mb+mf"),
        (["--gp-inducing", "1"], "gp_inducing must be 0 (exact GPs) or at least 2"),
        (["--surface-lengthscale-prior", "2"], "surface_lengthscale_prior must be 0 or 1"),
        (["--trials", "0"], "trials must be at least 1"),
        (["--seed-start", "-3"], "seed must be at least 0"),
        (["--task", "cartpole"], "task must be one of"),
        (["--method", "pilco"], "method must be one of"),
        (["--particles", "0"], "n_particles must be at least 1"),
        (["--jobs", "0"], "--jobs must be"),
        (["--preset", "turbo"], "preset must be one of paper, fast, revised, legacy (version"),
        (["--gp-fit", "torch"], "gp_fit must be 'gpy' or 'numpy'; got 'torch'"),
        (
            ["--method", "mb", "--model", "box-mass-x2"],
            "model 'box-mass-x2' is a simulator of task arm-push; it cannot be used on task",
        ),
        # An explicit option the method does not use, or out of range.
        (["--method", "mf", "--F", "3"], "--F is the refit period of MBMF; --method mf does not"),
        (["--method", "mb", "--F", "1"], "--F is the refit period of MBMF; --method mb does not"),
        (["--method", "mbmf", "--K", "2"], "--K is the number of MB iterations of MB+MF"),
        (["--F", "3"], "F must be at most iterations (2): it is MBMF's refit period"),
        # Empty results path, malformed scheduler address, non-finite time-outs.
        (["--scheduler", "garbage"], "--scheduler: 'garbage' is not a dask scheduler address"),
        (["--scheduler", "tcp://host"], "missing port number"),
        (["--scheduler", "foo://h:1"], "unknown scheme 'foo'"),
        (["--scheduler", "tcp://h:99999"], "port 99999 is not in 1..65535"),
        (["--connect-timeout", "nan"], "--connect-timeout must be a positive finite number"),
        (["--connect-timeout", "inf"], "--connect-timeout must be a positive finite number"),
    ],
)
def test_bad_input_is_refused(args, message, tmp_path, capsys):
    results = tmp_path / "results"
    assert main(run(args, results)) == 2
    err = capsys.readouterr().err
    assert err.startswith("mbmf: error: ") and message in err
    assert "Traceback" not in err
    assert files_under(results) == []


def test_non_integer_is_refused_by_argparse(tmp_path, capsys):
    results = tmp_path / "results"
    assert main(run(["--F", "ten"], results)) == 2
    assert "invalid value 'ten': an integer refit period or 'auto'" in capsys.readouterr().err
    assert main(run(["--K", "ten"], results)) == 2
    assert "invalid int value" in capsys.readouterr().err
    assert not results.exists()


def test_config_options_come_from_the_fields_not_from_the_source(monkeypatch, capsys):
    """The options are built from the dataclass fields, their types and their documentation
    (field metadata), so the parser builds where no source is readable."""
    import inspect

    from mbmf.cli import build_parser
    from mbmf.config import field_docs

    def no_source(obj):
        raise OSError("no source")

    monkeypatch.setattr(inspect, "getsource", no_source)
    parser = build_parser()
    ns = parser.parse_args(["run", "--gp-stop", "budget", "--particles", "8"])
    assert (ns.gp_stop, ns.n_particles) == ("budget", 8)
    assert not hasattr(ns, "polish")  # not given: absent (the preset's or Config's value)
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    words = "When each L-BFGS-B run of the numpy dynamics fit stops"
    assert field_docs()["gp_stop"].startswith(words) and f"--gp-stop GP_STOP {words}" in text


def test_field_options_of_every_simple_type():
    """A bool field is --name / --no-name; int, float and str fields parse their values, and
    a wrong value is argparse's error naming the field."""
    import argparse

    from mbmf.cli import add_field_options
    from mbmf.config import ConfigError, setting

    @dataclasses.dataclass(frozen=True)
    class Settings:
        fast: bool = setting(False, "Run fast. More text.")
        rate: float = setting(0.5, "Step size.")
        steps: int = setting(10, "Steps.")
        name: str = setting("a", "Name.")

    parser = argparse.ArgumentParser(exit_on_error=False)
    add_field_options(parser, Settings)
    ns = parser.parse_args(["--fast", "--rate", "0.25", "--steps", "3", "--name", "b"])
    assert vars(ns) == {"fast": True, "rate": 0.25, "steps": 3, "name": "b"}
    assert vars(parser.parse_args(["--no-fast"])) == {"fast": False}
    assert vars(parser.parse_args([])) == {}
    assert "Run fast (default False)" in " ".join(parser.format_help().split())
    with pytest.raises(argparse.ArgumentError, match="steps must be an integer; got '3.5'"):
        parser.parse_args(["--steps", "3.5"])
    with pytest.raises(argparse.ArgumentError, match="rate must be a number; got 'x'"):
        parser.parse_args(["--rate", "x"])
    from mbmf.config import parse_value

    assert parse_value("fast", "yes", Settings) is True
    with pytest.raises(ConfigError, match="fast must be true or false"):
        parse_value("fast", "maybe", Settings)


def test_config_checks_each_field_by_its_type():
    from mbmf.config import ConfigError

    assert type(Config(F=np.int64(2)).F) is int
    with pytest.raises(ConfigError, match="F must be an integer, got True"):
        Config(F=True)
    with pytest.raises(ConfigError, match="n_init must be an integer, got 2.0"):
        Config(n_init=2.0)
    with pytest.raises(ConfigError, match="task must be a string, got 3"):
        Config(task=3)


def test_unreachable_scheduler(tmp_path, capsys):
    results = tmp_path / "results"
    address = f"tcp://127.0.0.1:{free_port()}"
    t0 = time.perf_counter()
    code = main(run(["--scheduler", address, "--connect-timeout", "2"], results))
    assert code == 2 and time.perf_counter() - t0 < 10
    err = capsys.readouterr().err
    assert err.startswith("mbmf: error: cannot reach the dask scheduler") and address in err
    assert files_under(results) == []


def test_results_folder_that_cannot_be_written(tmp_path, capsys):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")  # (tests run as root too, so no chmod: a file in the way)
    assert main(run([], blocker / "results")) == 2
    err = capsys.readouterr().err
    assert err.startswith("mbmf: error: the results folder") and "cannot be written" in err
    assert main(run([], blocker)) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert blocker.read_text() == "x"


def test_run_then_status(tmp_path, capsys):
    results = tmp_path / "results"
    args = ["--task", "point-mass", "--method", "mbmf", "--F", "1", "--trials", "2"]
    assert main(run(args, results)) == 0
    out = capsys.readouterr().out
    assert "stored 2 trials (2 new)" in out
    assert "point-mass MBMF (F=1): best cost after 2 iterations" in out and "±" in out
    store = ResultStore(results)
    assert sorted(c.seed for c in store.configs()) == [0, 1]
    assert {c.label for c in store.configs()} == {"MBMF (F=1)"}
    # A second run loads instead of recomputing.
    assert main(run(args, results)) == 0
    assert "stored 2 trials (0 new)" in capsys.readouterr().out

    # A trial of another package version is reported and ignored.
    old = store.load(store.configs()[0])
    ResultStore(results, version="0.0.1").save(old)
    assert main(["status", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    assert "stored trials: 2" in out
    assert "paper set, point-mass (25 iterations):" in out
    assert "paper set, arm-push (20 iterations):" in out
    assert re.search(r"^ +MBMF \(F=10\) +0/30 +missing 30$", out, re.M)
    assert (
        "point-mass MBMF (F=1) (2 iterations, n_init=2, direct_maxfun=40, "
        "gp_max_points=50, gp_restarts=0, surface_restarts=0): 2 trial(s)"
    ) in out
    assert "1 stored trial(s) of other package versions are ignored (0.0.1: 1)" in out


def test_run_with_a_preset_takes_explicit_options_over_it(tmp_path, capsys):
    results = tmp_path / "results"
    assert main(run(["--method", "mf", "--trials", "1", "--preset", "fast"], results)) == 0
    (cfg,) = ResultStore(results).configs()
    # gp_fit from the preset; the particles and DIRECT budget given explicitly (TINY_ARGS).
    assert (cfg.gp_fit, cfg.n_particles, cfg.direct_maxfun) == ("numpy", 4, 40)
    capsys.readouterr()
    assert main(["status", "--preset", "fast", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    assert "paper set at the fast preset, point-mass (25 iterations):" in out
    assert "direct_maxfun=40" in out  # the tiny trial is not of the fast paper set
    # A trial of the fast paper set is counted there, not listed among the others.
    from mbmf.config import PRESETS
    from mbmf.paper import paper_configs

    store = ResultStore(results)
    trial = as_trial_of(store.load(cfg), paper_configs("arm-push", trials=1, **PRESETS["fast"])[0])
    store.save(trial)
    assert main(["status", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    assert "paper set at the fast preset: 1/510 trials stored (mbmf status --preset fast)" in out
    assert "arm-push MF" not in out


def test_status_counts_paper_trials(tmp_path, capsys, monkeypatch):
    store = ResultStore(tmp_path)
    cfg = paper.paper_configs("point-mass", trials=1)[0]  # MF seed 0
    tiny = run_trial(Config(**{**cfg.to_dict(), **dict(iterations=2)}))
    fake = as_trial_of(tiny, cfg)  # stored under the paper configuration
    store.save(fake)
    assert main(["status", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^ +MF +1/30 +missing 29 +[0-9.]+ core-s per trial$", out, re.M)
    assert re.search(r"^ +MB +0/30 +missing 30$", out, re.M)
    # The compute of what is stored: the one trial's compute_seconds.
    from mbmf.sweep import compute_seconds

    spent = re.search(r"^compute of the stored trials: ([0-9.]+) core-s \(the sum", out, re.M)
    assert float(spent.group(1)) == round(compute_seconds(fake), 1) > 0
    assert re.search(
        r"^compute of the 569 missing trials: about [0-9.]+ core-minutes \([0-9.]+ min on \d+ "
        r"cores\) for 29 trial\(s\), from the stored trials of the same configurations; the "
        r"other 540 trial\(s\) are of configurations with none stored: their compute is "
        r"unknown and not included$",
        out,
        re.M,
    )
    # Trials outside the paper set are listed with the settings that set them apart.
    for changes in (dict(iterations=2), dict(surface_lengthscale_prior=0, n_particles=7)):
        store.save(as_trial_of(tiny, cfg.replace(**changes)))
    assert main(["status", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "stored trials: 3" in out
    assert "  point-mass MF (2 iterations): 1 trial(s)" in out
    assert (
        "  point-mass MF (25 iterations, n_particles=7, surface_lengthscale_prior=0): 1 trial(s)"
        in out
    )


def test_status_counts_the_bias_study_by_model(tmp_path, capsys):
    """The model-bias study's trials (mbmf.bias) are counted per method and model, not listed
    among the other configurations; a simulator model's trial outside it is listed with its
    model and without the GP settings that the model normalises away."""
    from mbmf.bias import BIAS_TRIALS, bias_configs
    from mbmf.config import preset_settings

    store = ResultStore(tmp_path)
    tiny = run_trial(Config(task="arm-push", method="mf", iterations=2, seed=100))
    (cfg,) = [
        c
        for c in bias_configs("arm-push", trials=1, **preset_settings("paper"))
        if c.model == "box-mass-x2" and c.method == "mb"
    ]
    store.save(as_trial_of(tiny, cfg))
    assert main(["status", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "model-bias study (mbmf.bias, notebooks/bias.ipynb), design seeds 100-119:" in out
    assert re.search(
        rf"^ +MB \| box-mass-x2 +1/{BIAS_TRIALS} +missing {BIAS_TRIALS - 1}$", out, re.M
    )
    assert re.search(rf"^ +MB \| oracle +0/{BIAS_TRIALS} +missing {BIAS_TRIALS}$", out, re.M)
    assert "seeds complete on both tasks (every configuration): none" in out
    assert "other configurations stored" not in out
    store.save(as_trial_of(tiny, cfg.replace(iterations=3)))
    assert main(["status", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "  arm-push MB (3 iterations, model=box-mass-x2): 1 trial(s)" in out


def test_reproduce_runs_missing_trials_and_notebooks(tmp_path, capsys, monkeypatch):
    # Once this version's set is the one the notebooks show (mbmf.paper.SHOWN_VERSION),
    # reproduce computes what is missing of it. A miniature paper set, so that the whole
    # command runs in seconds.
    monkeypatch.setattr("mbmf.paper.SHOWN_VERSION", mbmf.__version__)
    tiny = dict(n_init=2, n_particles=4, direct_maxfun=40, gp_max_points=50, gp_restarts=0)
    real_configs, real_optimal = paper.paper_configs, paper.optimal_policy
    real_reference = paper.reference_configs
    monkeypatch.setattr(paper, "PAPER", {"point-mass": PaperSet(iterations=2, K=(1,), F=(1,))})
    monkeypatch.setattr(
        paper,
        "paper_configs",
        lambda task, trials=1, **preset: real_configs(
            task, 1, surface_restarts=0, **{**preset, **tiny}
        ),
    )
    monkeypatch.setattr(
        paper,
        "reference_configs",
        lambda task, trials=1, **preset: real_reference(task, 1, **{**preset, **tiny}),
    )
    monkeypatch.setattr(
        paper,
        "optimal_policy",
        lambda task, store: real_optimal(task, budget=20, store=store),
    )
    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    monkeypatch.setattr("mbmf.paths.notebooks_dir", lambda: notebooks)
    results = tmp_path / "results"
    args = ["reproduce", "--results", str(results), "--no-progress"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"paper set of mbmf {mbmf.__version__}: 0/4 trials stored" in out
    assert "no notebooks" in out
    stored = ResultStore(results).configs()
    assert len(stored) == 5  # the paper set and random search, the reference
    assert sorted(c.method for c in stored) == ["mb", "mb+mf", "mbmf", "mf", "random"]
    assert len(list((results / "optimal").iterdir())) == 1
    assert main(["status", "--results", str(results)]) == 0
    assert "optimal policies" in capsys.readouterr().out

    # A notebook is executed in place, in the notebooks folder.
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    parameters = nbformat.v4.new_code_cell("trials = 1")
    parameters.metadata["tags"] = ["parameters"]
    nb.cells = [
        parameters,
        nbformat.v4.new_code_cell("open('ran.txt', 'w').write('ok')\nprint(6 * 7, trials)"),
        nbformat.v4.new_code_cell("import os\nprint(os.environ['MBMF_RESULTS'])"),
    ]
    nbformat.write(nb, notebooks / "demo.ipynb")
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"paper set of mbmf {mbmf.__version__}: 4/4 trials stored" in out
    assert "demo.ipynb trials=30\n" in out  # jobs is not declared by it
    assert (notebooks / "ran.txt").read_text() == "ok"
    executed = nbformat.read(notebooks / "demo.ipynb", as_version=4)
    # After the sweep a notebook is run with the paper's number of trials, on --results.
    assert executed.cells[0].source == "trials = 30"  # the notebook reads as it was run
    assert executed.cells[-2].outputs[0]["text"].strip() == "42 30"
    assert executed.cells[-1].outputs[0]["text"].strip() == str(results.resolve())
    assert "papermill" not in executed.metadata
    assert not any("papermill" in c.metadata or "execution" in c.metadata for c in executed.cells)
    assert not list(notebooks.glob(".*.running.ipynb"))
    # --no-sweep: nothing computed first, the notebook runs with its own parameters.
    nbformat.write(nb, notebooks / "demo.ipynb")
    assert main([*args, "--no-sweep"]) == 0
    assert "paper set" not in capsys.readouterr().out
    executed = nbformat.read(notebooks / "demo.ipynb", as_version=4)
    assert executed.cells[-2].outputs[0]["text"].strip() == "42 1"
    for bad, message in (
        (["--no-sweep", "--no-notebooks"], "leave nothing to do"),
        (["--no-sweep", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler is for the paper sweep"),
        (["--no-notebooks", "--out", "x"], "--out is where the notebooks go"),
    ):
        assert main([*args, *bad]) == 2
        assert message in capsys.readouterr().err

    # Another preset: its paper set is computed, and the notebook runs with the preset into
    # --out, leaving the committed notebook as it was.
    nb.cells[0].source = "trials = 1\npreset = 'paper'"
    nb.cells[1].source = "print(6 * 7, trials, preset)"
    nbformat.write(nb, notebooks / "demo.ipynb")
    other = nbformat.v4.new_notebook(metadata=nb.metadata)
    other.cells = [nbformat.v4.new_code_cell("raise RuntimeError('must not run')")]
    nbformat.write(other, notebooks / "other.ipynb")  # no preset parameter
    out_dir = tmp_path / "out"
    assert main([*args, "--preset", "fast", "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert f"paper set (fast preset) of mbmf {mbmf.__version__}: 0/4 trials stored" in out
    assert "not run at the fast preset (no preset parameter): other.ipynb" in out
    assert sorted(p.name for p in out_dir.iterdir()) == ["demo.ipynb"]
    (notebooks / "other.ipynb").unlink()
    assert {c.polish for c in ResultStore(results).configs() if c.method != "random"} == {
        600,
        200,
    }
    executed = nbformat.read(out_dir / "demo.ipynb", as_version=4)
    assert executed.cells[0].source == "trials = 30\npreset = 'fast'"
    assert executed.cells[1].outputs[0]["text"].strip() == "42 30 fast"
    assert nbformat.read(notebooks / "demo.ipynb", as_version=4) == nb
    (notebooks / "demo.ipynb").unlink()

    # A failing notebook is reported (exit status 1) after the others have run.
    nb.cells = [nbformat.v4.new_code_cell("raise ValueError('boom')")]
    nbformat.write(nb, notebooks / "broken.ipynb")
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "broken.ipynb failed" in err and "1 notebook(s) failed" in err
    # ... and the failed notebook is left as it was (not half-executed).
    assert nbformat.read(notebooks / "broken.ipynb", as_version=4) == nb


def test_reproduce_reads_the_released_set_and_never_computes_it(tmp_path, capsys):
    """A released set (0.1.0) is read: where a trial of it is missing (an empty folder
    here) ``reproduce --version 0.1.0`` stops before computing anything, with exit 2 and how
    to reproduce this version's set instead."""
    results = tmp_path / "results"
    args = ["reproduce", "--results", str(results), "--no-progress", "--no-notebooks"]
    args += ["--version", "0.1.0"]
    assert main(args) == 2
    captured = capsys.readouterr()
    assert "paper set of mbmf 0.1.0: 0/510 trials stored" in captured.out
    assert "trial(s) are not stored under version 0.1.0" in captured.err
    assert f"this is mbmf {mbmf.__version__}, which cannot compute them" in captured.err
    assert not list(results.rglob("*.json.gz"))
    assert main([*args, "--version", "9.9"]) == 2
    err = capsys.readouterr().err
    assert "--version must be one of 0.1.0, 0.2.0, 0.3.0, 0.3.1; got '9.9'" in err


def test_status_of_another_version_and_of_this_one(tmp_path, capsys):
    """``status`` shows this version's paper set and says which set the notebooks show;
    ``--version`` shows another's, read only, with what is missing of it."""
    results = tmp_path / "results"
    assert main(["status", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    from mbmf.paper import SHOWN_VERSION

    assert f"(result set of mbmf {mbmf.__version__}, this version)" in out
    if SHOWN_VERSION == mbmf.__version__:
        assert "the committed notebooks show this result set" in out
    else:
        assert f"the committed notebooks show the mbmf {SHOWN_VERSION} paper set" in out
        assert "until this version's is complete" in out
    assert "seeds complete on both tasks (every configuration): none" in out
    assert main(["status", "--results", str(results), "--version", "0.1.0"]) == 0
    out = capsys.readouterr().out
    assert f"(result set of mbmf 0.1.0, read only; this is mbmf {mbmf.__version__})" in out
    shown = f"the committed notebooks show the mbmf {SHOWN_VERSION} paper set"
    assert (shown if SHOWN_VERSION != "0.1.0" else "show this result set") in out
    assert "until this version's is complete" not in out
    assert "570 trials are missing from this released set" in out


def test_python_dash_m(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "mbmf", "status", "--results", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0 and "stored trials: 0" in out.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "mbmf", "run", "--F", "0", "--results", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and bad.stderr.startswith("mbmf: error: F must be at least 1")
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------ the bad inputs
def _rewrite(path, edit) -> None:
    import gzip
    import json

    doc = json.loads(gzip.decompress(path.read_bytes()))
    doc = edit(doc) or doc
    path.write_bytes(gzip.compress(json.dumps(doc).encode()))


@pytest.mark.parametrize(
    "edit, reason",
    [
        (lambda d: d["records"].__setitem__("cost", ["abc"]), "records.cost has 1 value(s)"),
        (lambda d: d["config"].__setitem__("iterations", "two"), "config: iterations must be"),
        (lambda d: [d], "the document is a list, not an object"),
        (lambda d: d.__setitem__("n_records", 1), "n_records is 1, but a trial of"),
        (  # best costs that contradict the costs would skew every table (issue 29)
            lambda d: d["records"].__setitem__("best_cost", [0.0] * d["n_records"]),
            "records.best_cost[0] is 0.0, but the lowest finite cost of records 0 .. 0 is",
        ),
    ],
    ids=["cost-string", "iterations-string", "list", "n_records-1", "best-cost-0"],
)
def test_malformed_stored_trial_in_status_and_run(edit, reason, tmp_path, capsys):
    results = tmp_path / "results"
    args = ["--method", "mf", "--trials", "2"]
    assert main(run(args, results)) == 0
    store = ResultStore(results)
    good, bad = sorted(store.configs(), key=lambda c: c.seed)
    before = comparable_of(store, good)
    path = store.path(bad)
    _rewrite(path, edit)
    data = path.read_bytes()
    capsys.readouterr()
    # status: listed as unreadable with its path and the reason, not counted; status 1.
    assert main(["status", "--results", str(results)]) == 1
    out, err = capsys.readouterr()
    assert "stored trials: 1" in out
    assert "1 stored file(s) are unreadable and not counted as stored" in out
    assert re.search(rf"^  .*{re.escape(path.name)}: .*{re.escape(reason)}", out, re.M)
    assert "mbmf: warning: 1 unreadable stored trial file(s)" in err and "Traceback" not in err
    assert path.read_bytes() == data
    # run: named on stderr, recomputed, the bad file kept as *.corrupt; status 0.
    assert main(run(args, results)) == 0
    out, err = capsys.readouterr()
    assert "stored 2 trials (1 new)" in out
    assert err.startswith("mbmf: warning: ") and str(path) in err and reason in err
    assert "mbmf: error" not in err and "Traceback" not in err
    assert path.with_name(path.name + ".corrupt").read_bytes() == data
    assert comparable_of(store, good) == before  # the good trial is untouched
    assert main(["status", "--results", str(results)]) == 0
    out = capsys.readouterr().out
    assert "stored trials: 2" in out and "1 unreadable file(s) set aside earlier" in out


def comparable_of(store, config):
    from mbmf.results import comparable

    return comparable(store.load(config, strict=True), timings=True)


def test_empty_results_path_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (
        ["run", *TINY_ARGS, "--method", "mf", "--trials", "1", "--results", ""],
        ["status", "--results", ""],
        ["reproduce", "--results", "", "--no-notebooks"],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("mbmf: error: --results is empty"), err
    monkeypatch.setenv("MBMF_RESULTS", "")
    for argv in (["run", *TINY_ARGS, "--method", "mf", "--trials", "1"], ["status"]):
        assert main(argv) == 2
        assert capsys.readouterr().err.startswith("mbmf: error: MBMF_RESULTS is set but empty")
    assert list(tmp_path.iterdir()) == []  # nothing written in the current folder


def test_status_of_a_file_is_an_error(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert main(["status", "--results", str(blocker)]) == 2
    assert "mbmf: error: the results folder" in capsys.readouterr().err
    monkeypatch.setenv("MBMF_RESULTS", str(blocker))
    assert main(["status"]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert blocker.read_text() == "x"


def test_malformed_scheduler_address_fails_at_once(tmp_path, capsys):
    results = tmp_path / "results"
    t0 = time.perf_counter()
    assert main(run(["--scheduler", "garbage"], results)) == 2
    assert time.perf_counter() - t0 < 5
    err = capsys.readouterr().err
    assert err.startswith("mbmf: error: --scheduler: 'garbage' is not a dask scheduler address")
    assert "Exception ignored" not in err and "Traceback" not in err
    assert files_under(results) == []
    with pytest.raises(sweep.SchedulerError, match="positive finite"):
        sweep.connect("tcp://127.0.0.1:1", float("nan"))


def test_jobs_are_capped_at_the_number_of_trials(tmp_path, capsys, monkeypatch):
    started = []

    class FakeLoky(sweep._Serial):
        def __init__(self, jobs):
            started.append(jobs)
            super().__init__(progress=False)

    monkeypatch.setattr(sweep, "_Loky", FakeLoky)
    assert main(run(["--method", "mf", "--trials", "1", "--jobs", "6"], tmp_path / "r")) == 0
    assert main(run(["--method", "mf", "--trials", "3", "--jobs", "2"], tmp_path / "r")) == 0
    assert started == [1, 2]  # one new trial, then two


def test_status_reports_old_temporary_files(tmp_path, capsys):
    import os

    old = tmp_path / "point-mass" / "mf" / ".tmp-000-abc.json.gz.x"
    old.parent.mkdir(parents=True)
    old.write_bytes(b"")
    os.utime(old, (time.time() - 3 * 86400,) * 2)
    assert main(["status", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "1 temporary file(s) of interrupted writes, older than a day" in out
    assert old.name in out and old.exists()


def test_closed_output_pipe_ends_quietly(tmp_path):
    import os

    read, write = os.pipe()
    os.close(read)  # the reader is gone (mbmf status | head, after head exits)
    try:
        out = subprocess.run(
            [sys.executable, "-m", "mbmf", "status", "--results", str(tmp_path)],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write)
    assert out.returncode == 141 and out.stderr == ""


# ------------------------------------------------------------------ the smaller items
def test_status_of_an_empty_or_missing_store_says_the_compute_is_unknown(
    tmp_path, capsys, monkeypatch
):
    """Not "about 0.0 core-hours" beside 510 missing trials; and status creates nothing,
    whether the folder is named by --results or by MBMF_RESULTS (nested)."""
    missing = tmp_path / "a" / "b" / "results"
    expected = (
        "compute of the 570 missing trials: unknown (no trial of their configurations is "
        "stored to estimate it from)"
    )
    assert main(["status", "--results", str(missing)]) == 0
    out = capsys.readouterr().out
    assert "stored trials: 0" in out and expected in out and "0.0 core" not in out
    monkeypatch.setenv("MBMF_RESULTS", str(missing))
    assert main(["status"]) == 0
    assert expected in capsys.readouterr().out
    assert list(tmp_path.iterdir()) == []  # nothing created


def test_a_method_folder_that_cannot_be_written_is_found_before_computing(
    tmp_path, capsys, monkeypatch
):
    results = tmp_path / "results"
    assert main(run(["--method", "mb", "--trials", "1"], results)) == 0
    kept = files_under(results)
    data = {p: p.read_bytes() for p in kept}
    blocker = results / "point-mass" / "mf"  # a file where the method's folder goes
    blocker.write_text("x")
    computed = []
    monkeypatch.setattr(sweep, "_execute", lambda *a, **k: computed.append(a))
    assert main(run(["--method", "mf", "--trials", "1"], results)) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"mbmf: error: the results folder {str(blocker)!r} cannot be written")
    assert computed == []  # refused before any trial was computed
    assert blocker.read_text() == "x"
    assert {p: p.read_bytes() for p in kept} == data and len(files_under(results)) == 2


def _slow_stored_trial(results, seconds: float) -> None:
    """Run one tiny MF trial (seed 0) and store it as if it had taken ``seconds``."""
    from dataclasses import replace

    assert main(run(["--method", "mf", "--trials", "1"], results)) == 0
    store = ResultStore(results)
    (cfg,) = store.configs()
    trial = store.load(cfg)
    per = seconds / len(trial.records)
    records = [
        replace(r, t_model=per, t_surface=0.0, t_acquisition=0.0, t_rollout=0.0)
        for r in trial.records
    ]
    store.save(TrialResult(config=cfg, records=records))


def test_a_long_sweep_prints_its_estimate_or_asks(tmp_path, capsys, monkeypatch):
    results = tmp_path / "results"
    _slow_stored_trial(results, 7200.0)  # two core-hours per trial
    before = {p: p.read_bytes() for p in files_under(results)}
    capsys.readouterr()
    estimate = "mbmf: 2 trials to compute: about 4.0 core-hours ("
    # On a terminal, without --yes: asked; "no" starts nothing.
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    monkeypatch.setattr("builtins.input", lambda prompt: "n")
    assert main(run(["--method", "mf", "--trials", "3"], results)) == 1
    err = capsys.readouterr().err
    assert err.startswith(estimate) and "mbmf: not started: 2 trials to compute" in err
    assert {p: p.read_bytes() for p in files_under(results)} == before
    # Not on a terminal (CI, papermill, a pipe), or with --yes: printed, then it goes on.
    monkeypatch.setattr("builtins.input", lambda prompt: pytest.fail("asked"))
    assert main(run(["--method", "mf", "--trials", "2", "--yes"], results)) == 0
    err = capsys.readouterr().err
    assert err.startswith("mbmf: 1 trials to compute: about 2.0 core-hours (")
    monkeypatch.setattr(sys.stdin, "isatty", lambda: False, raising=False)
    assert main(run(["--method", "mf", "--trials", "3"], results)) == 0
    assert "stored 3 trials (1 new)" in capsys.readouterr().out
    assert all(p.read_bytes() == b for p, b in before.items())


def test_a_long_sweep_of_new_seeds_is_estimated_from_the_stored_ones(tmp_path, capsys, monkeypatch):
    # Issue 29, item 5: no trial of seeds 200-201 is stored; the seed-0 trial of the same
    # configuration is, and the estimate comes from it.
    results = tmp_path / "results"
    _slow_stored_trial(results, 7200.0)
    before = {p: p.read_bytes() for p in files_under(results)}
    capsys.readouterr()
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    monkeypatch.setattr("builtins.input", lambda prompt: "n")
    args = ["--method", "mf", "--trials", "2", "--seed-start", "200"]
    assert main(run(args, results)) == 1
    err = capsys.readouterr().err
    assert err.startswith("mbmf: 2 trials to compute: about 4.0 core-hours (")
    assert "mbmf: not started" in err
    assert {p: p.read_bytes() for p in files_under(results)} == before
    # Another configuration (MB) has no stored trial to estimate from: not asked.
    monkeypatch.setattr("builtins.input", lambda prompt: pytest.fail("asked"))
    assert main(run(["--method", "random", "--seed-start", "200"], results)) == 0


def test_mb_plus_mf_says_it_stored_its_mb_prefix_too(tmp_path, capsys):
    results = tmp_path / "results"
    args = ["--method", "mb+mf", "--K", "1", "--trials", "1"]
    assert main(run(args, results)) == 0
    out = capsys.readouterr().out
    assert "stored 1 trials (1 new)" in out
    assert "stored 1 MB trial(s) too, the prefix of MB+MF (K=1) (new), in " in out
    store = ResultStore(results)
    (mb,) = [c for c in store.configs() if c.method == "mb"]
    (mbplusmf_path,) = [store.path(c) for c in store.configs() if c.method == "mb+mf"]
    assert len(files_under(results)) == 2
    # A corrupt prefix is set aside and recomputed: said so, as is the MB+MF trial redone.
    mb_path = store.path(mb)
    mb_path.write_bytes(b"not gzip")
    mbplusmf_path.unlink()
    assert main(run(args, results)) == 0
    out = capsys.readouterr().out
    assert "stored 1 trials (1 new)" in out and "stored 1 MB trial(s) too" in out
    assert mb_path.with_name(mb_path.name + ".corrupt").read_bytes() == b"not gzip"
    assert store.load(mb) is not None
    # Nothing new: neither line says new.
    assert main(run(args, results)) == 0
    out = capsys.readouterr().out
    assert "stored 1 trials (0 new)" in out and "MB trial(s) too" not in out


def test_a_long_sweep_in_a_notebook_prints_its_estimate_first(tmp_path, capsys, monkeypatch):
    """notebook.results (what papermill runs) never asks: the estimate is on stderr first."""
    from mbmf import notebook

    results = tmp_path / "results"
    _slow_stored_trial(results, 7200.0)
    capsys.readouterr()
    cfg = ResultStore(results).configs()[0]
    order = []
    monkeypatch.setattr(
        sweep,
        "_execute",
        lambda *a, **k: order.append(capsys.readouterr().err) or run_trial(a[0]),
    )
    settings = {
        k: getattr(cfg, k)
        for k in (
            "n_init",
            "n_particles",
            "direct_maxfun",
            "gp_max_points",
            "gp_restarts",
            "surface_restarts",
        )
    }
    frame = notebook.results(
        "point-mass",
        ["MF"],
        trials=2,
        iterations=2,
        progress=False,
        store=ResultStore(results),
        **settings,
    )
    assert sorted(frame["seed"].unique()) == [0, 1]
    assert order[0].startswith("mbmf: 1 trials to compute: about 2.0 core-hours (")


def test_sigterm_shuts_the_worker_processes_down(tmp_path):
    """SIGTERM: the loky workers are stopped with the parent (status 143), finished trials
    are kept. SIGKILL cannot be caught: the workers then exit when their trial ends."""
    import os
    import signal

    def tree(pid):
        try:
            with open(f"/proc/{pid}/task/{pid}/children") as fh:
                kids = [int(k) for k in fh.read().split()]
        except OSError:
            return []
        return [p for k in kids for p in (k, *tree(k))]

    def alive(pid):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    if not os.path.exists(f"/proc/{os.getpid()}/task/{os.getpid()}/children"):
        pytest.skip("needs /proc/<pid>/task/<pid>/children")
    err = (tmp_path / "err").open("w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mbmf",
            "run",
            "--method",
            "mb",
            "--trials",
            "4",
            "--jobs",
            "2",
            "--no-progress",
            "--results",
            str(tmp_path / "results"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=err,
    )
    t0 = time.time()
    while len(tree(proc.pid)) < 3 and time.time() - t0 < 60:  # two workers and loky's helper
        time.sleep(0.2)
    time.sleep(1.0)
    workers = tree(proc.pid)
    assert len(workers) >= 2
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 143
    err.close()
    assert "mbmf: terminated; every finished trial is stored" in (tmp_path / "err").read_text()
    deadline = time.time() + 5
    while any(map(alive, workers)) and time.time() < deadline:
        time.sleep(0.2)
    assert not [w for w in workers if alive(w)]


def test_reproduce_keeps_a_study_notebooks_own_preset_and_trials():
    # The bias study names its own trials (20 design seeds), preset and result set:
    # reproducing the paper set (30 trials) or another preset must not re-run it with those.
    from mbmf.paper import FIGURES
    from mbmf.reproduce import notebook_parameters

    study = FIGURES["bias"]
    wanted = {"trials": 30, "jobs": 2, "preset": "fast", "version": "0.2.0"}
    assert {k: study[k] for k in ("trials", "preset", "version")} != {
        k: wanted[k] for k in ("trials", "preset", "version")
    }
    assert notebook_parameters("bias", wanted) == {
        "trials": study["trials"],
        "jobs": 2,
        "preset": study["preset"],
        "version": study["version"],
    }
    wanted = {"trials": 30, "jobs": 2, "preset": "paper", "version": mbmf.__version__}
    assert notebook_parameters("fig1", wanted) == wanted
    assert notebook_parameters("bias", {"jobs": 2}) == {"jobs": 2}  # --no-sweep: its own
    # A notebook that shows another result set than the shown one (presets: 0.1.0's, which
    # holds its fast preset) keeps it when the shown set is reproduced, and follows an
    # explicit other version.
    from mbmf.paper import SHOWN_VERSION

    assert FIGURES["presets"]["version"] != SHOWN_VERSION
    shown = {"trials": 30, "jobs": 2, "version": SHOWN_VERSION}
    assert notebook_parameters("presets", shown) == {**shown, "version": "0.1.0"}
    other = {**shown, "version": "9.9.9"}
    assert notebook_parameters("presets", other) == other
    assert notebook_parameters("fig1", shown) == shown


def test_run_notebook_leaves_jobs_as_committed_and_the_kernel_quiet(tmp_path, capfd):
    """``mbmf reproduce --jobs 2`` runs a notebook with ``jobs = 2`` but writes it back with
    its own ``jobs = 1`` (so the committed notebooks stay unmodified), and the kernel's
    connection is encrypted (no "running over TCP without encryption" warning)."""
    from mbmf.reproduce import run_notebook

    nb = nbformat.v4.new_notebook()
    params = nbformat.v4.new_code_cell("trials = 30\njobs = 1")
    params.metadata["tags"] = ["parameters"]
    nb.cells = [params, nbformat.v4.new_code_cell("print('ran with', 2 * jobs, 'half-jobs')")]
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    path = tmp_path / "tiny.ipynb"
    nbformat.write(nb, path)
    run_notebook(path, {"trials": 30, "jobs": 2}, tmp_path / "results", progress=False)
    done = nbformat.read(path, as_version=4)
    assert done.cells[0].source == "trials = 30\njobs = 1"
    assert done.cells[1].outputs[0]["text"] == "ran with 4 half-jobs\n"  # it ran with 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.ipynb"]
    assert "without encryption" not in capfd.readouterr().err


def test_strip_run_metadata_joins_the_pieces_of_one_stream():
    """Where the kernel flushed its buffer depends on timing: the committed text must not."""
    import nbformat

    from mbmf.reproduce import strip_run_metadata

    cell = nbformat.v4.new_code_cell("print(1); print(2)")
    cell.outputs = [
        nbformat.v4.new_output("stream", name="stdout", text="a\n"),
        nbformat.v4.new_output("stream", name="stdout", text="b\n"),
        nbformat.v4.new_output("stream", name="stderr", text="warn\n"),
        nbformat.v4.new_output("execute_result", data={"text/plain": "3"}, execution_count=1),
        nbformat.v4.new_output("stream", name="stdout", text="c\n"),
    ]
    cell.metadata["execution"] = {"iopub.status.busy": "2026-01-01"}
    nb = nbformat.v4.new_notebook(cells=[cell], metadata={"papermill": {"duration": 1.0}})
    strip_run_metadata(nb)
    assert "papermill" not in nb.metadata and "execution" not in cell.metadata
    assert [(o.output_type, o.get("name"), o.get("text")) for o in cell.outputs] == [
        ("stream", "stdout", "a\nb\n"),
        ("stream", "stderr", "warn\n"),
        ("execute_result", None, None),
        ("stream", "stdout", "c\n"),
    ]
    nbformat.validate(nb)


def test_verify_reruns_stored_trials_and_reports_them(tmp_path, capsys):
    """``mbmf verify`` re-runs stored trials here and stores nothing: trials of this
    machine's numerics are identical (exit 0); a deliberately perturbed re-run is reported
    as not identical, with the paired difference of the final cost still computed."""
    from mbmf.numerics import verify

    results = tmp_path / "results"
    args = ["--method", "mb", "--trials", "2", "--polish", "20"]
    assert main(run(args, results)) == 0
    capsys.readouterr()
    files = sorted(results.rglob("*.json.gz"))
    verify_args = ["verify", *TINY_ARGS, *args, "--results", str(results)]
    assert main(verify_args) == 0
    out = capsys.readouterr().out
    assert "point-mass MB: 2 stored trial(s) re-run here" in out
    assert "stored on this machine's numerics: 2; on other or unrecorded numerics: 0" in out
    assert "identical records: 2/2 (2/2 of this machine's)" in out
    assert "final best cost, re-run - stored: +0.00 ± 0.00 (mean ± SE over 2 seeds)" in out
    assert sorted(results.rglob("*.json.gz")) == files  # nothing stored

    store = ResultStore(results)
    stored = [store.load(c) for c in store.configs()]

    def perturbed(config):
        trial = run_trial(config)
        last = trial.records[-1]
        trial.records[-1] = dataclasses.replace(last, best_cost=last.best_cost + 1.5)
        return trial

    report = verify(stored, rerun=perturbed)
    assert (report.n, report.identical, report.same_numerics) == (2, 0, 2)
    assert report.initial_agree == 2 and not report.as_promised
    assert report.difference == pytest.approx(1.5) and report.difference_se == pytest.approx(0)
    assert "NOT as promised" in report.text()
    # Trials that are not stored are refused before anything runs.
    assert main([*verify_args[:-2], "--seed-start", "5", "--results", str(results)]) == 2
    assert "2 of the 2 trials are not stored under mbmf" in capsys.readouterr().err


def _checksums(folder) -> dict:
    import hashlib

    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_a_file_whose_name_and_content_disagree_is_unreadable_everywhere(tmp_path, capsys):
    """Another seed's trial copied under a trial's name, or a trial whose document names
    another version than its name's key: one verdict, unreadable, from status (exit 1),
    to_frame (warned, or raised with strict) and load; run sets it aside as *.corrupt and
    recomputes it; nothing else stored is touched."""
    import shutil

    from mbmf.results import CorruptResultError, dumps_gz, loads_gz

    results = tmp_path / "results"
    assert main(run(["--method", "mf", "--trials", "3", "--seed-start", "4"], results)) == 0
    store = ResultStore(results)
    by_seed = {c.seed: store.path(c) for c in store.configs()}
    shutil.copy(by_seed[6], by_seed[5])  # seed 6's trial under seed 5's name
    doc = loads_gz(by_seed[4].read_bytes())
    doc["version"] = "0.1.0"  # a version edited inside, the name kept
    by_seed[4].write_bytes(dumps_gz(doc))
    before = _checksums(results)
    capsys.readouterr()
    assert main(["status", "--results", str(results)]) == 1
    out = capsys.readouterr().out
    assert "2 stored file(s) are unreadable and not counted as stored" in out
    assert out.count("its configuration or key is not the one its file name stands for") == 2
    assert "stored trials: 1" in out
    with pytest.raises(CorruptResultError):
        store.to_frame(strict=True)
    assert sorted(store.to_frame()["seed"].unique()) == [6]
    for seed in (4, 5):
        cfg = store.configs()[0].replace(seed=seed)
        with pytest.raises(CorruptResultError, match="file name|version 0.1.0"):
            store.load(cfg, strict=True)
    assert _checksums(results) == before  # reading changed nothing
    assert main(run(["--method", "mf", "--trials", "3", "--seed-start", "4"], results)) == 0
    err = capsys.readouterr().err
    assert err.count("it is recomputed (the file is kept as") == 2
    after = _checksums(results)
    for seed in (4, 5):
        name = str(by_seed[seed].relative_to(results))
        assert after[name + ".corrupt"] == before[name]  # the bad file kept aside
    assert main(["status", "--results", str(results)]) == 0


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ("{not json", "not a JSON document"),
        ("[1, 2]", "the document is a list, not an object"),
        ('{"kind": "optimal-policy"}', "the document has no 'task'"),
        ("COST_STRING", "cost must be a finite number, got 'low'"),
    ],
)
def test_a_bad_optimal_policy_file_is_named(tmp_path, capsys, content, reason):
    """results/optimal/*.json is checked like a trial file: status names it (exit 1), and
    optimal_policy() sets it aside and recomputes it."""
    import json

    results = tmp_path / "results"
    store = ResultStore(results)
    good = paper.optimal_policy("point-mass", budget=20, store=store)
    (path,) = (results / "optimal").glob("*.json")
    if content == "COST_STRING":
        doc = json.loads(path.read_text())
        doc["cost"] = "low"
        content = json.dumps(doc)
    path.write_text(content)
    assert main(["status", "--results", str(results)]) == 1
    out = capsys.readouterr().out
    assert f"optimal/{path.name}: {reason}" in out or reason in out
    again = paper.optimal_policy("point-mass", budget=20, store=store)
    assert again.cost == good.cost
    assert (path.parent / (path.name + ".corrupt")).read_text() == content


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_lab_starts_jupyter_as_root_too(tmp_path):
    """As root (a container's default user) Jupyter refuses to start without --allow-root;
    `make lab` passes it then, and only then (a stand-in jupyter prints its arguments)."""
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    jupyter = venv / "bin" / "jupyter"
    jupyter.write_text('#!/bin/sh\necho "jupyter $*"\n')
    jupyter.chmod(0o755)
    (venv / ".installed").touch()  # set up already (newer than the lock)
    out = subprocess.run(
        ["make", "--no-print-directory", "lab", f"VENV={venv}", "-o", "system-deps"],
        cwd=Path(__file__).resolve().parents[1],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    want = "jupyter lab notebooks/" + (" --allow-root" if os.getuid() == 0 else "")
    assert out.splitlines()[-1].rstrip() == want
