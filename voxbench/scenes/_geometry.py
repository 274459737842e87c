"""The former name of :mod:`voxbench.scenes.geometry`, kept while a module still imports it: the same module object."""

import sys

from . import geometry

sys.modules[__name__] = geometry
