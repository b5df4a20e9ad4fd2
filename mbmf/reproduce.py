"""Reproduce the paper: ``python -m mbmf.reproduce`` (what ``make reproduce`` runs).

It checks the installation and renders a frame of each task into ``figures/``
(``figures/<task>.png``); ``make reproduce`` then runs ``mbmf reproduce`` for the paper's
trials and notebooks.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import mbmf
from mbmf.paths import figures_dir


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
