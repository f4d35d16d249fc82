"""The Parquet frame schema of releases, and its version.

One row per frame at the output rate. Angles rad, velocities rad/s, accelerations rad/s^2,
currents A, forces N, torques Nm; wrenches in the F/T sensor frame. The current columns
i1..i6 hold the robot's joint effort: motor currents (A), or joint torques (Nm) where the
release's manifest says so for the config (its "effort": datasets/release.py). The F/T columns are
the reading with the tool's weight removed (and the bias, when the converter removed it);
true_* is the simulator's ground truth, null for real robots. q_cmd1..q_cmd6 are the joint
position setpoints sent to the robot in the period that led to the frame (rad; the log's
/joint_command), null where the source has none (another robot's bag).

Versions: 1.1.0 added q_cmd1..q_cmd6 (a 1.0.0 release is read as before, without them:
SCHEMAS holds each version's schema).
"""

from __future__ import annotations

import pyarrow as pa

FRAME_FORMAT_VERSION = "1.1.0"
DOF = 6
AXES = ("fx", "fy", "fz", "tx", "ty", "tz")

Q = tuple(f"q{j}" for j in range(1, DOF + 1))
QD = tuple(f"qd{j}" for j in range(1, DOF + 1))
QDD = tuple(f"qdd{j}" for j in range(1, DOF + 1))
CURRENT = tuple(f"i{j}" for j in range(1, DOF + 1))
WRENCH = AXES
TRUE_WRENCH = tuple(f"true_{a}" for a in AXES)
Q_CMD = tuple(f"q_cmd{j}" for j in range(1, DOF + 1))
FLOAT_COLUMNS = Q + QD + QDD + CURRENT + WRENCH + TRUE_WRENCH + Q_CMD
NULLABLE = TRUE_WRENCH + Q_CMD             # columns a source may lack (all null in its rows)



def _schema(version: str, floats: tuple[str, ...]) -> pa.Schema:
    return pa.schema(
        [pa.field("episode", pa.string(), nullable=False),
         pa.field("frame", pa.int32(), nullable=False),
         pa.field("time", pa.float64(), nullable=False),       # s since the episode's first frame
         pa.field("recipe", pa.string(), nullable=False),
         pa.field("ik_class", pa.int16(), nullable=False)]
        + [pa.field(c, pa.float64(), nullable=c in NULLABLE) for c in floats],
        metadata={"ftcollect_frame_format": version},
    )


SCHEMA = _schema(FRAME_FORMAT_VERSION, FLOAT_COLUMNS)
# every version this ftcollect reads, with the schema of its files
SCHEMAS = {"1.0.0": _schema("1.0.0", FLOAT_COLUMNS[: -len(Q_CMD)]), FRAME_FORMAT_VERSION: SCHEMA}
