"""The results store: exact round trips, keys, layout, atomic writes, version isolation."""

from __future__ import annotations

import gzip
import json
import math
import re
from dataclasses import fields

import pytest
from conftest import TINY

import mbmf
from mbmf.config import Config, ConfigError
from mbmf.loop import IterationRecord, TrialResult, run_trial
from mbmf.results import (
    CorruptResultError,
    ResultStore,
    ResultStoreError,
    TrialFormatError,
    canonical_json,
    comparable,
    config_key,
    results_frame,
    trial_from_dict,
    trial_to_dict,
)


def _record(i: int, cost: float, best: float, **kw) -> IterationRecord:
    base = dict(
        iteration=i,
        phase="init" if i == 0 else "mbmf",
        theta=(0.1 + 0.2, -0.0, 1e-300, 123456.789012345678, 5e-324, -1.5, 2.0**60, 0.0),
        cost=cost,
        best_cost=best,
        model_cost=float("nan"),
        model_cost_se=float("nan"),
        model_refit=i % 2 == 0,
        diverged=math.isnan(cost),
        n_transitions=50 * (i + 1),
        t_model=0.5,
        t_surface=1 / 3,
        t_acquisition=2.0**-40,
        t_rollout=0.01,
        n_jl=7 * i,
    )
    base.update(kw)
    return IterationRecord(**base)


def handmade_trial() -> TrialResult:
    """A trial with NaN costs, a diverged run, awkward floats and an infinite value (a
    well-formed point-mass trial: 8 policy parameters, n_init + iterations records)."""
    cfg = Config(task="point-mass", method="mbmf", F=5, seed=3, **TINY)
    records = [
        _record(0, 12.345678901234567, 12.345678901234567),
        _record(0, float("nan"), 12.345678901234567),
        _record(1, 3.0000000000000004, 3.0000000000000004, model_cost=float("inf")),
        _record(2, 1e-17, 1e-17, model_cost=2.5, model_cost_se=0.1),
    ]
    return TrialResult(config=cfg, records=records)


def tiny_trial(seed: int = 0, method: str = "mf", **kw) -> TrialResult:
    return run_trial(Config(task="point-mass", method=method, seed=seed, **TINY, **kw))


def test_round_trip_is_exact_including_nan():
    trial = handmade_trial()
    text = json.dumps(trial_to_dict(trial))  # through real JSON text, as stored
    back = trial_from_dict(json.loads(text))
    assert back.config == trial.config
    assert comparable(back, timings=True) == comparable(trial, timings=True)
    for a, b in zip(back.records, trial.records, strict=True):
        for name in a.__dataclass_fields__:
            x, y = getattr(a, name), getattr(b, name)
            assert type(x) is type(y), name
            if isinstance(x, float) and math.isnan(x):
                assert math.isnan(y)
            else:
                assert x == y, name
    # -0.0 and the last bits of every float survive.
    assert math.copysign(1.0, back.records[0].theta[1]) == -1.0
    assert back.records[0].theta[0] == 0.1 + 0.2


def test_store_layout_save_load(tmp_path):
    store = ResultStore(tmp_path)
    trial = tiny_trial(seed=1)
    assert not store.has(trial.config) and store.load(trial.config) is None
    path = store.save(trial)
    key = config_key(trial.config)
    assert path == tmp_path / "point-mass" / "mf" / f"001-{key[:12]}.json.gz"
    doc = json.loads(gzip.decompress(path.read_bytes()))
    assert doc["key"] == key and doc["version"] == mbmf.__version__
    assert doc["config"] == trial.config.to_dict()
    assert store.has(trial.config)
    assert comparable(store.load(trial.config), timings=True) == comparable(trial, timings=True)
    assert store.configs() == [trial.config]
    other = trial.config.replace(seed=2)
    assert store.missing([trial.config, other, other]) == [other]
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary files left
    # Saving the same trial again replaces the file by an identical one.
    data = path.read_bytes()
    store.save(trial)
    assert path.read_bytes() == data


