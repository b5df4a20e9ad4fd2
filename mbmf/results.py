"""The results store: every trial stored once, keyed by its configuration and the version.

A trial (:class:`~mbmf.loop.TrialResult`) is written as one gzip'd JSON document::

    results/<task>/<method slug>/<seed>-<key[:12]>.json.gz
    e.g. results/point-mass/mbmf-F10/007-3fa2c1d09b7e.json.gz

where ``key = sha256(canonical JSON of {"config": config.to_dict(), "version": version})``
(:func:`config_key`) and ``version`` is :data:`mbmf.__version__`. The document holds the
format number, the version, the full key, the configuration and the records (column-wise,
floats written with ``repr`` precision, so a round trip is exact; NaN allowed).

Writes are atomic (a temporary file in the same folder, then :func:`os.replace`): an
interrupted sweep never leaves a half-written result, and two sweeps storing the same trial
at once simply replace one complete file by another identical one. Results stored under
another package version are never loaded (:meth:`ResultStore.stale` lists them).

Every stored trial is checked when it is read (:func:`check_trial_dict`: types, lengths, the
record count ``n_init + iterations``, finiteness). A file that fails is never loaded: it is
reported with its path (``mbmf status`` lists it as unreadable; :meth:`ResultStore.to_frame`
skips it with a logged warning, or raises :class:`CorruptResultError` with ``strict=True``),
and a sweep recomputes the trial, keeping the bad file renamed ``*.corrupt``.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import logging
import math
import os
import tempfile
import time
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mbmf.config import KEYED_IF_CHANGED, Config
from mbmf.loop import IterationRecord, TrialResult

__all__ = [
    "TIMING_FIELDS",
    "check_trial_dict",
    "comparable",
    "CorruptResultError",
    "FORMAT",
    "ResultStore",
    "ResultStoreError",
    "StaleResult",
    "TrialFormatError",
    "config_key",
    "method_slug",
    "results_frame",
    "trial_from_dict",
    "trial_to_dict",
    "write_atomic",
]

FORMAT = 1
"""Version of the document layout written by :func:`trial_to_dict`."""

_SUFFIX = ".json.gz"
_TMP_PREFIX = ".tmp-"
_CORRUPT_SUFFIX = ".corrupt"
STALE_TMP_SECONDS = 24 * 3600
"""Age after which a ``.tmp-*`` file of an interrupted write is reported as left over."""

log = logging.getLogger(__name__)


class ResultStoreError(RuntimeError):
    """The results folder cannot be used (e.g. it cannot be written)."""


class TrialFormatError(ValueError):
    """A document is not a well-formed trial; the message names the offending field."""


class CorruptResultError(ResultStoreError):
    """A stored trial file cannot be read or is not a well-formed trial.

    Attributes:
        path: the file.
        reason: what is wrong with it (e.g. ``"records.cost[1] must be a number, got null"``).
    """

    def __init__(self, path: Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{str(self.path)!r} is not a readable stored trial: {reason}")


def _version() -> str:
    import mbmf

    return mbmf.__version__


def canonical_json(obj: Any) -> str:
    """Canonical JSON text of ``obj`` (sorted keys, no spaces): the input of every key."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def config_key(config: Config, version: str | None = None) -> str:
    """The store key of a trial: sha256 (hex) of its full configuration and the version.

    The fields of :data:`mbmf.config.KEYED_IF_CHANGED` count only when they differ from
    the value every trial had before they existed (frozen, not the current defaults), so a
    stored trial's key never changes.
    """
    version = _version() if version is None else version
    settings = config.to_dict()
    for name, before in KEYED_IF_CHANGED.items():
        if settings[name] == before:
            del settings[name]
    text = canonical_json({"config": settings, "version": version})
    return hashlib.sha256(text.encode()).hexdigest()


def method_slug(config: Config) -> str:
    """Folder name of a configuration's method: ``mf``, ``mb``, ``mb+mf-K5``, ``mbmf-F10``
    (``mbmf-Fauto`` for the automatic refit rule)."""
    if config.method == "mbmf":
        return f"mbmf-F{'auto' if config.refit == 'auto' else config.F}"
    if config.method == "mb+mf":
        return f"mb+mf-K{config.K}"
    return config.method


