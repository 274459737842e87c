"""The object catalogue: the category -> builder table, :data:`OBJECT_CLASSES`, :func:`make_object`
(normalised or at real size) and the real-size cars and people the scenes place.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from .. import geometry as g

from .furniture import (
    _bed,
    _bench,
    _bookshelf,
    _chair,
    _desk,
    _door,
    _dresser,
    _night_stand,
    _sofa,
    _stairs,
    _table,
    _wardrobe,
)
from .household import (
    _bathtub,
    _bottle,
    _bowl,
    _cup,
    _flower_pot,
    _guitar,
    _keyboard,
    _lamp,
    _laptop,
    _monitor,
    _plant,
    _stool,
    _tent,
    _toilet,
    _vase,
)
from .people_and_vehicles import _airplane, _car, _cone, _person


class UnknownObjectError(KeyError):
    """An object category that the procedural set does not have."""

    def __str__(self) -> str:  # KeyError would print the message with quotes
        return str(self.args[0])


_BUILDERS: dict[str, Callable[[np.random.Generator], trimesh.Trimesh]] = {
    "airplane": _airplane,
    "bathtub": _bathtub,
    "bed": _bed,
    "bench": _bench,
    "bookshelf": _bookshelf,
    "bottle": _bottle,
    "bowl": _bowl,
    "car": _car,
    "chair": _chair,
    "cone": _cone,
    "cup": _cup,
    "desk": _desk,
    "door": _door,
    "dresser": _dresser,
    "flower_pot": _flower_pot,
    "guitar": _guitar,
    "keyboard": _keyboard,
    "lamp": _lamp,
    "laptop": _laptop,
    "monitor": _monitor,
    "night_stand": _night_stand,
    "person": _person,
    "plant": _plant,
    "sofa": _sofa,
    "stairs": _stairs,
    "stool": _stool,
    "table": _table,
    "tent": _tent,
    "toilet": _toilet,
    "vase": _vase,
    "wardrobe": _wardrobe,
}

OBJECT_CLASSES: tuple[str, ...] = tuple(_BUILDERS)


def make_object(name: str, rng: np.random.Generator, *, normalize: bool = True) -> trimesh.Trimesh:
    """A procedural object of ModelNet40 category ``name``, its shape drawn from ``rng``.

    name: one of :data:`OBJECT_CLASSES`; rng: numpy Generator (the same state gives the same vertices).
    normalize=True (default): bounding box centred at the origin, scaled to fit the unit sphere
    (farthest vertex at radius 1), z up, x forward; it rests on ``z = mesh.bounds[0, 2]``.
    normalize=False: real size in metres, bounding box centred in x and y, resting on z = 0.
    Raises :class:`UnknownObjectError` (a ``KeyError``) listing the known names.
    """
    try:
        builder = _BUILDERS[name]
    except KeyError:
        raise UnknownObjectError(f"unknown object class {name!r}; known: {', '.join(OBJECT_CLASSES)}") from None
    m = builder(rng)
    if normalize:
        return g.normalize_to_unit_sphere(m)
    v = np.asarray(m.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return g.mesh(v - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], m.faces)


def make_car(rng: np.random.Generator, kind: str | None = None) -> trimesh.Trimesh:
    """A car at real size (metres), x forward, bounding box centred in x-y, wheels on z = 0.

    kind: ``"sedan"``, ``"hatchback"``, ``"suv"``, ``"van"``, ``"pickup"`` or None (drawn from rng).
    """
    return _at_rest(_car(rng, kind))


def make_person(
    rng: np.random.Generator, height_m: float | None = None, stride_rad: float | None = None
) -> trimesh.Trimesh:
    """A person at real size (metres), facing +x, centred in x-y, feet on z = 0.

    height_m: body height (None: drawn in [1.5, 1.95]); stride_rad: leg half-angle of the walking pose.
    """
    return _at_rest(_person(rng, height_m, stride_rad))


def _at_rest(m: trimesh.Trimesh) -> trimesh.Trimesh:
    v = np.asarray(m.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return g.mesh(v - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], m.faces)
