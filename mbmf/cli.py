"""The command-line tool ``mbmf`` (also ``python -m mbmf``).

::

    mbmf run --task point-mass --method mbmf --F 10 --trials 30 [--jobs 2]
    mbmf verify --task point-mass --method mb --trials 5 --version 0.1.0   # re-run, compare
    mbmf status [--preset fast] [--version 0.1.0]
    mbmf reproduce [--jobs N] [--scheduler tcp://host:8786] [--no-notebooks] [--no-sweep]
    mbmf reproduce --preset fast --jobs 2      # the whole paper at the fast preset
    mbmf reproduce --version 0.2.0 --jobs 2    # this version's paper set (computed if missing)

A result set is a package version and a preset: ``status`` shows this version's paper set by
default, ``reproduce`` the one the committed notebooks show
(:data:`mbmf.paper.SHOWN_VERSION`); another version's trials are read, never computed.

Every setting of :class:`mbmf.config.Config` has an option (defaults: ``Config``'s, or those
of ``--preset``, :data:`mbmf.config.PRESETS`; an option given explicitly wins).
Invalid input is reported as ``mbmf: error: ...`` on stderr with exit status 2, before
anything is computed or written. A stored trial file that is not a well-formed trial is
named on stderr (``mbmf: warning: ...``): ``mbmf run`` and ``mbmf reproduce`` recompute the
trial and keep the file as ``*.corrupt``; ``mbmf status`` lists it as unreadable (not counted
as stored) and exits with status 1. Output to a closed pipe (``mbmf status | head``) ends
quietly with status 141.

A sweep estimated at more than an hour of compute
(:data:`mbmf.sweep.LONG_SWEEP_SECONDS`, from the stored trials of the same
configurations) prints its estimate first; on a terminal ``run`` and ``reproduce`` then ask
before starting it (``--yes``: do not ask); elsewhere they go on. SIGTERM unwinds like
Ctrl-C (the worker processes are shut down, finished trials are kept) and exits with status
143; SIGKILL cannot be caught (the workers exit once their current trial ends).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
from collections.abc import Sequence
from dataclasses import MISSING, fields

import numpy as np

from mbmf.paths import display_path

__all__ = ["add_field_options", "build_parser", "main"]

# Config fields with their own options (the rest are generated from Config).
_EXPLICIT = {"task", "method", "F", "K", "seed"}
_ALIASES = {"n_particles": ["--particles"]}


class _UsageError(Exception):
    """Bad input: reported as ``mbmf: error: ...`` with exit status 2."""


class _Terminated(KeyboardInterrupt):
    """SIGTERM received: unwinds like Ctrl-C (worker processes are shut down, every finished
    trial is kept) and ends with exit status 143."""


def _on_sigterm(signum, frame) -> None:
    raise _Terminated()


def _config_defaults() -> dict:
    from mbmf.config import Config

    return {f.name: f.default for f in fields(Config) if f.default is not MISSING}


def _first_sentence(doc: str, name: str) -> str:
    """The first sentence of a field's documentation (``name`` if it has none)."""
    return doc.split(". ")[0].rstrip(".") if doc else name


