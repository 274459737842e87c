"""Trajectory.positions_at: pose_at's translations bit for bit (without slerp), and the velocity from them."""

import numpy as np
from scipy.spatial.transform import Rotation

from voxbench.scenes.base import Trajectory
from voxbench.pose import make_pose


def test_positions_at_are_pose_at_translations_and_velocity_is_known_by_hand():
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.uniform(0.05, 0.2, 30))
    poses = [make_pose(Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(size=3) * 10) for _ in times]
    traj = Trajectory(times, poses)
    t = np.concatenate([rng.uniform(times[0] - 1, times[-1] + 1, 500), times])
    np.testing.assert_array_equal(traj.positions_at(t), traj.pose_at(t)[:, :3, 3])
    static = Trajectory.static(make_pose(translation=(1.0, 2.0, 3.0)))
    np.testing.assert_array_equal(static.positions_at([0.0, 5.0]), [[1.0, 2.0, 3.0]] * 2)
    # 3 m/s along x and -1 m/s along z: the central difference is exact on a straight segment
    line = Trajectory(np.array([0.0, 10.0]), [make_pose(), make_pose(translation=(30.0, 0.0, -10.0))])
    np.testing.assert_allclose(line.velocity_at([2.0, 7.5]), [[3.0, 0.0, -1.0]] * 2, atol=1e-9)
