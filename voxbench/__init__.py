"""voxbench: a benchmark and dataset generator for per-voxel scan registration under bias."""

__version__ = "0.1.0"

from voxbench import envs as _envs  # noqa: E402,F401 - registers the gymnasium environments
