"""Simulator dynamics models: MuJoCo models of the task used as ``f_L`` (Remark 2).

Remark 2 of the paper: MBMF is agnostic to the model of the dynamics. These models are the
controlled end of that range, for a model-bias study: the true simulator (``"oracle"``, zero
model bias) and simulators with a known, dialable error. None of them learns anything:
``fit`` is a no-op. Registered names (``Config.model`` values):

* ``"oracle"``: the true simulator of the trial's task (point mass or arm).
* ``"obstacle-blind"`` (point mass): the same arena without the three cylinders (their
  ``contype``/``conaffinity`` zeroed): exact free-space physics that knows nothing of the
  obstacles, the bias of a model that never saw a contact.
* ``"box-mass-x0.5"``, ``"box-mass-x2"`` (arm): the box's mass and inertia times the
  factor, and the table's Coulomb friction with them (``frictionloss`` of the box joints,
  so the friction coefficient is unchanged: the same table, a lighter or heavier box).
* ``"box-friction-x0.5"``, ``"box-friction-x2"`` (arm): the table's friction on the box
  (``frictionloss`` of its three planar joints) times the factor.

:func:`register_physics_factor` registers other factors (also ``"wrist-stiffness"``, the
passive joint's spring); :func:`register_simulator_model` any edit of the MuJoCo model.

On the arm the learner's state (angles, velocities, box position) is not the simulator's
state (the box velocity and yaw are missing), so a one-step ``predict`` from an observed
state is not defined there. ``J_L`` under a simulator model is therefore a full-state rollout
of the policy from the task's start, as the real system runs it (:meth:`rollout_costs`,
which :class:`~mbmf.model_cost.ModelCost` uses when a model has it); with the oracle it is
the true cost ``J(theta)`` to round-off.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from mbmf.models.base import FitInfo
from mbmf.models.registry import register_model
from mbmf.types import Transitions

__all__ = [
    "PHYSICS_FACTORS",
    "SimulatorDynamics",
    "register_physics_factor",
    "register_simulator_model",
]

_POOL = 64
"""MjData kept per model: rows simulated together (the policy is evaluated for all at once)."""


@dataclass(frozen=True)
class _Layout:
    """How a task's observed state sits in its simulator's ``(qpos, qvel)``."""

    xml: str
    frame_skip: int
    qpos0: np.ndarray | None  # None: the model's keyframe "start", as the env resets
    index: np.ndarray  # observed state = concat(qpos, qvel)[index] + offset
    offset: np.ndarray | float


def _layout(task_name: str) -> _Layout:
    from mbmf.envs import arm_push as ap
    from mbmf.envs import point_mass as pm

    if task_name == "point-mass":
        start = np.asarray(pm.POINT_MASS_START, float)
        return _Layout(str(pm.POINT_MASS_XML), pm.POINT_MASS_FRAME_SKIP, start, np.arange(4), 0.0)
    if task_name == "arm-push":
        offset = np.concatenate([np.zeros(6), ap.ARM_PUSH_BOX_START])
        index = np.array([0, 1, 2, 6, 7, 8, 3, 4])  # angles, angular velocities, box x, y
        return _Layout(str(ap.ARM_PUSH_XML), ap.ARM_PUSH_FRAME_SKIP, None, index, offset)
    raise ValueError(f"no simulator for task {task_name!r}; known: point-mass, arm-push")


class SimulatorDynamics:
    """A MuJoCo simulator of a task as the dynamics model ``f_L`` (Remark 2).

    Args:
        task_name: ``"point-mass"`` or ``"arm-push"``.
        edit: changes the model before it is compiled (``edit(spec: mujoco.MjSpec)``);
            ``None`` is the true simulator, loaded from the task's XML as the real system is.
        noise_std: standard deviation of Gaussian noise added to the observed state after
            every control step, scalar or ``(n,)``; 0 (default) is deterministic.
        name: the model's name (for messages).
    """

    def __init__(
        self,
        task_name: str,
        *,
        edit: Callable[[mujoco.MjSpec], None] | None = None,
        noise_std: float | Sequence[float] = 0.0,
        name: str = "simulator",
    ) -> None:
        self.task_name, self.name = task_name, name
        self._lay = lay = _layout(task_name)
        if edit is None:
            self.mj_model = mujoco.MjModel.from_xml_path(lay.xml)
        else:
            spec = mujoco.MjSpec.from_file(lay.xml)
            edit(spec)
            self.mj_model = spec.compile()
        m = self.mj_model
        self.state_dim = lay.index.size
        std = np.broadcast_to(np.asarray(noise_std, float), (self.state_dim,)).copy()
        if np.any(~np.isfinite(std) | (std < 0)):
            raise ValueError(f"noise_std must be finite and >= 0, got {noise_std!r}")
        self.noise_std = std
        self.full_state = set(lay.index.tolist()) == set(range(m.nq + m.nv))
        self._key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "start")
        self._data: list[mujoco.MjData] = []

    # ------------------------------------------------------------ DynamicsModel
    learns = False
    """The model does not change with the data: the loop keeps its ``J_L`` (and cache)
    across refits."""

    def fit(self, data: Transitions, rng: np.random.Generator) -> FitInfo:
        """Nothing to learn: returns ``FitInfo(len(data), nan)``."""
        return FitInfo(n_points=len(data), log_likelihood=float("nan"))

    def predict(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control step from ``states (B, n)`` under ``actions (B, m)``.

        Defined where the observed state is the full simulator state (the point mass); the
        solver starts cold at every row, so it agrees with a rollout to solver tolerance.
        Actions pass the float32 cast of :func:`mbmf.task.rollout`.

        Returns:
            ``(mean, var)``, each ``(B, n)``; ``var = noise_std**2``.
        """
        if not self.full_state:
            raise NotImplementedError(
                f"{self.name}: the {self.task_name} state the learner sees is not the "
                "simulator's full state; use rollout_costs (full-state rollouts)"
            )
        states, actions = np.atleast_2d(states), np.atleast_2d(actions)
        out = np.empty_like(states, dtype=float)
        d = self._pool(1)[0]
        for b in range(states.shape[0]):
            mujoco.mj_resetData(self.mj_model, d)
            self._write(d, states[b])
            d.ctrl[:] = np.clip(actions[b].astype(np.float32), -1.0, 1.0)
            mujoco.mj_step(self.mj_model, d, nstep=self._lay.frame_skip)
            out[b] = self._read(d)
        return out, np.broadcast_to(self.noise_std**2, out.shape).copy()

    # ------------------------------------------------------------ full rollouts
    def rollout_costs(
        self, task, thetas: np.ndarray, noise: np.ndarray, *, return_states: bool = False
    ):
        """Particle costs of the policies ``thetas`` run in the simulator from the start.

        Every row runs exactly as :func:`mbmf.task.rollout` runs the real system (reset,
        ``a = clip(W phi(s))`` cast to float32, ``frame_skip`` MuJoCo steps per action),
        with ``noise_std * noise[k, p]`` added to particle ``p``'s observed state after step
        ``k``. With zero noise the particles are identical: one row per policy, broadcast.

        Args:
            task: the :class:`~mbmf.task.Task` (policy, running cost, horizon).
            thetas: ``(B, d)`` policy parameters.
            noise: ``(T, P, n)`` common random numbers.
            return_states: also return the visited states.

        Returns:
            ``costs (B, P)`` (``J`` of every particle), and with ``return_states`` the states
            ``(B, P, T + 1, n)`` too.
        """
        if task.name != self.task_name:
            raise ValueError(f"{self.name} simulates {self.task_name!r}, not task {task.name!r}")
        thetas = np.atleast_2d(np.asarray(thetas, float))
        T, P, n = noise.shape
        B, noisy = thetas.shape[0], bool(np.any(self.noise_std > 0))
        R = B * P if noisy else B
        rows_theta = np.repeat(thetas, P, axis=0) if noisy else thetas
        costs = np.empty((R, T))
        states = np.empty((R, T + 1, n)) if return_states else None
        for lo in range(0, R, _POOL):
            hi = min(R, lo + _POOL)
            part = np.arange(lo, hi) % P  # each row's particle (if noisy)
            c, s = self._simulate(task, rows_theta[lo:hi], noise[:, part] if noisy else None)
            costs[lo:hi] = c
            if return_states:
                states[lo:hi] = s
        total = costs.sum(axis=1)  # summed as rollout sums its per-step costs
        if noisy:
            out = total.reshape(B, P)
        else:
            out = np.broadcast_to(total[:, None], (B, P)).copy()
        if not return_states:
            return out
        shape = (B, P, T + 1, n)
        states = states.reshape(shape) if noisy else np.broadcast_to(states[:, None], shape)
        return out, np.array(states)

    # --------------------------------------------------------------- internals
    def _simulate(self, task, thetas, eps):
        """``R <= _POOL`` rows, one MjData each: ``(costs (R, T), states (R, T + 1, n))``."""
        m, lay = self.mj_model, self._lay
        R, T, nq, skip = thetas.shape[0], task.horizon, m.nq, lay.frame_skip
        pool = self._pool(R)
        X = np.empty((R, nq + m.nv))  # the simulator's (qpos, qvel) of every row
        S = np.empty((R, T + 1, self.state_dim))
        for r, d in enumerate(pool):
            if lay.qpos0 is None:
                mujoco.mj_resetDataKeyframe(m, d, self._key)
            else:
                mujoco.mj_resetData(m, d)
                d.qpos[:] = lay.qpos0
            mujoco.mj_forward(m, d)
            X[r, :nq], X[r, nq:] = d.qpos, d.qvel
        S[:, 0] = X[:, lay.index] + lay.offset
        for k in range(T):
            # As rollout passes the action (float32) and the env applies it (float64, clipped).
            A = task.policy(thetas, S[:, k]).astype(np.float32).astype(np.float64)
            A = np.clip(A, -1.0, 1.0)
            for r, d in enumerate(pool):
                d.ctrl[:] = A[r]
                mujoco.mj_step(m, d, nstep=skip)
                X[r, :nq], X[r, nq:] = d.qpos, d.qvel
            S[:, k + 1] = X[:, lay.index] + lay.offset
            if eps is not None:
                S[:, k + 1] += self.noise_std * eps[k]
                for r, d in enumerate(pool):
                    self._write(d, S[r, k + 1])
        return np.asarray(task.running_cost(S[:, 1:]), float), S

    def _pool(self, R: int) -> list[mujoco.MjData]:
        while len(self._data) < R:
            self._data.append(mujoco.MjData(self.mj_model))
        return self._data[:R]

    def _read(self, d: mujoco.MjData) -> np.ndarray:
        return np.concatenate([d.qpos, d.qvel])[self._lay.index] + self._lay.offset

    def _write(self, d: mujoco.MjData, s: np.ndarray) -> None:
        x = np.concatenate([d.qpos, d.qvel])
        x[self._lay.index] = s - self._lay.offset
        d.qpos[:], d.qvel[:] = x[: self.mj_model.nq], x[self.mj_model.nq :]


