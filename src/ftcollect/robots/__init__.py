"""Robot descriptions as data, their parameters, scene composition and RobotModel."""

from ftcollect.robots.model import RobotModel
from ftcollect.robots.tool import GRAVITY, ToolInfo
from ftcollect.robots.params import DriveParams, FTSensorParams, RobotParams
from ftcollect.robots.scene import Hole, Plate, SceneConfig, Table

__all__ = ["GRAVITY", "DriveParams", "FTSensorParams", "Hole", "Plate", "RobotModel", "RobotParams",
           "SceneConfig", "Table", "ToolInfo"]
