"""The 2-D point mass among obstacles of the paper (Section 6.1, Fig. 2).

:class:`PointMassEnv` is the real system, registered with Gymnasium as
``mbmf/PointMass-v0``; :func:`point_mass_task` describes it to the learners (task name
``"point-mass"``): running cost, linear-policy features and the box of policy parameters.
The layout constants below mirror ``assets/point_mass.xml``; the tests check that they agree.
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
    "POINT_MASS_ID",
    "POINT_MASS_XML",
    "POINT_MASS_TIMESTEP",
    "POINT_MASS_FRAME_SKIP",
    "POINT_MASS_DT",
    "POINT_MASS_HORIZON",
    "POINT_MASS_START",
    "POINT_MASS_GOAL",
    "POINT_MASS_RADIUS",
    "POINT_MASS_ARENA_HALF_WIDTH",
    "POINT_MASS_OBSTACLES",
    "POINT_MASS_MAX_FORCE",
    "POINT_MASS_DAMPING",
    "POINT_MASS_MAX_SPEED_BOUND",
    "POINT_MASS_GOAL_TOLERANCE",
    "FEATURE_POS_SCALE",
    "FEATURE_VEL_SCALE",
    "N_FEATURES",
    "THETA_BOUND",
    "REFERENCE_THETA",
    "PointMassEnv",
    "point_mass_cost",
    "point_mass_features",
    "point_mass_task",
]

POINT_MASS_ID = "mbmf/PointMass-v0"
"""Gymnasium id (registered in :mod:`mbmf.envs`)."""
POINT_MASS_XML = Path(__file__).resolve().parent / "assets" / "point_mass.xml"
"""The MuJoCo model, next to this module."""

POINT_MASS_TIMESTEP = 0.005
"""MuJoCo integration step (s); ``<option timestep>`` in the XML."""
POINT_MASS_FRAME_SKIP = 10
"""MuJoCo steps per control step."""
POINT_MASS_DT = POINT_MASS_TIMESTEP * POINT_MASS_FRAME_SKIP
"""Control period (s): 0.05 s, i.e. 20 Hz."""
POINT_MASS_HORIZON = 50
"""Control steps per episode ``T`` (2.5 s of simulated time)."""

POINT_MASS_START = np.array([-0.65, 0.0])
"""Fixed start position ``(x, y)`` of the mass (m): the red circle."""
POINT_MASS_GOAL = np.array([0.65, 0.0])
"""Goal position ``(x, y)`` (m): the green circle."""
POINT_MASS_RADIUS = 0.05
"""Radius of the spherical mass (m)."""
POINT_MASS_ARENA_HALF_WIDTH = 1.0
"""Walls bound the arena ``[-1, 1] x [-1, 1]`` (m) (inner faces)."""
POINT_MASS_OBSTACLES = np.array(
    [
        [-0.42, 0.00, 0.12],  # right in front of the start, on the straight line to the goal
        [0.10, 0.30, 0.14],  # upper half of the middle of the arena
        [0.15, -0.32, 0.12],  # lower half of the middle of the arena
    ]
)
"""Grey cylinders, one row ``(x, y, radius)`` each (m)."""
POINT_MASS_MAX_FORCE = 3.0
"""Force (N) per axis at ``|action| = 1`` (actuator ``gear``)."""
POINT_MASS_DAMPING = 2.0
"""Viscous damping (N s / m) of both slide joints; the mass is 1 kg."""
POINT_MASS_MAX_SPEED_BOUND = 10.0
"""Velocity bound (m/s) of the observation space: the terminal speed at full force is
1.5 m/s, so this leaves room for contact rebounds and start noise."""
POINT_MASS_GOAL_TOLERANCE = 0.1
"""A policy "reaches the goal" if its final distance to the goal is below this (m)."""

FEATURE_POS_SCALE = 0.5
"""Scale (m) of the goal-error features: the error at the start is 2.6 feature units."""
FEATURE_VEL_SCALE = 0.5
"""Scale (m/s) of the velocity features: top speed 1.5 m/s is 3 feature units."""
N_FEATURES = 4
"""``p``: features ``[gx - x, gy - y, vx, vy]`` (scaled)."""
THETA_BOUND = 3.0
"""The policy box is ``[-THETA_BOUND, THETA_BOUND]^8``."""

# Found by `python -m mbmf.envs.search point-mass --budget 6000 --seed 0` (about 20 s):
# J = 21.30257806726631, final distance to the goal 0.035 m; it passes 0.4 mm from obstacle 0
# and 2 mm from obstacle 2. Three of its entries sit at the box bound: a still faster
# controller may exist outside [-3, 3]^8 (a search in [-6, 6]^10 with a bias feature found
# J = 22.0, so the box costs little).
REFERENCE_THETA = np.array(
    [
        0.25464188227948065,
        2.989932955897392,
        1.3310166306376456,
        -2.9958460342349187,
        -2.276128512305257,
        2.630614633725481,
        1.6462020243506883,
        -2.0370135278433192,
    ]
)
"""A policy that goes round the obstacles and reaches the goal; shape ``(8,)``."""

for _const in (POINT_MASS_START, POINT_MASS_GOAL, POINT_MASS_OBSTACLES, REFERENCE_THETA):
    _const.setflags(write=False)
del _const


def point_mass_cost(states: np.ndarray) -> np.ndarray:
    """Running cost ``l(s)``: squared distance (m^2) of the mass to the goal.

    Args:
        states: ``(..., 4)`` states ``(x, y, vx, vy)``.

    Returns:
        ``(...)`` costs.
    """
    states = np.asarray(states, dtype=float)
    diff = states[..., :2] - POINT_MASS_GOAL
    return np.sum(diff * diff, axis=-1)


def point_mass_features(states: np.ndarray) -> np.ndarray:
    """Policy features ``phi(s) = [(gx - x) / 0.5, (gy - y) / 0.5, vx / 0.5, vy / 0.5]``.

    No constant feature: with ``a = W phi(s)`` every stable controller comes to rest exactly
    at the goal (a bias would shift its equilibrium away from it).

    Args:
        states: ``(..., 4)`` states ``(x, y, vx, vy)``.

    Returns:
        ``(..., 4)`` features.
    """
    states = np.asarray(states, dtype=float)
    err = (POINT_MASS_GOAL - states[..., :2]) / FEATURE_POS_SCALE
    vel = states[..., 2:4] / FEATURE_VEL_SCALE
    return np.concatenate([err, vel], axis=-1)


class PointMassEnv(MujocoTaskEnv):
    r"""A force-controlled 2-D point mass that must go round grey cylinders to reach a goal.

    ## Description
    The first task of Bansal et al. (2017), Section 6.1 and Fig. 2: a point mass moves on
    a plane in the presence of obstacles and has to get from the start (red circle) to the
    goal (green circle). The learner observes position and velocity only and knows nothing
    about the obstacles, so to it the dynamics are smooth (damped double integrator) except
    where contact with a cylinder stops the mass: they are discontinuous, which is the point
    of the task.

    The mass is a sphere of radius 0.05 m and 1 kg on two slide joints (x and y; no z
    degree of freedom, so gravity plays no role and is set to zero). Both joints have viscous
    damping 2 N s/m (time constant 0.5 s), so the mass does not glide forever: at full force
    it reaches a terminal speed of 1.5 m/s, i.e. it can cross the arena in about 1.5 s of the
    2.5 s episode. The floor is only drawn (no contact, hence no floor friction). The
    cylinders and the four walls are static geoms that collide with the sphere (soft
    contacts with friction coefficient 1, so a mass pushed into a cylinder at less than about
    45 degrees from its centre stays stuck there rather than sliding round it).

    Layout (metres; constants of :mod:`mbmf.envs.point_mass`):

    | Item                | Centre (x, y)  | Radius | Constant                    |
    |---------------------|----------------|--------|-----------------------------|
    | start (red, site)   | (-0.65, 0)     | 0.06   | `POINT_MASS_START`          |
    | goal (green, site)  | (0.65, 0)      | 0.06   | `POINT_MASS_GOAL`           |
    | obstacle 0 (grey)   | (-0.42, 0)     | 0.12   | `POINT_MASS_OBSTACLES[0]`   |
    | obstacle 1 (grey)   | (0.10, 0.30)   | 0.14   | `POINT_MASS_OBSTACLES[1]`   |
    | obstacle 2 (grey)   | (0.15, -0.32)  | 0.12   | `POINT_MASS_OBSTACLES[2]`   |
    | walls               | inner faces at x, y = +-1 |  | `POINT_MASS_ARENA_HALF_WIDTH` |

    Obstacle 0 sits right next to the start, on the straight line to the goal, with only
    0.06 m between its surface and the mass: a "go straight to the goal" controller drives
    the mass into it head-on and stays there (cost 77.2, against 84.5 for doing nothing;
    friction holds it even if it arrives up to about 45 degrees off-centre). The controller
    must first move sideways, round obstacle 0, then either pass between obstacles 1 and 2
    (the centre of the mass has the band -0.15 < y < 0.11 there) or swing wide round one of
    them; a swing of the wrong size runs into obstacle 1 or 2. The best route found
    (`REFERENCE_THETA`, cost 21.3) passes just below obstacle 0 and just above obstacle 2;
    swinging over obstacle 1 costs about 28. The layout is asymmetric (obstacle 1 is larger
    and nearer the centre line than obstacle 2), so the two sides are not equally good, as in
    the paper's Fig. 2. The start and goal circles are MuJoCo sites (drawn, never in
    contact). The arena (2 m x 2 m, walls) is large enough that the walls play no role for
    sensible policies but keep wild ones in view of the camera.

    ## Action Space
    `Box(-1, 1, (2,), float32)`: normalised forces. Each unit is `gear = 3` N.

    | Num | Action            | Control Min | Control Max | Name (in XML) | Joint   | Type (Unit) |
    |-----|-------------------|-------------|-------------|---------------|---------|-------------|
    | 0   | force along x     | -1          | 1           | force_x       | slide_x | Force (3 N) |
    | 1   | force along y     | -1          | 1           | force_y       | slide_y | Force (3 N) |

    Actions outside `[-1, 1]` are clipped to it (MuJoCo's `ctrlrange` would clip too). An
    action of the wrong shape, or one containing NaN or infinity, raises `ValueError`.

    ## Observation Space
    `Box([-1, -1, -10, -10], [1, 1, 10, 10], (4,), float64)`, the state `s` the learner
    models (nothing about the obstacles):

    | Num | Observation        | Min  | Max | Name (in XML) | Joint   | Type (Unit)  |
    |-----|--------------------|------|-----|---------------|---------|--------------|
    | 0   | x of the mass      | -1   | 1   | slide_x       | slide   | position (m) |
    | 1   | y of the mass      | -1   | 1   | slide_y       | slide   | position (m) |
    | 2   | velocity along x   | -10  | 10  | slide_x       | slide   | velocity (m/s) |
    | 3   | velocity along y   | -10  | 10  | slide_y       | slide   | velocity (m/s) |

    The walls keep the centre of the mass within `[-0.95, 0.95]`; the terminal speed at full
    force is 1.5 m/s, so the velocity bound of 10 m/s (`POINT_MASS_MAX_SPEED_BOUND`) leaves
    ample room for contact rebounds.

    ## Rewards
    The running cost is the squared distance of the mass to the goal,
    `l(s) = (x - 0.65)^2 + y^2` (m^2), computed by :func:`point_mass_cost` on the state
    reached after the action; the reward is `-l(s)`, and `info` holds `"cost"` and
    `"distance"`. The paper's episode cost is `J = sum_{k=1}^{T} l(s_k)`. For scale: the zero
    policy costs 84.5, the straight controller stuck at obstacle 0 77.2, and the reference
    controller that goes round and settles at the goal 21.3 (most of it is the unavoidable
    time spent travelling); the best of 1000 random policies `theta ~ N(0, I)` costs about 28
    and the median about 106.

    ## Policy class (task `"point-mass"`)
    The learners use `a = clip(W phi(s), -1, 1)` with `phi(s) = [gx - x, gy - y, vx, vy] / 0.5`
    and `theta = vec(W)` (row-major, 8 parameters) in the box `[-3, 3]^8`; see
    :func:`point_mass_task`. Off-diagonal gains make the rotational field that takes the mass
    round obstacle 0; with no constant feature every stable controller rests at the goal.

    ## Starting State
    The mass starts at rest at `(-0.65, 0)`. With `reset_noise_scale > 0`, uniform noise in
    `[-reset_noise_scale, reset_noise_scale]` drawn from `self.np_random` (seeded by
    `reset(seed=...)`) is added to each of the four state entries.

    ## Episode End
    ### Termination
    Never (`terminated` is always False): the task is to reach the goal and stay there.
    ### Truncation
    After `T = 50` control steps, by the `TimeLimit` wrapper that `gymnasium.make` adds
    (`max_episode_steps=POINT_MASS_HORIZON`). A control step is 10 MuJoCo steps of
    0.005 s, i.e. 0.05 s (20 Hz): fine enough for the contacts (soft-contact time constant
    0.02 s), coarse enough that 50 steps (2.5 s) take the mass round the obstacles and let
    it settle, and short enough to keep the Monte-Carlo model rollouts of ``J_L`` cheap
    (their cost grows linearly with ``T``).

    ## Arguments
    `gymnasium.make("mbmf/PointMass-v0", **kwargs)` accepts:

    | Parameter           | Type        | Default | Description                          |
    |---------------------|-------------|---------|--------------------------------------|
    | `render_mode`       | str or None | None    | `None` or `"rgb_array"` (off-screen) |
    | `width`             | int         | 480     | frame width, at most 1024            |
    | `height`            | int         | 480     | frame height, at most 1024           |
    | `reset_noise_scale` | float       | 0.0     | half-width of the start-state noise  |

    Frames come from the fixed top-down camera `top`, which shows the whole arena (walls,
    obstacles, start and goal); +x is to the right and +y up in the image.
    A `width` or `height` larger than the model's off-screen buffer
    (`<visual><global offwidth offheight>`) raises `ValueError` at construction. The GL back
    end is chosen by ``MUJOCO_GL`` (see :mod:`mbmf._gl`: ``egl``, else ``osmesa``).
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": int(round(1.0 / POINT_MASS_DT)),
    }

    xml_path = POINT_MASS_XML
    timestep = POINT_MASS_TIMESTEP
    frame_skip = POINT_MASS_FRAME_SKIP
    env_id = POINT_MASS_ID
    action_help = "(force x, force y)"

    def __init__(
        self,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        reset_noise_scale: float = 0.0,
    ) -> None:
        super().__init__(render_mode, width, height, reset_noise_scale)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        high = np.array([POINT_MASS_ARENA_HALF_WIDTH] * 2 + [POINT_MASS_MAX_SPEED_BOUND] * 2)
        self.observation_space = spaces.Box(-high, high, dtype=np.float64)
        self._init_qpos = POINT_MASS_START.copy()
        self._init_qvel = np.zeros(2)

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Put the mass at rest at the start (plus optional seeded noise).

        Returns:
            The observation ``(x, y, vx, vy)``, shape ``(4,)``, and an info dict.
        """
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        qpos, qvel = self._init_qpos.copy(), self._init_qvel.copy()
        if self.reset_noise_scale > 0:
            c = self.reset_noise_scale
            qpos = qpos + self.np_random.uniform(-c, c, size=2)
            qvel = qvel + self.np_random.uniform(-c, c, size=2)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)
        obs = self._get_obs()
        return obs, self._info(obs)

    # ------------------------------------------------------------- helpers
    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel]).astype(np.float64)

    @staticmethod
    def _info(obs: np.ndarray) -> dict[str, Any]:
        cost = float(point_mass_cost(obs))
        return {"cost": cost, "distance": float(np.sqrt(cost))}


def _make_env(**kwargs: Any) -> gym.Env:
    """``gymnasium.make("mbmf/PointMass-v0", **kwargs)`` (with the ``TimeLimit`` wrapper)."""
    return gym.make(POINT_MASS_ID, **kwargs)


def point_mass_task() -> Task:
    """The point-mass task for the learners (name ``"point-mass"``).

    Linear policy ``a = clip(W phi(s), -1, 1)``, ``W`` of shape ``(2, 4)``,
    ``theta = vec(W)`` (row-major, 8 parameters) in the box ``[-3, 3]^8``.
    ``make_env(**kwargs)`` is ``gymnasium.make("mbmf/PointMass-v0", **kwargs)``.
    """
    d = 2 * N_FEATURES
    return Task(
        name="point-mass",
        make_env=_make_env,
        horizon=POINT_MASS_HORIZON,
        start_state=np.concatenate([POINT_MASS_START, np.zeros(2)]),
        running_cost=point_mass_cost,
        features=point_mass_features,
        action_low=-np.ones(2),
        action_high=np.ones(2),
        theta_low=-THETA_BOUND * np.ones(d),
        theta_high=THETA_BOUND * np.ones(d),
        description=(
            "Linear state feedback a = clip(W phi(s), -1, 1) on phi(s) = [gx - x, gy - y, vx, "
            "vy] / 0.5 (goal error in units of 0.5 m, velocity in units of 0.5 m/s: the start "
            "error is 2.6 units and the top speed 3 units, so theta ~ N(0, I) gives actions of "
            "order one and a variety of behaviours, from creeping to saturated swings). The "
            "diagonal gains form a PD controller towards the goal (positive position gains, "
            "negative velocity gains); on its own it drives straight into the cylinder next to "
            "the start and stays there. The off-diagonal position gains add a rotational field: "
            "while the goal error is large it pushes the mass sideways, so it curves round that "
            "cylinder, and it vanishes at the goal; the velocity gains shape the arc (cross "
            "terms turn it) and damp the arrival. There is no constant feature, so every "
            "stable controller comes to rest at the goal itself. These 8 parameters express a "
            "controller that swings round the first cylinder, passes between the other two and "
            "settles at the goal (REFERENCE_THETA, found by `python -m mbmf.envs.search "
            "point-mass`, inside the box [-3, 3]^8, which also holds almost all theta ~ N(0, I))."
        ),
    )
