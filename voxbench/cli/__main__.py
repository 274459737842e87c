"""``python -m voxbench.cli``: the ``voxbench`` command."""

import sys

from voxbench.cli.entry import main

sys.exit(main())
