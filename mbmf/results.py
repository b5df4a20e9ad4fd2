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
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mbmf.config import KEYED_IF_CHANGED, Config
from mbmf.loop import IterationRecord, TrialResult

_DEFAULTS = {f.name: f.default for f in fields(Config)}

__all__ = [
    "TIMING_FIELDS",
    "comparable",
    "FORMAT",
    "ResultStore",
    "ResultStoreError",
    "StaleResult",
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


class ResultStoreError(RuntimeError):
    """The results folder cannot be used (e.g. it cannot be written)."""


def _version() -> str:
    import mbmf

    return mbmf.__version__


def canonical_json(obj: Any) -> str:
    """Canonical JSON text of ``obj`` (sorted keys, no spaces): the input of every key."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def config_key(config: Config, version: str | None = None) -> str:
    """The store key of a trial: sha256 (hex) of its full configuration and the version.

    The fields of :data:`mbmf.config.KEYED_IF_CHANGED` count only when they differ from
    their default (the trials stored before they existed ran with the default).
    """
    version = _version() if version is None else version
    settings = config.to_dict()
    for name in KEYED_IF_CHANGED:
        if settings[name] == _DEFAULTS[name]:
            del settings[name]
    text = canonical_json({"config": settings, "version": version})
    return hashlib.sha256(text.encode()).hexdigest()


def method_slug(config: Config) -> str:
    """Folder name of a configuration's method: ``mf``, ``mb``, ``mb+mf-K5``, ``mbmf-F10``."""
    if config.method == "mbmf":
        return f"mbmf-F{config.F}"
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
    return {
        "format": FORMAT,
        "version": version,
        "key": config_key(result.config, version),
        "config": result.config.to_dict(),
        "n_records": len(result.records),
        "records": columns,
    }


def trial_from_dict(doc: dict) -> TrialResult:
    """Inverse of :func:`trial_to_dict`.

    Raises:
        ValueError: the document is not a trial of a known format.
    """
    if doc.get("format") != FORMAT:
        raise ValueError(f"unknown result format {doc.get('format')!r} (expected {FORMAT})")
    config = Config(**doc["config"])
    columns = doc["records"]
    n = int(doc["n_records"])
    records = []
    for i in range(n):
        kwargs = {}
        for f in _RECORD_FIELDS:
            if f.name in columns:
                kwargs[f.name] = _typed(f, columns[f.name][i])
            elif f.default is MISSING:
                raise ValueError(f"stored records lack the field {f.name!r}")
        records.append(IterationRecord(**kwargs))
    return TrialResult(config=config, records=records)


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


class ResultStore:
    """Trials stored once each, keyed by configuration and package version.

    Args:
        root: the results folder (default :func:`mbmf.paths.results_dir`). Nothing is
            created until something is written (or :meth:`check_writable` is called).
        version: the package version results are stored and loaded under (default
            :data:`mbmf.__version__`; other values are for tests).
    """

    def __init__(self, root: str | os.PathLike | None = None, *, version: str | None = None):
        if root is None:
            from mbmf.paths import results_dir

            try:
                root = results_dir()
            except OSError as err:
                raise ResultStoreError(f"cannot create the results folder: {err}") from err
        self.root = Path(root)
        self.version = _version() if version is None else str(version)

    def __repr__(self) -> str:
        return f"ResultStore({str(self.root)!r}, version={self.version!r})"

    # ---- paths
    def key(self, config: Config) -> str:
        """The key of ``config`` under this store's version (:func:`config_key`)."""
        return config_key(config, self.version)

    def path(self, config: Config) -> Path:
        """Where the trial of ``config`` is (or would be) stored."""
        name = f"{config.seed:03d}-{self.key(config)[:12]}{_SUFFIX}"
        return self.root / config.task / method_slug(config) / name

    def check_writable(self) -> None:
        """Create the results folder if needed and check a file can be written in it.

        Raises:
            ResultStoreError: with the reason, before any computation is started.
        """
        if self.root.exists() and not self.root.is_dir():
            raise ResultStoreError(f"the results folder {str(self.root)!r} is not a folder")
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=_TMP_PREFIX + "check.", dir=self.root)
            os.close(fd)
            os.unlink(tmp)
        except OSError as err:
            raise ResultStoreError(
                f"the results folder {str(self.root)!r} cannot be written: {err.strerror or err}"
            ) from err

    # ---- single trials
    def has(self, config: Config) -> bool:
        """Whether the trial of ``config`` is stored (under this version)."""
        return self.load(config) is not None

    def load(self, config: Config) -> TrialResult | None:
        """The stored trial of ``config``, or ``None`` if there is none (or it is not of
        this version, or unreadable)."""
        doc = self._read(self.path(config))
        if doc is None or doc.get("key") != self.key(config) or doc.get("version") != self.version:
            return None
        return trial_from_dict(doc)

    def save(self, result: TrialResult) -> Path:
        """Store a trial (atomically; replacing an existing copy is harmless)."""
        path = self.path(result.config)
        try:
            write_atomic(path, dumps_gz(trial_to_dict(result, self.version)))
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
        """Stored files that are ignored: another package version, or unreadable."""
        return self._scan()[1]

    def load_all(self, configs: Iterable[Config] | None = None) -> list[TrialResult]:
        """The stored trials of ``configs`` (default: all), skipping those not stored."""
        if configs is None:
            return [trial_from_dict(doc) for _, doc in self._scan(keep_docs=True)[0]]
        return [r for r in (self.load(c) for c in configs) if r is not None]

    def to_frame(self, configs: Iterable[Config] | None = None) -> pd.DataFrame:
        """One row per stored trial and execution (see :func:`results_frame`)."""
        return results_frame(self.load_all(configs))

    # ---- generic documents (e.g. the optimal policies)
    def read_json(self, relpath: str | os.PathLike) -> dict | None:
        """A plain JSON document under the root, or ``None`` if absent or unreadable."""
        try:
            return json.loads((self.root / relpath).read_text())
        except (OSError, ValueError):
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
    def _read(self, path: Path) -> dict | None:
        try:
            return loads_gz(path.read_bytes())
        except FileNotFoundError:
            return None
        except (OSError, ValueError, EOFError):
            return None

    def _files(self) -> list[Path]:
        if not self.root.is_dir():
            return []
        return sorted(
            p for p in self.root.glob(f"*/*/*{_SUFFIX}") if not p.name.startswith(_TMP_PREFIX)
        )

    def _scan(self, keep_docs: bool = False):
        good: list[tuple[Config, dict | None]] = []
        stale: list[StaleResult] = []
        for path in self._files():
            doc = self._read(path)
            if doc is None or "config" not in doc:
                stale.append(StaleResult(path, "?", "unreadable"))
                continue
            version = str(doc.get("version", "?"))
            if version != self.version:
                stale.append(StaleResult(path, version, "other package version"))
                continue
            try:
                config = Config(**doc["config"])
            except (TypeError, ValueError):
                stale.append(StaleResult(path, version, "configuration no longer valid"))
                continue
            if doc.get("key") != self.key(config) or self.path(config) != path:
                # e.g. a Config field added since: the stored key no longer matches.
                stale.append(StaleResult(path, version, "configuration fields changed"))
                continue
            good.append((config, doc if keep_docs else None))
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
