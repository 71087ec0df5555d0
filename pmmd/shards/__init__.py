"""HDF5 shards of pmmd records: writer, reader, resumable conversion runner, manifest and reject ledger.

See docs/shard-format.md.
"""

from pmmd.shards.ledger import Reject, read_ledger
from pmmd.shards.manifest import merge, read_manifest
from pmmd.shards.reader import ShardDataset, shard_files
from pmmd.shards.runner import add_runner_arguments, parse_part, run_conversion
from pmmd.shards.schema import SCHEMA_VERSION, ShardSpec
from pmmd.shards.writer import ShardWriter

__all__ = [
    "SCHEMA_VERSION", "Reject", "ShardDataset", "ShardSpec", "ShardWriter", "add_runner_arguments", "merge",
    "parse_part", "read_ledger", "read_manifest", "run_conversion", "shard_files",
]
