"""Whole trials of a released version's own code beside this code's, at the same time.

    python scripts/release_trials.py --seed 100 --json docs/release_trials_0.2.0.json
    python scripts/release_trials.py --seed 100 --candidate gp_kernels=native

``mbmf.bench --trials`` and ``scripts/paper_seed_compute.py`` compare *settings* with this
version's code on both sides (0.2.0's settings re-run under it bit for bit). The speed-ups
of the 0.3 line that change no bits (the stacked predictor, docs/performance.md) then speed
up both sides and do not show in the ratio. This compares what the versions themselves
compute: MB and MBMF (F=1), both tasks, the paper's iterations, one design seed,

* in one process, the released code (``git archive`` of its commit, :data:`RELEASES`, into a
  scratch folder; nothing of it is kept) at that version's defaults;
* in another process at the same time, this code at the released version's settings, at this
  version's defaults, and at ``--candidate`` settings if given, trial by trial,

one BLAS thread each, so the two processes take the machine's two cores. Each trial's CPU
time and its parts (refits, policy search, surface fits) are printed and written to
``--json``; the released code's trials are checked against this code's at the released
settings (the same numerics: bit-identical final costs).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

RELEASES = {"0.2.0": "9c69023"}
"""Released versions and the commit whose code computed their paper set (0.2.0: the commit
that stored its last seed)."""

TRIALS = (("point-mass", "mb"), ("point-mass", "mbmf"), ("arm-push", "mb"), ("arm-push", "mbmf"))
PARTS = {"refits": "t_model", "search": "t_acquisition", "surface": "t_surface"}


def worker(root: str, sides: list[dict], seed: int, out: str) -> None:
    """Run every trial of :data:`TRIALS` under each side's settings with the package at
    ``root``, writing the results to ``out`` (JSON) after each trial."""
    sys.path.insert(0, root)
    from threadpoolctl import threadpool_limits

    import mbmf
    from mbmf.config import Config
    from mbmf.loop import run_trial

    iterations = {"point-mass": 25, "arm-push": 20}  # the paper's (Section 6)
    rows = []
    assert Path(mbmf.__file__).resolve().is_relative_to(Path(root).resolve()), mbmf.__file__
    with threadpool_limits(limits=1, user_api="blas"):
        for task, method in TRIALS:
            for side in sides:
                settings = {"iterations": iterations[task], **side["settings"]}
                cfg = Config(task=task, method=method, F=1, seed=seed, **settings)
                t0 = time.process_time()
                res = run_trial(cfg)
                cpu = time.process_time() - t0
                parts = {
                    k: float(sum(getattr(r, f) for r in res.records)) for k, f in PARTS.items()
                }
                rows.append(
                    {
                        "side": side["name"],
                        "trial": f"{task} {cfg.label}",
                        "version": mbmf.__version__,
                        "total": cpu,
                        **parts,
                        "final_cost": float(res.final_cost),
                    }
                )
                print(f"{side['name']}: {rows[-1]['trial']} {cpu:.0f} s", flush=True)
                Path(out).write_text(json.dumps(rows, indent=2))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--release", default="0.2.0", choices=sorted(RELEASES))
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--candidate", nargs="+", metavar="FIELD=VALUE", help="more settings, this code")
    p.add_argument("--json", type=Path, help="write the rows and the table's inputs here")
    p.add_argument("--worker", nargs=3, metavar=("ROOT", "SIDES", "OUT"), help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        root, sides, out = a.worker
        worker(root, json.loads(sides), a.seed, out)
        return
    if a.seed < 100:
        p.error("design seeds only (100-129): the paper seeds 0-29 are for reporting")

    import mbmf
    from mbmf.bench import parse_settings
    from mbmf.config import preset_settings

    released = preset_settings("paper", a.release)
    here = [
        {"name": f"this code, {a.release}'s settings", "settings": released},
        {"name": f"this code, {mbmf.__version__}'s defaults", "settings": {}},
    ]
    if a.candidate:
        here.append(
            {"name": "this code, " + " ".join(a.candidate), "settings": parse_settings(a.candidate)}
        )
    old_side = [{"name": f"{a.release}'s code", "settings": {}}]
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "release"
        tree.mkdir()
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", RELEASES[a.release], "mbmf"],
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
        outs = [Path(tmp) / "old.json", Path(tmp) / "here.json"]
        procs = [
            subprocess.Popen(
                [
                    sys.executable,
                    __file__,
                    "--seed",
                    str(a.seed),
                    "--worker",
                    str(root),
                    json.dumps(sides),
                    str(out),
                ]
            )
            for root, sides, out in ((tree, old_side, outs[0]), (ROOT, here, outs[1]))
        ]
        if any(proc.wait() != 0 for proc in procs):
            sys.exit("a worker failed")
        rows = json.loads(outs[0].read_text()) + json.loads(outs[1].read_text())
    print(table(rows, [s["name"] for s in old_side + here]))
    print(same_costs(rows, old_side[0]["name"], here[0]["name"]))
    if a.json:
        a.json.write_text(
            json.dumps({"seed": a.seed, "release": a.release, "rows": rows}, indent=2) + "\n"
        )
        print(f"wrote {a.json}")


def same_costs(rows: list[dict], released: str, here: str) -> str:
    """How many trials of the released code end at this code's final cost at the released
    settings, bit for bit (the same numerics: all of them)."""
    by = {(r["trial"], r["side"]): r["final_cost"] for r in rows}
    trials = list(dict.fromkeys(r["trial"] for r in rows))
    same = sum(by[(t, released)] == by[(t, here)] for t in trials)
    return f"{released} and {here}: {same} of {len(trials)} final costs bit-identical"


def table(rows: list[dict], sides: list[str]) -> str:
    """Per trial, each side's CPU seconds (refits / search), the ratio to the released
    code's, and the final cost."""
    by = {(r["trial"], r["side"]): r for r in rows}
    trials = list(dict.fromkeys(r["trial"] for r in rows))
    lines = [
        "| trial | " + " | ".join(sides) + " |",
        "|---|" + "---|" * len(sides),
    ]
    for t in trials:
        base = by[(t, sides[0])]["total"]
        cells = []
        for s in sides:
            r = by[(t, s)]
            ratio = "" if s == sides[0] else f", {base / r['total']:.2f}x"
            parts = f"{r['refits']:.0f} / {r['search']:.0f}{ratio}"
            cells.append(f"{r['total']:.0f} s ({parts}); {r['final_cost']:.2f}")
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    total = {s: sum(by[(t, s)]["total"] for t in trials) for s in sides}
    lines.append(
        "| all four | "
        + " | ".join(
            f"{total[s]:.0f} s" + ("" if s == sides[0] else f", {total[sides[0]] / total[s]:.2f}x")
            for s in sides
        )
        + " |"
    )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