def test_slugs_of_every_method(tmp_path):
    store = ResultStore(tmp_path)
    cfgs = [
        Config(method="mf", seed=0),
        Config(method="mb", seed=0),
        Config(method="mb+mf", K=5, seed=12),
        Config(method="mbmf", F=10, seed=0),
    ]
    names = [str(store.path(c).relative_to(tmp_path).parent) for c in cfgs]
    assert names == ["point-mass/mf", "point-mass/mb", "point-mass/mb+mf-K5", "point-mass/mbmf-F10"]
    assert store.path(cfgs[2]).name.startswith("012-")


_OTHER_CHOICE = {  # a value other than the default
    "gp_fit": "gpy",
    "model": "oracle",
    "gp_refit": "warm",
    "gp_mean": "linear",
    "surface_bounds": "legacy",
    "surface_warp": "log",
    "acquisition": "ei",
    "refit": "auto",
    "prior": "distribution",
    "gp_stop": "progress",
}


def test_key_depends_on_every_field_and_the_version():
    bases = [
        Config(task="point-mass", method="mbmf", F=5, seed=0),
        Config(task="point-mass", method="mb+mf", K=5, seed=0),
    ]
    variants = list(bases) + [bases[0].replace(task="arm-push"), bases[0].replace(method="mb")]
    bases.append(bases[0].replace(refit="auto"))  # refit_z is used by F=auto
    for base in bases:
        for f in fields(Config):
            value = getattr(base, f.name)
            if f.name == "surface_lengthscale_prior":
                variants.append(base.replace(**{f.name: 1 - value}))  # 0 or 1
            elif f.name in _OTHER_CHOICE:
                variants.append(base.replace(**{f.name: _OTHER_CHOICE[f.name]}))
            elif isinstance(value, int):
                variants.append(base.replace(**{f.name: value + 1}))
    distinct = {canonical_json(c.to_dict()): c for c in variants}
    keys = {config_key(c) for c in distinct.values()}
    assert len(keys) == len(distinct) > 2 * len(fields(Config)) - 4
    assert len({config_key(bases[0], version=v) for v in ("0.0.0", "0.0.1", None)}) == 3
    # Equal trials have equal keys (unused fields are normalised by Config).
    assert config_key(Config(method="mf", F=7)) == config_key(Config(method="mf", F=1))


def test_fields_added_later_enter_the_key_only_when_changed():
    """Trials stored before a field existed ran with the value it had then
    (``KEYED_IF_CHANGED``, frozen; not today's default): the key of a configuration with
    those values is the key of the fields that existed then, so those trials are found, and
    a stored document that lacks the fields is read with those values."""
    import hashlib

    from mbmf.config import KEYED_IF_CHANGED

    cfg = Config(task="arm-push", method="mbmf", F=10, seed=3, **KEYED_IF_CHANGED)
    old_fields = {k: v for k, v in cfg.to_dict().items() if k not in KEYED_IF_CHANGED}
    text = canonical_json({"config": old_fields, "version": mbmf.__version__})
    assert config_key(cfg) == hashlib.sha256(text.encode()).hexdigest()
    # Today's defaults differ from those values where 0.2.0, 0.3.0 and 0.3.1 changed them.
    default = Config(task="arm-push", method="mbmf", F=10, seed=3)
    keyed = {k for k in KEYED_IF_CHANGED if getattr(default, k) != KEYED_IF_CHANGED[k]}
    assert keyed == {
        "gp_fit",
        "gp_refit",
        "surface_bounds",
        "acquisition",
        "polish",
        "gp_stop",
        "gp_restart_growth",
        "gp_kernels",
    }
    text = canonical_json(
        {
            "config": {**old_fields, **{k: getattr(default, k) for k in keyed}},
            "version": mbmf.__version__,
        }
    )
    assert config_key(default) == hashlib.sha256(text.encode()).hexdigest()
    doc = trial_to_dict(tiny_trial(**KEYED_IF_CHANGED))
    for name in KEYED_IF_CHANGED:
        del doc["config"][name]
    read = trial_from_dict(doc)
    assert {k: getattr(read.config, k) for k in KEYED_IF_CHANGED} == KEYED_IF_CHANGED
    changed = cfg.replace(surface_lengthscale_prior=0)
    assert config_key(changed) != config_key(cfg)
    with pytest.raises(ConfigError, match="surface_lengthscale_prior must be 0 or 1"):
        cfg.replace(surface_lengthscale_prior=2)
    assert config_key(cfg.replace(gp_fit="numpy")) not in (config_key(cfg), config_key(changed))
    with pytest.raises(ConfigError, match="gp_fit must be 'gpy' or 'numpy'"):
        cfg.replace(gp_fit="torch")