# ----------------------------------------------------------------------- registry
def register_simulator_model(
    name: str,
    tasks: Sequence[str],
    *,
    edit: Callable[[mujoco.MjSpec], None] | None = None,
    noise_std: float = 0.0,
) -> None:
    """Register ``name`` as a :class:`SimulatorDynamics` for the tasks ``tasks``; building it
    for another task raises :class:`~mbmf.config.ConfigError` naming the model and the task."""
    tasks = tuple(tasks)

    def factory(config) -> SimulatorDynamics:
        if config.task not in tasks:
            from mbmf.config import ConfigError

            raise ConfigError(
                f"model {name!r} is a simulator of task {' or '.join(tasks)}; "
                f"it cannot be used on task {config.task!r}"
            )
        return SimulatorDynamics(config.task, edit=edit, noise_std=noise_std, name=name)

    register_model(name, factory, deterministic=not np.any(np.asarray(noise_std) > 0), tasks=tasks)


def _remove_obstacles(spec: mujoco.MjSpec) -> None:
    for i in range(3):
        geom = spec.geom(f"obstacle_{i}")
        geom.contype = geom.conaffinity = 0


def _box_mass(f: float) -> Callable[[mujoco.MjSpec], None]:
    def edit(spec: mujoco.MjSpec) -> None:
        spec.geom("box").mass *= f  # inertia is inferred from the geom: scales with it
        for j in ("box_x", "box_y", "box_yaw"):
            spec.joint(j).frictionloss *= f  # the same table: Coulomb friction ~ weight

    return edit


