"""The under-actuated three-DoF arm pushing a box of the paper (Section 6.1, Fig. 4).

:class:`ArmPushEnv` is the real system, registered with Gymnasium as ``mbmf/ArmPush-v0``;
:func:`arm_push_task` describes it to the learners (task name ``"arm-push"``): running cost,
linear-policy features and the box of policy parameters. The layout constants below mirror
``assets/arm_push.xml``; the tests check that they agree.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from mbmf.envs.base import MujocoTaskEnv
from mbmf.task import Task

__all__ = [
    "ARM_PUSH_ID",
    "ARM_PUSH_XML",
    "ARM_PUSH_TIMESTEP",
    "ARM_PUSH_FRAME_SKIP",
    "ARM_PUSH_DT",
    "ARM_PUSH_HORIZON",
    "ARM_PUSH_LINK_LENGTHS",
    "ARM_PUSH_START_ANGLES",
    "ARM_PUSH_BOX_START",
    "ARM_PUSH_BOX_HALF_SIZE",
    "ARM_PUSH_GOAL",
    "ARM_PUSH_MAX_TORQUE",
    "ARM_PUSH_GOAL_TOLERANCE",
    "DRIVEN_JOINTS",
    "PASSIVE_JOINT",
    "FEATURE_POS_SCALE",
    "THETA_BOUND",
    "REFERENCE_THETA",
    "ArmPushEnv",
    "arm_push_cost",
    "arm_push_features",
    "arm_push_task",
]

ARM_PUSH_ID = "mbmf/ArmPush-v0"
"""Gymnasium id (registered in :mod:`mbmf.envs`)."""
ARM_PUSH_XML = Path(__file__).resolve().parent / "assets" / "arm_push.xml"
"""The MuJoCo model, next to this module."""

ARM_PUSH_TIMESTEP = 0.005
"""MuJoCo integration step (s); ``<option timestep>`` in the XML."""
ARM_PUSH_FRAME_SKIP = 10
"""MuJoCo steps per control step."""
ARM_PUSH_DT = ARM_PUSH_TIMESTEP * ARM_PUSH_FRAME_SKIP
"""Control period (s): 0.05 s, i.e. 20 Hz."""
ARM_PUSH_HORIZON = 50
"""Control steps per episode ``T`` (2.5 s of simulated time)."""

ARM_PUSH_LINK_LENGTHS = np.array([1.2, 0.7, 0.5])
"""Lengths (m) of the upper arm, the forearm and the passive end link."""
ARM_PUSH_START_ANGLES = np.array([-0.6, 0.0, 0.0])
"""Start joint angles ``(q1, q2, q3)`` (rad): the arm stretched, swung 0.6 rad below +x."""
ARM_PUSH_BOX_START = np.array([1.5, 0.2])
"""Start position ``(x, y)`` of the box centre (m): the red box."""
ARM_PUSH_BOX_HALF_SIZE = 0.1
"""Half side (m) of the square box (0.2 m x 0.2 m, 0.1 m high, 0.5 kg)."""
ARM_PUSH_GOAL = np.array([1.5, 1.2])
"""Goal position ``(x, y)`` of the box centre (m): the green box, 1 m straight "up"."""
ARM_PUSH_MAX_TORQUE = np.array([8.0, 6.0])
"""Torque (N m) of the shoulder and elbow motors at ``|action| = 1`` (actuator ``gear``)."""
ARM_PUSH_GOAL_TOLERANCE = 0.1
"""A policy "pushes the box to the goal" if the final box distance is below this (m)."""

DRIVEN_JOINTS = ("shoulder", "elbow")
"""The two actuated hinges (actions 0 and 1)."""
PASSIVE_JOINT = "wrist"
"""The un-actuated hinge (damping 0.3 N m s/rad, spring 1 N m/rad)."""

FEATURE_POS_SCALE = 0.5
"""Scale (m) of the box-error features (the error is 2 scales at the start)."""
THETA_BOUND = 3.0
"""The policy box is ``[-THETA_BOUND, THETA_BOUND]^12``."""

# Found by `python -m mbmf.envs.search arm-push --budget 6000 --seed 0` (about 50 s):
# J = 18.4573 (zero policy: 50.0); the box ends 0.070 m from the goal, 0.07 m left of the
# line x = 1.5 (a budget of 12000 with seed 1 gives J = 18.4343, the same final offset).
REFERENCE_THETA = np.array(
    [
        2.2839173600517633,
        -2.7362840982179417,
        -1.9770859261469353,
        -2.0703639091061348,
        2.723642240109278,
        0.033531126415230456,
        -2.7790416114499106,
        -0.021732079201583772,
        -2.7763618670916554,
        -1.91708999247661,
        -1.9409298377329134,
        0.623207036855253,
    ]
)
"""A policy that pushes the box close to the goal; shape ``(12,)``."""


def arm_push_cost(states: np.ndarray) -> np.ndarray:
    """Running cost ``l(s)``: squared distance (m^2) of the box centre to the goal.

    Args:
        states: ``(..., 8)`` states ``(q1, q2, q3, dq1, dq2, dq3, box_x, box_y)``.

    Returns:
        ``(...)`` costs.
    """
    states = np.asarray(states, dtype=float)
    diff = states[..., 6:8] - ARM_PUSH_GOAL
    return np.sum(diff * diff, axis=-1)


def arm_push_features(states: np.ndarray) -> np.ndarray:
    """Policy features ``phi(s) = [(bx - gx)/0.5, (by - gy)/0.5, q1, q2, q3, 1]``, ``p = 6``.

    Args:
        states: ``(..., 8)`` states ``(q1, q2, q3, dq1, dq2, dq3, box_x, box_y)``.

    Returns:
        ``(..., 6)`` features.
    """
    states = np.asarray(states, dtype=float)
    err = (states[..., 6:8] - ARM_PUSH_GOAL) / FEATURE_POS_SCALE
    ones = np.ones(states.shape[:-1] + (1,))
    return np.concatenate([err, states[..., 0:3], ones], axis=-1)


class ArmPushEnv(MujocoTaskEnv):
    r"""An under-actuated planar 3-DoF arm that must push a box straight to a goal.

    ## Description
    The second task of Bansal et al. (2017), Section 6.1 and Fig. 4: "an under-actuated
    three DoF robotic arm (only two of the three joints can be controlled) is trying to push
    an object from one position to another". A planar arm on a table, seen from above: three
    hinges about the vertical axis, links lying in the table plane. The shoulder and the elbow
    have torque motors; the wrist is passive (viscous damping 0.3 N m s/rad and a weak
    centring spring 1 N m/rad, no actuator), so the end link swings with the motion of the
    arm and gives way when it pushes. The red box must be pushed 1 m straight "up" (+y in the
    top view) to the green goal. Pushing is contact-rich (the box is struck and pushed by any
    of the three links, it slides along them and turns), so the dynamics have contact and
    non-contact modes and are discontinuous; the box moves only while it is pushed.

    Layout (metres, radians; constants of :mod:`mbmf.envs.arm_push`):

    | Item               | Value                                   | Constant                  |
    |--------------------|-----------------------------------------|---------------------------|
    | shoulder (base)    | at (0, 0), fixed                        |                           |
    | link lengths       | 1.2, 0.7, 0.5 (capsules, radius 0.04)   | `ARM_PUSH_LINK_LENGTHS`   |
    | link masses        | 1.0, 0.6, 0.3 kg                        |                           |
    | joint damping      | 3.0, 2.0, 0.3 N m s/rad                 |                           |
    | joint limits       | shoulder free, elbow +-2.6, wrist +-2.0 |                           |
    | start angles       | (-0.6, 0, 0)                            | `ARM_PUSH_START_ANGLES`   |
    | box (red)          | 0.2 x 0.2 x 0.1, 0.5 kg, centre (1.5, 0.2) | `ARM_PUSH_BOX_START`   |
    | goal (green)       | (1.5, 1.2), drawn only                  | `ARM_PUSH_GOAL`           |

    At the start the arm is stretched and swung 0.6 rad below the +x axis, clear of the box
    (which sits above the forearm's line of sweep): a policy must first swing the arm up (a free
    swing of about 0.65 rad, 1 m at the box's radius), strike the box and then push it 1 m along
    a straight line. Most policies never touch the box (the cost landscape is flat at J = 50
    over about two thirds of theta ~ N(0, I)), and of those that do, two thirds leave it more
    than 0.2 m to the side of the line and only one in twenty ends within 0.15 m of the goal.
    The simplest good behaviour is a shoulder swing that is released as the box nears the goal:
    the damped elbow then lags and keeps the forearm roughly level, so the box travels nearly
    straight up (J about 21, box 0.2 m beyond the goal); stopping the box at the goal on the
    line needs the elbow torque and the timing of the release to be coordinated with the passive
    wrist, and the best linear policies found still end about 0.07 m to the side of the line x =
    1.5 (J about 18.5). The table is drawn only; its Coulomb friction on the box (mu = 0.5, i.e.
    2.5 N on the 0.5 kg box, 0.15 N m about its axis) is MuJoCo `frictionloss` on the box's
    planar joints (slide x, slide y, hinge z; per joint, so the friction bound is per axis
    rather than a disc), which stops the box within 0.2 s (four control steps) even from 1 m/s
    once it is no longer pushed; the box has no z degree of freedom, so it cannot hop or tip and
    gravity plays no role (set to zero). Arm-box contact has friction coefficient 0.5; the arm
    never collides with itself.

    ## Action Space
    `Box(-1, 1, (2,), float32)`: normalised joint torques.

    | Num | Action          | Min | Max | Name (in XML) | Joint    | Type (Unit)    |
    |-----|-----------------|-----|-----|---------------|----------|----------------|
    | 0   | shoulder torque | -1  | 1   | shoulder      | shoulder | torque (8 N m) |
    | 1   | elbow torque    | -1  | 1   | elbow         | elbow    | torque (6 N m) |

    The wrist has no actuator. Actions outside `[-1, 1]` are clipped to it (MuJoCo's
    `ctrlrange` would clip too). An action of the wrong shape, or one containing NaN or
    infinity, raises `ValueError`.

    ## Observation Space
    `Box(-inf, inf, (8,), float64)`, the state `s` the learner models, one GP per entry:

    | Num | Observation             | Min  | Max | Name (in XML) | Joint    | Type (Unit)       |
    |-----|-------------------------|------|-----|---------------|----------|-------------------|
    | 0   | shoulder angle q1       | -Inf | Inf | shoulder      | hinge    | angle (rad)       |
    | 1   | elbow angle q2          | -Inf | Inf | elbow         | hinge    | angle (rad)       |
    | 2   | wrist angle q3 (passive)| -Inf | Inf | wrist         | hinge    | angle (rad)       |
    | 3   | shoulder velocity       | -Inf | Inf | shoulder      | hinge    | ang. vel. (rad/s) |
    | 4   | elbow velocity          | -Inf | Inf | elbow         | hinge    | ang. vel. (rad/s) |
    | 5   | wrist velocity          | -Inf | Inf | wrist         | hinge    | ang. vel. (rad/s) |
    | 6   | box centre x            | -Inf | Inf | box_x         | slide    | position (m)      |
    | 7   | box centre y            | -Inf | Inf | box_y         | slide    | position (m)      |

    The box velocity and its orientation are *not* observed, to keep the number of GPs at 8
    (the paper calls its tasks under-observed): friction decelerates the box at about
    6 m/s^2, so once no longer pushed it stops within 0.2 s (four control steps) even from
    1 m/s, and while it is pushed its velocity follows from the arm's; its yaw matters only
    through contact. `info["box_yaw"]` reports the yaw.

    ## Rewards
    The running cost is the squared distance of the box centre to the goal,
    `l(s) = (box_x - 1.5)^2 + (box_y - 1.2)^2` (m^2), computed by :func:`arm_push_cost` on
    the state reached after the action; the reward is `-l(s)`, and `info` holds `"cost"` and
    `"distance"`. The paper's episode cost is `J = sum_{k=1}^{T} l(s_k)`. For scale: the zero
    policy (and every policy that misses the box) costs exactly 50; a policy that swings into
    the box and pushes it to the goal costs about 18.5 (most of it is the unavoidable time
    spent reaching and pushing); policies that shove the box away from the goal cost up to
    about 100. Of the initial policies theta ~ N(0, I), about two thirds miss the box
    (J = 50), 5 % reach J < 25 and one in several hundred J < 20. The paper's arm costs
    are 46 to 55.

    ## Starting State
    The arm at rest at the start angles, the box at rest at (1.5, 0.2) with zero yaw
    (keyframe `start` of the XML). With `reset_noise_scale > 0`, uniform noise in
    `[-reset_noise_scale, reset_noise_scale]` drawn from `self.np_random` (seeded by
    `reset(seed=...)`) is added to the three joint angles and the three joint velocities.

    ## Episode End
    ### Termination
    Never (`terminated` is always False): the task is to bring the box to the goal and leave
    it there.
    ### Truncation
    After `T = 50` control steps, by the `TimeLimit` wrapper that `gymnasium.make` adds
    (`max_episode_steps=ARM_PUSH_HORIZON`). A control step is 10 MuJoCo steps of 0.005 s,
    i.e. 0.05 s (20 Hz): fine enough for the contacts (soft-contact time constant 0.01 s,
    implicit-fast integration), coarse enough that 50 steps (2.5 s) let a full-torque swing
    reach the box, push it 1 m and stop, and short enough to keep the Monte-Carlo model
    rollouts of ``J_L`` cheap (their cost grows linearly with ``T``).

    ## Arguments
    `gymnasium.make("mbmf/ArmPush-v0", **kwargs)` accepts:

    | Parameter           | Type        | Default | Description                              |
    |---------------------|-------------|---------|------------------------------------------|
    | `render_mode`       | str or None | None    | `None` or `"rgb_array"` (see below)      |
    | `width`             | int         | 480     | frame width, at most 1024                |
    | `height`            | int         | 480     | frame height, at most 1024               |
    | `reset_noise_scale` | float       | 0.0     | half-width of the uniform arm-start noise |

    `"rgb_array"` renders off-screen from the fixed top-down camera `top`, which shows the
    arm's whole reach, the box and the goal (the frames of the paper's Fig. 4 filmstrips).
    A `width` or `height` larger than the model's off-screen buffer
    (`<visual><global offwidth offheight>`) raises `ValueError` at construction. The GL back
    end is chosen by ``MUJOCO_GL`` (see :mod:`mbmf._gl`: ``egl``, else ``osmesa``).
    """

    metadata = {  # noqa: RUF012
        "render_modes": ["rgb_array"],
        "render_fps": int(round(1.0 / ARM_PUSH_DT)),
    }

    xml_path = ARM_PUSH_XML
    timestep = ARM_PUSH_TIMESTEP
    frame_skip = ARM_PUSH_FRAME_SKIP
    env_id = ARM_PUSH_ID
    action_help = "(shoulder torque, elbow torque; the wrist is passive)"

    def __init__(
        self,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        reset_noise_scale: float = 0.0,
    ) -> None:
        super().__init__(render_mode, width, height, reset_noise_scale)
        self._key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, "start")
        self._box_qadr = int(self.model.jnt_qposadr[self.model.joint("box_x").id])
        self._box_yaw_qadr = int(self.model.jnt_qposadr[self.model.joint("box_yaw").id])

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(8,), dtype=np.float64)

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Put arm and box at rest in the start configuration (plus optional seeded noise).

        Returns:
            The observation, shape ``(8,)``, and an info dict.
        """
        super().reset(seed=seed)
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._key)
        if self.reset_noise_scale > 0:
            c = self.reset_noise_scale
            self.data.qpos[:3] += self.np_random.uniform(-c, c, size=3)
            self.data.qvel[:3] += self.np_random.uniform(-c, c, size=3)
        mujoco.mj_forward(self.model, self.data)
        obs = self._get_obs()
        return obs, self._info(obs)

    # ------------------------------------------------------------- helpers
    def _get_obs(self) -> np.ndarray:
        q, v = self.data.qpos, self.data.qvel
        box = q[self._box_qadr : self._box_qadr + 2] + ARM_PUSH_BOX_START
        return np.concatenate([q[:3], v[:3], box]).astype(np.float64)

    def _info(self, obs: np.ndarray) -> dict[str, Any]:
        cost = float(arm_push_cost(obs))
        return {
            "cost": cost,
            "distance": float(np.sqrt(cost)),
            "box_yaw": float(self.data.qpos[self._box_yaw_qadr]),
        }


