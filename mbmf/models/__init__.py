"""Dynamics models ``f_L: (s_k, a_k) -> s_{k+1}`` (Algorithm 1, line 4; Remark 2).

Every model implements :class:`~mbmf.models.base.DynamicsModel`; the default is
:class:`~mbmf.models.gp.GPDynamics`, one GPy GP per state dimension. Importing the package
registers the simulator models of the model-bias study (:mod:`mbmf.models.simulator`:
``"oracle"``, ``"obstacle-blind"``, ``"box-mass-x2"``, ...).
"""

from mbmf.models.base import DynamicsModel, FitInfo
from mbmf.models.gp import GPDynamics
from mbmf.models.registry import make_model, model_names, register_model
from mbmf.models.simulator import (
    SimulatorDynamics,
    register_physics_factor,
    register_simulator_model,
)

__all__ = [
    "DynamicsModel",
    "FitInfo",
    "GPDynamics",
    "SimulatorDynamics",
    "make_model",
    "model_names",
    "register_model",
    "register_physics_factor",
    "register_simulator_model",
]