# ------------------------------------------------------------------ (de)serialisation
_RECORD_FIELDS = fields(IterationRecord)


def trial_to_dict(result: TrialResult, version: str | None = None) -> dict:
    """A :class:`TrialResult` as a JSON-ready dict (records stored column-wise).

    Floats are kept as Python floats (``json`` writes them with ``repr`` precision, NaN as
    ``NaN``), so :func:`trial_from_dict` gives back equal records.
    """
    version = _version() if version is None else version
    columns: dict[str, list] = {}
    for f in _RECORD_FIELDS:
        values = [getattr(r, f.name) for r in result.records]
        if f.name == "theta":
            values = [[float(x) for x in v] for v in values]
        columns[f.name] = [_plain(v) for v in values]
    doc = {
        "format": FORMAT,
        "version": version,
        "key": config_key(result.config, version),
        "config": result.config.to_dict(),
        "n_records": len(result.records),
        "records": columns,
    }
    if result.numerics is not None:  # the machine's fingerprint (mbmf.numerics)
        doc["numerics"] = dict(result.numerics)
    return doc


def trial_from_dict(doc: dict) -> TrialResult:
    """Inverse of :func:`trial_to_dict`, checking the document first (:func:`check_trial_dict`).

    Raises:
        TrialFormatError: (a :class:`ValueError`) the document is not a well-formed trial of
            a known format; the message names the offending field.
    """
    config, columns, n = check_trial_dict(doc)
    records = []
    for i in range(n):
        kwargs = {
            f.name: _typed(f, columns[f.name][i]) for f in _RECORD_FIELDS if f.name in columns
        }
        records.append(IterationRecord(**kwargs))
    return TrialResult(config=config, records=records, numerics=doc.get("numerics"))


PHASES = ("init", "mb", "bo", "mbmf", "random")
"""The values of :attr:`IterationRecord.phase`."""


