"""A dataset's identity: its id, its version and the digest of its definition (the recipe as parsed + the generator).

Identity is not integrity. The **content hash** (:mod:`voxbench.data.hashing`) pins every byte of every array: a
dataset regenerated on another CPU (another libm, another SIMD width in Embree) can differ in the last bits of a few
values and so has another content hash, yet it is the same dataset. The **definition digest** says which dataset a
file is meant to be, whatever machine made it: the sha256 of

1. ``b"voxbench-definition-v1\\n"``;
2. the canonical JSON (sorted keys, no spaces, ASCII-safe UTF-8) of
   ``{"generator_version": GENERATOR_VERSION, "recipe": <the recipe as parsed>}``, where the recipe as parsed is
   :meth:`voxbench.recipes.Recipe.as_dict` with ``used_only=True`` (the sections the family reads, every field with
   its default filled in), so that the TOML's formatting, comments, key order, ``1`` vs ``1.0`` and a default
   written out or left implicit change nothing, and one field's value changes it.

What the canonical form leaves out or rewrites (see :func:`canonical_definition`):

- ``dataset.description``: free text, it defines no array;
- path-valued fields: ``objects.source`` when it names a ModelNet40 folder (not ``"procedural"``) and
  ``source.path`` (the ``kitti`` family's folder) are replaced by :data:`FOLDER_MARKER`. Two machines that keep the
  same ModelNet40 or KITTI folder in different places get the same digest; what is *in* the folder is not part of the
  definition (it would mean reading every file): a different folder shows up as another content hash whose
  statistical fingerprint (:mod:`voxbench.data.fingerprint`) disagrees;
- numbers: an integral float (``10.0``) is written as the integer (``10``), so ``speed = 10`` and ``speed = 10.0``
  in a ``[scene] params`` table are the same definition.

:data:`GENERATOR_VERSION` is the version of the code that turns a recipe into arrays. **Bump it whenever that code
changes what a dataset's arrays hold** (voxbench/tasks/, voxels.py, d2d.py, sim/, scenes/, the schema): a checkpoint
trained on the old arrays is then no longer accepted for the new ones on the strength of the definition alone. A
change that only makes generation faster, or changes the last bits of a few values, keeps it.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

#: Version of the code that defines a dataset's arrays from its recipe. Bump it whenever that code changes
#: what the arrays hold (see the module docstring); it enters every definition digest.
GENERATOR_VERSION: int = 2

DEFINITION_PREAMBLE = b"voxbench-definition-v1\n"
#: What a path-valued recipe field is replaced by in the canonical definition.
FOLDER_MARKER = "<folder>"
#: ``(section, field)`` of the recipe fields that free text or a folder's location fill, not the data's definition.
EXCLUDED_FIELDS: tuple[tuple[str, str], ...] = (("dataset", "description"),)


def _canonical_value(value: Any) -> Any:
    """``value`` with tuples as lists, dict keys as strings and integral floats as ints (recursively)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"definition: a recipe value is {value!r}, which has no canonical JSON form")
        return int(value) if value.is_integer() and abs(value) < 2**53 else value
    if isinstance(value, int):
        return value
    if isinstance(value, dict):
        return {str(k): _canonical_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical_value(v) for v in value]
    raise TypeError(f"definition: a recipe value of type {type(value).__name__} has no canonical form: {value!r}")


def _as_recipe(recipe):
    from voxbench.recipes import Recipe, load_recipe

    return recipe if isinstance(recipe, Recipe) else load_recipe(recipe if isinstance(recipe, str) else Path(recipe))


def canonical_definition(recipe) -> dict:
    """The definition the digest is taken over: ``{"generator_version": ..., "recipe": {section: {field: value}}}``.

    recipe: a :class:`voxbench.recipes.Recipe`, a recipe path or TOML text (loaded with ``load_recipe``). Only the
    sections the family reads, defaults filled in; ``dataset.description`` left out; ``objects.source`` (when a
    folder) and ``source.path`` replaced by :data:`FOLDER_MARKER`; integral floats as ints.
    """
    return _definition(_as_recipe(recipe), GENERATOR_VERSION)


def _definition(recipe, generator_version: int) -> dict:
    sections = recipe.as_dict(used_only=True)
    for section, name in EXCLUDED_FIELDS:
        sections.get(section, {}).pop(name, None)
    objects = sections.get("objects")
    if objects is not None and objects.get("source") != "procedural":
        objects["source"] = FOLDER_MARKER
    source = sections.get("source")
    if source is not None and source.get("path"):
        source["path"] = FOLDER_MARKER
    return {"generator_version": int(generator_version), "recipe": _canonical_value(sections)}


def canonical_definition_bytes(recipe, *, generator_version: int | None = None) -> bytes:
    """The bytes hashed by :func:`definition_digest` (after its preamble)."""
    version = GENERATOR_VERSION if generator_version is None else generator_version
    if isinstance(version, bool) or not isinstance(version, int) or version < 0:
        raise ValueError(f"generator_version must be a non-negative integer, got {version!r}")
    definition = _definition(_as_recipe(recipe), version)
    return json.dumps(definition, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode()


def definition_digest(recipe, *, generator_version: int | None = None) -> str:
    """sha256 (64 hex digits) of a recipe's definition: what dataset it makes, independent of the machine.

    recipe: a :class:`voxbench.recipes.Recipe`, a recipe path or TOML text. generator_version: default
    :data:`GENERATOR_VERSION` (another value gives the digest that version of the generator would write).
    The same recipe reformatted (comments, order, spacing, defaults written out) gives the same digest; another value
    of any field the family reads, or another generator version, gives another. Path-valued fields (a ModelNet40 or
    KITTI folder) count only as "a folder", never by where it lies (see the module docstring).
    """
    data = canonical_definition_bytes(recipe, generator_version=generator_version)
    return hashlib.sha256(DEFINITION_PREAMBLE + data).hexdigest()


def definition_metadata(recipe) -> dict:
    """The metadata keys :func:`voxbench.generate.generate` writes: ``definition_digest`` and ``generator_version``.

    Both enter the content hash (they are content-defining metadata, as ``recipe_resolved`` is).
    """
    recipe = _as_recipe(recipe)
    return {"definition_digest": definition_digest(recipe), "generator_version": GENERATOR_VERSION}
