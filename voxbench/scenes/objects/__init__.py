"""Procedural object set shaped like ModelNet40 categories, with real parametric variation per seed.

Each category is a small builder that draws its proportions and its style (leg count and shape,
backrest kind, body type, ...) from a numpy Generator and assembles trimesh primitives in metres.
:func:`make_object` then normalises the result:

* z up, x forward (the front of a chair, sofa, monitor, car or person faces +x);
* the axis-aligned bounding box is centred at the origin (x, y and z);
* scaled so the farthest vertex is at distance 1: the object fits the unit sphere, touching it;
* it rests on the plane ``z = mesh.bounds[0, 2]`` (negative): place it on a floor at height h by
  translating it up by ``h - mesh.bounds[0, 2]``.

``make_object(name, rng, normalize=False)`` returns the same object at its real size in metres,
bounding box centred in x and y, resting on z = 0 (the scene generators use this for cars and
pedestrians). Meshes are unions of closed parts ("watertight-ish"), a few hundred to a few
thousand triangles each.
"""

from __future__ import annotations

from .catalogue import OBJECT_CLASSES, UnknownObjectError, make_car, make_object, make_person


__all__ = ["OBJECT_CLASSES", "make_object", "UnknownObjectError", "make_car", "make_person"]
