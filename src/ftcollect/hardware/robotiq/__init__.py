"""Robotiq FT 300 over USB serial (Modbus RTU start, 100 Hz data stream): the bytes, a
client and a pseudo-terminal emulator."""

from ftcollect.hardware.robotiq.client import RobotiqFT300
from ftcollect.hardware.robotiq.emulator import FT300Emulator

__all__ = ["FT300Emulator", "RobotiqFT300"]