def _make_env(**kwargs: Any) -> gym.Env:
    """``gymnasium.make("mbmf/ArmPush-v0", **kwargs)`` (with the ``TimeLimit`` wrapper)."""
    return gym.make(ARM_PUSH_ID, **kwargs)


def arm_push_task() -> Task:
    """The arm-push task for the learners (name ``"arm-push"``).

    Linear policy ``a = clip(W phi(s), -1, 1)``, ``W`` of shape ``(2, 6)``,
    ``theta = vec(W)`` (row-major, 12 parameters) in the box ``[-3, 3]^12``.
    """
    d = 2 * 6
    return Task(
        name="arm-push",
        make_env=_make_env,
        horizon=ARM_PUSH_HORIZON,
        start_state=np.concatenate([ARM_PUSH_START_ANGLES, np.zeros(3), ARM_PUSH_BOX_START]),
        running_cost=arm_push_cost,
        features=arm_push_features,
        action_low=-np.ones(2),
        action_high=np.ones(2),
        theta_low=-THETA_BOUND * np.ones(d),
        theta_high=THETA_BOUND * np.ones(d),
        description=(
            "Features phi(s) = [(bx - gx)/0.5, (by - gy)/0.5, q1, q2, q3, 1] (box error to "
            "the goal in units of 0.5 m, joint angles in radians, a bias; all of order one "
            "over the task, so theta ~ N(0, I) gives torques of order one: about two thirds "
            "of the draws swing the arm away or miss the box, the rest strike it in many "
            "ways). "
            "The box-error columns make the torques depend on how far the box still is from "
            "the goal: a negative shoulder gain on by - gy swings the arm up while the box is "
            "below the goal and releases it as the box arrives, so the push stops at the "
            "goal; the gain on bx - gx steers the push back towards the line x = 1.5. The "
            "angle columns with the bias form joint-space spring controllers (target "
            "configurations) whose coupling makes the elbow counter-rotate as the shoulder "
            "swings, keeping the pushing link roughly level so the box travels straight up; "
            "the passive wrist angle tells the policy how hard the end link is bent by the "
            "box. So the 12 parameters can express a swing-strike-push-stop controller "
            "(REFERENCE_THETA, found on the simulator and inside the box [-3, 3]^12)."
        ),
    )
