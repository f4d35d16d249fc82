"""ROS 2 message types and their fixed-layout packing (ros.py, msg/), and the Parquet frame
schema of releases with its version (frames.py). The log format that uses the message types
is ftcollect.logfile."""

from ftcollect.schemas.ros import FixedLayout, typestore

__all__ = ["FixedLayout", "typestore"]
