"""One source of truth for where things live.

Everything is found from the repository root (the parent of the ``mbmf`` package), never
from the current directory. ``MBMF_RESULTS`` overrides the results folder (e.g. a shared
disk on a cluster); ``MBMF_FIGURES`` the figures folder.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "ROOT",
    "PACKAGE",
    "ASSETS",
    "display_path",
    "notebooks_dir",
    "figures_dir",
    "results_dir",
]

PACKAGE = Path(__file__).resolve().parent
"""The ``mbmf`` package folder."""
ROOT = PACKAGE.parent
"""The repository root (holds ``notebooks/``, ``figures/``, ``results/``)."""
ASSETS = PACKAGE / "envs" / "assets"
"""MuJoCo XML models shipped with the package."""


def notebooks_dir() -> Path:
    """The folder of the paper's notebooks."""
    return ROOT / "notebooks"


def figures_dir() -> Path:
    """Where figures are written (created on demand)."""
    path = _from_environment("MBMF_FIGURES", ROOT / "figures")
    path.mkdir(parents=True, exist_ok=True)
    return path


def results_dir(create: bool = True) -> Path:
    """Where trial results are stored (created on demand, unless ``create`` is false: then
    a missing folder is returned as it is, e.g. for ``mbmf status``, which only reads).

    Raises:
        ValueError: ``MBMF_RESULTS`` is set but empty.
        NotADirectoryError: the path exists and is not a folder.
    """
    path = _from_environment("MBMF_RESULTS", ROOT / "results")
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(20, "Not a directory", str(path))
    if create:
        path.mkdir(parents=True, exist_ok=True)
    return path


def _from_environment(name: str, default: Path) -> Path:
    """The folder named by the environment variable ``name``, else ``default``. Set but
    empty is an error: it would be the current folder, which is never used."""
    value = os.environ.get(name)
    if value is None:
        return default
    if not value.strip():
        raise ValueError(f"{name} is set but empty; unset it (default {default}) or name a folder")
    return Path(value)


def display_path(path: Path) -> str:
    """A path relative to the current folder when below it (no absolute machine paths)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