def test_other_package_version_is_ignored(tmp_path, monkeypatch):
    trial = tiny_trial()
    ResultStore(tmp_path, version="0.0.1").save(trial)
    store = ResultStore(tmp_path)
    assert not store.has(trial.config)
    assert store.load(trial.config) is None
    assert store.configs() == [] and store.missing([trial.config]) == [trial.config]
    (stale,) = store.stale()
    assert stale.version == "0.0.1" and stale.reason == "other package version"
    # The same holds when the package version itself changes.
    ResultStore(tmp_path).save(trial)
    monkeypatch.setattr(mbmf, "__version__", "99.0")
    assert ResultStore(tmp_path).load(trial.config) is None
    assert len(ResultStore(tmp_path).stale()) == 2


def test_unreadable_file_is_ignored(tmp_path):
    store = ResultStore(tmp_path)
    trial = tiny_trial()
    path = store.save(trial)
    path.write_bytes(path.read_bytes()[:20])  # e.g. truncated by hand
    assert store.load(trial.config) is None and store.configs() == []
    assert store.stale()[0].reason == "unreadable"


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    store = ResultStore(tmp_path)
    trial = tiny_trial()

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("mbmf.results.os.replace", broken_replace)
    with pytest.raises(ResultStoreError, match="No space left"):
        store.save(trial)
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []


def test_check_writable(tmp_path):
    ResultStore(tmp_path / "new" / "folder").check_writable()
    assert list((tmp_path / "new" / "folder").iterdir()) == []
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    with pytest.raises(ResultStoreError, match="cannot be written"):
        ResultStore(blocker / "results").check_writable()
    with pytest.raises(ResultStoreError, match="not a folder"):
        ResultStore(blocker).check_writable()
    assert blocker.read_text() == "not a folder"


def test_frame(tmp_path):
    store = ResultStore(tmp_path)
    trials = [tiny_trial(seed=0), tiny_trial(seed=1, method="mbmf", F=1)]
    for t in trials:
        store.save(t)
    frame = store.to_frame()
    assert len(frame) == 2 * (TINY["n_init"] + TINY["iterations"])
    for col in ["task", "method", "label", "F", "K", "seed", "iteration", "phase", "cost"]:
        assert col in frame.columns
    for col in ["best_cost", "model_cost", "t_model", "t_acquisition", "t_rollout", "key"]:
        assert col in frame.columns
    assert set(frame["label"]) == {"MF", "MBMF (F=1)"}
    sub = frame[frame["seed"] == 1]
    assert list(sub["best_cost"]) == [r.best_cost for r in trials[1].records]
    assert len(results_frame([])) == 0
    assert len(store.to_frame([trials[0].config])) == TINY["n_init"] + TINY["iterations"]


# ------------------------------------------------------------------ malformed stored trials
def _edit(doc: dict, change: str):
    """Apply one edit (a name of MALFORMED) to a stored trial document; return the new doc."""
    r = doc["records"]
    if change == "cost-string":
        r["cost"] = ["abc"]
    elif change == "cost-null":
        r["cost"][1] = None
    elif change == "n_records-string":
        doc["n_records"] = "five"
    elif change == "records-missing":
        del doc["records"]
    elif change == "format-string":
        doc["format"] = "1"
    elif change == "document-list":
        return [doc]
    elif change == "config-list":
        doc["config"] = list(doc["config"].items())
    elif change == "theta-scalar":
        r["theta"][0] = 0.5
    elif change == "iterations-string":
        doc["config"]["iterations"] = "two"
    elif change == "truncated":
        doc["n_records"] = 1
        for name in r:
            r[name] = r[name][:1]
    elif change == "theta-length":
        r["theta"][2] = r["theta"][2][:3]
    elif change == "iteration-fraction":
        r["iteration"][2] = 0.5
    elif change == "theta-nan":
        r["theta"][1][0] = float("nan")
    elif change == "cost-nan-not-diverged":
        r["cost"][2] = float("nan")
    elif change == "refit-int":
        r["model_refit"][0] = 1
    return doc


