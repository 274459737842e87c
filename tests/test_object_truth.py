"""Object-task truth from firing times, checked a second, independent way.

``build_lidar_object_unit`` labels ``t_true`` from the object's trajectory at the times its
returns fired. Here each new-scan return is instead traced back through the mesh: its
noise-free hit point is mapped into the object's body frame at its firing time, written in
the barycentric coordinates of the triangle it hit, and that body point is carried to where
it was at the keyframe's mean firing time. Both must agree to 1 mm, at the sweep's seam
(where one scan hits the object at the start of its sweep and the other at the end) and
away from it, for a rotating sensor and for the paper's instantaneous one.
"""

from pathlib import Path

import numpy as np
import pytest

from voxbench.recipes import load_recipe, parse_recipe
from voxbench.tasks import body_smear, body_truth, build_unit, scan_object_pair

MINI = Path(__file__).resolve().parents[1] / "generators" / "modelnet40-lidar-mini.toml"
SEAM_DEG = 15.0


def _recipe(preset: str):
    text = load_recipe(MINI).text.replace('preset = "paper-matlab"', f'preset = "{preset}"')
    return parse_recipe(text)


def _seam_and_rest(recipe, n_search=80):
    """Indices of test tasks whose keyframe mean lies within 15 deg of the seam (azimuth +-180), and others."""
    seam, rest = [], []
    for i in range(n_search):
        unit = build_unit(recipe, "test", i)
        if len(unit) == 0:
            continue
        m = unit.tasks["mean_ref"][0]
        near = abs(abs(np.arctan2(m[1], m[0])) - np.pi) < np.deg2rad(SEAM_DEG)
        (seam if near else rest).append(i)
        if len(seam) >= 2 and len(rest) >= 2:
            break
    return seam[:2], rest[:2]


def _barycentric(p, tri):
    """Barycentric (u, v) of points p (P, 3) in triangles tri (P, 3, 3), and the distance off each plane."""
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    basis = np.stack([e1, e2], axis=2)  # (P, 3, 2)
    # the 2x2 normal equations per point
    gram = np.einsum("pki,pkj->pij", basis, basis)
    rhs = np.einsum("pki,pk->pi", basis, p - a)
    uv = np.linalg.solve(gram, rhs[..., None])[..., 0]
    off = np.linalg.norm(a + np.einsum("pki,pi->pk", basis, uv) - p, axis=1)
    return uv, off


def _independent_truth(pair):
    """t_true from triangles and barycentric coordinates in the body frame (see the module docstring)."""
    key, new = pair.scans
    on = pair.on_object[1]
    tau = new.time_s[on]
    # noise-free hit in the world: the sensor only translates, so a deskewed return is
    # beam * measured range + the sensor's displacement since the sweep began
    offset = pair.sensor_velocity * (tau - new.t0)[:, None]
    beam = (new.points_deskewed[on] - offset) / new.range_m[on][:, None]
    hit_world = pair.sensor_velocity * tau[:, None] + beam * new.range_true_m[on][:, None]
    # into the body frame at each return's firing time
    T_hit = pair.trajectory.pose_at(tau)
    body = np.einsum("pji,pj->pi", T_hit[:, :3, :3], hit_world - T_hit[:, :3, 3])
    tri = np.asarray(pair.mesh.triangles)[new.triangle[on]]
    uv, off = _barycentric(body, tri)
    assert off.max() < 1e-3, "a return does not lie on the triangle it hit"
    assert uv.min() > -1e-3 and uv.sum(axis=1).max() < 1 + 1e-3
    body_point = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
    t_ref = key.time_s[pair.on_object[0]].mean()
    T_ref = pair.trajectory.pose_at(np.array([t_ref]))[0]
    where_then = body_point @ T_ref[:3, :3].T + T_ref[:3, 3]
    # the displacement of each body point from where it was hit to where it was then (the
    # measured returns carry range noise along the beam, which is no displacement of the body)
    return (where_then - hit_world).mean(axis=0)


@pytest.mark.parametrize("preset", ["hdl64e", "paper-matlab"])
def test_truth_matches_body_points_at_firing_times(preset):
    recipe = _recipe(preset)
    seam, rest = _seam_and_rest(recipe)
    assert seam and rest, "the search found no task near the seam or none away from it"
    off_nominal = []
    for i in seam + rest:
        pair, _, _ = scan_object_pair(recipe, "test", i)
        t_true = build_unit(recipe, "test", i).tasks["t_true"][0]
        np.testing.assert_allclose(t_true, _independent_truth(pair), atol=1e-3)
        nominal = -pair.velocity * recipe.motion.dt_s  # the old label: columns exactly dt_s apart
        off_nominal.append(np.linalg.norm(t_true - nominal))
    if recipe.sensor.preset == "paper-matlab":
        np.testing.assert_allclose(off_nominal, 0.0, atol=1e-9)  # instantaneous: exactly -v dt
    else:
        assert max(off_nominal) > 0.01  # a rotating sweep: the nominal label is centimetres off


def test_body_truth_by_hand():
    from voxbench.pose import make_pose
    from voxbench.scenes.base import Trajectory

    v = np.array([2.0, -1.0, 0.5])
    traj = Trajectory(np.array([-1.0, 2.0]), [make_pose(translation=v * t) for t in (-1.0, 2.0)])
    points = np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 1.0]])
    times = np.array([0.10, 0.16])
    # translating body: v (t_ref - mean tau) = v (0.03 - 0.13)
    np.testing.assert_allclose(body_truth(traj, points, times, 0.03), v * -0.10, atol=1e-12)
    assert body_smear(traj, times) == pytest.approx(np.linalg.norm(v) * 0.06)
    assert body_smear(traj, np.array([0.2, 0.2])) == 0.0


def test_rotating_body_truth_by_hand():
    from scipy.spatial.transform import Rotation

    from voxbench.pose import make_pose
    from voxbench.scenes.base import Trajectory

    # a body spinning about z at 1 rad/s around the origin; a point at (1, 0, 0) hit at t = 0
    # was, at t_ref = pi/2, at (0, 1, 0)
    times = np.linspace(-1, 3, 401)
    poses = [make_pose(Rotation.from_euler("z", t).as_matrix(), np.zeros(3)) for t in times]
    traj = Trajectory(times, poses)
    got = body_truth(traj, np.array([[1.0, 0.0, 0.0]]), np.array([0.0]), np.pi / 2)
    np.testing.assert_allclose(got, [-1.0, 1.0, 0.0], atol=1e-6)


def test_global_shutter_scans_fire_at_once():
    recipe = _recipe("paper-matlab")
    pair, _, _ = scan_object_pair(recipe, "test", 0)
    for scan in pair.scans:
        assert np.all(scan.time_s == scan.t0)
    unit = build_unit(recipe, "test", 0)
    assert unit.tasks["sweep_smear_m"][0] == 0.0
