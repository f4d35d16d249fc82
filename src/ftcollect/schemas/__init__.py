"""Message definitions, topics, the frame schema, and the versions of what ftcollect writes.

LOG_SCHEMA_VERSION is the one version of the MCAP log layout (topics, types, metadata
record); FRAME_FORMAT_VERSION that of the Parquet frame schema of releases. Bump them when
any of their parts changes.
"""

from ftcollect.schemas.ros import (LOG_SCHEMA_VERSION, METADATA_NAME, TOPICS, FixedLayout,
                                   Topic, typestore)

__all__ = ["LOG_SCHEMA_VERSION", "METADATA_NAME", "TOPICS", "FixedLayout", "Topic", "typestore"]