MALFORMED = {
    "cost-string": "records.cost has 1 value(s), but n_records is 4",
    "cost-null": "records.cost[1] must be a number, got null",
    "n_records-string": 'n_records must be an integer, got "five"',
    "records-missing": "the document has no 'records'",
    "format-string": 'unknown result format "1" (expected 1)',
    "document-list": "the document is a list, not an object",
    "config-list": "config must be an object, got a list",
    "theta-scalar": "records.theta[0] must be a list of the 8 policy parameters of point-mass, "
    "got 0.5",
    "iterations-string": "config: iterations must be an integer, got 'two' (str)",
    "truncated": "n_records is 1, but a trial of n_init + iterations = 2 + 2 has 4 records",
    "theta-length": "records.theta[2] must be a list of the 8 policy parameters of point-mass, "
    "got 3 value(s)",
    "iteration-fraction": "records.iteration[2] must be an integer, got 0.5",
    "theta-nan": "records.theta[1][0] must be a finite number, got NaN",
    "cost-nan-not-diverged": "records.cost[2] is NaN but records.diverged[2] is false",
    "refit-int": "records.model_refit[0] must be true or false, got 1",
}


@pytest.fixture(scope="module")
def two_trials():
    return tiny_trial(seed=0), tiny_trial(seed=1)


def _corrupt(store: ResultStore, trial: TrialResult, change: str):
    path = store.path(trial.config)
    doc = json.loads(gzip.decompress(path.read_bytes()))
    path.write_bytes(gzip.compress(json.dumps(_edit(doc, change)).encode()))
    return path


@pytest.mark.parametrize("change", list(MALFORMED))
def test_malformed_document_is_refused_naming_the_field(change, two_trials):
    doc = json.loads(json.dumps(trial_to_dict(two_trials[0])))
    with pytest.raises(TrialFormatError) as info:
        trial_from_dict(_edit(doc, change))
    assert MALFORMED[change] in str(info.value)


@pytest.mark.parametrize("change", list(MALFORMED))
def test_malformed_stored_trial_is_unreadable_with_its_path(change, two_trials, tmp_path, caplog):
    store = ResultStore(tmp_path)
    bad, good = two_trials
    store.save(good)
    path = store.save(bad)
    _corrupt(store, bad, change)
    data = path.read_bytes()
    # Not loaded, not counted as stored; listed as unreadable with its path and reason.
    assert store.load(bad.config) is None and not store.has(bad.config)
    assert store.configs() == [good.config]
    assert store.missing([bad.config, good.config]) == [bad.config]
    (stale,) = store.stale()
    assert (stale.path, stale.reason) == (path, "unreadable") and MALFORMED[change] in stale.detail
    with pytest.raises(CorruptResultError) as info:
        store.load(bad.config, strict=True)
    assert str(path) in str(info.value) and MALFORMED[change] in str(info.value)
    # to_frame skips it with a warning naming the file (or raises, strict=True).
    caplog.set_level("WARNING", logger="mbmf.results")
    for configs in (None, [bad.config, good.config]):
        caplog.clear()
        frame = store.to_frame(configs)
        assert set(frame["seed"]) == {1} and len(frame) == len(good.records)
        assert str(path) in caplog.text and MALFORMED[change] in caplog.text
        with pytest.raises(CorruptResultError, match=re.escape(str(path))):
            store.to_frame(configs, strict=True)
    assert path.read_bytes() == data  # reading never changes or removes it


