"""The notebooks' helpers (mbmf.notebook) and the notebooks under papermill.

The notebooks' committed outputs are checked by ``pytest --nbval`` (see the Makefile's test
target); here: their parameter checks stop a bad run with a clear message, and a setting
that is not stored is computed and stored.
"""

from __future__ import annotations

import importlib.util
import re

import nbformat
import numpy as np
import pandas as pd
import papermill
import pytest

import mbmf
from mbmf import notebook
from mbmf.config import PRESETS, Config
from mbmf.paper import SHOWN_VERSION
from mbmf.paths import ROOT, notebooks_dir
from mbmf.results import ResultStore

TINY_NB = dict(iterations=2, n_init=2, direct_maxfun=30, surface_restarts=0, gp_restarts=0)

NOTEBOOKS = [
    "beyond",
    "bias",
    "fig1",
    "fig2",
    "fig3",
    "fig4",
    "fig5",
    "fig6",
    "fig7",
    "fig8",
    "presets",
    "table1",
    "table2",
]


# ------------------------------------------------------------------ parameter checks
def test_check_accepts_and_normalises():
    p = notebook.check(
        task="arm-push", trials=np.int64(3), iterations=20, seed=0, F=10, K=15, jobs=-1, Fs=[1, 5]
    )
    assert p == {
        "task": "arm-push",
        "trials": 3,
        "iterations": 20,
        "seed": 0,
        "F": 10,
        "K": 15,
        "jobs": -1,
        "Fs": (1, 5),
    }
    assert type(p["trials"]) is int


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"F": 0}, "parameter F (MBMF's model-refit period) must be at least 1; got 0"),
        ({"K": -1}, "parameter K (MB+MF's switch point) must be at least 1; got -1"),
        ({"trials": 0}, "parameter trials (trials per configuration) must be at least 1; got 0"),
        ({"F": "abc"}, "parameter F (MBMF's model-refit period) must be an integer; got 'abc'"),
        ({"F": 2.5}, "must be an integer; got 2.5 (float)"),
        ({"F": True}, "must be an integer; got True (bool)"),
        ({"task": "cube"}, "parameter task must be one of 'point-mass', 'arm-push'; got 'cube'"),
        ({"jobs": 0}, "parameter jobs (worker processes, or -1 for every CPU) must be at least 1"),
        ({"Ks": "[5, 10]"}, "parameter Ks must be a non-empty list of integers; got '[5, 10]'"),
        ({"Ks": []}, "parameter Ks must be a non-empty list of integers"),
        ({"Fs": [1, 0]}, "parameter Fs[1] (MBMF's model-refit period) must be at least 1; got 0"),
        ({"K": 25, "iterations": 25}, "parameter K must be smaller than iterations (25)"),
        ({"Ks": [5, 30], "iterations": 25}, "parameter Ks[1] must be smaller than iterations"),
        # The rule of Config and the command line (issue 29, item 6).
        ({"F": 26, "iterations": 25}, "parameter F must be at most iterations (25): it is"),
        ({"Fs": [1, 30], "iterations": 25}, "parameter Fs[1] must be at most iterations (25)"),
        ({"refit_z": 0}, "parameter refit_z (MBMF (F=auto)'s refit threshold) must be at least 1"),
        ({"colour": 1}, "unknown parameter 'colour'"),
        (
            {"preset": "turbo"},
            "parameter preset must be one of 'paper', 'fast', 'revised', 'legacy'; got 'turbo'",
        ),
        ({"preset": 1}, "parameter preset must be one of"),
        ({"version": "9.9"}, "parameter version (the package version of the result set shown)"),
        ({"version": 0.1}, "must be one of '0.1.0', '0.2.0', '0.3.0', '0.3.1'; got 0.1"),
    ],
)
def test_check_rejects_bad_parameters(params, message):
    with pytest.raises(notebook.ParameterError) as err:
        notebook.check(**params)
    assert message in str(err.value)


