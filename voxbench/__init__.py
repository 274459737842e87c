"""voxbench: a benchmark and dataset generator for per-voxel scan registration under bias."""

__version__ = "0.1.0"
