"""voxbench: a benchmark and dataset generator for per-voxel scan registration under bias."""

import os as _os

__version__ = "0.1.0"

# numba must not vectorise voxbench.exact's libm calls with Intel's SVML (other roundings): it
# reads this when it is first imported, which voxbench does after this line.
_os.environ.setdefault("NUMBA_DISABLE_INTEL_SVML", "1")

# The package root imports nothing else, so that `import voxbench.data` needs neither gymnasium nor torch;
# `import voxbench.envs` registers the Gymnasium environments (or gym.make("voxbench.envs:voxbench/...")).
