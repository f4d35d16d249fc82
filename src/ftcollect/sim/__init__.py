"""The MuJoCo backend: SimRobot, its motor-current and F/T sensor models, simulated hands."""

from ftcollect.sim.current_model import MotorCurrentModel
from ftcollect.sim.ft_sensor import FTSensorModel
from ftcollect.sim.hands import GuidingHand, Hand, HandWrench, ManualContactGenerator
from ftcollect.sim.sim_robot import SimRobot, SimTruth

__all__ = ["FTSensorModel", "GuidingHand", "Hand", "HandWrench", "ManualContactGenerator",
           "MotorCurrentModel", "SimRobot", "SimTruth"]