def add_field_options(
    parser: argparse.ArgumentParser,
    cls: type,
    *,
    skip: Sequence[str] = (),
    aliases: dict[str, list[str]] | None = None,
) -> None:
    """An option per field of the dataclass ``cls`` (not in ``skip``), generated from the
    fields, their types and their documentation (:func:`mbmf.config.setting`): ``--name``
    (underscores as dashes) with the first sentence of its documentation as help; a bool
    field as ``--name`` / ``--no-name``, the others parsed by
    :func:`mbmf.config.parse_value`. An option not given is absent from the parsed
    namespace (its value then comes from a preset or the field's default)."""
    from mbmf.config import ConfigError, field_docs, field_types, parse_value

    docs, kinds = field_docs(cls), field_types(cls)
    for f in fields(cls):
        if f.name in skip:
            continue
        flags = ["--" + f.name.replace("_", "-"), *(aliases or {}).get(f.name, [])]
        text = f"{_first_sentence(docs[f.name], f.name)} (default {f.default})"
        if kinds[f.name] is bool:
            parser.add_argument(
                *flags,
                dest=f.name,
                action=argparse.BooleanOptionalAction,
                default=argparse.SUPPRESS,
                help=text,
            )
            continue

        def convert(text: str, name: str = f.name):
            try:
                return parse_value(name, text, cls)
            except ConfigError as err:
                raise argparse.ArgumentTypeError(str(err)) from None

        convert.__name__ = kinds[f.name].__name__  # argparse names it in its message
        parser.add_argument(*flags, dest=f.name, type=convert, default=argparse.SUPPRESS, help=text)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--results",
        metavar="DIR",
        default=None,
        help="results folder (default: results/ of the repository, or $MBMF_RESULTS)",
    )


def _add_preset(p: argparse.ArgumentParser, what: str) -> None:
    from mbmf.config import PRESETS

    p.add_argument(
        "--preset",
        default="paper",
        metavar="NAME",
        help=f"settings preset of {what}: {', '.join(PRESETS)} (default paper; "
        "mbmf.config.PRESETS)",
    )


def _add_version(p: argparse.ArgumentParser, default: str, what: str) -> None:
    from mbmf.config import PRESETS_BY_VERSION

    p.add_argument(
        "--version",
        default=None,
        metavar="V",
        help=f"package version of the result set {what}: {', '.join(PRESETS_BY_VERSION)} "
        f"(default {default}); another version's trials are read, never computed",
    )


def _add_parallel(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--jobs", type=int, default=1, metavar="N", help="worker processes (joblib); -1: all"
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        default=None,
        help="run on a dask.distributed cluster, e.g. tcp://127.0.0.1:8786",
    )
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the scheduler (default 10)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--yes",
        action="store_true",
        help="start a sweep estimated at more than an hour of compute without asking "
        "(asked only on a terminal; otherwise the estimate is printed and the sweep goes on)",
    )


def _F_option(text: str) -> int | str:
    """``--F``: an integer, or ``auto`` (MBMF's automatic refit rule, ``--refit auto``)."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid value {text!r}: an integer refit period or 'auto'"
        ) from None


def _from_args(args, settings: dict) -> dict:
    """``settings`` with the configuration options given on the command line (``--F auto``
    is ``refit="auto"``)."""
    settings = {**settings, **{n: getattr(args, n) for n in settings if hasattr(args, n)}}
    if settings.get("F") == "auto":
        settings["F"], settings["refit"] = 1, "auto"
    return settings


def _add_config_options(run: argparse.ArgumentParser, defaults: dict) -> None:
    """The options of one configuration over seeds (``run`` and ``verify``): every
    :class:`~mbmf.config.Config` field, ``--trials`` and ``--seed-start``."""
    from mbmf.config import METHODS

    run.add_argument("--task", default=defaults["task"], help="task name (default %(default)s)")
    run.add_argument(
        "--method",
        default=defaults["method"],
        help=f"one of {', '.join(METHODS)} (default %(default)s)",
    )
    # Not given: Config's default; given with a method that does not use it: an error.
    run.add_argument(
        "--F",
        type=_F_option,
        default=argparse.SUPPRESS,
        help=f"MBMF: refit period, at most --iterations, or 'auto' (--refit auto) "
        f"(default {defaults['F']})",
    )
    run.add_argument(
        "--K",
        type=int,
        default=argparse.SUPPRESS,
        help="MB+MF: MB iterations, 1 <= K < --iterations",
    )
    run.add_argument("--trials", type=int, default=30, help="number of trials (default 30)")
    run.add_argument("--seed-start", type=int, default=0, help="seed of the first trial")
    from mbmf.config import Config

    # Not given: the preset's value, else Config's.
    add_field_options(run, Config, skip=tuple(_EXPLICIT), aliases=_ALIASES)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``mbmf``."""

    defaults = _config_defaults()
    parser = argparse.ArgumentParser(
        prog="mbmf",
        description="MBMF: model-based priors for model-free RL (Bansal et al., 2017).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = sub.add_parser("run", help="run (or load) trials of one configuration")
    _add_config_options(run, defaults)
    _add_preset(run, "the trials")
    _add_parallel(run)
    _add_common(run)

    ver = sub.add_parser(
        "verify",
        help="re-run stored trials of one configuration here and compare (nothing is stored)",
    )
    _add_config_options(ver, defaults)
    _add_preset(ver, "the trials")
    _add_version(ver, "this version's", "re-run")
    ver.add_argument(
        "--jobs", type=int, default=1, metavar="N", help="worker processes (joblib); -1: all"
    )
    ver.add_argument("--no-progress", action="store_true", help="no progress bars (none shown)")
    _add_common(ver)

    status = sub.add_parser("status", help="what is stored, what is missing of the paper set")
    _add_preset(status, "the paper set shown")
    _add_version(status, "this version's", "shown")
    _add_common(status)

    rep = sub.add_parser(
        "reproduce", help="run every missing paper trial, then every notebook (papermill)"
    )
    rep.add_argument("--no-notebooks", action="store_true", help="do not run the notebooks")
    rep.add_argument(
        "--no-sweep",
        action="store_true",
        help="do not compute the paper set first: run the notebooks with their committed "
        "parameters (the trials they need that are missing are still computed)",
    )
    _add_preset(rep, "the paper set and the notebooks")
    _add_version(rep, "the one the notebooks show, mbmf.paper.SHOWN_VERSION", "reproduced")
    rep.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="where the executed notebooks go (default: in place for the paper preset, "
        "reproduce-<preset>/ for another; the figures keep the folder of figures/, named "
        "after the settings that differ from the paper's)",
    )
    _add_parallel(rep)
    _add_common(rep)
    return parser