def test_config_of_labels():
    assert notebook.config_of("point-mass", "MF") == Config(task="point-mass", method="mf")
    c = notebook.config_of("arm-push", "MBMF (F=5)", iterations=20, seed=3)
    assert (c.method, c.F, c.iterations, c.seed) == ("mbmf", 5, 20, 3)
    assert notebook.config_of("point-mass", "MB+MF (K=10)").K == 10
    for bad in ("MBMF", "MB (K=5)", "MBMF (K=5)", "mbmf (F=5)", "PILCO"):
        with pytest.raises(notebook.ParameterError, match="unknown method label"):
            notebook.config_of("point-mass", bad)
    with pytest.raises(notebook.ParameterError, match="K must be smaller than iterations"):
        notebook.config_of("point-mass", "MB+MF (K=5)", iterations=5)


def test_configs_of_seeds():
    cs = notebook.configs_of("point-mass", ["MF", "MB"], trials=3, seed=4, iterations=2)
    assert [(c.method, c.seed) for c in cs] == [
        ("mf", 4),
        ("mf", 5),
        ("mf", 6),
        ("mb", 4),
        ("mb", 5),
        ("mb", 6),
    ]


def test_figure_name():
    paper = {"task": "arm-push", "F": 1, "K": 15, "trials": 30}
    assert notebook.figure_name("fig3", paper) == "fig3"
    assert notebook.figure_name("fig3", {"task": "arm-push", "F": 10, "K": 15}) == "fig3-F10"
    assert notebook.figure_name("fig6", {"Fs": (2, 8), "seed": 0}) == "fig6-Fs2_8"
    assert notebook.figure_name("table1", {"preset": "fast", "seed": 0}) == "table1-presetfast"
    shown = {"version": SHOWN_VERSION, "F": 1}
    assert notebook.figure_name("fig3", shown) == "fig3"
    assert notebook.figure_name("fig3", {**shown, "version": "9.9.9"}) == "fig3-version9.9.9"
    assert notebook.check(preset="fast") == {"preset": "fast"}


# ------------------------------------------------------------------ results
def _frame() -> pd.DataFrame:
    rows = []
    for label, method, costs in (("MF", "mf", [3.0, 5.0]), ("MB", "mb", [1.0, 2.0])):
        for seed, c in enumerate(costs):
            for it, best in enumerate([10.0, c]):
                config = Config(task="point-mass", method=method, iterations=1, seed=seed)
                rows.append(
                    {
                        **config.to_dict(),
                        "key": f"{label}{seed}",
                        "label": label,
                        "iteration": it,
                        "cost": best,
                        "best_cost": best,
                    }
                )
    return pd.DataFrame(rows)


def test_describe_and_final_costs():
    frame = _frame()
    assert notebook.describe(frame) == (
        "point-mass, 1 iterations: 2 configurations x 2 trials (seeds 0-1)"
    )
    assert notebook.describe(frame.iloc[:0]) == "no results"
    table = notebook.final_costs(frame)
    assert list(table.index) == ["MF", "MB"]
    assert table.loc["MF", "mean"] == 4.0
    assert table.loc["MB", "std"] == round(float(np.std([1.0, 2.0], ddof=1)), 2)
    assert table.loc["MB", "n"] == 2


def test_results_computes_missing_and_then_loads(tmp_path):
    store = ResultStore(tmp_path)
    kw = dict(trials=2, iterations=2, seed=1, store=store, progress=False)
    frame = notebook.results("point-mass", ["MF"], **kw)
    assert sorted(frame["seed"].unique()) == [1, 2]
    assert len(store.configs()) == 2
    again = notebook.results("point-mass", ["MF"], **kw)
    pd.testing.assert_frame_equal(frame, again)
    # A preset's settings, with explicit settings on top, are other trials.
    fast = notebook.results("point-mass", ["MF"], preset="fast", direct_maxfun=30, **kw)
    assert set(fast["direct_maxfun"]) == {30}
    assert set(fast["polish"]) == {PRESETS["fast"]["polish"]} != set(frame["polish"])
    assert len(store.configs()) == 4
    with pytest.raises(notebook.ParameterError, match="preset must be one of"):
        notebook.results("point-mass", ["MF"], preset="turbo", **kw)


