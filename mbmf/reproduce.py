"""Reproduce the paper: the notebooks' runner of ``mbmf reproduce``, and the task frames.

* :func:`run_notebooks`: execute every notebook of ``notebooks/`` with papermill
  (:func:`run_notebook`: in its folder, on a results folder, with the parameters
  :func:`notebook_parameters` gives it), writing each back without what differs between runs
  (:func:`strip_run_metadata`); ``mbmf reproduce`` (:mod:`mbmf.cli`) runs it after the paper
  set is computed.
* ``python -m mbmf.reproduce`` (what ``make reproduce`` runs first): it checks the
  installation and renders a frame of each task into ``figures/``
  (``figures/task_<task>.png``, :func:`render_task_frames`); ``make reproduce`` then runs
  ``mbmf reproduce`` for the paper's trials and notebooks.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import mbmf
from mbmf import paper, paths
from mbmf.paths import display_path, figures_dir
from mbmf.results import ResultStore

__all__ = [
    "RUN_ONLY",
    "notebook_parameters",
    "render_task_frames",
    "restore_parameters",
    "run_notebook",
    "run_notebooks",
    "set_parameters",
    "strip_run_metadata",
]


def run_notebooks(
    store: ResultStore,
    *,
    preset: str = "paper",
    jobs: int = 1,
    trials: int | None = None,
    out: str | Path | None = None,
    progress: bool = True,
) -> list[str]:
    """Execute every notebook of ``notebooks/`` (:func:`mbmf.paths.notebooks_dir`) on the
    result set of ``store`` at ``preset``; return the names of those that failed (each is
    reported on stderr as it fails, and the others still run).

    Args:
        store: the results folder and the result set (its version) the notebooks show.
        preset: another preset than ``"paper"`` runs only the notebooks that take a preset
            (the rest, the comparison of presets, belongs to the paper's settings).
        jobs: the notebooks' ``jobs`` (the trials a notebook still has to compute run on
            that many processes; written back as committed, :data:`RUN_ONLY`).
        trials: the notebooks' number of trials (after the paper sweep: the paper's 30);
            ``None``: each notebook's own.
        out: where the executed notebooks go; default: in place for the paper preset of
            the set the notebooks show (:data:`mbmf.paper.SHOWN_VERSION`), else
            ``reproduce-[<version>-][<preset>]/``.
        progress: papermill's progress bar.
    """
    folder = paths.notebooks_dir()
    notebooks = sorted(folder.glob("*.ipynb")) if folder.is_dir() else []
    if not notebooks:
        print(f"no notebooks in {display_path(folder)} yet; nothing more to run")
        return []
    if preset != "paper":
        notebooks = _taking_a_preset(notebooks, preset)
    wanted = {"jobs": jobs} if trials is None else {"trials": trials, "jobs": jobs}
    wanted["preset"] = preset
    wanted["version"] = store.version
    shown = store.version == paper.SHOWN_VERSION
    if out is None and not (shown and preset == "paper"):
        out = "reproduce-" + "-".join(
            ([] if shown else [store.version]) + ([] if preset == "paper" else [preset])
        )
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    failed = []
    for path in notebooks:
        dest = path if out is None else Path(out) / path.name
        these = notebook_parameters(path.stem, wanted)
        try:
            run_notebook(path, these, store.root, progress=progress, dest=dest)
        except Exception as err:  # noqa: BLE001  (report every failing notebook)
            print(f"mbmf: error: {path.name} failed: {type(err).__name__}: {err}", file=sys.stderr)
            failed.append(path.name)
    return failed


def _taking_a_preset(notebooks: list[Path], preset: str) -> list[Path]:
    """The notebooks with a ``preset`` parameter (the others are named on stdout)."""
    import papermill

    def takes_preset(nb: Path) -> bool:
        try:
            return "preset" in papermill.inspect_notebook(str(nb))
        except Exception:  # noqa: BLE001  (unreadable: run it, so that it is reported)
            return True

    kept = [nb for nb in notebooks if takes_preset(nb)]
    skipped = sorted(nb.name for nb in notebooks if nb not in kept)
    if skipped:
        print(f"not run at the {preset} preset (no preset parameter): {', '.join(skipped)}")
    return kept


def notebook_parameters(stem: str, wanted: dict) -> dict:
    """The parameters ``mbmf reproduce`` gives notebook ``stem``: ``wanted``, except that a
    study of ours with its own settings in :data:`mbmf.paper.FIGURES` (one that names its
    number of trials, e.g. ``bias``: 0.3.0's paper preset on 20 design seeds) keeps its own
    trials, preset and result set, whatever those of the paper set; and a notebook that
    shows another result set than :data:`mbmf.paper.SHOWN_VERSION` (``presets``: 0.1.0's,
    which holds its fast preset) keeps it when the shown set is reproduced."""
    these = dict(wanted)
    study = paper.FIGURES.get(stem, {})
    if "trials" in study:
        for name in ("trials", "preset", "version"):
            if name in these and name in study:
                these[name] = study[name]
    own = study.get("version", paper.SHOWN_VERSION)
    if these.get("version") == paper.SHOWN_VERSION and own != paper.SHOWN_VERSION:
        these["version"] = own
    return these


def run_notebook(
    path: Path, wanted: dict, results: Path, progress: bool, dest: Path | None = None
) -> None:
    """Execute a notebook with papermill in its folder and replace it (or write ``dest``)
    when it succeeds.

    The parameters in ``wanted`` that the notebook declares are set in its ``parameters``
    cell (so the notebook keeps its cells, and reads as run); its kernel reads and writes
    the results folder ``results`` (``MBMF_RESULTS``). The executed copy is written next to
    it and moved over it only on success (a failed run leaves the notebook as it was),
    without papermill's metadata (timestamps, machine paths), and with the notebook's own
    values of :data:`RUN_ONLY` (``jobs``: how fast, not what it shows), so that
    ``mbmf reproduce --jobs 2`` leaves a committed notebook unmodified.
    """
    import nbformat
    import papermill

    declared = papermill.inspect_notebook(str(path))
    parameters = {k: v for k, v in wanted.items() if k in declared}
    shown = "".join(f" {k}={v}" for k, v in parameters.items())
    print(f"running {display_path(path)}{shown}", flush=True)
    tmp = path.with_name(f".{path.stem}.running.ipynb")
    original = nbformat.read(path, as_version=4)
    nb = nbformat.read(path, as_version=4)
    set_parameters(nb, parameters)
    nbformat.write(nb, tmp)
    previous = os.environ.get("MBMF_RESULTS")
    os.environ["MBMF_RESULTS"] = str(Path(results).resolve())  # inherited by the kernel
    try:
        papermill.execute_notebook(
            str(tmp), str(tmp), cwd=str(path.parent), progress_bar=progress, **_kernel_options()
        )
        nb = nbformat.read(tmp, as_version=4)
        strip_run_metadata(nb)
        restore_parameters(nb, original, RUN_ONLY)
        nbformat.write(nb, tmp)
        if dest is None or Path(dest).resolve() == path.resolve():
            os.replace(tmp, path)
        else:
            shutil.move(tmp, dest)  # --out may be on another file system
    finally:
        if previous is None:
            os.environ.pop("MBMF_RESULTS", None)
        else:
            os.environ["MBMF_RESULTS"] = previous
        tmp.unlink(missing_ok=True)


RUN_ONLY = ("jobs",)
"""Notebook parameters that change how a notebook runs, not what it shows (the trials are
the same however many processes compute them): ``mbmf reproduce`` sets them for the run and
writes the executed notebook back with the notebook's own values."""


def _kernel_options() -> dict:
    """papermill options that encrypt the connection to the kernel (CurveZMQ, where pyzmq
    and jupyter_client support it): over plain TCP ipykernel warns at every start. The
    kernel runs on this machine either way; without that support nothing changes."""
    import zmq
    from jupyter_client.manager import KernelManager
    from traitlets.config import Config

    if not zmq.has("curve") or not KernelManager.class_traits().get("transport_encryption"):
        return {}
    return {"config": Config({"KernelManager": {"transport_encryption": "auto"}})}


def _parameter_lines(nb) -> list[tuple[str | None, str]]:
    """``(name, line)`` of each line of the notebook's cell tagged ``parameters`` (``name``
    is what a ``name = ...`` line sets, else ``None``); ``[]`` without such a cell."""
    for cell in nb.cells:
        if "parameters" in cell.metadata.get("tags", []):
            out = []
            for line in cell.source.splitlines():
                m = re.match(r"^(\w+)\s*=", line)
                out.append((m.group(1) if m else None, line))
            return out
    return []


def _set_parameter_lines(nb, lines: dict[str, str]) -> None:
    """Replace the ``name = ...`` lines of the ``parameters`` cell by ``lines[name]``."""
    for cell in nb.cells:
        if "parameters" in cell.metadata.get("tags", []):
            cell.source = "\n".join(
                lines.get(name, line) if name else line for name, line in _parameter_lines(nb)
            )
            return


def set_parameters(nb, values: dict) -> None:
    """Set ``name = value`` lines of the notebook's cell tagged ``parameters``."""
    _set_parameter_lines(nb, {name: f"{name} = {value!r}" for name, value in values.items()})


def restore_parameters(nb, original, names: Sequence[str]) -> None:
    """Give the ``parameters`` cell of ``nb`` the lines of ``original``'s that set ``names``."""
    _set_parameter_lines(nb, {n: line for n, line in _parameter_lines(original) if n in names})


def strip_run_metadata(nb) -> None:
    """Remove what makes an executed notebook differ between runs and machines but is not
    output: papermill's metadata (paths, timestamps, durations) and cell execution times;
    and join consecutive pieces of one output stream (where the kernel's buffer happened to
    be flushed depends on timing, not on what was printed)."""
    nb.metadata.pop("papermill", None)
    for cell in nb.cells:
        cell.metadata.pop("papermill", None)
        cell.metadata.pop("execution", None)
        outputs = cell.get("outputs")
        if not outputs:
            continue
        joined = []
        for out in outputs:
            prev = joined[-1] if joined else None
            if (
                prev is not None
                and out.get("output_type") == prev.get("output_type") == "stream"
                and out.get("name") == prev.get("name")
            ):
                prev["text"] = "".join(prev["text"]) + "".join(out["text"])
            else:
                joined.append(out)
        cell["outputs"] = joined


def render_task_frames(width: int = 480, height: int = 480) -> list[str]:
    """Render the start frame of every registered task to ``figures/task_<name>.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for name in mbmf.task_names():
        task = mbmf.make_task(name)
        env = task.make_env(render_mode="rgb_array", width=width, height=height)
        env.reset(seed=0)
        frame = np.asarray(env.render())
        env.close()
        path = figures_dir() / f"task_{name.replace('-', '_')}.png"
        plt.imsave(path, frame)
        written.append(str(path.relative_to(figures_dir().parent)))
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mbmf.reproduce", description=__doc__)
    parser.parse_args(argv)
    print(f"mbmf {mbmf.__version__}; MuJoCo GL back end: {mbmf.configure_gl()}")
    for path in render_task_frames():
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
