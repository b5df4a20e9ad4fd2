"""The committed paper-scale results can be recomputed from scratch.

Every random number of a trial comes from its seed and BLAS runs on one thread, so a trial
re-run on the same kind of machine reproduces its stored records exactly (timings aside).
The cheapest stored trial of each method family present is re-run (the model-based ones
take minutes at paper scale, so one MF trial and, if stored, the BO tail of one MB+MF
trial replayed from its stored MB prefix).
"""

from __future__ import annotations

import pytest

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