def test_results_read_a_released_set_and_never_compute_into_it(tmp_path):
    """A result set of another version (the 0.1.0 set, which `presets` shows) is read
    with the settings that version gave the preset; a trial missing from it is an error
    that says how to get this version's set, and nothing is computed or stored."""
    from mbmf.config import preset_settings
    from mbmf.loop import run_trial
    from mbmf.sweep import OtherVersionError

    old = ResultStore(tmp_path, version="0.1.0")
    settings = {**preset_settings("paper", "0.1.0"), **TINY_NB}
    cfg = Config(task="point-mass", method="mf", seed=0, **settings)
    assert (cfg.gp_fit, cfg.n_particles, cfg.acquisition, cfg.polish) == ("gpy", 20, "ei", 0)
    old.save(run_trial(cfg))
    kw = dict(iterations=TINY_NB["iterations"], progress=False, store=ResultStore(tmp_path))
    small = {k: v for k, v in TINY_NB.items() if k != "iterations"}
    frame = notebook.results("point-mass", ["MF"], trials=1, version="0.1.0", **small, **kw)
    assert frame["cost"].tolist() == [r.cost for r in old.load(cfg).records]
    assert set(frame["n_particles"]) == {20} and set(frame["acquisition"]) == {"ei"}
    with pytest.raises(OtherVersionError, match=r"1 trial\(s\) are not stored under version 0.1.0"):
        notebook.results("point-mass", ["MF"], trials=2, version="0.1.0", **small, **kw)
    with pytest.raises(OtherVersionError, match=f"-p version '{mbmf.__version__}'"):
        notebook.results("point-mass", ["MB"], trials=1, version="0.1.0", **small, **kw)
    assert len(list(tmp_path.rglob("*.json.gz"))) == 1
    # The current version's set is another one: computed where missing, stored apart.
    new = notebook.results("point-mass", ["MF"], trials=1, **small, **kw)
    assert set(new["acquisition"]) == {"logei"} and set(new["polish"]) == {600}
    assert len(list(tmp_path.rglob("*.json.gz"))) == 2


def test_shown_set_names_the_version():
    import mbmf

    assert notebook.shown_set(mbmf.__version__) == (
        f"result set: mbmf {mbmf.__version__}, paper preset (this version)"
    )
    line = notebook.shown_set("0.1.0", "fast")
    assert line.startswith("result set: mbmf 0.1.0, fast preset (stored, read only;")


# ------------------------------------------------------------------ the notebooks
def test_every_notebook_has_a_parameters_cell():
    for name in NOTEBOOKS:
        declared = papermill.inspect_notebook(str(notebooks_dir() / f"{name}.ipynb"))
        assert declared, name
        assert "jobs" in declared, name


def _committed(name: str):
    return nbformat.read(notebooks_dir() / f"{name}.ipynb", as_version=4)


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_notebook_is_executed_and_clean(name):
    """Committed executed (so nbval compares real outputs), with its figures, and without
    anything that differs between runs or machines."""
    nb = _committed(name)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code), "a cell was never executed"
    assert not any(o.get("output_type") == "error" for c in code for o in c.outputs)
    images = [o for c in code for o in c.outputs if "image/png" in o.get("data", {})]
    saved = sum(c.source.count("plots.save(") for c in code)
    assert saved >= 1 and len(images) == saved  # every figure it saves is shown
    assert "papermill" not in nb.metadata
    text = nbformat.writes(nb)
    for marker in ("/work/", "/home/", "/tmp/", "0x7f", "Warning"):
        assert marker not in text, marker


