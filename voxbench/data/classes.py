"""The semantic classes of voxbench's datasets: a return's ``class_id`` (and a task's) is an index into
:data:`SEMANTIC_CLASSES`. Every scene generator labels its triangles with these and only these."""

from __future__ import annotations

# Semantic classes: the id is the index. Every generator uses these and only these.
SEMANTIC_CLASSES: tuple[str, ...] = (
    "unlabeled",  # 0
    "ground",  # 1: terrain, grass-free soil
    "road",  # 2
    "sidewalk",  # 3: sidewalks and curbs
    "building",  # 4: walls, facades, balconies
    "roof",  # 5
    "trunk",  # 6: tree trunks and branches
    "foliage",  # 7: leaves of trees
    "bush",  # 8
    "hedge",  # 9
    "lawn",  # 10
    "rock",  # 11
    "pole",  # 12
    "sign",  # 13
    "fence",  # 14
    "car",  # 15
    "pedestrian",  # 16
    "object",  # 17: an isolated object (procedural or ModelNet40)
)
SEMANTIC_ID: dict[str, int] = {name: i for i, name in enumerate(SEMANTIC_CLASSES)}
# Porous, leafy classes: the returns on which perspective shift biases D2D.
FOLIAGE_CLASS_IDS: frozenset[int] = frozenset(SEMANTIC_ID[c] for c in ("foliage", "bush", "hedge"))


def semantic_id(name: str) -> int:
    """Id of a semantic class by name; raises ``KeyError`` naming the unknown class."""
    try:
        return SEMANTIC_ID[name]
    except KeyError:
        raise KeyError(f"unknown semantic class {name!r}; known: {', '.join(SEMANTIC_CLASSES)}") from None
