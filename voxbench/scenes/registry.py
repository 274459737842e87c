"""The scene registry: every scene family a recipe's ``[scene] generator`` may name, its generator and the
units and ranges of its keywords. The recipes, the task builder and the command line all read it here.

A family is registered by one :class:`SceneFamily` entry of :data:`SCENE_FAMILIES`: its generator
``make(seed, **params) -> Scene`` and ``params`` (keyword -> :class:`~voxbench.scenes.base.SceneParam`), the
``PARAMS`` of its module.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass

from . import city, forest, residential
from .base import Scene, SceneParam


@dataclass(frozen=True)
class SceneFamily:
    """One registered scene family: ``name`` (the recipe's ``[scene] generator``), ``make`` (``f(seed, **params)
    -> Scene``) and ``params`` (keyword -> SceneParam: unit and range)."""

    name: str
    make: Callable[..., Scene]
    params: dict[str, SceneParam]


#: The registered scene families, by name.
SCENE_FAMILIES: dict[str, SceneFamily] = {
    f.name: f
    for f in (
        SceneFamily("forest", forest.make_forest, forest.PARAMS),
        SceneFamily("city", city.make_city, city.PARAMS),
        SceneFamily("residential", residential.make_residential, residential.PARAMS),
    )
}

#: Scene family -> generator ``f(seed, **params) -> Scene`` (the registry's generators).
SCENE_GENERATORS: dict[str, Callable[..., Scene]] = {name: f.make for name, f in SCENE_FAMILIES.items()}


def scene_family(name: str) -> SceneFamily:
    """The registry entry of ``name``; ``KeyError`` naming the known families."""
    try:
        return SCENE_FAMILIES[name]
    except KeyError:
        raise KeyError(f"unknown scene family {name!r}; known: {', '.join(SCENE_FAMILIES)}") from None


def scene_generator(name: str) -> Callable[..., Scene]:
    """The function that builds a scene family: ``make_forest``, ``make_city`` or ``make_residential``."""
    return scene_family(name).make


def scene_params(name: str) -> dict:
    """The keywords a recipe may set for scene generator ``name``: {keyword: (default, SceneParam)}.

    From the generator's signature (the default gives the type) and its family's ``params``
    declarations (unit and range); a keyword without a declaration is a bug, raised here."""
    family = scene_family(name)
    out = {}
    for key, p in inspect.signature(family.make).parameters.items():
        if key == "seed" or p.kind not in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD):
            continue
        if key not in family.params:
            raise RuntimeError(f"voxbench.scenes.{name}.PARAMS declares no unit and range for make_{name}'s {key!r}")
        out[key] = (p.default, family.params[key])
    return out


def make_scene(family: str, seed: int, **params) -> Scene:
    """Build a scene of ``family`` (``"forest"``, ``"city"``, ``"residential"``) from ``seed`` and keyword ``params``.

    Raises ``KeyError`` naming the known families, ``TypeError`` naming an unknown parameter.
    """
    return scene_generator(family)(seed, **params)