def check_trial_dict(doc: Any) -> tuple[Config, dict, int]:
    """Check that ``doc`` is a well-formed trial document (:func:`trial_to_dict`).

    Checked: the layout (an object with ``format`` 1, ``version``, ``key``, ``config``,
    ``n_records``, ``records``); the configuration (a valid :class:`Config`); the record
    count (``n_init + iterations`` of the configuration, every column as long); the
    ``iteration`` column (``0`` for each initial policy, then ``1 .. iterations``); each
    value's type (integers, booleans, numbers, a known ``phase``; ``theta`` a list of the
    task's number of parameters); finiteness where required (``theta`` and the timings
    finite, timings and counts not negative; ``cost`` finite except where ``diverged`` is
    true); ``best_cost`` the lowest finite cost so far (exactly, as the loop stores it; NaN
    only while there is none). ``model_cost`` and ``model_cost_se`` may be anything
    numeric (NaN where there is no model).

    Returns:
        ``(config, columns, n_records)``.

    Raises:
        TrialFormatError: naming the first problem found.
    """
    if not isinstance(doc, dict):
        raise TrialFormatError(f"the document is {_kind(doc)}, not an object")
    for name in ("format", "version", "key", "config", "n_records", "records"):
        if name not in doc:
            raise TrialFormatError(f"the document has no {name!r}")
    fmt = doc["format"]
    if not _is_int(fmt) or fmt != FORMAT:
        raise TrialFormatError(f"unknown result format {_show(fmt)} (expected {FORMAT})")
    for name in ("version", "key"):
        if not isinstance(doc[name], str):
            raise TrialFormatError(f"{name} must be a string, got {_show(doc[name])}")
    numerics = doc.get("numerics")
    if numerics is not None and not (
        isinstance(numerics, dict) and all(isinstance(v, str) for v in numerics.values())
    ):
        raise TrialFormatError(f"numerics must be an object of strings, got {_show(numerics)}")
    settings = doc["config"]
    if not isinstance(settings, dict):
        raise TrialFormatError(f"config must be an object, got {_kind(settings)}")
    try:
        # A field added since the trial was stored had its pre-existence value then.
        absent = {k: v for k, v in KEYED_IF_CHANGED.items() if k not in settings}
        config = Config(**absent, **settings)
    except (TypeError, ValueError) as err:  # ConfigError is a ValueError
        raise TrialFormatError(f"config: {err}") from None
    n = doc["n_records"]
    if not _is_int(n):
        raise TrialFormatError(f"n_records must be an integer, got {_show(n)}")
    expected = config.n_init + config.iterations
    if n != expected:
        raise TrialFormatError(
            f"n_records is {n}, but a trial of n_init + iterations = {config.n_init} + "
            f"{config.iterations} has {expected} records"
        )
    columns = doc["records"]
    if not isinstance(columns, dict):
        raise TrialFormatError(f"records must be an object of columns, got {_kind(columns)}")
    known = {f.name for f in _RECORD_FIELDS}
    unknown = sorted(set(columns) - known)
    if unknown:
        raise TrialFormatError(f"records has unknown field(s) {', '.join(map(repr, unknown))}")
    for f in _RECORD_FIELDS:
        if f.name not in columns:
            if f.default is MISSING:
                raise TrialFormatError(f"stored records lack the field {f.name!r}")
            continue
        column = columns[f.name]
        if not isinstance(column, list):
            raise TrialFormatError(f"records.{f.name} must be a list, got {_kind(column)}")
        if len(column) != n:
            raise TrialFormatError(
                f"records.{f.name} has {len(column)} value(s), but n_records is {n}"
            )
    n_params = _n_params(config.task)
    # Column by column (fast), naming the first bad value.
    its = columns["iteration"]
    want = [0] * config.n_init + list(range(1, config.iterations + 1))
    if its != want or not all(type(v) is int for v in its):
        i = next(
            i
            for i, (v, w) in enumerate(zip(its, want, strict=True))
            if type(v) is not int or v != w
        )
        if not _is_int(its[i]):
            raise TrialFormatError(
                f"records.iteration[{i}] must be an integer, got {_show(its[i])}"
            )
        raise TrialFormatError(
            f"records.iteration[{i}] is {its[i]}, expected {want[i]} (0 for each of the "
            f"{config.n_init} initial policies, then 1 .. {config.iterations})"
        )
    for name in ("diverged", "model_refit"):
        if name in columns and not all(type(v) is bool for v in columns[name]):
            i, v = _first(columns[name], lambda v: type(v) is not bool)
            raise TrialFormatError(f"records.{name}[{i}] must be true or false, got {_show(v)}")
    if not all(type(v) is str and v in PHASES for v in columns["phase"]):
        i, v = _first(columns["phase"], lambda v: type(v) is not str or v not in PHASES)
        raise TrialFormatError(
            f"records.phase[{i}] must be one of {', '.join(PHASES)}, got {_show(v)}"
        )
    thetas = columns["theta"]
    if not all(type(t) is list and len(t) == n_params for t in thetas):
        i, t = _first(thetas, lambda t: type(t) is not list or len(t) != n_params)
        got = f"{len(t)} value(s)" if isinstance(t, list) else _show(t)
        raise TrialFormatError(
            f"records.theta[{i}] must be a list of the {n_params} policy parameters of "
            f"{config.task}, got {got}"
        )
    flat = [x for t in thetas for x in t]
    fine = set(map(type, flat)) <= _NUMBER_SET and all(map(math.isfinite, flat))
    for i, t in enumerate([] if fine else thetas):
        if not all(type(x) in _NUMBER and math.isfinite(x) for x in t):
            j, x = _first(t, lambda x: type(x) not in _NUMBER or not math.isfinite(x))
            raise TrialFormatError(
                f"records.theta[{i}][{j}] must be a finite number, got {_show(x)}"
            )
    for name in ("cost", "best_cost", "model_cost", "model_cost_se"):
        if not all(type(v) in _NUMBER for v in columns[name]):
            i, v = _first(columns[name], lambda v: type(v) not in _NUMBER)
            raise TrialFormatError(f"records.{name}[{i}] must be a number, got {_show(v)}")
    diverged = columns["diverged"]
    any_finite, running = False, math.nan
    for i, (cost, best) in enumerate(zip(columns["cost"], columns["best_cost"], strict=True)):
        if not math.isfinite(cost) and not diverged[i]:
            raise TrialFormatError(
                f"records.cost[{i}] is {_show(cost)} but records.diverged[{i}] is false "
                "(only a diverged run has no finite cost)"
            )
        if math.isfinite(cost):
            running = cost if not any_finite else min(running, cost)
            any_finite = True
        if not (math.isfinite(best) or (math.isnan(best) and not any_finite)):
            raise TrialFormatError(
                f"records.best_cost[{i}] must be finite once a cost is, got {_show(best)}"
            )
        if any_finite and best != running:  # the loop stores min(cost[:i + 1]) exactly
            raise TrialFormatError(
                f"records.best_cost[{i}] is {_show(best)}, but the lowest finite cost of "
                f"records 0 .. {i} is {_show(running)}"
            )
    for f in _RECORD_FIELDS:
        column = columns.get(f.name)
        if column is None:
            continue
        if f.name.startswith("t_"):
            if not all(type(v) in _NUMBER and math.isfinite(v) and v >= 0 for v in column):
                i, v = _first(
                    column, lambda v: type(v) not in _NUMBER or not math.isfinite(v) or v < 0
                )
                raise TrialFormatError(
                    f"records.{f.name}[{i}] must be a finite number of seconds, got {_show(v)}"
                )
        elif f.name in ("n_transitions", "n_jl"):
            if not all(type(v) is int and v >= 0 for v in column):
                i, v = _first(column, lambda v: type(v) is not int or v < 0)
                raise TrialFormatError(
                    f"records.{f.name}[{i}] must be a non-negative integer, got {_show(v)}"
                )
    return config, columns, n


