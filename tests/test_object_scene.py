"""Object-task scenes: one ground ray caster per process for every task, with the hits of a scene
built from scratch."""

import numpy as np
import trimesh

from voxbench.scenes.base import SceneBuilder, Trajectory
from voxbench.pose import make_pose
from voxbench.sim.raycast import SceneRaycaster
from voxbench.tasks import ground_quad, object_scene


def test_object_scenes_share_the_ground_caster_and_cast_as_a_fresh_scene():
    traj = Trajectory(
        np.array([0.0, 1.0]), [make_pose(translation=(5.0, 0.0, -1.0)), make_pose(translation=(6.0, 0, -1.0))]
    )
    a = object_scene(ground_quad(-1.7, 20.0), trimesh.creation.box((1, 1, 1)), traj)
    b = object_scene(ground_quad(-1.7, 20.0), trimesh.creation.icosphere(1), traj)
    other = object_scene(ground_quad(-2.0, 20.0), trimesh.creation.box((1, 1, 1)), traj)
    ca, cb, co = (SceneRaycaster.for_scene(s) for s in (a, b, other))
    assert ca.static is cb.static and co.static is not ca.static
    builder = SceneBuilder("object")
    builder.add(ground_quad(-1.7, 20.0), "ground", instance=0)
    builder.add_actor(trimesh.creation.icosphere(1), traj, "object", name="object")
    fresh = builder.build()
    rng = np.random.default_rng(0)
    d = rng.normal(size=(500, 3)) + np.array([5.0, 0.0, -0.5])
    times = rng.uniform(0, 1, 500)
    got, want = (
        cb.cast(np.zeros((500, 3)), d, times),
        SceneRaycaster.for_scene(fresh).cast(np.zeros((500, 3)), d, times),
    )
    assert 50 < (got.actor >= 0).sum() < 450 and (got.semantic >= 0).sum() > 100
    for name in ("distance", "triangle", "actor", "semantic", "instance"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
    # the hand-known case: straight down from 1.7 m above the ground hits it at 1.7 m
    down = cb.cast(np.zeros((1, 3)), np.array([[0.0, 0.0, -1.0]]), 0.0)
    np.testing.assert_allclose(down.distance, [1.7], rtol=1e-6)
