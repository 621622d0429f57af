"""Graspable sets as Parquet shards plus a manifest: schema, per-object rows, writer, readers.

`open(OUT)` reads a build from a local path or fsspec URL; `gomp_data.shards.stream` has the
torch IterableDataset (imported separately so that the CLI does not load torch).
"""

from gomp_data.shards.reader import GraspSets, ShardError, open
from gomp_data.shards.schema import OBSERVATION_POINTS, SCHEMA, SCHEMA_VERSION

__all__ = ["GraspSets", "OBSERVATION_POINTS", "SCHEMA", "SCHEMA_VERSION", "ShardError", "open"]