_NUMBER = (int, float)
_NUMBER_SET = frozenset(_NUMBER)


def _first(values: list, bad) -> tuple[int, Any]:
    """The index and value of the first of ``values`` for which ``bad`` holds."""
    return next((i, v) for i, v in enumerate(values) if bad(v))


_N_PARAMS: dict[tuple[str, Any], int] = {}


def _n_params(task: str) -> int:
    """The number of policy parameters of the registered task ``task`` (cached per factory)."""
    from mbmf.task import _REGISTRY, make_task

    ident = (task, _REGISTRY.get(task))
    if ident not in _N_PARAMS:
        _N_PARAMS[ident] = make_task(task).n_params
    return _N_PARAMS[ident]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _kind(v: Any) -> str:
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}
    if v is None:
        return "null"
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return f"a number ({_show(v)})"
    return names.get(type(v), type(v).__name__)


def _show(v: Any) -> str:
    """A value as it reads in the JSON file (``null``, ``"abc"``, ``NaN``)."""
    try:
        text = json.dumps(v, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return value


def _typed(f, value: Any) -> Any:
    kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
    if f.name == "theta":
        return tuple(float(x) for x in value)
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    if kind == "bool":
        return bool(value)
    return value


def dumps_gz(doc: dict) -> bytes:
    """Gzip'd JSON bytes of ``doc``; reproducible (no timestamp in the gzip header)."""
    return gzip.compress(json.dumps(doc, allow_nan=True).encode(), compresslevel=6, mtime=0)


def loads_gz(data: bytes) -> dict:
    """Inverse of :func:`dumps_gz`."""
    return json.loads(gzip.decompress(data).decode())


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, fsync'd,
    then :func:`os.replace`. Readers see the old file or the new one, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_TMP_PREFIX + path.name + ".", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


# ------------------------------------------------------------------ the store
@dataclass(frozen=True)
class StaleResult:
    """A stored file that is not loaded: another package version or an unreadable file."""

    path: Path
    version: str
    """The version it was stored under (``"?"`` if unreadable)."""
    reason: str
    """``"other package version"``, ``"unreadable"`` (not a well-formed trial: never loaded,
    recomputed by a sweep) or ``"configuration fields changed"``."""
    detail: str = ""
    """What is wrong with an unreadable file (names the field)."""


class ResultStore:
    """Trials stored once each, keyed by configuration and package version.

    Args:
        root: the results folder (default :func:`mbmf.paths.results_dir`). Nothing is
            created until something is written (or :meth:`check_writable` is called).
        version: the package version results are stored and loaded under (default
            :data:`mbmf.__version__`; other values are for tests).

    A stored file that is not a well-formed trial (:func:`check_trial_dict`: wrong types,
    lengths or record count, a non-finite value where one is required, or not gzip'd JSON
    at all) is never loaded as a trial: :meth:`load` treats it as missing (or raises
    :class:`CorruptResultError` naming it, ``strict=True``), :meth:`stale` lists it as
    ``"unreadable"`` with the reason, :meth:`load_all` and :meth:`to_frame` skip it with a
    logged warning naming the file (or raise, ``strict=True``), and
    :func:`mbmf.sweep.run_sweep` sets it aside (:meth:`set_aside`, renamed
    ``*.corrupt``, never deleted) and recomputes the trial.

    Raises:
        ResultStoreError: ``root`` is empty (``""`` is not the current folder).
    """

    def __init__(self, root: str | os.PathLike | None = None, *, version: str | None = None):
        if root is None:
            from mbmf.paths import results_dir

            try:
                root = results_dir(create=False)  # created when something is written
            except NotADirectoryError as err:
                raise ResultStoreError(
                    f"the results folder {str(err.filename)!r} is not a folder"
                ) from err
            except OSError as err:
                raise ResultStoreError(f"cannot create the results folder: {err}") from err
            except ValueError as err:  # MBMF_RESULTS set but empty
                raise ResultStoreError(str(err)) from err
        if not str(os.fspath(root)).strip():
            raise ResultStoreError(
                "the results folder is empty (''); give a folder (the current one is '.')"
            )
        self.root = Path(root)
        self.version = _version() if version is None else str(version)

    def __repr__(self) -> str:
        return f"ResultStore({str(self.root)!r}, version={self.version!r})"

    # ---- paths
    def key(self, config: Config) -> str:
        """The key of ``config`` under this store's version (:func:`config_key`)."""
        return config_key(config, self.version)

    def path(self, config: Config, version: str | None = None) -> Path:
        """Where the trial of ``config`` is (or would be) stored (under ``version``, default
        this store's)."""
        key = self.key(config) if version is None else config_key(config, version)
        name = f"{config.seed:03d}-{key[:12]}{_SUFFIX}"
        return self.root / config.task / method_slug(config) / name

    def check_readable(self) -> None:
        """Check that the results folder is a folder, if it exists (nothing is created).

        Raises:
            ResultStoreError: ``root`` is a file (or something else that is not a folder).
        """
        if self.root.exists() and not self.root.is_dir():
            raise ResultStoreError(f"the results folder {str(self.root)!r} is not a folder")

    def check_writable(self, configs: Iterable[Config] = ()) -> None:
        """Create the results folder if needed and check a file can be written in it, and
        in the folder of each trial of ``configs`` (``<task>/<method slug>/``, created too),
        so that a folder that cannot be written is found before a trial is computed.

        Raises:
            ResultStoreError: naming the folder and the reason, before any computation.
        """
        if self.root.exists() and not self.root.is_dir():
            raise ResultStoreError(f"the results folder {str(self.root)!r} is not a folder")
        self._check_folder(self.root)
        for folder in sorted({self.path(c).parent for c in configs}):
            self._check_folder(folder)

    @staticmethod
    def _check_folder(folder: Path) -> None:
        """Create ``folder`` if needed and write (then remove) a temporary file in it."""
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=_TMP_PREFIX + "check.", dir=folder)
            os.close(fd)
            os.unlink(tmp)
        except OSError as err:
            raise ResultStoreError(
                f"the results folder {str(folder)!r} cannot be written: {err.strerror or err}"
            ) from err

    # ---- single trials
    def has(self, config: Config) -> bool:
        """Whether the trial of ``config`` is stored (under this version)."""
        return self.load(config) is not None

    def load(self, config: Config, *, strict: bool = False) -> TrialResult | None:
        """The stored trial of ``config``, or ``None`` if there is none (or it is of another
        package version).

        A file that is not a well-formed trial of ``config`` gives ``None`` too (it is
        missing: a sweep recomputes it), or with ``strict`` raises
        :class:`CorruptResultError` naming the file and what is wrong.
        """
        path = self.path(config)
        try:
            doc = self._read(path)
            if doc is None:
                return None
            version = doc.get("version") if isinstance(doc, dict) else None
            if isinstance(version, str) and version != self.version:
                # The file has the name of this version's trial: its content disagrees.
                raise CorruptResultError(
                    path,
                    f"it holds a trial of version {version}, but its name is the key of a "
                    f"version-{self.version} trial",
                )
            try:
                trial = trial_from_dict(doc)
            except TrialFormatError as err:
                raise CorruptResultError(path, str(err)) from None
            key = self.key(config)
            if doc["key"] != key or self.key(trial.config) != key:
                raise CorruptResultError(
                    path, "its configuration or key is not the one its file name stands for"
                )
            return trial
        except CorruptResultError:
            if strict:
                raise
            return None

    def set_aside(self, path: str | os.PathLike) -> Path:
        """Rename an unreadable stored file ``path`` to ``<name>.corrupt`` (``<name>.2.corrupt``
        if that exists, ...), out of the store but kept; return the new path.

        Raises:
            ResultStoreError: the file cannot be renamed.
        """
        path = Path(path)
        target = path.with_name(path.name + _CORRUPT_SUFFIX)
        n = 1
        while target.exists():
            n += 1
            target = path.with_name(f"{path.name}.{n}{_CORRUPT_SUFFIX}")
        try:
            os.replace(path, target)
        except OSError as err:
            raise ResultStoreError(
                f"cannot set aside the unreadable {str(path)!r}: {err.strerror or err}"
            ) from err
        return target

    def corrupt_files(self) -> list[Path]:
        """Files set aside by :meth:`set_aside` (``*.corrupt``), sorted."""
        if not self.root.is_dir():
            return []
        return sorted(self.root.glob(f"*/*/*{_CORRUPT_SUFFIX}"))

    def stale_temporaries(self, age: float = STALE_TMP_SECONDS) -> list[Path]:
        """Temporary files (``.tmp-*``) of interrupted writes older than ``age`` seconds.

        A write lasts milliseconds, so these are left over from a process killed while it
        wrote; they are never read (and can be deleted)."""
        if not self.root.is_dir():
            return []
        now = time.time()
        out = []
        for p in sorted(self.root.rglob(_TMP_PREFIX + "*")):
            try:
                if p.is_file() and now - p.stat().st_mtime > age:
                    out.append(p)
            except OSError:
                continue
        return out

    def save(self, result: TrialResult) -> Path:
        """Store a trial (atomically; replacing an existing copy is harmless), after checking
        it as a stored trial is checked when read (:func:`check_trial_dict`): a trial that
        would not load back is never written.

        Raises:
            TrialFormatError: the trial is not well formed (naming the file and the field);
                nothing is written.
            ResultStoreError: the file cannot be written.
        """
        path = self.path(result.config)
        doc = trial_to_dict(result, self.version)
        try:
            check_trial_dict(doc)
        except TrialFormatError as err:
            raise TrialFormatError(f"not stored as {str(path)!r}: {err}") from None
        try:
            write_atomic(path, dumps_gz(doc))
        except OSError as err:
            raise ResultStoreError(f"cannot write {str(path)!r}: {err.strerror or err}") from err
        return path

    # ---- many trials
    def missing(self, configs: Iterable[Config]) -> list[Config]:
        """The configurations (in order, without duplicates) that are not stored."""
        unique: dict[str, Config] = {}
        for c in configs:
            unique.setdefault(self.key(c), c)
        return [c for c in unique.values() if not self.has(c)]

    def configs(self) -> list[Config]:
        """Every configuration stored under this version (sorted by path)."""
        return [doc_config for doc_config, _ in self._scan()[0]]

    def stale(self) -> list[StaleResult]:
        """Stored files that are ignored: another package version, or unreadable (with
        the reason in :attr:`StaleResult.detail`)."""
        return self._scan()[1]

    def load_all(
        self, configs: Iterable[Config] | None = None, *, strict: bool = False
    ) -> list[TrialResult]:
        """The stored trials of ``configs`` (default: all), skipping those not stored.

        An unreadable file (not a well-formed trial) is skipped with a logged warning that
        names it, or with ``strict`` raises :class:`CorruptResultError` naming it.
        """
        if configs is None:
            good, stale = self._scan(keep_docs=True)
            for s in stale:
                if s.reason == "unreadable":
                    self._corrupt(CorruptResultError(s.path, s.detail), strict)
            return [trial for _, trial in good]
        out = []
        for c in configs:
            try:
                r = self.load(c, strict=True)
            except CorruptResultError as err:
                self._corrupt(err, strict)
                continue
            if r is not None:
                out.append(r)
        return out

    def to_frame(
        self, configs: Iterable[Config] | None = None, *, strict: bool = False
    ) -> pd.DataFrame:
        """One row per stored trial and execution (see :func:`results_frame`).

        Unreadable files are skipped with a logged warning naming each (``strict``: raise
        :class:`CorruptResultError` instead); see :meth:`load_all`.
        """
        return results_frame(self.load_all(configs, strict=strict))

    @staticmethod
    def _corrupt(err: CorruptResultError, strict: bool) -> None:
        if strict:
            raise err
        log.warning("skipped %s", err)

    # ---- generic documents (e.g. the optimal policies)
    def read_json(self, relpath: str | os.PathLike, *, strict: bool = False) -> Any:
        """A plain JSON document under the root; ``None`` if absent, or if unreadable (with
        ``strict``: :class:`CorruptResultError` naming the file)."""
        path = self.root / relpath
        try:
            return json.loads(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as err:
            if strict:
                raise CorruptResultError(path, f"not a JSON document ({err})") from None
            return None

    def write_json(self, relpath: str | os.PathLike, doc: dict) -> Path:
        """Write a plain JSON document under the root, atomically."""
        path = self.root / relpath
        try:
            write_atomic(path, (json.dumps(doc, indent=1, allow_nan=True) + "\n").encode())
        except OSError as err:
            raise ResultStoreError(f"cannot write {str(path)!r}: {err.strerror or err}") from err
        return path

    # ---- internals
    def _read(self, path: Path) -> Any:
        """The JSON document of ``path`` (any JSON value), ``None`` if there is no file.

        Raises:
            CorruptResultError: the file cannot be read, or is not gzip'd JSON.
        """
        try:
            data = path.read_bytes()
        except (FileNotFoundError, NotADirectoryError):  # e.g. a file where a folder goes
            return None
        except OSError as err:
            raise CorruptResultError(path, f"cannot be read ({err.strerror or err})") from None
        try:
            return loads_gz(data)
        except (OSError, EOFError, zlib.error) as err:  # gzip.BadGzipFile is an OSError
            raise CorruptResultError(path, f"not a gzip file ({err})") from None
        except (ValueError, RecursionError) as err:  # JSON or UTF-8
            raise CorruptResultError(path, f"not JSON ({type(err).__name__}: {err})") from None

    def _files(self, folders: Iterable[str] = ("*/*",)) -> list[Path]:
        if not self.root.is_dir():
            return []
        return sorted(
            p
            for folder in folders
            for p in self.root.glob(f"{folder}/*{_SUFFIX}")
            if not p.name.startswith(_TMP_PREFIX)
        )

    def load_seeds(self, configs: Iterable[Config]) -> list[TrialResult]:
        """Every stored trial (of this version) of the configurations of ``configs`` with
        the seed aside: their trials of any seed, e.g. to estimate what other seeds cost
        (:func:`mbmf.sweep.run_sweep`). Unreadable files are left out."""
        wanted = {c.replace(seed=0) for c in configs}
        folders = sorted({f"{c.task}/{method_slug(c)}" for c in wanted})
        good, _ = self._scan(keep_docs=True, folders=folders)
        return [t for c, t in good if c.replace(seed=0) in wanted]

    def _scan(self, keep_docs: bool = False, folders: Iterable[str] = ("*/*",)):
        """``(good, stale)``: ``(config, trial or None)`` of every well-formed trial of this
        version (in ``folders``, globs of ``task/method``), and the files ignored
        (:class:`StaleResult`)."""
        good: list[tuple[Config, TrialResult | None]] = []
        stale: list[StaleResult] = []
        for path in self._files(folders):
            try:
                doc = self._read(path)
            except CorruptResultError as err:
                stale.append(StaleResult(path, "?", "unreadable", err.reason))
                continue
            if doc is None:  # removed since it was listed
                continue
            version = doc.get("version") if isinstance(doc, dict) else None
            other = isinstance(version, str) and version != self.version
            try:
                trial = trial_from_dict(doc) if keep_docs and not other else None
                config = trial.config if trial is not None else check_trial_dict(doc)[0]
            except TrialFormatError as err:
                shown = version if isinstance(version, str) else "?"
                stale.append(StaleResult(path, shown, "unreadable", str(err)))
                continue
            # One verdict for a file whose name and content disagree (another seed's trial
            # copied in, a version edited): unreadable, as load() says (keys never change:
            # mbmf.config.KEYED_IF_CHANGED).
            if doc["key"] != config_key(config, version) or self.path(config, version) != path:
                detail = "its configuration or key is not the one its file name stands for"
                stale.append(StaleResult(path, version, "unreadable", detail))
                continue
            if other:
                stale.append(StaleResult(path, version, "other package version"))
                continue
            good.append((config, trial))
        return good, stale


# ------------------------------------------------------------------ tables
_CONFIG_COLUMNS = [f.name for f in fields(Config)]
_RECORD_COLUMNS = [f.name for f in _RECORD_FIELDS]


def results_frame(results: Sequence[TrialResult]) -> pd.DataFrame:
    """One row per trial and execution.

    Columns: ``key`` (the trial's store key), ``label``, every :class:`Config` field
    (``task``, ``method``, ``F``, ``K``, ``seed``, budgets...), then every
    :class:`IterationRecord` field (``iteration``, ``phase``, ``theta`` (a tuple),
    ``cost``, ``best_cost``, ``model_cost``, ..., timings ``t_*``). The initial policies
    are the rows with ``iteration == 0``.
    """
    rows = []
    for r in results:
        head = {"key": config_key(r.config), "label": r.config.label, **r.config.to_dict()}
        for rec in r.records:
            rows.append({**head, **{name: getattr(rec, name) for name in _RECORD_COLUMNS}})
    columns = ["key", "label", *_CONFIG_COLUMNS, *_RECORD_COLUMNS]
    frame = pd.DataFrame(rows, columns=columns)
    for name in ("cost", "best_cost", "model_cost", "model_cost_se"):
        frame[name] = frame[name].astype(float)
    return frame


TIMING_FIELDS = tuple(f.name for f in _RECORD_FIELDS if f.name.startswith("t_"))
"""Record fields that measure time (they differ between otherwise identical runs)."""


def comparable(
    result: TrialResult, *, timings: bool = False, exclude: Sequence[str] = ()
) -> list[tuple]:
    """The records of a trial as tuples that compare equal when the runs agree.

    NaN is replaced by the string ``"nan"`` (``nan != nan``); timing fields are left out
    unless ``timings``, and so are the fields named in ``exclude``. Two runs of the same
    configuration (seeded, BLAS on one thread) give equal lists: ``comparable(a) == comparable(b)``.
    """
    names = [
        f.name
        for f in _RECORD_FIELDS
        if (timings or f.name not in TIMING_FIELDS) and f.name not in exclude
    ]

    def fix(v):
        if isinstance(v, float) and v != v:
            return "nan"
        if isinstance(v, tuple):
            return tuple(fix(x) for x in v)
        return v

    return [tuple((n, fix(getattr(r, n))) for n in names) for r in result.records]
