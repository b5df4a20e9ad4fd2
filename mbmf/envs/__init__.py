"""The paper's two MuJoCo tasks (Section 6.1) behind the Gymnasium API.

* ``mbmf/PointMass-v0`` (:class:`mbmf.envs.point_mass.PointMassEnv`), task ``"point-mass"``
* ``mbmf/ArmPush-v0`` (:class:`mbmf.envs.arm_push.ArmPushEnv`), task ``"arm-push"``
"""

from __future__ import annotations

import gymnasium as gym

from mbmf.task import Task, register_task

POINT_MASS_ID = "mbmf/PointMass-v0"
ARM_PUSH_ID = "mbmf/ArmPush-v0"


def _point_mass_task() -> Task:
    from mbmf.envs.point_mass import point_mass_task

    return point_mass_task()


def _arm_push_task() -> Task:
    from mbmf.envs.arm_push import arm_push_task

    return arm_push_task()


def _register() -> None:
    from mbmf.envs.arm_push import ARM_PUSH_HORIZON
    from mbmf.envs.point_mass import POINT_MASS_HORIZON

    if POINT_MASS_ID not in gym.registry:
        gym.register(
            id=POINT_MASS_ID,
            entry_point="mbmf.envs.point_mass:PointMassEnv",
            max_episode_steps=POINT_MASS_HORIZON,
        )
    if ARM_PUSH_ID not in gym.registry:
        gym.register(
            id=ARM_PUSH_ID,
            entry_point="mbmf.envs.arm_push:ArmPushEnv",
            max_episode_steps=ARM_PUSH_HORIZON,
        )
    register_task("point-mass", _point_mass_task)
    register_task("arm-push", _arm_push_task)


_register()
