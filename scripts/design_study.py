"""Choose the settings the paper leaves open on the design seeds (100-129), never 0-29.

    python scripts/design_study.py --task point-mass --labels MF MB "MBMF (F=10)" \\
        --models gp oracle --seeds 100 110 --set acquisition=logei polish=500 --jobs 2

Runs every ``label x model`` (MF and random search only once: they use no model) for the
seeds ``FIRST .. STOP-1`` with the given :class:`mbmf.config.Config` settings, stores each
trial as it finishes (``mbmf.results.ResultStore``: an interrupted study resumes), then
prints the final best cost per configuration (mean +- standard error), the paired
differences against ``--reference`` and the compute per trial. The numbers in
docs/method.md come from this script; each is quoted with its command line.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mbmf.config import Config, preset_settings
from mbmf.notebook import config_of
from mbmf.paper import PAPER
from mbmf.results import ResultStore
from mbmf.sweep import compute_seconds, run_sweep

_NO_MODEL = {"mf", "random"}


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def configs_for(task: str, labels, models, seeds, settings) -> list[Config]:
    """Every configuration of the study, grouped by label and model."""
    out = []
    for label in labels:
        for model in models:
            cfg = config_of(task, label, seed=seeds[0], **{**settings, "model": model})
            if cfg.method in _NO_MODEL and model != models[0]:
                continue
            if cfg.method in _NO_MODEL:
                cfg = cfg.replace(model="gp")
            out += [cfg.replace(seed=s) for s in seeds]
    return out


def name(cfg: Config) -> str:
    """``"MBMF (F=10) | oracle"`` (the model only where the method uses one)."""
    return cfg.label if not cfg.uses_model else f"{cfg.label} | {cfg.model}"


def report(results, reference: str | None) -> str:
    """Final best cost per configuration and paired differences against ``reference``."""
    rows = {}
    for r in results:
        rows.setdefault(name(r.config), {})[r.config.seed] = (r.final_cost, compute_seconds(r))
    lines = [f"{'configuration':34s} {'n':>3s} {'final best cost':>17s} {'s/trial':>8s}"]
    for key, by_seed in rows.items():
        cost = np.array([v[0] for v in by_seed.values()])
        secs = np.array([v[1] for v in by_seed.values()])
        se = cost.std(ddof=1) / np.sqrt(len(cost)) if len(cost) > 1 else float("nan")
        lines.append(f"{key:34s} {len(cost):3d} {cost.mean():8.2f} +- {se:5.2f} {secs.mean():8.1f}")
    if reference is not None and reference in rows:
        lines.append(f"\npaired differences against {reference} (mean +- SE over shared seeds)")
        ref = rows[reference]
        for key, by_seed in rows.items():
            if key == reference:
                continue
            seeds = sorted(set(ref) & set(by_seed))
            d = np.array([by_seed[s][0] - ref[s][0] for s in seeds])
            if len(d) > 1:
                se = d.std(ddof=1) / np.sqrt(len(d))
                lines.append(f"{key:34s} {d.mean():+8.2f} +- {se:5.2f}  (n={len(d)})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", required=True, choices=list(PAPER))
    p.add_argument("--labels", nargs="+", required=True, help='method labels, e.g. "MBMF (F=10)"')
    p.add_argument("--models", nargs="+", default=["gp"], help="dynamics models (Config.model)")
    p.add_argument("--seeds", type=int, nargs=2, default=(100, 130), metavar=("FIRST", "STOP"))
    p.add_argument("--preset", default="paper", help="settings preset (mbmf.config.PRESETS)")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="Config fields")
    p.add_argument("--iterations", type=int, default=None, help="default: the paper's")
    p.add_argument("--reference", default=None, help="configuration for paired differences")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--report-only", action="store_true", help="report what is stored")
    p.add_argument(
        "--version",
        default=None,
        help="result set (package version) to read; another version's is read, never computed",
    )
    a = p.parse_args(argv)
    if a.seeds[0] < 100:
        p.error("design studies use the design seeds (100 and above); 0-29 are for reporting")
    settings = preset_settings(a.preset, a.version)
    for item in a.set:
        field, _, value = item.partition("=")
        settings[field] = _value(value)
    settings["iterations"] = a.iterations or PAPER[a.task].iterations
    seeds = list(range(*a.seeds))
    configs = configs_for(a.task, a.labels, a.models, seeds, settings)
    store = ResultStore(version=a.version)
    t0 = time.perf_counter()
    if not a.report_only:
        run_sweep(configs, store, jobs=a.jobs, progress=False)
    results = [r for r in (store.load(c) for c in configs) if r is not None]
    settings_text = " ".join(f"{k}={v}" for k, v in settings.items())
    print(f"{a.task}, seeds {a.seeds[0]}-{a.seeds[1] - 1}, {settings_text}")
    print(report(results, a.reference))
    print(f"wall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
