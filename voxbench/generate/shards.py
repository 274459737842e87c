"""The shards of a generation run: how a recipe's units are cut into shards, built, and handed to the workers.

:func:`shard_plan` cuts each split into contiguous blocks of units (ending where a sequence ends for a family
whose shards follow its sequences, :mod:`voxbench.families`); :func:`build_shard` builds one; a
:class:`ShardQueue` hands them out so that a worker keeps its sequence, stealing only when that pays
(:class:`SwitchCost`).
"""

from __future__ import annotations

import warnings
from typing import Callable

import numpy as np

from voxbench.families import family
from voxbench.recipes import Recipe
from voxbench.tasks import Unit, build_unit, concatenate_units


def shard_plan(recipe: Recipe) -> list[tuple[str, int, range]]:
    """Every shard of the dataset: (split, shard index, unit indices).

    ``splits.shard_size`` units a shard, numbered in unit order; the shards of a family whose shards follow
    its sequences (the scene family's, :mod:`voxbench.families`) also end where a sequence ends (a shard
    across two sequences makes its worker build both scenes).
    The shards' order is the units' order, so the dataset does not depend on where they are cut.
    """
    plan = []
    size = recipe.splits.shard_size
    per_sequence = recipe.scene.frames_per_sequence if family(recipe.dataset.family).sequence_shards else None
    for split, n_units in recipe.split_sizes.items():
        step = per_sequence or max(n_units, 1)
        starts = [
            (start, min(start + size, first + step, n_units))
            for first in range(0, n_units, step)
            for start in range(first, min(first + step, n_units), size)
        ]
        plan.extend((split, shard, range(lo, hi)) for shard, (lo, hi) in enumerate(starts))
    return plan


def _discard_stale_shards(writer, recipe: Recipe, plan: list) -> None:
    """Forget the staged shards that this plan does not cut the same way (a run of an older voxbench
    cut scene shards every ``shard_size`` units, across sequences; its shards recorded no range):
    they are built again."""
    size = recipe.splits.shard_size
    planned = {(s, i): (u.start, u.stop) for s, i, u in plan}
    for split, n_units in recipe.split_sizes.items():
        old = writer.shard_units(split)
        legacy = {i: (i * size, min((i + 1) * size, n_units)) for i in old}
        bad = sorted(i for i, units in old.items() if planned.get((split, i)) != (units or legacy[i]))
        if bad:
            warnings.warn(
                f"{writer.tmp_path}: {len(bad)} staged {split} shards were cut otherwise than this plan cuts "
                "them (an older voxbench's run); building them again",
                RuntimeWarning,
                stacklevel=3,
            )
            writer.discard_shards(split, bad)


def build_shard(recipe: Recipe, split: str, units: range) -> Unit:
    """Build and concatenate the units of one shard."""
    built = [build_unit(recipe, split, i) for i in units]
    return concatenate_units(built, recipe.dataset.points_per_voxel, family(recipe.dataset.family).frames)


def shard_group(recipe: Recipe, split: str, units: range):
    """The key of the state a shard's worker reuses: (split, sequence) for a recipe whose shards follow its
    sequences (a scene recipe: the scene, its BVH and trajectory are built once per worker per sequence), None
    otherwise."""
    if not family(recipe.dataset.family).sequence_shards:
        return None
    return split, units.start // recipe.scene.frames_per_sequence


class ShardQueue:
    """Hands out shards so that a worker keeps its sequence.

    ``next_for(group)`` returns the next shard of ``group`` (the one the worker last built) while
    that group has shards left; else the first shard of a group no worker has started; else the
    last shard of the group with the most left (a worker steals from the end, where the owner
    arrives last), if that group has more than ``switch_cost`` shards left: a worker that changes
    group first builds the group's scene, and stealing one of the owner's last few shards ends the
    run later than leaving them to it. Shards are (split, shard index, unit range); groups come
    from :func:`shard_group`.
    """

    def __init__(self, recipe: Recipe, todo: list[tuple[str, int, range]]):
        self._groups: dict = {}
        for item in todo:
            self._groups.setdefault(shard_group(recipe, item[0], item[2]), []).append(item)
        self._started: set = set()

    def __len__(self) -> int:
        return sum(len(v) for v in self._groups.values())

    def next_for(self, group=None, switch_cost: Callable[[], float] | None = None):
        """(group, shard) for a worker whose last shard was of ``group``; (None, None) when nothing is
        left for it. switch_cost: what changing group costs, in shards of work (:meth:`SwitchCost.shards`),
        asked only when the worker would steal; None: nothing."""
        if self._groups.get(group):
            return group, self._groups[group].pop(0)
        fresh = [g for g, items in self._groups.items() if items and g not in self._started]
        if fresh:
            self._started.add(fresh[0])
            return fresh[0], self._groups[fresh[0]].pop(0)
        busy = max((g for g, items in self._groups.items() if items), key=lambda g: len(self._groups[g]), default=None)
        if busy is None or len(self._groups[busy]) <= (switch_cost() if switch_cost is not None else 0.0):
            return None, None
        return busy, self._groups[busy].pop()


class SwitchCost:
    """What a worker's change of group costs, in shards, from the shards' measured times.

    ``done(worker, group, submitted_s, done_s)`` records a finished shard; a worker builds its shards
    one after the other, so a shard ran from its submission or the worker's previous shard, whichever
    is later. A shard of another group than the worker's previous one (or its first) pays the group's
    set-up (the scene and its BVH, and the worker's start for its first). ``shards()`` is
    ``(median switching shard - median other shard) / median other shard``, 0 until both were seen.
    """

    def __init__(self):
        self._last: dict = {}  # worker -> (group, done_s) of its latest shard
        self._switching: list[float] = []
        self._steady: list[float] = []

    def done(self, worker, group, submitted_s: float, done_s: float) -> None:
        last_group, last_done = self._last.get(worker, (_NO_GROUP, -np.inf))
        seconds = done_s - max(submitted_s, last_done)
        (self._steady if group == last_group else self._switching).append(seconds)
        self._last[worker] = (group, done_s)

    def shards(self) -> float:
        if not (self._switching and self._steady):
            return 0.0
        steady = float(np.median(self._steady))
        return max(0.0, (float(np.median(self._switching)) - steady) / steady) if steady > 0 else 0.0


_NO_GROUP = object()
