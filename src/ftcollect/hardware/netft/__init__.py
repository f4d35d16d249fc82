"""ATI Net F/T over UDP (RDT streaming): the wire format, a client and an emulator."""

from ftcollect.hardware.netft.client import NetFTSensor
from ftcollect.hardware.netft.emulator import NetFTEmulator
from ftcollect.hardware.netft.protocol import Calibration, RdtCommand, RdtRecord

__all__ = ["Calibration", "NetFTEmulator", "NetFTSensor", "RdtCommand", "RdtRecord"]
