"""mbmf: reference implementation of "MBMF: Model-Based Priors for Model-Free
Reinforcement Learning" (Bansal, Calandra, Chua, Levine, Tomlin, 2017).

Importing the package registers the paper's two tasks with Gymnasium
(``mbmf/PointMass-v0``, ``mbmf/ArmPush-v0``) and with :func:`mbmf.make_task`
(``"point-mass"``, ``"arm-push"``).
"""

from mbmf._gl import configure_gl as configure_gl

configure_gl()

from mbmf import envs as envs  # noqa: E402  (registers the tasks)
from mbmf.task import Task, make_task, rollout, task_names  # noqa: E402

__version__ = "0.3.1"

__all__ = ["Task", "make_task", "rollout", "task_names", "__version__"]
