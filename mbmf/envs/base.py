"""What the two MuJoCo tasks share: loading the model, validating actions, stepping with a
frame skip, and off-screen rendering from a fixed camera."""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

__all__ = ["MujocoTaskEnv"]


class MujocoTaskEnv(gym.Env):
    """Base of :class:`~mbmf.envs.point_mass.PointMassEnv` and
    :class:`~mbmf.envs.arm_push.ArmPushEnv`.

    Subclasses set the class attributes and implement ``_get_obs`` and ``_info`` (whose
    ``"cost"`` entry is the running cost; the reward is its negative).
    """

    xml_path: ClassVar[Path]
    """The MuJoCo model."""
    timestep: ClassVar[float]
    """Integration step the XML must declare (s)."""
    frame_skip: ClassVar[int]
    """MuJoCo steps per control step."""
    env_id: ClassVar[str]
    """Gymnasium id (for messages)."""
    action_help: ClassVar[str]
    """What the two action entries are (for messages)."""
    camera: ClassVar[str] = "top"
    """Name of the fixed camera used for rendering."""

    def __init__(
        self,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        reset_noise_scale: float = 0.0,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if not np.isfinite(reset_noise_scale) or reset_noise_scale < 0:
            raise ValueError(f"reset_noise_scale must be >= 0, got {reset_noise_scale}")
        self.model = mujoco.MjModel.from_xml_path(str(self.xml_path))
        self.data = mujoco.MjData(self.model)
        if abs(self.model.opt.timestep - self.timestep) > 1e-12:
            raise RuntimeError(f"{self.xml_path.name} timestep disagrees with {self.timestep}")
        width, height = int(width), int(height)
        if width < 1 or height < 1:
            raise ValueError(f"render width and height must be positive, got {width}x{height}")
        offw, offh = self.model.vis.global_.offwidth, self.model.vis.global_.offheight
        if width > offw or height > offh:
            raise ValueError(
                f"render size {width}x{height} exceeds the model's off-screen buffer "
                f"{offw}x{offh} (<visual><global offwidth offheight> in {self.xml_path.name}); "
                f"use width <= {offw} and height <= {offh}"
            )
        self.render_mode = render_mode
        self.width, self.height = width, height
        self.reset_noise_scale = float(reset_noise_scale)
        self.dt = self.timestep * self.frame_skip
        self._renderer: mujoco.Renderer | None = None

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply the (clipped) normalised action for one control step.

        Args:
            action: shape ``(2,)``, finite; clipped to ``[-1, 1]``.

        Returns:
            ``(obs, reward = -l(obs), terminated = False, truncated = False, info)``.

        Raises:
            ValueError: if the action has the wrong shape or is not finite.
        """
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"action must be a numeric array of shape (2,), got {action!r}"
            ) from exc
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) {self.action_help}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        self.data.ctrl[:] = np.clip(a, -1.0, 1.0)
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        obs = self._get_obs()
        info = self._info(obs)
        return obs, -info["cost"], False, False, info

    def render(self) -> np.ndarray | None:
        """Render from the fixed top-down camera.

        Returns:
            ``(height, width, 3)`` uint8 frame if ``render_mode == "rgb_array"``, else None.
        """
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' "
                f'to gymnasium.make("{self.env_id}", ...)'
            )
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
        self._renderer.update_scene(self.data, camera=self.camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        """Release the renderer (safe to call more than once)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _get_obs(self) -> np.ndarray:
        raise NotImplementedError

    def _info(self, obs: np.ndarray) -> dict[str, Any]:
        raise NotImplementedError
