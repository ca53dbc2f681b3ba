"""Models: task models (vector trajectories) and robot models from URDF."""

from ..exceptions import JointTypeNotSupported
from .model import Model, TaskModel
from .robot import RobotModel

__all__ = ["Model", "TaskModel", "RobotModel", "JointTypeNotSupported"]
