"""Dynamics models ``f_L: (s_k, a_k) -> s_{k+1}`` (Algorithm 1, line 4; Remark 2).

Every model implements :class:`~mbmf.models.base.DynamicsModel`; the default is
:class:`~mbmf.models.gp.GPDynamics`, one GPy GP per state dimension.
"""

from mbmf.models.base import DynamicsModel, FitInfo
from mbmf.models.gp import GPDynamics
from mbmf.models.registry import make_model, model_names, register_model

__all__ = [
    "DynamicsModel",
    "FitInfo",
    "GPDynamics",
    "make_model",
    "model_names",
    "register_model",
]