_WARNING_LOGGERS = ("mbmf.results", "mbmf.sweep", "mbmf.paper")
"""Loggers whose warnings (e.g. an unreadable stored trial or optimal policy) read
``mbmf: warning: ...``."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 failed trials, unreadable
    stored files or a long sweep not confirmed, 2 bad input, 130 interrupted, 141 output
    pipe closed, 143 terminated by SIGTERM)."""
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # argparse has printed its message (or --help)
            return int(exc.code or 0)
        with _warnings_on_stderr():
            code = _dispatch(args)
        sys.stdout.flush()  # here, so that a closed pipe is caught below
        return code
    except BrokenPipeError:  # e.g. mbmf status | head: the reader has what it wanted
        _silence_stdout()
        return 141
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _dispatch(args) -> int:
    from mbmf.config import ConfigError
    from mbmf.results import ResultStoreError
    from mbmf.sweep import SchedulerError, SweepCancelled, SweepError

    try:
        commands = {"run": _run, "verify": _verify, "status": _status, "reproduce": _reproduce}
        return commands[args.command](args)
    except (ConfigError, ResultStoreError, SchedulerError, _UsageError) as err:
        print(f"mbmf: error: {err}", file=sys.stderr)
        return 2
    except SweepError as err:
        print(f"mbmf: error: {err}", file=sys.stderr)
        return 1
    except SweepCancelled as err:
        print(f"mbmf: {err}", file=sys.stderr)
        return 1
    except _Terminated:
        print("mbmf: terminated; every finished trial is stored", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("mbmf: interrupted; every finished trial is stored", file=sys.stderr)
        return 130


class _warnings_on_stderr:
    """Warnings of the store and the sweeps as ``mbmf: warning: ...`` on stderr."""

    def __enter__(self):
        self.handler = logging.StreamHandler(sys.stderr)
        self.handler.setFormatter(logging.Formatter("mbmf: warning: %(message)s"))
        self.handler.setLevel(logging.WARNING)
        self.saved = []
        for name in _WARNING_LOGGERS:
            logger = logging.getLogger(name)
            self.saved.append((logger, logger.propagate))
            logger.addHandler(self.handler)
            logger.propagate = False
        return self

    def __exit__(self, *exc):
        for logger, propagate in self.saved:
            logger.removeHandler(self.handler)
            logger.propagate = propagate
        return False


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the flush at exit does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # e.g. a captured stdout without a file
        pass


# ------------------------------------------------------------------ commands
def _store(args):
    from mbmf.results import ResultStore

    if args.results is not None and not args.results.strip():
        raise _UsageError(
            "--results is empty; name a folder (the current one is '.') or leave it out"
        )
    version = getattr(args, "version", None)
    if version is not None:
        from mbmf.config import PRESETS_BY_VERSION

        if version not in PRESETS_BY_VERSION:
            raise _UsageError(
                f"--version must be one of {', '.join(PRESETS_BY_VERSION)}; got {version!r}"
            )
    return ResultStore(args.results, version=version)


def _check_parallel(args) -> None:
    from mbmf.sweep import SchedulerError, check_scheduler_address

    if args.jobs < 1 and args.jobs != -1:
        raise _UsageError(f"--jobs must be a positive integer or -1; got {args.jobs}")
    if not math.isfinite(args.connect_timeout) or args.connect_timeout <= 0:
        raise _UsageError(
            f"--connect-timeout must be a positive finite number of seconds; "
            f"got {args.connect_timeout}"
        )
    if args.scheduler is not None:
        try:
            check_scheduler_address(args.scheduler)
        except SchedulerError as err:
            raise _UsageError(f"--scheduler: {err}") from None


def _sweep(configs, store, client, args) -> list:
    """:func:`mbmf.sweep.run_sweep` with the options of the command line."""
    from mbmf.sweep import run_sweep

    return run_sweep(
        configs,
        store,
        jobs=args.jobs,
        scheduler=client,
        progress=not args.no_progress,
        confirm=_confirm(args),
    )


def _confirm(args):
    """The ``confirm`` of :func:`mbmf.sweep.run_sweep`: print the estimate of a long
    sweep, then ask on a terminal (unless ``--yes``); elsewhere go on."""

    def confirm(text: str) -> bool:
        print(f"mbmf: {text}", file=sys.stderr, flush=True)
        if args.yes or not sys.stdin.isatty():
            return True
        try:
            answer = input("start it? [y/N] ")
        except EOFError:
            return False
        return answer.strip().lower() in ("y", "yes")

    return confirm


def _client(args):
    """Connect to the scheduler (if any) before anything is computed."""
    from mbmf.sweep import connect

    if args.scheduler is None:
        return None
    return connect(args.scheduler, args.connect_timeout)


def _run(args) -> int:
    from mbmf.config import Config, ConfigError, preset_settings
    from mbmf.sweep import prefix_config

    if args.trials < 1:
        raise ConfigError(f"trials must be at least 1; got {args.trials}")
    if args.seed_start < 0:
        raise ConfigError(f"seed must be at least 0; got {args.seed_start}")
    _check_parallel(args)
    settings = {**_config_defaults(), **preset_settings(args.preset)}
    settings = _from_args(args, settings)
    settings.pop("seed")
    configs = [
        Config(seed=s, **settings) for s in range(args.seed_start, args.seed_start + args.trials)
    ]
    _check_method_options(args, configs[0])
    store = _store(args)
    store.check_writable()
    client = _client(args)
    try:
        n_before = len(store.missing(configs))
        prefixes = store.missing(p for c in configs if (p := prefix_config(c)) is not None)
        results = _sweep(configs, store, client, args)
    finally:
        if client is not None:
            client.close()
    cfg = configs[0]
    finals = np.array([r.final_cost for r in results])
    print(
        f"stored {len(results)} trials ({n_before} new) in {display_path(store.path(cfg).parent)}"
    )
    if prefixes:  # an MB+MF trial's missing MB prefix is computed first, and stored too
        print(
            f"stored {len(prefixes)} MB trial(s) too, the prefix of MB+MF (K={cfg.K}) "
            f"(new), in {display_path(store.path(prefixes[0]).parent)}"
        )
    spread = (
        f" ± {np.std(finals, ddof=1):.2f} (mean ± std over {len(finals)} trials)"
        if len(finals) > 1
        else " (one trial)"
    )
    print(
        f"{cfg.task} {cfg.label}: best cost after {cfg.iterations} iterations "
        f"{np.mean(finals):.2f}{spread}"
    )
    return 0


def _verify(args) -> int:
    from mbmf.config import Config, ConfigError, preset_settings
    from mbmf.numerics import verify
    from mbmf.paper import PAPER

    if args.trials < 1:
        raise ConfigError(f"trials must be at least 1; got {args.trials}")
    if args.seed_start < 0:
        raise ConfigError(f"seed must be at least 0; got {args.seed_start}")
    if args.jobs < 1 and args.jobs != -1:
        raise _UsageError(f"--jobs must be a positive integer or -1; got {args.jobs}")
    store = _store(args)
    settings = {**_config_defaults(), **preset_settings(args.preset, store.version)}
    if not hasattr(args, "iterations") and args.task in PAPER:
        settings["iterations"] = PAPER[args.task].iterations  # the paper's, as stored
    settings = _from_args(args, settings)
    settings.pop("seed")
    configs = [
        Config(seed=s, **settings) for s in range(args.seed_start, args.seed_start + args.trials)
    ]
    _check_method_options(args, configs[0])
    store.check_readable()
    stored = [store.load(c, strict=True) for c in configs]
    missing = [c.seed for c, t in zip(configs, stored, strict=True) if t is None]
    if missing:
        raise _UsageError(
            f"{len(missing)} of the {len(configs)} trials are not stored under mbmf "
            f"{store.version} (seeds {', '.join(map(str, missing[:10]))}"
            f"{', ...' if len(missing) > 10 else ''}); verify re-runs stored trials only"
        )
    report = verify(stored, jobs=args.jobs)
    print(f"{report.text()}\n  (stored under mbmf {store.version}, {args.preset} preset)")
    return 0 if report.as_promised else 1


def _check_method_options(args, cfg) -> None:
    """``--F`` and ``--K`` given explicitly must be used by the method, and in range
    (:func:`mbmf.config.schedule_error`, the notebooks' rule too)."""
    from mbmf.config import schedule_error

    error = schedule_error(cfg.iterations, F=cfg.F if cfg.method == "mbmf" else None)
    if error:
        raise _UsageError(error)
    if hasattr(args, "F"):
        if cfg.method != "mbmf":
            raise _UsageError(
                f"--F is the refit period of MBMF; --method {cfg.method} does not use it"
            )
    if hasattr(args, "K") and cfg.method != "mb+mf":
        raise _UsageError(
            f"--K is the number of MB iterations of MB+MF; --method {cfg.method} does not use it"
        )


_NAMED_BY_LABEL = {"task", "method", "K", "F", "seed", "iterations"}


def _changed_settings(config, base: dict | None = None) -> str:
    """``"n_particles=10, surface_lengthscale_prior=0"``: the settings of a
    :class:`~mbmf.config.Config` that differ from those of the same method with the
    settings ``base`` (default: none, i.e. the defaults; e.g. a version's paper preset),
    besides those its label and task name."""
    defaults = {**_config_defaults(), **(base or {})}
    # Compared with the same model: the settings a model does not use are normalised with it
    # (a simulator model learns no GP), and are not differences of the trial.
    ref = config.replace(**{**defaults, "task": config.task, "model": config.model})
    ref = ref.replace(**{name: getattr(config, name) for name in _NAMED_BY_LABEL})
    model = config.replace(model=defaults["model"]).model  # "-" where no model is used
    changed = [f"model={config.model}"] if config.model != model else []
    return ", ".join(
        changed
        + [
            f"{name}={getattr(config, name)}"
            for name in _config_defaults()
            if name not in _NAMED_BY_LABEL | {"model"}
            and getattr(config, name) != getattr(ref, name)
        ]
    )


def _set_name(preset: str) -> str:
    """``"paper set"`` or ``"paper set at the fast preset"``."""
    return "paper set" if preset == "paper" else f"paper set at the {preset} preset"


def _status(args) -> int:
    import mbmf
    from mbmf.config import PRESETS_BY_VERSION, preset_settings
    from mbmf.paper import PAPER, SHOWN_VERSION, paper_configs, reference_configs
    from mbmf.sweep import compute_projection, describe_estimate

    store = _store(args)
    settings = preset_settings(args.preset, store.version)
    named = _set_name(args.preset)
    store.check_readable()
    stored = store.configs()
    current = store.version == mbmf.__version__
    which = "this version" if current else f"read only; this is mbmf {mbmf.__version__}"
    print(
        f"results folder: {display_path(store.root)} (result set of mbmf {store.version}, {which})"
    )
    if store.version != SHOWN_VERSION:
        until = " until this version's is complete" if current else ""
        print(
            f"the committed notebooks show the mbmf {SHOWN_VERSION} paper set "
            f"(mbmf status --version {SHOWN_VERSION}){until}"
        )
    else:
        print("the committed notebooks show this result set")
    print(f"stored trials: {len(stored)}")
    paper_keys = set()
    projected, timed, unknown, spent = 0.0, 0, 0, 0.0
    complete_seeds: set[int] | None = None
    for task in PAPER:
        # The 17 configurations of Tables 1-2 and random search, their reference row.
        configs = paper_configs(task, **settings) + reference_configs(task, **settings)
        paper_keys |= {store.key(c) for c in configs}
        have = {store.key(c) for c in stored}
        seeds = {c.seed for c in configs}
        seeds -= {c.seed for c in configs if store.key(c) not in have}
        complete_seeds = seeds if complete_seeds is None else complete_seeds & seeds
        print(f"\n{named}, {task} ({configs[0].iterations} iterations):")
        for row in compute_projection(store, configs).itertuples():
            want = row.stored + row.missing
            mark = "complete" if row.missing == 0 else f"missing {row.missing}"
            per = row.seconds_per_trial
            cost = f"{per:7.1f} core-s per trial" if np.isfinite(per) else ""
            print(f"  {row.label:<14} {row.stored:>3}/{want:<3} {mark:<11} {cost}".rstrip())
            if row.stored and np.isfinite(per):
                spent += per * row.stored
            if row.missing and np.isfinite(per):
                projected += row.projected_seconds
                timed += row.missing
            elif row.missing:
                unknown += row.missing
    print(f"\nseeds complete on both tasks (every configuration): {_seed_ranges(complete_seeds)}")
    if spent:
        amount = f"{spent / 3600:.2f} core-hours" if spent >= 3600 else f"{spent:.1f} core-s"
        print(f"compute of the stored trials: {amount} (the sum of their compute_seconds)")
    if (timed or unknown) and not current:
        print(
            f"\n{timed + unknown} trials are missing from this released set; mbmf "
            f"{mbmf.__version__} cannot compute them (they are mbmf {store.version}'s)"
        )
    elif timed or unknown:
        print(
            f"\ncompute of the {timed + unknown} missing trials: "
            + describe_estimate(projected, timed, unknown)
        )
    paper_keys |= _bias_status(store, settings, stored)
    for name, other in PRESETS_BY_VERSION[store.version].items():
        if name == args.preset or other == settings:  # e.g. revised = paper since 0.2.0
            continue
        keys = {store.key(c) for task in PAPER for c in paper_configs(task, **other)}
        have = sum(store.key(c) in keys for c in stored)
        if have:
            print(
                f"\n{_set_name(name)}: {have}/{len(keys)} trials stored "
                f"(mbmf status --preset {name}"
                + ("" if current else f" --version {store.version}")
                + ")"
            )
        paper_keys |= keys
    others: dict[tuple, int] = {}
    for c in stored:
        if store.key(c) not in paper_keys:
            k = (c.task, c.label, c.iterations, _changed_settings(c, settings))
            others[k] = others.get(k, 0) + 1
    if others:
        print("\nother configurations stored:")
        for (task, label, iterations, changed), n in sorted(others.items()):
            extra = f", {changed}" if changed else ""
            print(f"  {task} {label} ({iterations} iterations{extra}): {n} trial(s)")
    optimal, bad_optimal = _optimal_policies(store)
    if optimal:
        print("\noptimal policies (search on the true system, Fig. 2):")
        for doc in optimal:
            budget, seed = doc["budget"], doc["seed"]
            print(f"  {doc['task']}: J = {doc['cost']:.4f} (budget {budget}, seed {seed})")
    stale = store.stale() + bad_optimal
    versions: dict[str, int] = {}
    for s in stale:
        if s.reason == "other package version":
            versions[s.version] = versions.get(s.version, 0) + 1
    if versions:
        listed = ", ".join(f"{v}: {n}" for v, n in sorted(versions.items()))
        print(
            f"\n{sum(versions.values())} stored trial(s) of other package versions are "
            f"ignored ({listed}); they are not loaded"
        )
    outdated = [s for s in stale if s.reason not in ("other package version", "unreadable")]
    if outdated:
        print(f"{len(outdated)} stored file(s) ignored as outdated:")
        for s in outdated[:10]:
            print(f"  {display_path(s.path)}: {s.reason}")
    corrupt = store.corrupt_files()
    if corrupt:
        print(
            f"\n{len(corrupt)} unreadable file(s) set aside earlier as *.corrupt (not loaded), "
            f"e.g. {display_path(corrupt[0])}"
        )
    leftovers = store.stale_temporaries()
    if leftovers:
        print(
            f"\n{len(leftovers)} temporary file(s) of interrupted writes, older than a day "
            "(never read; they can be deleted):"
        )
        for p in leftovers[:10]:
            print(f"  {display_path(p)}")
    unreadable = [s for s in stale if s.reason == "unreadable"]
    if unreadable:
        print(
            f"\n{len(unreadable)} stored file(s) are unreadable and not counted as stored "
            "(mbmf run / reproduce recompute them, keeping each file as *.corrupt):"
        )
        for s in unreadable:
            print(f"  {display_path(s.path)}: {s.detail}")
        sys.stdout.flush()
        print(
            f"mbmf: warning: {len(unreadable)} unreadable stored trial file(s), listed above",
            file=sys.stderr,
        )
        return 1
    return 0


def _bias_status(store, settings: dict, stored) -> set[str]:
    """Print the model-bias study's progress (:mod:`mbmf.bias`, :data:`~mbmf.bias.BIAS_TRIALS`
    design seeds at ``settings``) if any of its trials is stored; return its keys."""
    from mbmf.bias import BIAS_SEEDS, BIAS_TRIALS, bias_configs
    from mbmf.paper import PAPER

    have = {store.key(c) for c in stored}
    per_task = {t: bias_configs(t, trials=BIAS_TRIALS, seed=BIAS_SEEDS, **settings) for t in PAPER}
    keys = {store.key(c) for configs in per_task.values() for c in configs}
    if not keys & have:
        return keys
    last = BIAS_SEEDS + BIAS_TRIALS - 1
    print(
        f"\nmodel-bias study (mbmf.bias, notebooks/bias.ipynb), design seeds {BIAS_SEEDS}-{last}:"
    )
    complete: set[int] = set(range(BIAS_SEEDS, last + 1))
    for task, configs in per_task.items():
        rows: dict[str, list[int]] = {}
        for c in configs:
            row = rows.setdefault(c.label if not c.uses_model else f"{c.label} | {c.model}", [0, 0])
            stored_ = store.key(c) in have
            row[stored_] += 1
            if not stored_:
                complete.discard(c.seed)
        print(f"  {task}:")
        for name, (missing, done) in rows.items():
            mark = "complete" if missing == 0 else f"missing {missing}"
            print(f"    {name:<30} {done:>3}/{done + missing:<3} {mark}")
    print(f"  seeds complete on both tasks (every configuration): {_seed_ranges(complete)}")
    return keys


def _seed_ranges(seeds) -> str:
    """``"0-5, 8"`` for ``{0, 1, 2, 3, 4, 5, 8}``; ``"none"`` when empty."""
    seeds = sorted(seeds or ())
    if not seeds:
        return "none"
    runs, start = [], seeds[0]
    for prev, nxt in zip(seeds, [*seeds[1:], None], strict=True):
        if nxt is None or nxt != prev + 1:  # a run ends at prev
            runs.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = nxt
    return ", ".join(runs)


def _optimal_policies(store) -> tuple[list[dict], list]:
    """The stored optimal policies of this store's version, and the unreadable files
    (:class:`mbmf.results.StaleResult`, checked as trial files are:
    :func:`mbmf.paper.check_optimal_doc`)."""
    from mbmf.paper import check_optimal_doc
    from mbmf.results import CorruptResultError, StaleResult

    good, bad = [], []
    for path in sorted((store.root / "optimal").glob("*.json")):
        try:
            doc = store.read_json(path.relative_to(store.root), strict=True)
            task = doc.get("task") if isinstance(doc, dict) else None
            check_optimal_doc(doc, task if task in _task_names() else "point-mass", path)
        except CorruptResultError as err:
            bad.append(StaleResult(path, "?", "unreadable", err.reason))
            continue
        if doc["version"] == store.version:
            good.append(doc)
    return good, bad


def _task_names() -> tuple[str, ...]:
    from mbmf.task import task_names

    return tuple(task_names())


def _reproduce(args) -> int:
    from mbmf.config import preset_settings
    from mbmf.paper import (
        PAPER,
        PAPER_TRIALS,
        SHOWN_VERSION,
        optimal_policy,
        paper_configs,
        reference_configs,
    )

    if args.version is None:
        args.version = SHOWN_VERSION
    _check_parallel(args)
    if args.no_sweep and args.no_notebooks:
        raise _UsageError("--no-sweep and --no-notebooks together leave nothing to do")
    if args.out is not None and args.no_notebooks:
        raise _UsageError("--out is where the notebooks go; it does nothing with --no-notebooks")
    if args.no_sweep and args.scheduler is not None:
        raise _UsageError("--scheduler is for the paper sweep; the notebooks run here (use --jobs)")
    store = _store(args)
    settings = preset_settings(args.preset, store.version)
    store.check_writable()
    if not args.no_sweep:
        client = _client(args)
        configs = [c for task in PAPER for c in paper_configs(task, **settings)]
        try:
            missing = store.missing(configs)
            named = "paper set" if args.preset == "paper" else f"paper set ({args.preset} preset)"
            print(
                f"{named} of mbmf {store.version}: {len(configs) - len(missing)}/{len(configs)} "
                "trials stored"
            )
            # Random search, the tables' reference row: seconds for all of it.
            configs += [c for task in PAPER for c in reference_configs(task, **settings)]
            _sweep(configs, store, client, args)
        finally:
            if client is not None:
                client.close()
        for task in PAPER:
            opt = optimal_policy(task, store=store)
            print(f"optimal policy of {task} (true-system search): J = {opt.cost:.4f}")
    if args.no_notebooks:
        return 0
    from mbmf.reproduce import run_notebooks

    # After the sweep every notebook shows the paper's 30 trials per configuration; what a
    # notebook still has to compute runs on --jobs processes.
    failed = run_notebooks(
        store,
        preset=args.preset,
        jobs=args.jobs,
        trials=None if args.no_sweep else PAPER_TRIALS,
        out=args.out,
        progress=not args.no_progress,
    )
    if failed:
        print(
            f"mbmf: error: {len(failed)} notebook(s) failed: {', '.join(failed)}", file=sys.stderr
        )
        return 1
    return 0