def _box_friction(f: float) -> Callable[[mujoco.MjSpec], None]:
    def edit(spec: mujoco.MjSpec) -> None:
        for j in ("box_x", "box_y", "box_yaw"):
            spec.joint(j).frictionloss *= f

    return edit


def _wrist_stiffness(f: float) -> Callable[[mujoco.MjSpec], None]:
    def edit(spec: mujoco.MjSpec) -> None:
        joint = spec.joint("wrist")
        joint.stiffness = np.asarray(joint.stiffness, float) * f

    return edit


PHYSICS_FACTORS: dict[str, tuple[str, Callable[[float], Callable[[mujoco.MjSpec], None]]]] = {
    "box-mass": ("arm-push", _box_mass),
    "box-friction": ("arm-push", _box_friction),
    "wrist-stiffness": ("arm-push", _wrist_stiffness),
}
"""Physical parameters :func:`register_physics_factor` can scale: name -> (task, edit)."""


def register_physics_factor(parameter: str, factor: float) -> str:
    """Register the simulator with ``parameter`` (a key of :data:`PHYSICS_FACTORS`) scaled by
    ``factor > 0`` under the name ``f"{parameter}-x{factor:g}"`` (e.g. ``"box-mass-x2"``);
    returns the name. Register in a module the workers import to use it in parallel sweeps."""
    if parameter not in PHYSICS_FACTORS:
        raise ValueError(
            f"parameter must be one of {', '.join(PHYSICS_FACTORS)}; got {parameter!r}"
        )
    if not (np.isfinite(factor) and factor > 0):
        raise ValueError(f"factor must be finite and > 0, got {factor!r}")
    task, make_edit = PHYSICS_FACTORS[parameter]
    name = f"{parameter}-x{factor:g}"
    register_simulator_model(name, (task,), edit=make_edit(float(factor)))
    return name


register_simulator_model("oracle", ("point-mass", "arm-push"))
register_simulator_model("obstacle-blind", ("point-mass",), edit=_remove_obstacles)
for _parameter in ("box-mass", "box-friction"):
    for _factor in (0.5, 2.0):
        register_physics_factor(_parameter, _factor)