def _generator():
    spec = importlib.util.spec_from_file_location(
        "make_notebooks", ROOT / "scripts" / "make_notebooks.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sources(cells) -> list[str]:
    """The cells' sources, the values of the parameters cell left out."""
    return [
        re.sub(r"(?m)^(\w+) = .*$", r"\1 = ...", c.source)
        if "parameters" in c.metadata.get("tags", [])
        else c.source
        for c in cells
    ]


def test_committed_notebooks_match_their_generator():
    """The notebooks are written by scripts/make_notebooks.py: the same cells (sources), and
    the same parameter names (their values may have been set by ``mbmf reproduce``)."""
    generated = _generator().notebooks(30)
    assert sorted(generated) == sorted(NOTEBOOKS)
    for name, cells in generated.items():
        assert _sources(_committed(name).cells) == _sources(cells), name


def test_committed_examples_match_their_generator_and_are_executed():
    module = _generator()
    examples = module.examples()
    assert sorted(p.stem for p in (ROOT / "examples").glob("*.ipynb")) == sorted(examples)
    for name, cells in examples.items():
        committed = nbformat.read(ROOT / "examples" / f"{name}.ipynb", as_version=4)
        assert [c.source for c in committed.cells] == [c.source for c in cells], name
        code = [c for c in committed.cells if c.cell_type == "code"]
        assert all(c.execution_count for c in code), f"{name} is not executed"


def _execute(tmp_path, name: str, **parameters):
    return papermill.execute_notebook(
        str(notebooks_dir() / f"{name}.ipynb"),
        str(tmp_path / f"{name}-out.ipynb"),
        parameters=parameters,
        cwd=str(notebooks_dir()),
        progress_bar=False,
        kernel_name="python3",
    )


@pytest.mark.parametrize(
    ("name", "parameters", "message"),
    [
        ("fig3", {"F": 0}, "parameter F (MBMF's model-refit period) must be at least 1; got 0"),
        ("fig1", {"task": "cube"}, "parameter task must be one of"),
        ("fig5", {"Ks": "abc"}, "parameter Ks must be a non-empty list of integers"),
        # What `mbmf run --F 3 --iterations 2` refuses (issue 29, item 6): nothing computed.
        (
            "fig1",
            {"F": 3, "iterations": 2, "K": 1, "trials": 1, "preset": "fast"},
            "parameter F must be at most iterations (2): it is MBMF's refit period",
        ),
        (
            "fig4",
            {"n_frames": "six"},
            "parameter n_frames (frames per filmstrip) must be an integer",
        ),
    ],
)
def test_bad_parameter_stops_notebook(tmp_path, monkeypatch, name, parameters, message):
    monkeypatch.setenv("MBMF_RESULTS", str(tmp_path / "results"))
    monkeypatch.setenv("MBMF_FIGURES", str(tmp_path / "figures"))
    with pytest.raises(papermill.PapermillExecutionError) as err:
        _execute(tmp_path, name, **parameters)
    assert err.value.ename == "ParameterError"
    assert message in err.value.evalue
    assert not list((tmp_path / "results").rglob("*.json.gz"))


def test_unknown_injected_reads_papermills_cell_after_the_parameters_cell():
    params = 'task = "point-mass"\ntrials = 11\nF = 10'
    assert notebook.unknown_injected(["", params, "# Parameters\nf = 10\ntrials = 3\n"]) == ["f"]
    assert notebook.unknown_injected(["", params, "# Parameters\nF = 1\n", "p = 2"]) == []
    assert notebook.unknown_injected(["", params, "p = notebook.check(F=F)"]) == []  # no papermill
    assert notebook.unknown_injected([]) == []


def test_misspelt_parameter_stops_notebook(tmp_path, monkeypatch):
    """papermill only warns on a name the parameters cell lacks; the check cell stops on it."""
    monkeypatch.setenv("MBMF_RESULTS", str(tmp_path / "results"))
    monkeypatch.setenv("MBMF_FIGURES", str(tmp_path / "figures"))
    with pytest.raises(papermill.PapermillExecutionError) as err:
        _execute(tmp_path, "fig3", f=10)
    assert err.value.ename == "ParameterError"
    assert "unknown parameter 'f' passed to the notebook; its parameters are task," in (
        err.value.evalue
    )
    assert not list((tmp_path / "figures").rglob("*.png"))


def test_notebook_computes_a_setting_that_is_not_stored(tmp_path, monkeypatch):
    """fig1 with settings nobody stored: the trials are computed, stored and plotted (under
    a name that says so, the number of trials too)."""
    monkeypatch.setenv("MBMF_RESULTS", str(tmp_path / "results"))
    monkeypatch.setenv("MBMF_FIGURES", str(tmp_path / "figures"))
    import mbmf

    nb = _execute(tmp_path, "fig1", trials=1, iterations=2, F=1, K=1, version=mbmf.__version__)
    stored = ResultStore(tmp_path / "results").configs()
    assert sorted(c.label for c in stored) == ["MB", "MB+MF (K=1)", "MBMF (F=1)", "MF", "Random"]
    assert all(c.iterations == 2 for c in stored)
    # The version is named only when it is not the one the committed notebooks show.
    other = mbmf.__version__ != SHOWN_VERSION
    name = "fig1-trials1-iterations2-F1-K1" + (f"-version{mbmf.__version__}" if other else "")
    assert (tmp_path / "figures" / f"{name}.png").is_file()
    assert (tmp_path / "figures" / f"{name}.pdf").is_file()
    printed = [
        o["text"] for c in nb.cells for o in c.get("outputs", []) if o.get("name") == "stdout"
    ]
    text = "".join(printed)
    assert "point-mass, 2 iterations: 5 configurations x 1 trial (seed 0)\n" in text
    assert f"result set: mbmf {mbmf.__version__}, paper preset (this version)\n" in text


def test_notebook_on_a_released_set_refuses_to_compute(tmp_path, monkeypatch):
    """A released set (0.1.0, also the one the committed notebooks show while a new version's
    set is incomplete) is read only: a setting it does not hold stops the notebook with the
    way to compute it at this version, before anything is computed."""
    monkeypatch.setenv("MBMF_RESULTS", str(tmp_path / "results"))
    monkeypatch.setenv("MBMF_FIGURES", str(tmp_path / "figures"))
    with pytest.raises(papermill.PapermillExecutionError) as err:
        _execute(tmp_path, "fig1", trials=1, iterations=2, F=1, K=1, version="0.1.0")
    assert err.value.ename == "OtherVersionError"
    assert "not stored under version 0.1.0" in err.value.evalue
    assert not list((tmp_path / "results").rglob("*.json.gz"))


def test_figure_name_says_the_number_of_trials():
    """Only another number of trials than the figure's own changes the name: the committed
    notebooks (30 trials; bias: 3) keep theirs, ``-p trials 1`` does not overwrite them."""
    paper = {"task": "point-mass", "trials": 30, "iterations": 25, "F": 10, "K": 5, "seed": 0}
    assert notebook.figure_name("fig1", paper) == "fig1"
    assert notebook.figure_name("fig1", {**paper, "trials": 1}) == "fig1-trials1"
    assert notebook.figure_name("fig1", {**paper, "trials": 1000, "F": 5}) == "fig1-trials1000-F5"
    assert notebook.figure_name("table1", {"trials": 5, "preset": "fast"}) == (
        "table1-trials5-presetfast"
    )
    from mbmf.paper import FIGURES

    own = FIGURES["bias"]["trials"]  # the study names its own number of design seeds
    assert notebook.figure_name("bias", {"trials": own, "seed": 100}) == "bias"
    assert notebook.figure_name("bias", {"trials": own + 1, "seed": 100}) == f"bias-trials{own + 1}"