def test_sweep_recomputes_a_malformed_trial_and_keeps_the_file_aside(two_trials, tmp_path, caplog):
    from mbmf.sweep import run_sweep

    store = ResultStore(tmp_path)
    bad, good = two_trials
    store.save(good)
    path = store.save(bad)
    _corrupt(store, bad, "truncated")
    data = path.read_bytes()
    caplog.set_level("WARNING", logger="mbmf.sweep")
    results = run_sweep([bad.config, good.config], store, progress=False)
    assert comparable(results[0]) == comparable(bad) and comparable(results[1]) == comparable(good)
    assert str(path) in caplog.text and "n_records is 1" in caplog.text
    aside = path.with_name(path.name + ".corrupt")
    assert aside.read_bytes() == data  # kept, byte for byte
    assert comparable(store.load(bad.config, strict=True)) == comparable(bad)
    assert store.stale() == [] and len(store.corrupt_files()) == 1
    # A second bad copy does not replace the first one set aside.
    _corrupt(store, bad, "cost-null")
    run_sweep([bad.config], store, progress=False)
    assert aside.read_bytes() == data
    assert {p.name for p in store.corrupt_files()} == {aside.name, path.name + ".2.corrupt"}


def test_not_gzip_or_not_json_is_unreadable_too(two_trials, tmp_path):
    store = ResultStore(tmp_path)
    path = store.save(two_trials[0])
    for data, reason in ((b"not gzip", "not a gzip file"), (gzip.compress(b"{"), "not JSON")):
        path.write_bytes(data)
        (stale,) = store.stale()
        assert stale.reason == "unreadable" and reason in stale.detail
        with pytest.raises(CorruptResultError, match=reason):
            store.load(two_trials[0].config, strict=True)


def test_empty_results_path_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ResultStoreError, match="the results folder is empty"):
        ResultStore("")
    monkeypatch.setenv("MBMF_RESULTS", "")
    with pytest.raises(ResultStoreError, match="MBMF_RESULTS is set but empty"):
        ResultStore()
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.setenv("MBMF_RESULTS", str(blocker))
    with pytest.raises(ResultStoreError, match="is not a folder"):
        ResultStore()
    with pytest.raises(ResultStoreError, match="is not a folder"):
        ResultStore(blocker).check_readable()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_stale_temporary_files_are_listed(two_trials, tmp_path):
    import os
    import time

    store = ResultStore(tmp_path)
    path = store.save(two_trials[0])
    old = path.parent / ".tmp-001-abc.json.gz.xyz"
    new = path.parent / ".tmp-002-abc.json.gz.xyz"
    for p in (old, new):
        p.write_bytes(b"")
    os.utime(old, (time.time() - 2 * 86400,) * 2)
    assert store.stale_temporaries() == [old]
    assert store.configs() == [two_trials[0].config]


def test_a_malformed_trial_is_never_stored(two_trials, tmp_path, monkeypatch):
    from dataclasses import replace

    import mbmf.sweep as sweep
    from mbmf.sweep import SweepError, run_sweep

    store = ResultStore(tmp_path)
    good, other = two_trials
    kept = store.save(good)
    data = kept.read_bytes()
    records = list(other.records)
    records[2] = replace(records[2], theta=records[2].theta[:3])  # 3 of 8 parameters
    bad = TrialResult(config=other.config, records=records)
    path = store.path(bad.config)
    with pytest.raises(TrialFormatError) as info:
        store.save(bad)
    message = str(info.value)
    assert f"not stored as {str(path)!r}" in message
    assert "records.theta[2] must be a list of the 8 policy parameters" in message
    assert not path.exists() and not list(path.parent.glob(".tmp-*"))
    # In a sweep: that trial fails (named), the others are stored, nothing stored is lost.
    monkeypatch.setattr(sweep, "_execute", lambda config, prefix, progress=False: bad)
    with pytest.raises(SweepError, match="not stored as .*records.theta"):
        run_sweep([good.config, other.config], store, progress=False)
    assert not path.exists() and kept.read_bytes() == data
    assert store.configs() == [good.config]
