"""The shards of the disk-full tests: 6 train shards of 300 random tasks (tests/data/_helpers.py), with frames."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data"))
from _helpers import make_metadata, make_shards  # noqa: E402

METADATA = make_metadata(dataset_id="voxbench/disk-full-test-v0")
SHARDS = make_shards(12, [(300, 3)] * 6)
