"""The committed paper-scale results can be recomputed from scratch.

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

import pytest

from mbmf.config import preset_settings
from mbmf.experiments import paper_configs
from mbmf.loop import run_trial
from mbmf.results import ResultStore, comparable


@pytest.fixture(scope="module")
def store() -> ResultStore:
    return ResultStore()


def _first_stored(store: ResultStore, method: str):
    for task in ("point-mass", "arm-push"):
        for cfg in paper_configs(task):
            if cfg.method == method and store.has(cfg):
                return cfg
    return None


def test_stored_mf_trial_reruns_identically(store):
    cfg = _first_stored(store, "mf")
    if cfg is None:
        pytest.skip("no paper-scale MF trial is stored")
    stored = store.load(cfg)
    assert comparable(run_trial(cfg)) == comparable(stored)


def test_stored_mb_plus_mf_trial_reruns_identically_from_its_prefix(store):
    cfg = _first_stored(store, "mb+mf")
    if cfg is None:
        pytest.skip("no paper-scale MB+MF trial is stored")
    prefix = store.load(cfg.replace(method="mb", K=0))
    assert prefix is not None, "an MB+MF trial is stored without its MB prefix"
    assert comparable(run_trial(cfg, prefix=prefix)) == comparable(store.load(cfg))


@pytest.mark.parametrize(
    ("method", "F", "preset"), [("mb", 1, "paper"), ("mbmf", 10, "fast")], ids=["mb", "mbmf-fast"]
)
def test_stored_model_based_trial_reruns_its_first_iterations_identically(store, method, F, preset):
    cfgs = [
        c
        for c in paper_configs("point-mass", **preset_settings(preset))
        if c.method == method and c.F == F
    ]
    cfg = next((c for c in cfgs if store.has(c)), None)
    if cfg is None:
        pytest.skip(f"no point-mass {method} trial is stored at the {preset} preset")
    n = 2
    rerun = comparable(run_trial(cfg.replace(iterations=n)), exclude=("model_refit",))
    stored = comparable(store.load(cfg), exclude=("model_refit",))
    # The initial policies and the first n iterations; the last of them is not refitted
    # after in the short run (nothing follows), hence model_refit is left out.
    assert len(rerun) == cfg.n_init + n
    assert rerun == stored[: len(rerun)]
