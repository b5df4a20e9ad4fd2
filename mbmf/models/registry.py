"""Named dynamics models (Remark 2: the approach is agnostic to the model of ``f_L``).

``Config.model`` names one of these; :func:`make_model` builds it for a trial. ``"gp"`` is
the learned GP model of the paper; others (e.g. the simulator models of the model-bias
study) are registered by :func:`register_model`. A model's name is part of a trial's store
key (it is a :class:`~mbmf.config.Config` field), so trials with different models never
collide.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mbmf.config import Config
    from mbmf.models.base import DynamicsModel

__all__ = ["is_deterministic", "make_model", "model_names", "register_model"]

_FACTORIES: dict[str, Callable[[Config], DynamicsModel]] = {}
_DETERMINISTIC: set[str] = set()
_TASKS: dict[str, tuple[str, ...]] = {}


def register_model(
    name: str,
    factory: Callable[[Config], DynamicsModel],
    *,
    deterministic: bool = False,
    tasks: tuple[str, ...] | None = None,
) -> None:
    """Register ``factory(config) -> DynamicsModel`` under ``name`` (replacing any).

    ``deterministic``: the model's predictions have no variance, so every Monte-Carlo
    particle of ``J_L`` is the same and ``Config.n_particles`` does not matter (it is stored
    at its default, so trials that differ only in it share a store key). ``tasks``: the
    tasks it models (``None``: any); :class:`~mbmf.config.Config` refuses it on another."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a model name must be a non-empty string, got {name!r}")
    _FACTORIES[name] = factory
    _DETERMINISTIC.discard(name)
    _TASKS.pop(name, None)
    if deterministic:
        _DETERMINISTIC.add(name)
    if tasks is not None:
        _TASKS[name] = tuple(tasks)


def model_tasks(name: str) -> tuple[str, ...] | None:
    """The tasks model ``name`` was registered for (``None``: any task)."""
    _ensure_builtin()
    return _TASKS.get(name)


def is_deterministic(name: str) -> bool:
    """Whether model ``name`` was registered as deterministic."""
    return name in _DETERMINISTIC


def model_names() -> tuple[str, ...]:
    """The registered model names, ``"gp"`` first."""
    _ensure_builtin()
    return tuple(_FACTORIES)


def make_model(config: Config) -> DynamicsModel:
    """The dynamics model ``config.model`` for a trial of ``config``."""
    _ensure_builtin()
    try:
        factory = _FACTORIES[config.model]
    except KeyError:
        raise ValueError(
            f"unknown model {config.model!r}; registered: {', '.join(_FACTORIES)}"
        ) from None
    return factory(config)


def _gp(config: Config) -> DynamicsModel:
    from mbmf.models.gp import GPDynamics

    return GPDynamics.from_config(config)


def _ensure_builtin() -> None:
    if "gp" not in _FACTORIES:
        others = dict(_FACTORIES)
        _FACTORIES.clear()
        _FACTORIES["gp"] = _gp
        _FACTORIES.update(others)
