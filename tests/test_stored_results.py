"""The committed paper-scale results can be recomputed from scratch.

The result sets checked: the released ones (``RELEASED``: 0.1.0 and 0.2.0; their settings
are ``preset_settings("paper", version)``, which this version's code still computes the same
way), the set the notebooks show (``SHOWN_VERSION``) and this version's set, as far as it is
stored (a new version's set is computed in blocks of seeds; its tests skip while none of its
trials is).

Every random number of a trial comes from its seed and BLAS runs on one thread, so a trial
re-run on the same kind of machine reproduces its stored records exactly (timings aside).
The cheapest stored trial of each method family present is re-run (the model-based ones
take minutes at paper scale, so one MF trial and, if stored, the BO tail of one MB+MF
trial replayed from its stored MB prefix). The model-based path (GP fits, ``J_L`` and
DIRECT) is covered by re-running the first iterations of stored model-based trials, at the
paper settings and at the fast preset: a trial cut short draws the same random numbers
for the iterations it runs, so its records are the stored ones' first records.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import TINY

import mbmf
from mbmf.config import RELEASED, Config, preset_settings
from mbmf.loop import run_trial
from mbmf.numerics import first_decision, same_numerics
from mbmf.paper import SHOWN_VERSION, paper_configs
from mbmf.results import ResultStore, comparable

VERSIONS = sorted({*RELEASED, SHOWN_VERSION, mbmf.__version__})


@pytest.fixture(scope="module", params=VERSIONS)
def store(request) -> ResultStore:
    return ResultStore(version=request.param)


def _first_stored(store: ResultStore, method: str, preset: str = "paper"):
    settings = preset_settings(preset, store.version)
    for task in ("point-mass", "arm-push"):
        for cfg in paper_configs(task, **settings):
            if cfg.method == method and store.has(cfg):
                return cfg
    return None


@pytest.mark.parametrize("version", sorted({*RELEASED, SHOWN_VERSION}))
def test_the_shown_paper_sets_are_complete(version):
    """Every trial the committed notebooks show is stored and read under this version's
    code: the paper set of ``SHOWN_VERSION`` (Tables 1-2 and random search; the figure and
    table notebooks) and the released ones (0.1.0's, which ``presets`` reads beside its fast
    preset, and 0.2.0's, which ``-p version '0.2.0'`` shows): no key changed with the
    defaults."""
    from mbmf.paper import reference_configs

    store = ResultStore(version=version)
    settings = preset_settings("paper", version)
    for task in ("point-mass", "arm-push"):
        configs = paper_configs(task, **settings) + reference_configs(task, **settings)
        assert store.missing(configs) == [], task
    assert not [s for s in store.stale() if s.reason != "other package version"]


def test_the_shown_bias_study_is_complete():
    """Every trial ``notebooks/bias.ipynb`` shows (``FIGURES["bias"]``: its result set, preset,
    seeds and each task's models) is stored, so that nbval and ``mbmf reproduce`` read the
    study and never compute it (at this version a missing trial would be computed: hours)."""
    from mbmf.bias import bias_configs
    from mbmf.paper import FIGURES

    fig = FIGURES["bias"]
    store = ResultStore(version=fig["version"])
    settings = preset_settings(fig["preset"], fig["version"])
    for task in fig["tasks"]:
        configs = bias_configs(task, trials=fig["trials"], seed=fig["seed"], **settings)
        assert store.missing(configs) == [], task


def test_stored_mf_trial_reruns_identically(store):
    cfg = _first_stored(store, "mf")
    if cfg is None:
        pytest.skip(f"no paper-scale MF trial is stored at {store.version}")
    stored = store.load(cfg)
    if not same_numerics(stored.numerics):
        assert _check_rerun(stored) == "round-off"
        return
    assert comparable(run_trial(cfg)) == comparable(stored)


def test_stored_mb_plus_mf_trial_reruns_identically_from_its_prefix(store):
    cfg = _first_stored(store, "mb+mf")
    if cfg is None:
        pytest.skip(f"no paper-scale MB+MF trial is stored at {store.version}")
    prefix = store.load(cfg.replace(method="mb", K=0))
    assert prefix is not None, "an MB+MF trial is stored without its MB prefix"
    stored = store.load(cfg)
    if not same_numerics(stored.numerics):
        assert _check_rerun(stored) == "round-off"
        return
    assert comparable(run_trial(cfg, prefix=prefix)) == comparable(stored)


@pytest.mark.parametrize(("method", "F"), [("mb", 1), ("mbmf", 10)], ids=["mb", "mbmf"])
def test_stored_model_based_trial_reruns_as_promised(store, method, F, record_property):
    """What mbmf.numerics promises: on the numerics that computed the trial (its stored
    fingerprint) the first iterations re-run bit for bit; on other numerics (or where the
    trial carries no fingerprint) the re-run agrees to round-off up to its first decision.
    The check made is recorded (``numerics``: ``identical`` or ``round-off``). MBMF at
    0.1.0 is taken at the fast preset (seconds instead of minutes)."""
    preset = "fast" if (method, store.version) == ("mbmf", "0.1.0") else "paper"
    cfgs = [
        c
        for c in paper_configs("point-mass", **preset_settings(preset, store.version))
        if c.method == method and c.F == F
    ]
    cfg = next((c for c in cfgs if store.has(c)), None)
    if cfg is None:
        pytest.skip(f"no point-mass {method} trial is stored at {store.version}, {preset} preset")
    stored = store.load(cfg)
    record_property("numerics", _check_rerun(stored))


def _check_rerun(stored, n: int = 2) -> str:
    """Check a re-run of ``stored`` as promised for this machine; return which check ran."""
    cfg = stored.config
    if same_numerics(stored.numerics):
        rerun = comparable(run_trial(cfg.replace(iterations=n)), exclude=("model_refit",))
        # The initial policies and the first n iterations; the last of them is not refitted
        # after in the short run (nothing follows), hence model_refit is left out.
        assert len(rerun) == cfg.n_init + n
        assert rerun == comparable(stored, exclude=("model_refit",))[: len(rerun)]
        return "identical"
    decision = first_decision(stored)
    assert decision.agrees(), decision
    if cfg.uses_model and cfg.method != "mb+mf":  # the first model was re-fitted and used
        assert np.isfinite(decision.model_cost_error)
    return "round-off"


def test_a_trial_from_other_numerics_is_checked_up_to_its_first_decision(tmp_path, monkeypatch):
    """A trial computed here checks as identical; the same trial with the fingerprint of
    another machine (faked) is checked up to its first decision, and passes too."""
    from mbmf import numerics

    cfg = Config(task="point-mass", method="mb", seed=4, **TINY, polish=20)
    trial = run_trial(cfg)
    assert trial.numerics == numerics.fingerprint()
    store = ResultStore(tmp_path)
    store.save(trial)
    stored = store.load(cfg)
    assert stored.numerics == trial.numerics  # stored with the trial
    assert _check_rerun(stored) == "identical"
    other = {**numerics.fingerprint(), "cpu": "GenuineIntel x86_64 avx512f avx2 fma sse4_2"}
    assert not numerics.same_numerics(other)
    stored.numerics = other
    assert _check_rerun(stored) == "round-off"
    # A perturbed initial cost is caught: the check can fail.
    first = stored.records[0]
    stored.records[0] = dataclasses.replace(first, cost=1.0001 * first.cost)
    assert not first_decision(stored).agrees()
