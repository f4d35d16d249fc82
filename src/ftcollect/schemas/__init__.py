"""Message definitions, topics and versions of what ftcollect writes.

LOG_SCHEMA_VERSION is the one version of the MCAP log layout (topics, types, metadata
record); bump it when any of them changes.
"""

from ftcollect.schemas.ros import (LOG_SCHEMA_VERSION, METADATA_NAME, TOPICS, FixedLayout,
                                   Topic, typestore)

__all__ = ["LOG_SCHEMA_VERSION", "METADATA_NAME", "TOPICS", "FixedLayout", "Topic", "typestore"]
